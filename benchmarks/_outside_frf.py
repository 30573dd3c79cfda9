"""FRFs from a simulator written apart from `jaxupdate`: the outside data of the identification coverage checks.

Nothing here goes through the project's modal superposition
(`correlation/_frf.py`, `examples/three_modes.py`, `tests/_frf_sim.py`): the
receptance is the direct solution of the frequency-domain equations of motion
of a spring-mass chain, line by line,

$$(K - \\omega^2 M + i \\omega C)\\, H(\\omega) = F,$$

so the damping model (Rayleigh, $C = a M + b K$: the damping ratio varies by
mode, $\\zeta_r = a / (2\\omega_r) + b \\omega_r / 2$), the noise model
(proportional to $|H|$ on each line plus a floor of a fraction of each FRF's
peak), the excitation (the second mass, not a sensor at the chain's end) and
the band (cut so that its top is inside a mode's half-power band) all differ
from the project's own checks.

The chain: six masses between two walls, springs of 1e6 N/m except the
perturbations written below. Mass 3 lies close to a node of the second mode
(a fixed-fixed chain of six equal masses has no mass at a node; the masses
and springs are chosen so that mode 2's component at mass 3 is about 4 % of
its largest); the driving point is mass 2.

Used by `benchmarks/identify_outside.py` and `tests/test_identify_outside.py`.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from jaxupdate import MeasuredFRF

MASSES_KG = np.array([1.0, 2.6, 0.8, 1.1, 0.9, 1.2])
SPRINGS_N_PER_M = np.array([1.0e6, 0.8e6, 1.4e6, 1.1e6, 0.9e6, 1.2e6, 1.0e6])  # wall, 1-2, ..., 6, wall
SENSORS = tuple((k + 1, "ux") for k in range(6))
EXCITATIONS = ((2, "ux"),)
#: Damping ratio of modes 1 and 4 that fixes the Rayleigh coefficients.
RAYLEIGH_ZETA = 0.02
#: Lines 0 .. F_MAX_HZ with spacing DF_HZ.
F_MAX_HZ, DF_HZ = 400.0, 0.5
PROPORTIONAL_NOISE, FLOOR_NOISE = 0.02, 0.001


def matrices(masses=MASSES_KG, springs=SPRINGS_N_PER_M) -> tuple[np.ndarray, np.ndarray]:
    """`(K, M)` of the fixed-fixed chain, assembled spring by spring."""
    n = len(masses)
    K = np.zeros((n, n))
    for s, k in enumerate(springs):
        ends = [e for e in (s - 1, s) if 0 <= e < n]
        for a in ends:
            K[a, a] += k
        if len(ends) == 2:
            K[ends[0], ends[1]] -= k
            K[ends[1], ends[0]] -= k
    return K, np.diag(np.asarray(masses, float))


def normal_modes() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`(f_hz, zeta, phi)`: undamped natural frequencies, Rayleigh damping ratios, mass-normalized shapes (scipy)."""
    K, M = matrices()
    lam, phi = scipy.linalg.eigh(K, M)
    w = np.sqrt(lam)
    a, b = rayleigh()
    return w / (2 * np.pi), a / (2 * w) + b * w / 2, phi


def rayleigh() -> tuple[float, float]:
    """`(a, b)` of `C = a M + b K` with damping RAYLEIGH_ZETA at modes 1 and 4."""
    K, M = matrices()
    w = np.sqrt(scipy.linalg.eigh(K, M, eigvals_only=True))
    w1, w4 = w[0], w[3]
    # zeta(w) = a/(2w) + b w/2 equal to z at w1 and w4.
    A = np.array([[1 / (2 * w1), w1 / 2], [1 / (2 * w4), w4 / 2]])
    a, b = np.linalg.solve(A, [RAYLEIGH_ZETA, RAYLEIGH_ZETA])
    return float(a), float(b)


def band_hz() -> tuple[float, float]:
    """The band: from below mode 1 to inside mode 5's half-power band (a quarter of it above the top)."""
    f, zeta, _ = normal_modes()
    return 0.5 * f[0], f[4] * (1 + 0.5 * zeta[4])


def exact_frf(df_hz: float = DF_HZ, f_start_hz: float = 0.0, excitations=EXCITATIONS,
              damping: str = "rayleigh") -> tuple[np.ndarray, np.ndarray]:
    """`(f, h)`: lines and the noise-free receptance `(sensor, excitation, line)` by direct solution per line.

    `damping`: `"rayleigh"` (viscous, `C = a M + b K`) or `"hysteretic"` (structural, `K (1 + i eta)` with
    `eta = 2 RAYLEIGH_ZETA`, no `C`): the undamped frequencies are the same, the poles are not
    ($|\\lambda| = \\omega_r (1 + \\eta^2)^{1/4}$ for the hysteretic one).
    """
    if f_start_hz < 0 or df_hz <= 0:
        raise ValueError(f"needs f_start_hz >= 0 and df_hz > 0, got {f_start_hz} and {df_hz}")
    K, M = matrices()
    a, b = rayleigh()
    if damping == "hysteretic":
        K, C = K * (1 + 2j * RAYLEIGH_ZETA), np.zeros_like(K)
    elif damping == "rayleigh":
        C = a * M + b * K
    else:
        raise ValueError(f"damping must be 'rayleigh' or 'hysteretic', got {damping!r}")
    f = np.arange(f_start_hz, F_MAX_HZ + 0.5 * df_hz, df_hz)
    inp = [n - 1 for n, _ in excitations]
    F = np.zeros((K.shape[0], len(inp)))
    F[inp, range(len(inp))] = 1.0
    h = np.empty((K.shape[0], len(inp), f.size), complex)
    for k, fk in enumerate(f):
        w = 2 * np.pi * fk
        h[:, :, k] = np.linalg.solve(K - w**2 * M + 1j * w * C, F)
    out = [n - 1 for n, _ in SENSORS]
    return f, h[out]


def outside_frf(seed: int, *, proportional: float = PROPORTIONAL_NOISE, floor: float = FLOOR_NOISE,
                df_hz: float = DF_HZ, f_start_hz: float = 0.0, excitations=EXCITATIONS,
                damping: str = "rayleigh") -> MeasuredFRF:
    """The chain's FRFs with noise: `proportional` of |H| on each line plus `floor` of each FRF's peak, complex Gaussian.

    `df_hz` and `f_start_hz` set the lines (`f_start_hz, f_start_hz + df_hz, ...` up to `F_MAX_HZ`);
    `excitations` the driving points (`((3, "ux"),)` drives mode 2 near its node); `damping` as in `exact_frf`.
    """
    f, h0 = exact_frf(df_hz, f_start_hz, excitations, damping)
    rng = np.random.default_rng(seed)
    e1 = (rng.standard_normal(h0.shape) + 1j * rng.standard_normal(h0.shape)) / np.sqrt(2)
    e2 = (rng.standard_normal(h0.shape) + 1j * rng.standard_normal(h0.shape)) / np.sqrt(2)
    h = h0 * (1 + proportional * e1) + floor * np.abs(h0).max(axis=2, keepdims=True) * e2
    return MeasuredFRF(f, h, list(SENSORS), list(excitations))
