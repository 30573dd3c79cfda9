r"""When an identified mode's stated uncertainty cannot be trusted: band edge, node at the driving point, misfit.

The stated standard deviations (`_modal_fit.py`) are those of a least-squares
estimate linearized about the truth, with the model right and the residuals
independent from line to line. Measured on FRFs from a simulator written apart
from the project (`benchmarks/_outside_frf.py`: direct solution of
$(K - \omega^2 M + i\omega C) H = F$ with Rayleigh damping, noise of 2 % of
$|H|$ plus 0.1 % of the peak; `benchmarks/identify_outside.py`) they cover as
stated for the modes inside the band, and fail in three situations, each
detected here from the data and the fit alone, so that the mode is marked
*unreliable* (with the reason) instead of stated with a small interval:

- **Band edge**: the mode's half-power band $f (1 \pm \zeta)$ is not inside the
  band. The lines that fix the pole's frequency and damping are partly outside
  the fit and the residual terms absorb part of the mode; the estimate is
  biased (on the outside data, mode 5 at 290 Hz with the band's top a quarter
  of its half-power band above it: mean error +0.6 to +1.2 stated standard
  deviations, coverage 0.73 at 0.25 Hz lines over 100 seeds).
- **Node at the driving point**: the mode's residue at every driving point is
  below `NODE_FRACTION` of its largest residue over the sensors for that
  excitation, i.e. $|\phi_{dp}| < 0.1 \max_o |\phi_o|$ for a real mode
  (residues $A_{oi} \propto \phi_o \phi_i$). The mode is barely excited,
  its pole is fixed by a signal near the noise, and its neighbours with a node
  there too may not be found at all (Ewins, *Modal Testing*, 2000, sec. 3.11,
  on driving-point placement). Without a measured driving point the check
  cannot be made and is not.
- **Misfit**: the fit's residual around the pole (lines within
  $f(1 \pm 3\zeta)$) is correlated from line to line: a mode missed nearby
  (a neighbour with a node at the driving point), a nonlinearity, a leak of
  a strong mode outside the band. The statistic is the lag-one autocorrelation
  of the residual pooled over the rows (the idea of Durbin & Watson,
  Biometrika 37, 1950; residual whiteness as the check of a frequency-domain
  model: Pintelon & Schoukens, *System Identification*, 2012, sec. 8.3),
  standardized by its own heteroscedasticity-consistent standard error,
  $z = \mathrm{Re}\sum_n r_n \bar r_{n+1} / \sqrt{\sum_n |r_n|^2 |r_{n+1}|^2 / 2}$,
  which is standard normal for independent residuals of any variances;
  $z >$ `MISFIT_Z` marks the mode.

What no check here can see: the damping model. FRFs of structural
(hysteretic) damping, $K(1 + i\eta)$, are fitted by viscous poles to the noise
(white residual), but the undamped frequency $|\lambda|$ of such a pole is
$\omega_r (1 + \eta^2)^{1/4}$, above the structure's by $\eta^2/4$ (4e-4 at
$\eta$ = 4 %, several stated standard deviations at 2 % noise); the data do
not say which model holds, so the frequency is defined for viscous damping
(`benchmarks/identify_outside.py` measures the hysteretic case and says so).

A flag leaves the identified numbers as they are (they are what the fit
gives) and adds a warning naming the mode and the reason;
`IdentifiedModes.uncertainty_reliable` and the `identification` block of the
modes file carry it per mode. What the fit reads is widened: the flagged
mode's frequency and shape half-widths in the modes file
(`IdentifiedModes.to_measured`) are `UNRELIABLE_INFLATION` times the stated
ones, so that an updating run weighs the mode by what the checks trust
rather than by a standard deviation known to be too small. The factor is the
largest error scatter over stated standard deviation measured on the flagged
modes of the outside data (RMS 3.04 for a mode whose neighbour went missing
at a node, 1.3-1.9 at a band edge or a node; `benchmarks/README.md`), rounded
up: the widened intervals of every flagged case cover at least as stated
there (the "as written" column of `benchmarks/identify_outside.py`).
"""

from __future__ import annotations

import math

import numpy as np

#: A driving point whose residue is below this fraction of the mode's largest is near a node.
NODE_FRACTION = 0.1
#: Standardized lag-one residual autocorrelation above which the fit around a pole is a misfit.
MISFIT_Z = 4.0
#: Half-width of the lines around a pole that the misfit test reads, in units of zeta * f.
MISFIT_HALF_WIDTH = 3.0
#: A flagged mode's half-widths in the modes file, times the stated ones (module notes).
UNRELIABLE_INFLATION = 3.0


def outside_band(f_hz: np.ndarray, zeta: np.ndarray, band_hz: tuple[float, float]) -> np.ndarray:
    """`(mode,)` True where the half-power band `f (1 +- zeta)` is not inside `band_hz`."""
    return (f_hz * (1 - zeta) < band_hz[0]) | (f_hz * (1 + zeta) > band_hz[1])


def driving_point_ratio(residues: np.ndarray, n_out: int, n_in: int, driving_points) -> np.ndarray:
    """`(mode,)` the largest over driving points of |residue there| / largest |residue| of that excitation; NaN without one."""
    m = residues.shape[1]
    R = np.abs(residues).reshape(n_out, n_in, m)
    if not driving_points:
        return np.full(m, np.nan)
    ratios = [R[o, i] / np.maximum(R[:, i].max(axis=0), 1e-300) for o, i in driving_points]
    return np.max(ratios, axis=0)


def residual_correlation_z(freq_hz, rows, reconstruction, noise_std, f_hz, zeta) -> np.ndarray:
    """`(mode,)` standardized lag-one autocorrelation of the fit's residual within `f (1 +- 3 zeta)`."""
    r = (rows - reconstruction) / np.maximum(noise_std, 1e-300)[:, None]
    out = np.empty(f_hz.size)
    for j, (f, z) in enumerate(zip(f_hz, zeta)):
        sel = np.flatnonzero(np.abs(freq_hz - f) <= MISFIT_HALF_WIDTH * max(z, 1e-4) * f)
        if sel.size < 3:
            out[j] = np.nan  # too few lines to tell; the edge test speaks for such a mode
            continue
        a, b = r[:, sel[:-1]], r[:, sel[1:]]
        num = float(np.sum(np.real(a * np.conj(b))))
        den = math.sqrt(float(np.sum(np.abs(a) ** 2 * np.abs(b) ** 2)) / 2.0)
        out[j] = num / den if den > 0 else np.nan
    return out


def unreliable_reasons(f_hz, zeta, band_hz, dp_ratio, misfit_z) -> list[list[str]]:
    """Per mode, the reasons its stated uncertainty is unreliable (empty when none)."""
    edge = outside_band(f_hz, zeta, band_hz)
    out = []
    for j in range(f_hz.size):
        why = []
        if edge[j]:
            why.append(f"half-power band {f_hz[j] * (1 - zeta[j]):.2f}-{f_hz[j] * (1 + zeta[j]):.2f} Hz "
                       f"not inside the band {band_hz[0]:g}-{band_hz[1]:g} Hz")
        if np.isfinite(dp_ratio[j]) and dp_ratio[j] < NODE_FRACTION:
            why.append(f"driving point near a node (residue {dp_ratio[j]:.3f} of the mode's largest)")
        if np.isfinite(misfit_z[j]) and misfit_z[j] > MISFIT_Z:
            why.append(f"fit residual correlated around the pole (z = {misfit_z[j]:.1f}: a missed neighbour?)")
        out.append(why)
    return out
