"""Precision checks.

The library never flips JAX's configuration at import time; the CLI, the tests
and the benchmarks enable x64. Library entry points call `check_x64` so that a
user who forgot gets a clear message instead of silently wrong eigenvectors.
"""

from __future__ import annotations

import jax


def x64_enabled() -> bool:
    return bool(jax.config.read("jax_enable_x64"))


def check_x64(where: str = "jaxupdate") -> None:
    """Raise `TypeError` when JAX runs in float32.

    Modal sensitivities and eigenvector derivatives lose most of their digits in
    float32; the engine refuses rather than returning them.
    """
    if not x64_enabled():
        raise TypeError(
            f"{where}: float64 is required; call jax.config.update('jax_enable_x64', True) "
            "before using jaxupdate (the CLI does this for you)"
        )


def enable_x64() -> None:
    """Turn on float64 in JAX (for applications: CLI, tests, benchmarks)."""
    jax.config.update("jax_enable_x64", True)
