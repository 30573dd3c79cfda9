r"""Channel consistency: a sensor the test got wrong, found before the structure is blamed (issue 29).

A reversed accelerometer (its sign flipped in every mode), two channels
swapped in the acquisition, or a channel with a wrong sensitivity (its data
scaled by the same factor in every mode) look to a model-updating engine like
a structure that bends where it does not: a column's `E` went to 150x steel's
to explain one reversed channel. What the structure cannot do is change the
sign or the scale of one channel *by the same factor in every mode*; that is
what this check tests, channel by channel, at the paired modes of the nominal
model.

**The statistic.** For paired test mode `k` (shape `x_k`) and its model
partner (`a_k`, at the sensors), the residual of channel `i` is
`r_ik = x_ik - s_k a_ik`, with the modal scale factor `s_k` fitted by least
squares on the *other* channels (the channel under test cannot pull it). The
scale of a residual in mode `k` is the robust spread of the `r_k` over the
channels, `sigma_k = 1.4826 median_i |r_ik - median r_k|`, floored at the
noise the file states (`shape_pct` is a uniform half-width, `UNIFORM_STD` of
it) and at `SCALE_FLOOR` of the mode's largest component: it takes in the
model's own error, which moves every channel somewhat, so that only a channel
far outside what the others show stands out. Then, per channel,

- `z2_i = sum_k (r_ik / sigma_k)^2`: its misfit as wired (`m` modes: about
  chi-square with `m` degrees of freedom when the channel is sound);
- the best gain `g_i` (the data as `g a_ik s_k`: `g = -1` is a reversed
  channel, `g = 2` a sensitivity twice the stated one) and its misfit
  `z2_i(g)`, `m - 1` degrees of freedom;
- for a suspect and any other channel, their misfits exchanged (`x_jk`
  against `s_k a_ik` and the reverse), `m` degrees of freedom each.

A channel is a suspect when its misfit as wired is beyond the chi-square
quantile `1 - ALPHA / n_channels` (a Bonferroni bound over the channels), and
it is named when a fault explains it:

- **swapped** with another channel `j` (tried first: one hypothesis, no
  fitted number, explains two channels): the two misfits exchanged sum to at
  most `1 / SWAP_IMPROVEMENT` of the two as wired, and each is smaller;
- **reversed**: the best gain is negative and within `GAIN_RATIO` of -1, and
  the misfit with the sign flipped is at most `1 / IMPROVEMENT` of the misfit
  as wired;
- **scaled**: the best gain is beyond `GAIN_RATIO` either way (or negative
  and far from -1) and at least `GAIN_T` of its own standard errors (the
  scatter of the modes about it) from 1: the same factor in every mode, not
  the mode-dependent change a structural error makes.

The worst explained suspect is taken out and everything is computed again
without it, so a second fault is judged against clean channels. With fewer
than `MIN_MODES` paired modes or `MIN_CHANNELS` channels the check has too
little to go on and says so: with six channels, a semi-rigid joint next to a
slab sensor made that channel look scaled by 0.61 in every mode.

Measured (`tests/test_channels.py`, the portal with 22 channels and a member
20-40 % softer): reversed and doubled channels named on 20 of 20 seeds, a
swap of two channels drawn at random on 17 of 20 (the rest exchanged two
identical axial readings); no channel named on 40 clean runs, model-form
errors outside the candidates included.

References: Allemang, *The modal assurance criterion — twenty years of use
and abuse*, Sound and Vibration 37 (2003) (the modal scale factor); Ewins,
*Modal Testing* (2000), sec. 4.6 (transducer checks: sign, calibration,
cross-talk); Huber & Ronchetti, *Robust Statistics* (2009), sec. 5.1 (the
normalized median absolute deviation).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy import stats

from ..data._measured import MeasuredModes
from ._distance import UNIFORM_STD

ALPHA = 1e-3
IMPROVEMENT = 10.0
GAIN_RATIO = 1.5
MIN_MODES = 3
MIN_CHANNELS = 10  # fewer: one local structural effect (a joint by a slab sensor) looks like a gain fault
SCALE_FLOOR = 1e-3  # of a mode's largest component: the digits a shape file keeps
MAD_TO_STD = 1.4826
GAIN_T = 3.5
SWAP_IMPROVEMENT = 5.0


@dataclasses.dataclass(frozen=True)
class ChannelFault:
    """A channel the data say is wired wrongly: `fault` is `reversed`, `scaled` or `swapped`.

    `gain` is the factor the channel's data carry (-1 reversed; the fitted
    value), `partner` the channel it is swapped with, `misfit` and
    `misfit_fixed` its `z2` as wired and with the fault undone, `dof` the
    number of paired modes they sum over.
    """

    sensor: tuple[int, str]
    fault: str
    gain: float
    misfit: float
    misfit_fixed: float
    dof: int
    partner: tuple[int, str] | None = None

    def reason(self) -> str:
        n, d = self.sensor
        what = {
            "reversed": "reversed (its sign flipped in every mode)",
            "scaled": f"scaled by {self.gain:.3g} in every mode (a wrong sensitivity)",
            "swapped": f"swapped with {self.partner[0]}:{self.partner[1]}" if self.partner else "swapped",
        }[self.fault]
        return (f"sensor {n}:{d} looks {what}: misfit {self.misfit:.3g} over {self.dof} paired modes as wired, "
                f"{self.misfit_fixed:.3g} with that undone")

    def to_json(self) -> dict:
        out = {"sensor": [int(self.sensor[0]), self.sensor[1]], "fault": self.fault, "gain": float(self.gain),
               "misfit": float(self.misfit), "misfit_fixed": float(self.misfit_fixed), "dof": int(self.dof),
               "reason": self.reason()}
        if self.partner is not None:
            out["partner"] = [int(self.partner[0]), self.partner[1]]
        return out


@dataclasses.dataclass(frozen=True)
class ChannelCheck:
    """What `check_channels` found: the faults, or why it could not look (`skipped`)."""

    faults: tuple[ChannelFault, ...]
    n_channels: int
    n_modes: int
    skipped: str | None = None

    def sensors(self) -> list[tuple[int, str]]:
        return [f.sensor for f in self.faults]

    def to_json(self) -> dict:
        out = {"n_channels": self.n_channels, "n_paired_modes": self.n_modes, "alpha": ALPHA,
               "faults": [f.to_json() for f in self.faults]}
        if self.skipped:
            out["skipped"] = self.skipped
        return out


def _scale_factors(x: np.ndarray, a: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """The modal scale factor of each mode (columns), fitted on the channels `keep` (rows, bool)."""
    xa = np.einsum("ik,ik->k", x[keep], a[keep])
    aa = np.einsum("ik,ik->k", a[keep], a[keep])
    return xa / np.where(aa > 0, aa, 1.0)


def _spread(r: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """The robust spread of each column of `r` (normalized MAD), not below `floor`."""
    med = np.median(r, axis=0)
    return np.maximum(MAD_TO_STD * np.median(np.abs(r - med), axis=0), floor)


def shape_residuals(x: np.ndarray, a: np.ndarray, floor: np.ndarray):
    """Per channel: the model shapes at the scale fitted without that channel (`fit`, `(c, m)`) and the
    residual spread of each mode over the channels (`sigma`, `(m,)`)."""
    xa, aa = x * a, a * a
    rest_xa, rest_aa = xa.sum(axis=0) - xa, aa.sum(axis=0) - aa  # each channel's sums over the others
    fit = rest_xa / np.where(rest_aa > 0, rest_aa, 1.0) * a
    sigma = _spread(x - fit, floor)
    return fit, sigma


def _gain(x: np.ndarray, fit: np.ndarray, sigma: np.ndarray) -> tuple[float, float, float]:
    """The channel's gain `g` (its data as `g * fit`, weighted by `1 / sigma`), the misfit left, and the
    distance of `g` from 1 in its own standard errors (the scatter of the modes about `g`)."""
    w = fit / sigma
    ww = float(w @ w)
    if ww <= 0.0 or w.size < 2:
        return float("nan"), float("nan"), 0.0
    g = float((x / sigma) @ w / ww)
    zg = float(np.sum((x / sigma - g * w) ** 2))
    se = np.sqrt(max(zg, 1e-300) / (w.size - 1) / ww)
    return g, zg, abs(g - 1.0) / se


def _explain(i: int, x, fit, a, sigma, z2, active) -> tuple[str, float, float, int | None] | None:
    """The fault that explains channel `i`'s misfit `z2[i]`, as `(fault, gain, misfit fixed, partner)`,
    or `None`: a swap with another active channel first (it explains two channels with no fitted number),
    then a reversed sign, then a gain."""
    best = None
    for j in np.flatnonzero(active):
        if j == i:
            continue
        keep = active.copy()
        keep[[i, j]] = False
        s = _scale_factors(x, a, keep)
        zi = float(np.sum(((x[j] - s * a[i]) / sigma) ** 2))
        zj = float(np.sum(((x[i] - s * a[j]) / sigma) ** 2))
        if ((zi + zj) * SWAP_IMPROVEMENT <= z2[i] + z2[j] and zi < z2[i] and zj < z2[j]
                and (best is None or zi + zj < best[2])):
            best = ("swapped", 1.0, zi + zj, int(j), zi, zj)
    if best is not None:
        return best
    g, zg, t = _gain(x[i], fit[i], sigma)
    if not np.isfinite(g) or (g > 0.0 and abs(np.log(g)) < np.log(GAIN_RATIO)):
        return None
    z_rev = float(np.sum(((x[i] + fit[i]) / sigma) ** 2))
    if g < 0.0 and 1.0 / GAIN_RATIO <= -g <= GAIN_RATIO and z_rev * IMPROVEMENT <= z2[i]:
        return ("reversed", -1.0, z_rev, None)
    if t >= GAIN_T:
        return ("scaled", g, zg, None)
    return None


def check_channels(measured: MeasuredModes, pairs: list[dict], model_shapes: np.ndarray) -> ChannelCheck:
    """Test every channel of `measured` against the paired model shapes (`model_shapes`: sensors x model
    modes, the correlation's, `pairs` its 1-based rows) for a reversed, scaled or swapped channel.

    The worst-fitting channel that a fault explains is named and taken out, and the scale factors, the
    spread and the misfits are computed again without it, until no misfit channel is explained (at most a
    quarter of the channels are named: beyond that the model, not the wiring, is what differs).
    """
    c = measured.n_sensors
    m = len(pairs)
    if m < MIN_MODES or c < MIN_CHANNELS:
        why = (f"{m} paired mode(s), at least {MIN_MODES} needed" if m < MIN_MODES
               else f"{c} channel(s), at least {MIN_CHANNELS} needed")
        return ChannelCheck((), c, m, skipped=why)
    tests = np.array([r["test"] - 1 for r in pairs])
    x = measured.shapes[:, tests]
    a = model_shapes[:, [r["model"] - 1 for r in pairs]]
    peak = np.max(np.abs(x), axis=0)
    stated = measured.shape_pct_of_modes()[tests] / 100.0 * UNIFORM_STD if measured.uncertainty_stated else 0.0
    floor = np.maximum(stated, SCALE_FLOOR) * peak
    big = stats.chi2.ppf(1.0 - ALPHA / c, m)
    sensors = measured.sensors
    active = np.ones(c, bool)
    faults: list[ChannelFault] = []
    while len(faults) < c // 4:
        idx = np.flatnonzero(active)
        fit_a, sigma = shape_residuals(x[idx], a[idx], floor)
        fit = np.zeros_like(x)
        fit[idx] = fit_a
        z2 = np.where(active, np.sum(((x - fit) / sigma) ** 2, axis=1), 0.0)
        found = None
        for i in np.argsort(-z2):
            if z2[i] <= big:
                break
            found = _explain(int(i), x, fit, a, sigma, z2, active)
            if found is not None:
                break
        if found is None:
            break
        kind, g, fixed, j = found[:4]
        if kind == "swapped":
            zi, zj = found[4:]
            faults.append(ChannelFault(sensors[i], kind, 1.0, float(z2[i]), zi, m, sensors[j]))
            faults.append(ChannelFault(sensors[j], kind, 1.0, float(z2[j]), zj, m, sensors[i]))
            active[[i, j]] = False
        else:
            faults.append(ChannelFault(sensors[i], kind, g, float(z2[i]), fixed, m))
            active[i] = False
    return ChannelCheck(tuple(faults), c, m)
