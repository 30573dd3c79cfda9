r"""Modal identification from measured FRFs: poles, real mode shapes, and their uncertainty from the data.

The chain (Peeters et al., "The PolyMAX frequency-domain method", Shock Vib.
11, 2004, is the industrial form of the same steps):

1. LSCF poles at orders 1..`max_order` through sdypy-EMA, and the
   stabilization diagram with its automatic rule (`_stabilization.py`), or the
   user's picks;
2. residues of the chosen poles by least squares in the frequency domain
   (LSFD, sdypy-EMA's `LSFD`), then the poles refined by nonlinear least
   squares with the linearized covariance (`_modal_fit.py`);
3. a complex shape per mode, the dominant left singular vector of its
   `(sensor, excitation)` residue matrix (rank one for a proportional
   structure), and the real normal mode nearest it: the shape rotated in the
   complex plane so that its real part is largest (Ibrahim, "Computation of
   normal modes from identified complex modes", AIAA J. 21, 1983);
   complexity by the modal phase collinearity MPC and the mean phase
   deviation MPD (Pappa, Elliott & Schenk, J. Guid. Control Dyn. 16, 1993);
4. uncertainty: the frequency's standard deviation from the noise (the fit's
   covariance), and the shape's from the residues' covariance propagated
   through step 3 by sampling. The scatter of the stable poles across model
   orders is computed and reported beside it, not added: it measures how the
   LSCF estimate moves with the order, not the error of the refined estimate,
   and adding it made the intervals cover the truth more often than they say
   (tests/test_identify.py, `test_stated_interval_covers_as_stated`: with the
   noise part alone the coverage over 50 seeds is the nominal one).
5. where that statement cannot be trusted (the half-power band not inside the
   band, a node at the driving point, a residual correlated around the pole),
   the mode is flagged with the reason instead (`_identify_checks.py`, measured
   on an outside simulator in `benchmarks/identify_outside.py`).

Uncertainties are written as the engine reads them (`_distance.py`: the stated
imprecision is the half-width of a uniform interval): `frequency_pct` is
$\sqrt{3}\,\sigma_f / f$ in percent, so the engine's standard deviation is the
identified one; for Gaussian errors the interval $f (1 \pm$ `frequency_pct`$/100)$
holds the true frequency with probability 0.917 (`INTERVAL_COVERAGE`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..base._errors import InputError
from ._frf_data import MeasuredFRF
from ._measured import MeasuredModes
from ..base._constants import MPC_HOLD_OUT
from ._identify_checks import UNRELIABLE_INFLATION, driving_point_ratio, residual_correlation_z, unreliable_reasons
from ._modal_fit import PoleResidueFit, fit_pole_residue, frequency_and_damping
from ._stabilization import Stabilization, lscf_poles, pick_columns, stabilization

#: Half-width of the stated interval in standard deviations (uniform interval of the same std).
HALF_WIDTH_SIGMAS = math.sqrt(3.0)
#: Probability that a Gaussian error falls inside +- sqrt(3) standard deviations.
INTERVAL_COVERAGE = math.erf(HALF_WIDTH_SIGMAS / math.sqrt(2.0))
DEFAULT_MAX_ORDER = 40
_SHAPE_SAMPLES = 200


@dataclasses.dataclass(frozen=True)
class IdentifiedModes:
    """Modes identified from FRFs, with the evidence.

    **Fields:**

    - `sensors`: `(node, dof)` of the shape rows.
    - `frequencies_hz`, `damping`: `(mode,)` undamped natural frequencies and damping ratios.
    - `shapes`: `(sensor, mode)` real normal modes, largest component +1.
    - `complex_shapes`: `(sensor, mode)` the complex shapes they come from.
    - `mpc`, `mpd_deg`: `(mode,)` modal phase collinearity (1 = real) and mean phase deviation.
    - `frequency_std_hz`: the frequency's standard deviation from the FRF noise
      (the stated one); `frequency_std_orders_hz`: the scatter of its stable
      poles across model orders (reported, not stated).
    - `damping_std`: `(mode,)` standard deviation of the damping ratios (noise).
    - `shape_std`: `(sensor, mode)` standard deviation of each shape component
      (relative to the largest component).
    - `stabilization`: the diagram and the rule.
    - `fit`: the pole-residue fit; `band_hz`: the band.
    - `warnings`: lines for the user (complex modes, weak excitation, unreliable uncertainty).
    - `unreliable_because`: per mode, the reasons its stated uncertainty is
      not to be trusted (band edge, node at the driving point, misfit;
      `_identify_checks.py`), empty when none.
    - `driving_point_ratio`, `residual_correlation_z`: `(mode,)` the numbers
      the node and misfit checks read (NaN where they cannot be computed).
    """

    sensors: tuple[tuple[int, str], ...]
    frequencies_hz: np.ndarray
    damping: np.ndarray
    shapes: np.ndarray
    complex_shapes: np.ndarray
    mpc: np.ndarray
    mpd_deg: np.ndarray
    frequency_std_hz: np.ndarray
    frequency_std_orders_hz: np.ndarray
    damping_std: np.ndarray
    shape_std: np.ndarray
    stabilization: Stabilization
    fit: PoleResidueFit
    band_hz: tuple[float, float]
    warnings: list[str]
    source: str | None = None
    unreliable_because: tuple[tuple[str, ...], ...] = ()
    driving_point_ratio: np.ndarray | None = None
    residual_correlation_z: np.ndarray | None = None

    @property
    def uncertainty_reliable(self) -> np.ndarray:
        """`(mode,)` False where the stated uncertainty is flagged unreliable."""
        if not self.unreliable_because:
            return np.ones(self.frequencies_hz.size, bool)
        return np.array([not why for why in self.unreliable_because], bool)

    @property
    def frequency_pct(self) -> np.ndarray:
        """`(mode,)` stated half-width, percent of the frequency."""
        return 100.0 * HALF_WIDTH_SIGMAS * self.frequency_std_hz / self.frequencies_hz

    @property
    def shape_pct(self) -> np.ndarray:
        """`(mode,)` stated half-width of a shape component, percent of the largest (RMS over sensors)."""
        return 100.0 * HALF_WIDTH_SIGMAS * np.sqrt(np.mean(self.shape_std**2, axis=0))

    @property
    def inflation(self) -> np.ndarray:
        """`(mode,)` the factor on the stated half-widths in the modes file: `UNRELIABLE_INFLATION` where the
        uncertainty is flagged unreliable, 1 elsewhere."""
        return np.where(self.uncertainty_reliable, 1.0, UNRELIABLE_INFLATION)

    def to_measured(self) -> MeasuredModes:
        """The modes as `MeasuredModes`: per-mode uncertainty (a flagged mode's widened by `inflation`: what the
        fit reads is what the checks trust), and as scalars their quadratic means."""
        fp, sp = self.frequency_pct * self.inflation, self.shape_pct * self.inflation
        return MeasuredModes(
            sensors=self.sensors, frequencies_hz=self.frequencies_hz, shapes=self.shapes,
            frequency_pct=float(np.sqrt(np.mean(fp**2))), shape_pct=float(np.sqrt(np.mean(sp**2))),
            source=self.source, frequency_pct_per_mode=fp, shape_pct_per_mode=sp, mpc_per_mode=self.mpc,
        )

    def identification_json(self, stabilization_png: str | None = None) -> dict:
        """The `identification` block of the modes file (information, not read back)."""
        return {
            "method": "LSCF poles (sdypy-EMA), LSFD residues, nonlinear least-squares refinement",
            "band_hz": [float(self.band_hz[0]), float(self.band_hz[1])],
            "rule": self.stabilization.rule,
            "interval": f"frequency_pct is sqrt(3) standard deviations: coverage {INTERVAL_COVERAGE:.3f} for Gaussian errors",
            "stabilization_png": stabilization_png,
            "modes": [
                {
                    "frequency_hz": float(self.frequencies_hz[j]),
                    "frequency_std_hz": float(self.frequency_std_hz[j]),
                    "frequency_std_orders_hz": float(self.frequency_std_orders_hz[j]),
                    "damping_ratio": float(self.damping[j]),
                    "damping_std": float(self.damping_std[j]),
                    "mpc": float(self.mpc[j]),
                    "mpd_deg": float(self.mpd_deg[j]),
                    "stable_orders": len(self.stabilization.columns[self.stabilization.modes[j]]),
                    "uncertainty_reliable": bool(self.uncertainty_reliable[j]),
                    "unreliable_because": list(self.unreliable_because[j]) if self.unreliable_because else [],
                    "uncertainty_inflation": float(self.inflation[j]),
                    "driving_point_ratio": _number(self.driving_point_ratio, j),
                    "residual_correlation_z": _number(self.residual_correlation_z, j),
                }
                for j in range(self.frequencies_hz.size)
            ],
            "warnings": list(self.warnings),
        }


def _number(a, j):
    """`a[j]` as a float, or None for a missing array or a NaN (JSON has no NaN)."""
    return None if a is None or not np.isfinite(a[j]) else float(a[j])


def real_mode(psi: np.ndarray) -> tuple[np.ndarray, float, float]:
    """The real normal mode nearest a complex shape, its MPC and MPD (degrees).

    The rotation $e^{-i\\theta}$ with $\\theta = \\arg(\\psi^T\\psi)/2$ maximizes
    $\\|\\mathrm{Re}(e^{-i\\theta}\\psi)\\|$; $\\mathrm{MPC} = |\\psi^T\\psi|^2 / (\\psi^H\\psi)^2$.
    """
    psi = np.asarray(psi, dtype=complex)
    s = np.sum(psi * psi)
    theta = 0.5 * np.angle(s)
    rot = psi * np.exp(-1j * theta)
    phi = rot.real
    mpc = float(abs(s) ** 2 / np.sum(np.abs(psi) ** 2) ** 2)
    # Phase of each component off the mode's line, folded to [0, 90] degrees.
    dev = np.abs(np.angle(rot))
    dev = np.minimum(dev, np.pi - dev)
    mag = np.abs(psi)
    mpd = float(np.degrees(np.sum(mag * dev) / np.sum(mag)))
    k = int(np.argmax(np.abs(phi)))
    return phi / phi[k], mpc, mpd


def _mode_shape(R: np.ndarray) -> np.ndarray:
    """Dominant left singular vector of a `(sensor, excitation)` residue matrix, scaled by its singular value."""
    u, s, _ = np.linalg.svd(R, full_matrices=False)
    return u[:, 0] * s[0]


def _shape_std(fit: PoleResidueFit, n_out: int, n_in: int, shapes: np.ndarray, rng) -> np.ndarray:
    """Standard deviation of each real-shape component by sampling the residues' covariance."""
    m = fit.poles.size
    std = np.empty((n_out, m))
    rows = n_out * n_in
    for j in range(m):
        draws = np.empty((_SHAPE_SAMPLES, n_out))
        idx = [j, m + j]
        L = [np.linalg.cholesky(fit.residue_cov[k][np.ix_(idx, idx)] + 1e-300 * np.eye(2)) for k in range(rows)]
        for s in range(_SHAPE_SAMPLES):
            z = np.array([L[k] @ rng.standard_normal(2) for k in range(rows)])
            R = (fit.residues[:, j] + z[:, 0] + 1j * z[:, 1]).reshape(n_out, n_in)
            phi, _, _ = real_mode(_mode_shape(R))
            ref = shapes[:, j]
            draws[s] = phi * (phi @ ref) / (phi @ phi)  # same scale and sign as the estimate
        std[:, j] = np.std(draws, axis=0)
    return std


