"""FRFs of three known modes with noise: the data of the stated-interval coverage checks of `identify`.

Three modes (30, 62, 130 Hz; damping 1, 3, 5 %), 4 sensors in `uy`, one
excitation at sensor 1, 601 lines in 0-200 Hz, receptance by modal
superposition $H_{oi}(\\omega) = \\sum_r \\phi_{or} \\phi_{ir} / (\\omega_r^2 -
\\omega^2 + 2 i \\zeta_r \\omega_r \\omega)$. The shapes are fixed (seed 99,
first row 1 so the driving point sees every mode); only the noise changes with
the seed. The 5 %-damped 130 Hz mode has its peak about 100 times below the
30 Hz one, so additive noise of 1 % of the largest |H| hides it.

Used by `benchmarks/identify_coverage.py` and `tests/test_identify.py`.
"""

from __future__ import annotations

import math

import numpy as np

from jaxupdate import MeasuredFRF

#: The true natural frequencies (Hz) and damping ratios.
FREQUENCIES_HZ = (30.0, 62.0, 130.0)
DAMPING = (0.01, 0.03, 0.05)
SENSORS = tuple((k + 1, "uy") for k in range(4))
EXCITATIONS = ((1, "uy"),)


def exact_frf() -> tuple[np.ndarray, np.ndarray]:
    """The noise-free data: `(f, h)` with `h` of shape `(sensor, excitation, line)`."""
    fr, zeta = np.asarray(FREQUENCIES_HZ), np.asarray(DAMPING)
    phi = np.random.default_rng(99).normal(size=(len(SENSORS), len(fr)))
    phi[0] = 1.0
    f = np.linspace(0.0, 200.0, 601)
    w, wr = 2 * np.pi * f[:, None], 2 * np.pi * fr
    return f, np.einsum("or,ir,fr->oif", phi, phi[:1], 1.0 / (wr**2 - w**2 + 2j * zeta * wr * w))


def three_mode_frf(noise: float, seed: int, *, multiplicative: bool = False, coherence: bool = False) -> MeasuredFRF:
    """The three modes' FRFs with complex Gaussian noise.

    **Arguments:**

    - `noise`: the noise's standard deviation, as a fraction of each FRF's
      largest |H| (additive, the same on every line) or, with
      `multiplicative`, of |H| on each line (largest at the peaks).
    - `seed`: the noise's seed (`numpy.random.default_rng`).
    - `coherence`: give the coherence that says how large the noise is,
      $|\\gamma| / \\sqrt{1 - \\gamma^2} = 1 / \\text{noise}$; without it the data
      carry no coherence.

    **Returns:** a `MeasuredFRF` (receptance).
    """
    f, h0 = exact_frf()
    rng = np.random.default_rng(seed)
    e = (rng.normal(size=h0.shape) + 1j * rng.normal(size=h0.shape)) / math.sqrt(2)
    h = h0 * (1 + noise * e) if multiplicative else h0 + noise * np.abs(h0).max(axis=2, keepdims=True) * e
    coh = np.full(h.shape, 1 / (1 + noise**2)) if coherence else None
    return MeasuredFRF(f, h, list(SENSORS), list(EXCITATIONS), coherence=coh)
