r"""An uncertainty the data did not state is estimated from the data, not assumed (issue 29).

A Universal File dataset 55 carries no uncertainty, nor does a
`jaxupdate.modes/1` file without its `uncertainty` block
(`MeasuredModes.uncertainty_stated` is then `False`). The defaults that stand
in (`DEFAULT_FREQUENCY_PCT = 0.5`, `DEFAULT_SHAPE_PCT = 10`, the reference
paper's) are half-widths of a uniform error; taken as the truth they are
loose for most tests, and a real discrepancy of a few true standard
deviations then passes as "within the stated uncertainty" (a column 37 %
too soft did). So `localize` and `update` estimate it:

1. run the selection once with the defaults;
2. at its final fit (`N` parameters), take the scatter of each row group
   over its own degrees of freedom, the variance factor
   `f = chi2 / nu` of the eigenvalue rows and of the shape rows
   (`_stepwise.variance_factors`: rows less the fit's leverage, less one modal
   scale factor per mode on the shape rows);
3. scale the half-widths by `sqrt(f)` (a row's standard deviation is
   proportional to its half-width, `UNIFORM_STD` of it: `row_weights`), not
   below the floors `FREQUENCY_PCT_FLOOR`, `SHAPE_PCT_FLOOR`;
4. run the selection again with the estimated uncertainty, and repeat 2-4
   from that selection's fit until the selection repeats (at most
   `_localization.MAX_PASSES` selections); the last is the result, and its
   summary and JSON (`uncertainty_used`, source `"estimated"`, with each
   pass in `estimate.passes`) say so. A stated uncertainty is the user's and
   is used as it is, once (source `"stated"`), with today's checks.

**The circularity, honestly.** The estimate is the residual of a fit, and
the fit depends on the uncertainty assumed. With the loose defaults the first
pass may leave a small real effect unexplained (on the portal frame of
`tests/test_estimated_uncertainty.py`, a 1 % stiffness loss, 4.8 true
standard deviations on one frequency, is 1.7 assumed ones, and the first
pass selects nothing); its residual then holds that effect as well as the
noise, so the first estimate is too large, by about `sqrt(1 + k^2 / nu)`
for an effect of `k` true standard deviations per row in a group of `nu`
degrees of freedom (there, 0.30 % for a true 0.1 % on frequencies: the
eigenvalue group has as many rows as modes, the shape group many more and
it came out at 1.1 % for a true 1 %). The second pass, at that tighter but
still conservative estimate, is the one that finds the effect; the estimate
from its fit no longer holds it, and the third pass confirms the selection
at the uncertainty its own residual gives: a fixed point, where the
uncertainty used and the scatter of the final fit agree. What a pass misses
is left in the residual and biases the estimate upwards, so the error is
on the conservative side; an effect too small to be found at
an estimate that still contains it stays unfound. The floors keep a fit
that explains every row almost exactly (as many parameters as eigenvalue
rows) from claiming a precision no test has, which would make any misfit
significant and the passes select noise.

References: Draper & Smith, *Applied Regression Analysis* (1998), ch. 15
(the residual mean square as the estimate of the error variance);
Friswell & Mottershead (1995), ch. 7.
"""

from __future__ import annotations

import dataclasses
import math

from ..data._measured import MeasuredModes

__all__ = [
    "FREQUENCY_PCT_FLOOR", "SHAPE_PCT_FLOOR", "stated_uncertainty", "estimated_uncertainty", "with_uncertainty",
    "uncertainty_words",
]

#: Smallest estimated frequency imprecision, percent (half-width): a natural
#: frequency identified from a test is rarely known better than about 0.02 %
#: (frequency resolution, temperature drift during a test); below it an
#: estimate says more about an over-fitted residual than about the test.
FREQUENCY_PCT_FLOOR = 0.02
#: Smallest estimated shape imprecision, percent of the mode's largest
#: component: sensor calibration and transverse sensitivity are about 0.5 %.
SHAPE_PCT_FLOOR = 0.5


def stated_uncertainty(measured: MeasuredModes) -> dict:
    """The `uncertainty_used` of data that stated their uncertainty: the file's values, source `"stated"`."""
    return {"frequency_pct": float(measured.frequency_pct), "shape_pct": float(measured.shape_pct), "source": "stated"}


def estimated_uncertainty(measured: MeasuredModes, variance: dict, n_params: int, selected=()) -> dict:
    """The `uncertainty_used` estimated from the variance factors of a fit made with `measured`'s uncertainty.

    **Arguments:**

    - `measured`: the data the first fit used (their scalars the assumed half-widths).
    - `variance`: `_stepwise.variance_factors` at that fit (`factor`, `dof` per row group).
    - `n_params`: parameters of that fit; `selected`: their names.

    **Returns:** `{"frequency_pct", "shape_pct", "source": "estimated", "estimate": {...}}`, the
    estimate's details: the assumed half-widths, the variance factors and degrees of freedom of each
    group, the floors and whether each bound, the selection of the fit (`fit_selected`).
    """
    out = {"source": "estimated"}
    detail = {"n_params": int(n_params), "fit_selected": list(selected)}
    for key, group, floor, assumed in (
        ("frequency_pct", "eigenvalue", FREQUENCY_PCT_FLOOR, measured.frequency_pct),
        ("shape_pct", "shape", SHAPE_PCT_FLOOR, measured.shape_pct),
    ):
        g = variance[group]
        raw = float(assumed) * math.sqrt(max(float(g["factor"]), 0.0))
        out[key] = max(raw, floor)
        detail[group] = {"assumed_pct": float(assumed), "factor": float(g["factor"]), "dof": float(g["dof"]),
                         "raw_pct": raw, "floor_pct": floor, "at_floor": raw < floor}
    return {"frequency_pct": out["frequency_pct"], "shape_pct": out["shape_pct"], "source": "estimated",
            "estimate": detail}


def with_uncertainty(measured: MeasuredModes, used: dict) -> MeasuredModes:
    """`measured` with the half-widths of `used` (`uncertainty_stated` kept: an estimate is not a statement)."""
    if used["source"] == "stated":
        return measured
    return dataclasses.replace(measured, frequency_pct=used["frequency_pct"], shape_pct=used["shape_pct"])


def uncertainty_words(used: dict) -> str:
    """One line for the printed summary."""
    f, s = used["frequency_pct"], used["shape_pct"]
    if used["source"] == "stated":
        return f"uncertainty stated: {f:.3g} % on frequencies, {s:.3g} % on shapes"
    d = used["estimate"]
    floors = [w for w, g in (("frequencies", "eigenvalue"), ("shapes", "shape")) if d[g]["at_floor"]]
    note = f"; at the floor on {' and '.join(floors)}" if floors else ""
    return (
        f"no uncertainty stated; estimated {f:.2g} % on frequencies, {s:.2g} % on shapes (from the residual of the "
        f"fit with {d['n_params']} parameter{'' if d['n_params'] == 1 else 's'} on {d['eigenvalue']['dof']:.1f} "
        f"(frequencies) and {d['shape']['dof']:.1f} (shapes) degrees of freedom, fitted at "
        f"{d['eigenvalue']['assumed_pct']:.2g} % and {d['shape']['assumed_pct']:.2g} %{note}); "
        + (f"{len(d['passes'])} selections, the first with the defaults, the last with this estimate" if "passes" in d
           else "fitted again with this estimate")
    )