def identify(
    frf: MeasuredFRF,
    band_hz: tuple[float, float],
    *,
    max_order: int = DEFAULT_MAX_ORDER,
    pick_hz=None,
    seed: int = 0,
) -> IdentifiedModes:
    """Identify the modes of a band from measured FRFs.

    **Arguments:**

    - `frf`: the measured FRFs (any kind; converted to receptance).
    - `band_hz`: `(f_min, f_max)`, Hz, inside the data.
    - `max_order`: highest LSCF model order (pole pairs).
    - `pick_hz`: optional frequencies; the pole columns nearest them are taken
      instead of the automatic rule.
    - `seed`: seed of the shape-uncertainty sampling.

    **Returns:**

    `IdentifiedModes`; an `InputError` on `--band` when no mode is stable in the band.
    """
    f_min, f_max = float(band_hz[0]), float(band_hz[1])
    idx = frf.check_band(f_min, f_max)
    idx = idx[frf.frequencies_hz[idx] > 0.0]
    freq = frf.frequencies_hz[idx]
    H = frf.receptance()[:, :, idx]
    n_out, n_in = H.shape[:2]
    rows = H.reshape(n_out * n_in, -1)
    coh = None if frf.coherence is None else frf.coherence[:, :, idx].reshape(n_out * n_in, -1)

    # LSCF sees the lines from 0 Hz (sdypy zero-pads below the first) to the band's top.
    top = frf.frequencies_hz <= freq[-1] + 1e-9 * freq[-1]
    all_poles = lscf_poles(frf.frequencies_hz[top], frf.receptance()[:, :, top].reshape(n_out * n_in, -1), f_min, max_order)
    stab = stabilization(all_poles, f_min, f_max)
    nuisance = []
    if pick_hz:
        auto = stab.modes
        stab = pick_columns(stab, list(pick_hz), frf.source)
        # The modes the automatic rule finds and the user left out stay in the
        # fit, unreported: left out, they would pull the picked poles to them.
        nuisance = [c for c in auto if c not in stab.modes]
    if not stab.modes:
        raise InputError(f"no stable pole in the band {f_min:g}-{f_max:g} Hz ({stab.rule})", source=frf.source, field="--band")
    poles0 = np.array([stab.start_pole(c) for c in stab.modes + nuisance])

    fit = _reported(fit_pole_residue(freq, rows, poles0, coh), len(stab.modes))
    f, zeta, sf_noise, sz = frequency_and_damping(fit.poles, fit.pole_cov)
    sf_orders = np.array([np.std(np.abs(stab.column_poles(c)) / (2 * np.pi), ddof=1) for c in stab.modes])
    order = np.argsort(f)
    notes = []
    if np.any(np.diff(f[order]) <= 0) or np.any((f < f_min) | (f > f_max)):
        notes.append("a refined pole left the band or met another; check the stabilization diagram")

    complex_shapes = np.stack([_mode_shape(fit.residues[:, j].reshape(n_out, n_in)) for j in range(fit.poles.size)], axis=1)
    shapes, mpc, mpd = np.empty((n_out, fit.poles.size)), np.empty(fit.poles.size), np.empty(fit.poles.size)
    for j in range(fit.poles.size):
        shapes[:, j], mpc[j], mpd[j] = real_mode(complex_shapes[:, j])
        if mpc[j] < MPC_HOLD_OUT:  # far from real: reported here, held out of the fit by `update`
            notes.append(f"mode at {f[j]:.2f} Hz is far from real (MPC {mpc[j]:.2f}, MPD {mpd[j]:.0f} deg)")
    shape_std = _shape_std(fit, n_out, n_in, shapes, np.random.default_rng(seed))
    _weak_excitation(frf, fit, f, notes)
    dp = driving_point_ratio(fit.residues, n_out, n_in, frf.driving_points())
    mz = residual_correlation_z(freq, rows, fit.reconstruction, fit.noise_std, f, zeta)
    why = unreliable_reasons(f, zeta, (f_min, f_max), dp, mz)
    for j in order:
        if why[j]:
            notes.append(f"mode at {f[j]:.2f} Hz: stated uncertainty unreliable: {'; '.join(why[j])}; the modes "
                         f"file states it {UNRELIABLE_INFLATION:g}x wider")

    pick = lambda a: a[..., order]
    return IdentifiedModes(
        sensors=frf.sensors, frequencies_hz=f[order], damping=zeta[order], shapes=pick(shapes),
        complex_shapes=pick(complex_shapes), mpc=mpc[order], mpd_deg=mpd[order],
        frequency_std_hz=sf_noise[order], frequency_std_orders_hz=sf_orders[order], damping_std=sz[order], shape_std=pick(shape_std),
        stabilization=dataclasses.replace(stab, modes=[stab.modes[j] for j in order]),
        fit=dataclasses.replace(fit, poles=fit.poles[order], residues=fit.residues[:, order]),
        band_hz=(f_min, f_max), warnings=notes, source=frf.source,
        unreliable_because=tuple(tuple(why[j]) for j in order), driving_point_ratio=dp[order],
        residual_correlation_z=mz[order],
    )


