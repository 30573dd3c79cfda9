"""Shared test set-up: float64 everywhere, as the CLI and benchmarks do."""

import jax
import pytest

jax.config.update("jax_enable_x64", True)


@pytest.fixture(scope="session")
def garteur():
    """The bundled frame's nominal model (66 parameters), built once."""
    from jaxupdate.examples import garteur_model

    return garteur_model()
