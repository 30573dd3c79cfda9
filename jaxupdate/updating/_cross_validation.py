"""Leave-one-mode-out: does the update predict a mode the fit did not see better than the nominal model?

For each test mode the final fit used, the selected parameters are fitted
again to the other used modes (Levenberg-Marquardt from the final values, the
modes paired at the final model, as `fit_parameters`) and the left-out mode
is predicted by that model: its frequency error against the nominal model's,
both in units of the mode's measurement standard deviation (the stated
frequency uncertainty, a uniform half-width: `UNIFORM_STD` of it). A used mode
predicted worse than nominal by more than `WORSE_BY` standard deviations
flags the update as over-fitted for that mode: the fit moved parameters to
fit what the other modes do not support.

The refits run the final fit's compiled programs: the problem holds the same
test modes as the fit's data (`fit_modes`, the modes not held out, paired at
the final model), those the fit did not use and the left-out mode are masked
(`ModalProblem.without`), so the arrays keep the fit's sizes and nothing is
compiled again (a problem of only the used modes has other array sizes where a
mode did not pair at nominal: about 10 s of compiles on the bundled frame). A
mode the final model does not pair gets no figure (said in `note`).

**The stepwise stop prefers the selection that predicts** (`prefer_predicting`):
when the final stepwise selection predicts a left-out mode worse than nominal
(flagged above), every shorter selection the data supported on the way (the
first `j` picks, each significant when it was added) is fitted and left out
mode by mode in turn, and the one that predicts the left-out modes best
(smallest RMS of the standardized errors, a flagged one only when all are)
is kept, said in the summary and in the JSON (`cross_validation_choice`). A
selection that is not flagged, or that an adopted extension completed
(`_update`), is kept without this search (it costs a fit and a
leave-one-mode-out per shorter selection).

Reference: the leave-one-out cross-validation of Stone (1974), J. R. Stat.
Soc. B 36; in model updating, e.g. Mottershead, Link & Friswell, MSSP 25
(2011) (the validation of an updated model on data the fit did not use).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ..base._errors import InputError
from ..correlation._correlate import correlate
from ..correlation._distance import UNIFORM_STD, ModalProblem
from ..data._measured import MeasuredModes
from ..model._loaded import LoadedModel
from ._correction import CorrectionResult, fit_parameters

#: A left-out mode predicted worse than nominal by more than this many of its standard deviations is flagged.
WORSE_BY = 2.0


@dataclasses.dataclass(frozen=True)
class CrossValidation:
    """Leave-one-mode-out figures per used test mode (1-based `test`), JSON-ready (`to_json`)."""

    rows: tuple[dict, ...]
    time_s: float
    note: str | None = None
    #: the stepwise stop's choice by prediction (`prefer_predicting`), JSON-ready; `None` when not searched
    choice: dict | None = None

    def worse(self) -> list[int]:
        """The test modes the update predicts worse than nominal by more than `WORSE_BY` standard deviations."""
        return [r["test"] for r in self.rows if r.get("worse")]

    def rms_z(self) -> float | None:
        """RMS of the left-out modes' predicted errors over their standard deviations; `None` without figures."""
        rows = [r for r in self.rows if r.get("predicted_error_pct") is not None]
        return float(np.sqrt(np.mean([(r["predicted_error_pct"] / r["std_pct"]) ** 2 for r in rows]))) if rows else None

    def better(self) -> bool | None:
        """Whether the update predicts the left-out modes better than nominal (RMS of the standardized
        errors); `None` without figures."""
        rows = [r for r in self.rows if r.get("predicted_error_pct") is not None]
        if not rows:
            return None
        rms = lambda key: np.sqrt(np.mean([(r[key] / r["std_pct"]) ** 2 for r in rows]))  # noqa: E731
        return bool(rms("predicted_error_pct") < rms("nominal_error_pct"))

    def summary(self) -> str:
        """One sentence for the tables and the report."""
        rows = [r for r in self.rows if r.get("predicted_error_pct") is not None]
        if not rows:
            return f"leave-one-mode-out: no figure ({self.note or 'no used mode to leave out'})"
        z_pred = np.sqrt(np.mean([(r["predicted_error_pct"] / r["std_pct"]) ** 2 for r in rows]))
        z_nom = np.sqrt(np.mean([(r["nominal_error_pct"] / r["std_pct"]) ** 2 for r in rows]))
        words = (f"leave-one-mode-out: each of {len(rows)} used modes predicted by a fit without it is "
                 f"{z_pred:.3g} standard deviations off (RMS), the nominal model {z_nom:.3g}: the update predicts "
                 f"unseen modes {'better' if z_pred < z_nom else 'no better'} than the nominal model")
        worse = self.worse()
        if worse:
            words += (f"; mode(s) {', '.join(map(str, worse))} predicted worse than nominal by more than "
                      f"{WORSE_BY:g} standard deviations: the selection is fitted to what the other modes do not support")
        if self.choice is not None:
            words += "; " + self.choice["words"]
        return words

    def to_json(self) -> list[dict]:
        return [dict(r) for r in self.rows]


def _std_pct(measured: MeasuredModes, k: int) -> float:
    """The frequency standard deviation of test mode `k` (0-based), in %: the stated half-width's `UNIFORM_STD`."""
    return float(measured.frequency_pct_of_modes()[k]) * UNIFORM_STD