def _reported(fit: PoleResidueFit, m: int) -> PoleResidueFit:
    """The fit restricted to its first `m` modes (the nuisance modes dropped)."""
    if fit.poles.size == m:
        return fit
    n = fit.poles.size
    idx = list(range(m)) + list(range(n, n + m))
    return dataclasses.replace(
        fit, poles=fit.poles[:m], residues=fit.residues[:, :m], pole_cov=fit.pole_cov[np.ix_(idx, idx)],
        residue_cov=fit.residue_cov[:, idx][:, :, idx],
    )


def _weak_excitation(frf: MeasuredFRF, fit: PoleResidueFit, f: np.ndarray, notes: list[str]) -> None:
    """Warn about a mode whose driving-point residues are within the noise (a node at the driving point)."""
    n_in = len(frf.excitations)
    m = fit.poles.size
    dps = frf.driving_points()
    for j in range(m):
        weak = []
        for o, i in dps:
            k = o * n_in + i
            c = fit.residue_cov[k][np.ix_([j, m + j], [j, m + j])]
            if abs(fit.residues[k, j]) < 2.0 * math.sqrt(np.trace(c)):
                weak.append(i)
        if dps and len(weak) == len(dps):
            notes.append(f"mode at {f[j]:.2f} Hz: driving-point residue within the noise (a node at the driving point?)")

