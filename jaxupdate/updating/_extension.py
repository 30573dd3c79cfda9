r"""The model extended when its candidates fail (issue 31, item 3).

A selection among the model's own parameters can only redistribute stiffness
and mass where the model already has them. A beam-to-column connection that
is semi-rigid, a support that gives, an unmodelled mass: none of them is a
change of `E`, a section or a density, and a fit that is given only those
will use them anyway (a semi-rigid connection became two point masses of 40
and 45 kg and left a chi-square of 119 on 28 degrees of freedom). So after the
selection `update` judges its final fit with the tests the stepwise stop uses:

- the chi-square of the whitened residual against the `1 - alpha` quantile
  of `chi2(nu)` (`nu` the fit's degrees of freedom), and the largest
  standardized residual against its two-sided Bonferroni bound over the rows
  (`_stepwise.largest_residual`);
- whether an estimate sits at a bound (`CorrectionResult.at_bound`: the data
  want more than the parameter may give).

A missing joint, support or mass is local: it leaves some rows far off (the
largest-residual test fails), or drives a parameter to its bound. A
chi-square excess spread thinly over the rows, with no row beyond its bound,
is what an uncertainty stated too small or a model error distributed over the
structure leaves (the GARTEUR frame of the demo, whose truth is finer than
its candidates: chi-square 388 on 232 degrees of freedom, largest |z| 4.0
against 4.1); no local physics explains it, and none is sought (it is said).
When the largest residual or a bound fails, each *extension family* the
model kind supports and the run did not include (`EXTENSION_KINDS`: joint
flexibility at frame connections, support and connection springs, point
masses) is offered in turn: forward steps of the stepwise selection, from the
fitted selection, over that family's candidates only (at most `MAX_ADDED`
parameters, each added only when its chi-square drop passes the stepwise
test, Bonferroni over the family's candidates), at the uncertainty the first
run used (an estimated uncertainty is held fixed: estimated again, it would
absorb the very misfit being tested). This is the engineer's step "add the
missing parameters, fit them": what the data found stays, and it costs a
screening and a few fits, not a second localization (which on the GARTEUR
frame, with every node's mass and every connection's joint as candidates,
took minutes per family). A family *explains* the data when it added a
parameter and the extended fit passes both tests with no estimate at a bound;
among those that do, the one with the smallest chi-square is taken, and
`update` goes on with it. The summary says which ("the model lacked joint
flexibility at a frame connection: ...") and by how much, or that none did,
with the time the trials took.

**What this cannot see.** With an uncertainty estimated from the residual
(none stated) the first fit's chi-square is near its degrees of freedom by
construction, so only the largest-residual and bound tests can send the run
to the extensions; the summary then says the tests were run at an estimated
uncertainty. A matrix model (`jaxupdate.matrices/1`) holds only the physics
of its influence matrices: a joint, a support or a mass that is not among its
parameters cannot be added, and the summary says so plainly.

References: Mottershead, Link & Friswell, *The sensitivity method in finite
element model updating: a tutorial*, MSSP 25 (2011), sec. 4 (parameter
selection beyond the physical parameters: joints and boundary conditions);
Friswell & Mottershead (1995), ch. 9.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import scipy.stats

from ..base._errors import InputError
from ..correlation._distance import ModalProblem, param_kind
from ..data._measured import MeasuredModes
from ..model._assembly import EXTENSION_KINDS
from ..model._loaded import LoadedModel
from ._correction import CorrectionResult, modes_of
from ._stepwise import extend_selection, largest_residual

#: What each family adds, in the summary's words.
FAMILY_WORDS = {
    "joint": "joint flexibility at a frame connection",
    "spring": "a support or connection spring",
    "mass": "an unmodelled point mass",
}
#: The most parameters one family adds to the selection.
MAX_ADDED = 2
#: Candidates of the family refitted per step (the best by the linear screening).
SHORTLIST = 2
MATRIX_NOTE = (
    "a matrix model holds only the physics of its influence matrices: joint flexibility, a support spring or a "
    "point mass that is not among its parameters cannot be added (export their influence matrices with the model)"
)


@dataclasses.dataclass(frozen=True)
class Verdict:
    """The tests on a final fit: `chi2` against `gof` on `dof`, `max_z` against `z_bound`, `at_bound`."""

    chi2: float
    dof: int
    gof: float
    max_z: float
    z_bound: float
    at_bound: tuple[str, ...]

    @property
    def explained(self) -> bool:
        return self.chi2 <= self.gof and self.max_z <= self.z_bound and not self.at_bound

    @property
    def local(self) -> bool:
        """A misfit some rows or a bound show: what a missing joint, support or mass leaves."""
        return self.max_z > self.z_bound or bool(self.at_bound)

    def words(self) -> str:
        out = (f"chi-square {self.chi2:.1f} {'<=' if self.chi2 <= self.gof else '>'} {self.gof:.1f} "
               f"(chi2({self.dof})), largest |z| {self.max_z:.2f} {'<=' if self.max_z <= self.z_bound else '>'} "
               f"{self.z_bound:.2f}")
        if self.at_bound:
            out += f", at a bound: {', '.join(self.at_bound)}"
        return out

    def to_json(self) -> dict:
        return {"chi2": self.chi2, "dof": self.dof, "chi2_quantile": self.gof, "max_abs_z": self.max_z,
                "z_bound": self.z_bound, "at_bound": list(self.at_bound), "explained": self.explained}


def fit_verdict(model: LoadedModel, data: MeasuredModes, fit: CorrectionResult, alpha: float, *,
                mac_threshold: float, freq_window: float | None) -> Verdict:
    """The tests on `fit` (a selection's final fit of `data`), at level `alpha`: on the fit's own rows (the
    modes paired at the nominal model and those that joined the fit, `modes_of`), at its final pairing."""
    problem = ModalProblem(model.affine, data, mac_threshold=mac_threshold, model_source=model.source,
                           freq_window=freq_window, limits=model.limits, join=modes_of(fit))
    b = problem.distance(fit.p, fit.pairs_index)
    z, bound, _ = largest_residual(problem, b, 1.0, alpha)
    dof = max(int(fit.dof), 1)
    at = tuple(n for n, a in zip(fit.names, fit.at_bound or ()) if a)
    return Verdict(float(fit.chi2), dof, float(scipy.stats.chi2.ppf(1.0 - alpha, dof)), float(z), float(bound), at)


@dataclasses.dataclass(frozen=True)
class Extension:
    """What the extension found: the families `tried`, the one that `explains` (or `None`), the first
    fit's `before` verdict, each trial's (`trials`), the time the trials took; `note` when none could be
    tried (a matrix model, nothing missing)."""

    before: Verdict
    tried: tuple[str, ...] = ()
    explains: str | None = None
    trials: tuple[dict, ...] = ()
    time_s: float = 0.0
    note: str | None = None
    estimated: bool = False

    def after(self) -> dict | None:
        return next((t for t in self.trials if t["family"] == self.explains), None)

    def summary(self) -> str:
        if self.before.explained:
            return f"the selection explains the data ({self.before.words()}): no extension needed"
        head = f"the selection leaves the data unexplained ({self.before.words()})"
        if self.estimated:
            head += " at the estimated uncertainty"
        if not self.before.local:
            return (f"{head}; no row stands out and no estimate is at a bound: an excess spread over the rows, "
                    "which an uncertainty stated too small or a model error distributed over the structure leaves, "
                    "not a missing joint, support or mass (none sought)")
        if not self.tried:
            return f"{head}; {self.note}" if self.note else head
        took = f"{len(self.tried)} extension famil{'y' if len(self.tried) == 1 else 'ies'} tried in {self.time_s:.0f} s"
        win = self.after()
        if win is not None:
            params = ", ".join(f"{n} = {v:.4g}" for n, v in zip(win["selected"], win["values"]))
            dropped = f", {', '.join(win['dropped'])} dropped" if win["dropped"] else ""
            return (f"{head}; the model lacked {FAMILY_WORDS[self.explains]}: with {', '.join(win['added'])} "
                    f"added{dropped}, the selection {params} explains the data (chi-square {self.before.chi2:.1f} -> "
                    f"{win['verdict']['chi2']:.1f}; {took})")
        best = min((t for t in self.trials if t["verdict"]), key=lambda t: t["verdict"]["chi2"], default=None)
        tail = "" if best is None else (f"; best {best['family']}: chi-square {self.before.chi2:.1f} -> "
                                        f"{best['verdict']['chi2']:.1f}")
        return (f"{head}; none of {', '.join(FAMILY_WORDS[f] for f in self.tried)} explains it{tail} ({took}): "
                "a modelling error of another kind, or test data at fault")

    def to_json(self) -> dict:
        win = self.after()
        out = {"tried": list(self.tried), "explains": self.explains, "chi2_before": self.before.chi2,
               "chi2_after": None if win is None else win["verdict"]["chi2"], "before": self.before.to_json(),
               "trials": list(self.trials), "time_s": self.time_s, "summary": self.summary()}
        if self.note:
            out["note"] = self.note
        return out


def missing_families(model: LoadedModel) -> list[str]:
    """The extension families a frame supports that `model`'s candidates do not include (none for a
    matrix model)."""
    if model.spec is None:
        return []
    present = {param_kind(n) for n in model.affine.param_names}
    return [k for k in EXTENSION_KINDS if k not in present]


def try_extensions(model: LoadedModel, data: MeasuredModes, fit: CorrectionResult, *, alpha: float,
                   mac_threshold: float, freq_window: float | None, estimated: bool, say=None):
    """Judge `fit` and, when it fails with a local misfit, extend its selection with each missing family in
    turn: forward stepwise steps from the fitted selection over that family's candidates only (at most
    `MAX_ADDED`, each tested as the stepwise tests do, at the same uncertainty). `(Extension, adopted)` with
    `adopted` the `(candidates, fit)` of the family that explains the data, or `None`."""
    from ._localization import _subset_model, candidate_model  # the localization imports this module's caller

    before = fit_verdict(model, data, fit, alpha, mac_threshold=mac_threshold, freq_window=freq_window)
    if before.explained or not before.local:
        return Extension(before, estimated=estimated), None
    families = missing_families(model)
    if not families:
        note = MATRIX_NOTE if model.spec is None else "every extension family is among the candidates already"
        return Extension(before, note=note, estimated=estimated), None
    t0 = time.perf_counter()
    kinds = sorted({param_kind(n) for n in model.affine.param_names})
    trials, tried, best = [], [], None
    for family in families:
        try:
            full, _ = candidate_model(model, tuple(kinds) + (family,))
        except InputError as exc:
            trials.append({"family": family, "error": str(exc), "verdict": None})
            continue
        offered = [n for n in full.param_names if param_kind(n) == family]
        if not offered:
            continue  # the structure has none of this family to offer (a spring kind without springs)
        tried.append(family)
        if say is not None:
            say(f"the selection leaves the data unexplained: trying {FAMILY_WORDS[family]} "
                f"({len(offered)} {family} candidates)")
        affine = _subset_model(full, list(fit.names) + offered)
        cand = LoadedModel(affine, model.spec, model.source, model.limits)
        problem = ModalProblem(affine, data, mac_threshold=mac_threshold, model_source=model.source,
                               freq_window=freq_window, limits=model.limits, join=modes_of(fit))
        p0 = np.array([fit.p[model.affine.param_index(n)] if n in fit.names else 0.0 for n in affine.param_names])
        names, ext_fit = extend_selection(problem, fit.names, p0, significance=alpha, max_added=MAX_ADDED,
                                                 shortlist=SHORTLIST, per_family=1)
        trial = {"family": family, "n_candidates": len(offered), "added": [n for n in names if n not in fit.names],
                 "dropped": [n for n in fit.names if n not in names],
                 "selected": list(names), "values": [float(v) for v in ext_fit.values] if ext_fit else [],
                 "verdict": None}
        if ext_fit is not None and trial["added"]:
            verdict = fit_verdict(cand, data, ext_fit, alpha, mac_threshold=mac_threshold, freq_window=freq_window)
            trial["verdict"] = verdict.to_json()
            if verdict.explained and verdict.chi2 < before.chi2 and (best is None or verdict.chi2 < best[0]):
                best = (verdict.chi2, family, cand, ext_fit)
        trials.append(trial)
    note = None if tried else "the structure offers no candidate of the families the run lacks"
    ext = Extension(before, tuple(tried), None if best is None else best[1], tuple(trials), time.perf_counter() - t0,
                    note=note, estimated=estimated)
    return ext, (None if best is None else (best[2], best[3]))
