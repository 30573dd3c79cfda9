r"""Frequency response functions by modal superposition.

Receptance with mass-normalized modes and proportional (modal) damping
(Ewins, *Modal Testing*, 2000, sec. 2.3; method notes):

$$H_{jk}(\omega) = \sum_r \frac{\phi_{jr}\,\phi_{kr}}{\omega_r^2 - \omega^2 + 2 i \zeta_r \omega_r \omega}$$

Default damping ratio 1 % on every mode, as in the reference paper. Measured
shapes have no mass normalization; `scaled_test_shapes` brings them to the
paired model shapes' scale by the modal scale factor so that a "test" FRF can be
synthesized from the identified modes.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Complex, Float

from ..modal._mac import modal_scale_factor

DEFAULT_DAMPING = 0.01


def receptance(
    frequencies_hz: Float[Array, " mode"],
    shapes_out: Float[Array, "out mode"],
    shapes_in: Float[Array, "in mode"],
    omega_hz: Float[Array, " freq"],
    damping: float | Float[Array, " mode"] = DEFAULT_DAMPING,
) -> Complex[Array, "freq out in"]:
    """Receptance `H(f)` (m/N) between the `in` and `out` DOFs at the frequencies `omega_hz`.

    **Arguments:**

    - `frequencies_hz`, `shapes_*`: natural frequencies and mass-normalized
      shapes at the output and input DOFs (columns are modes).
    - `omega_hz`: where to evaluate, Hz.
    - `damping`: modal damping ratio, one value or one per mode.
    """
    wr = 2 * jnp.pi * jnp.asarray(frequencies_hz)
    w = 2 * jnp.pi * jnp.asarray(omega_hz)
    zeta = jnp.broadcast_to(jnp.asarray(damping, dtype=wr.dtype), wr.shape)
    den = wr[None, :] ** 2 - w[:, None] ** 2 + 2j * zeta[None, :] * wr[None, :] * w[:, None]
    return jnp.einsum("or,ir,fr->foi", jnp.asarray(shapes_out), jnp.asarray(shapes_in), 1.0 / den)


def scaled_test_shapes(test_shapes, model_shapes) -> np.ndarray:
    """Each test shape scaled (sign included) to its paired model shape by the modal scale factor."""
    test_shapes = np.asarray(test_shapes)
    msf = np.asarray(modal_scale_factor(np.asarray(model_shapes), test_shapes))
    return test_shapes * msf[None, :]


def frequency_grid(f_max_hz: float, n: int = 2000, f_min_hz: float | None = None) -> np.ndarray:
    """An evenly spaced grid from `f_min_hz` (default `f_max / n`) to `f_max_hz`."""
    lo = f_max_hz / n if f_min_hz is None else f_min_hz
    return np.linspace(lo, f_max_hz, n)