def leave_one_mode_out(
    model: LoadedModel,
    measured: MeasuredModes,
    used: list[int],
    fit: CorrectionResult,
    before,
    *,
    mac_threshold: float,
    freq_window: float | None,
    fit_modes: list[int] | None = None,
) -> CrossValidation:
    """Leave-one-mode-out of the final fit `fit` (module notes).

    **Arguments:** `model` (the candidates), `measured` (every test mode),
    `used` (1-based test modes the fit used), `fit` (its `CorrectionResult`),
    `before` (the nominal `Correlation`), the pairing options of the fit,
    `fit_modes` (1-based test modes of the fit's data, `used` among them: the
    modes not held out; default `used`).
    """
    t0 = time.perf_counter()
    names = tuple(fit.names)
    if not names:
        return CrossValidation((), 0.0, "no parameter was fitted")
    if len(used) < 2:
        return CrossValidation((), 0.0, "one used mode: none to fit without it")
    nominal = {r["test"]: r for r in before.pairs}
    # the start of each refit: the final fit's own parameters (the model's p: a joint's relative change, not k)
    start = np.array([fit.p[model.affine.param_index(n)] for n in names])
    rows = []
    # the fit's data, paired at the final model, the modes the fit did not use masked; each used mode
    # masked out of it in turn
    fit_modes = list(used) if fit_modes is None else list(fit_modes)
    data = measured.select([t - 1 for t in fit_modes])
    try:
        problem = ModalProblem(model.affine, data, mac_threshold=mac_threshold, model_source=model.source,
                               freq_window=freq_window, limits=model.limits, p0=fit.p)
    except InputError as exc:
        return CrossValidation((), time.perf_counter() - t0, str(exc))
    for slot, t in enumerate(fit_modes):
        if t not in used and slot in problem.test and problem.n_pairs > 1:
            problem = problem.without(slot)
    pairs = problem.pair(fit.p)[0]  # the final model's pairs, tracked from there by each refit
    for t in used:
        slot = fit_modes.index(t)
        row = {"test": t, "nominal_error_pct": nominal[t]["frequency_error_pct"] if t in nominal else None,
               "predicted_error_pct": None, "std_pct": _std_pct(measured, t - 1), "worse": False}
        if slot not in problem.test or problem.n_pairs < 2:
            row["note"] = "not paired at the final model" if slot not in problem.test else "no other used mode"
            rows.append(row)
            continue
        loo = fit_parameters(problem.without(slot), names, start=start, p_base=fit.p, pairs=pairs, max_outer=3)
        # the refitted model against every test mode (one mode alone would read as a unit slip when its
        # frequency is near 2 pi times the model's first; and the pairing has its context)
        after = {r["test"]: r for r in correlate(model, measured, loo.p, mac_threshold=mac_threshold,
                                                 freq_window=freq_window).pairs}
        if t not in after:
            row["note"] = "not paired by the model fitted without it"
        elif row["nominal_error_pct"] is None:
            # a mode that joined the fit: the nominal model has no partner to compare with
            row["note"] = (f"unpaired at the nominal model (joined the fit); the model fitted without it pairs it "
                           f"{after[t]['frequency_error_pct']:+.3g} % off")
        else:
            pred = after[t]["frequency_error_pct"]
            row["predicted_error_pct"] = pred
            row["worse"] = bool(abs(pred) > abs(row["nominal_error_pct"]) + WORSE_BY * row["std_pct"])
        rows.append(row)
    return CrossValidation(tuple(rows), time.perf_counter() - t0)


def prefer_predicting(fit: CorrectionResult, cv: CrossValidation, refit, validate) -> tuple[CorrectionResult, CrossValidation]:
    """The stepwise stop's preference for the selection that predicts (module notes).

    **Arguments:** `fit`, `cv`: the final fit of the selection (its `names` in
    the order of the picks) and its leave-one-mode-out; `refit(names)` fits
    a shorter selection, `validate(fit)` leaves its modes out in turn.

    **Returns:** `(fit, cv)` of the selection kept; its `cv.choice` says what
    was tried (`None` when `cv` flags no mode or one pick was made).
    """
    names = tuple(fit.names)
    if not cv.worse() or len(names) < 2:
        return fit, cv
    t0 = time.perf_counter()
    tried = [(fit, cv)]
    for j in range(len(names) - 1, 0, -1):
        f_j = refit(list(names[:j]))
        tried.append((f_j, validate(f_j)))
    scored = [(f, c) for f, c in tried if c.rms_z() is not None]
    if not scored:
        return fit, cv
    clean = [(f, c) for f, c in scored if not c.worse()]
    best_fit, best_cv = min(clean or scored, key=lambda fc: fc[1].rms_z())
    rows = [{"parameters": list(f.names), "rms_z": c.rms_z(), "worse": c.worse()} for f, c in tried]
    kept = len(best_fit.names)
    if best_fit is fit:
        words = (f"no shorter selection the data supported predicts the left-out modes better (tried the first "
                 f"{', '.join(str(len(f.names)) for f, _ in tried[1:])} picks): all {len(names)} kept")
    else:
        words = (f"the stepwise stop prefers the first {kept} of {len(names)} picks ({', '.join(best_fit.names)}): "
                 f"they predict the left-out modes at {best_cv.rms_z():.3g} standard deviations (RMS) against "
                 f"{cv.rms_z():.3g} for all {len(names)}")
    choice = {"tried": rows, "chosen": list(best_fit.names), "selected_by_stepwise": list(names), "words": words,
              "time_s": time.perf_counter() - t0}
    return best_fit, dataclasses.replace(best_cv, choice=choice)
