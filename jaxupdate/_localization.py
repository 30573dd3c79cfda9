r"""Localization: which correction parameters explain the distance between model and test.

Three methods, called through `localize(model, measured, method=...)`:

- `"subspace"`, the reference paper's traditional approach, the *best
  subspace* forward selection of Lallement & Piranda (1990): at each step the
  column of `S` that most reduces the residual error
  `eps_d = ||b - S_d dp_d|| / ||b||` is added (orthogonal least squares: with
  `s~` the candidate made orthogonal to the chosen columns and `r` the current
  residual, the score is `(s~^T r)^2 / ||s~||^2`); the selection stops when the
  drop `eps_{d-1} - eps_d` is at most `tol` (default 0.01, the paper's). `S`
  and `b` are the paper's eqs. 5-8, linearized at the nominal model, rows made
  dimensionless and weighted as in `_distance` (`weighting="unit"` default).
- `"fuzzy"`, the reference paper's fuzzy approach (`_fuzzy.py`).
- `"stepwise"` (default), forward selection with nonlinear refits and a
  chi-square stopping rule; see `stepwise_selection`.

References: Lallement & Piranda, "Localization methods for parametric updating
of finite element models in elastodynamics", IMAC 8 (1990); the reference
paper (eqs. 5-20); Friswell & Mottershead, *Finite Element Model Updating in
Structural Dynamics* (1995), ch. 7 (subset selection, Gauss-Newton).
"""

from __future__ import annotations

import dataclasses
import json
import time
import warnings
from collections.abc import Sequence

import numpy as np
import scipy.stats

from ._affine import AffineModel
from ._arguments import count, fraction, open_fraction
from ._correction import CorrectionResult, fit_parameters, screening_fit
from ._distance import ModalProblem, param_kind
from ._errors import InputError
from ._structure import DEFAULT_KINDS, EXTENSION_KINDS, SUBDOMAIN_KINDS, frame_affine_model
from ._tables import table
from ._model import LoadedModel
from ._constants import COLLINEAR_COS, DEAD_COLUMN_RTOL, MAC_THRESHOLD, SPAN_RTOL
from ._output import finite_or_note, fmt
from ._measured import MeasuredModes

METHODS = ("stepwise", "subspace", "fuzzy")
DEFAULT_METHOD = "stepwise"
#: Default tolerance of each method: the residual drop (subspace, the paper's
#: 1 %), the fraction of the first surface (fuzzy, the paper's 25 %), and the
#: significance level of the statistical tests (stepwise).
DEFAULT_TOL = {"subspace": 0.01, "fuzzy": 0.25, "stepwise": 0.01}
#: Tolerances of the stepwise method's fits between steps (the final fit uses
#: `fit_parameters`' own, 1e-7): parameters to 1e-5 relative are far inside
#: their standard deviations, and the chi-square they reach agrees to about
#: 1e-8 relative while the Levenberg-Marquardt tail takes a third of the steps.
STEP_FIT = {"rtol": 1e-5, "atol": 1e-5}


@dataclasses.dataclass(frozen=True)
class LocalizationResult:
    """What a localization selected, in order, and why it stopped.

    **Fields:**

    - `method`: the method that ran.
    - `selected`: parameter names in the order of selection.
    - `values`: their values in the contract's units (relative change; kg for
      `mass.<node>`; N/m or N m/rad for `spring.<node>.<dof>`): the nonlinear
      fit (`stepwise`), the least-squares solution of the selected columns
      (`subspace`), the peak of the fuzzy corrections (`fuzzy`).
    - `std`: one standard deviation of each value (stepwise), else `None`.
    - `criterion`: what `path` holds: `"chi2"`, `"residual_error"` or
      `"average_surface"`; `path[d]` is its value with `d` parameters
      selected (`path[0]`: none, where defined).
    - `stop_reason`: the rule that stopped the selection, in words.
    - `warnings`: identifiability and numerical warnings, in words.
    - `collinear_groups`: groups of candidates whose columns are (nearly)
      collinear (the data cannot tell them apart).
    - `fuzzy`: for the fuzzy method, `{"alphas": [...], "cuts": {name:
      {"lower": [...], "upper": [...]}}}` (the fuzzy corrections' alpha-cuts).
    - `correction`: the final `CorrectionResult` (stepwise).
    - `details`: method-specific numbers (thresholds, degrees of freedom, ...).
    - `time_s`: wall time.
    """

    method: str
    selected: tuple[str, ...]
    values: np.ndarray
    criterion: str
    path: np.ndarray
    stop_reason: str
    warnings: tuple[str, ...] = ()
    collinear_groups: tuple[tuple[str, ...], ...] = ()
    std: np.ndarray | None = None
    fuzzy: dict | None = None
    correction: CorrectionResult | None = None
    details: dict = dataclasses.field(default_factory=dict)
    time_s: float = 0.0

    def to_json(self) -> dict:
        """The `localize --json` document: `selected` (name, value) in order, then the rest."""
        sel = []
        for k, (n, v) in enumerate(zip(self.selected, self.values)):
            row = {"name": n, "value": float(v)}
            if self.std is not None:
                why = self.correction.std_reasons[k] if self.correction is not None and self.correction.std_reasons else None
                row.update(finite_or_note("std", self.std[k], why))
            sel.append(row)
        out = {
            "selected": sel,
            "method": self.method,
            "criterion": self.criterion,
            "path": [float(x) for x in self.path],
            "stop_reason": self.stop_reason,
            "warnings": list(self.warnings),
            "collinear_groups": [list(g) for g in self.collinear_groups],
            "details": _jsonable(self.details),
            "time_s": float(self.time_s),
        }
        if self.fuzzy is not None:
            out["fuzzy"] = _jsonable(self.fuzzy)
        return out

    def format_table(self) -> str:
        """A text table of the selection (step, name, value, criterion), the stop reason and warnings."""
        crit = {"chi2": "chi2", "residual_error": "eps_d", "average_surface": "surf_avg"}[self.criterion]
        off = 1 if self.criterion != "average_surface" else 0
        rows = []
        for k, (n, v) in enumerate(zip(self.selected, self.values)):
            c = self.path[k + off] if k + off < len(self.path) else float("nan")
            row = [k + 1, n, fmt(v, ".6g")]
            if self.std is not None:
                row.append(fmt(self.std[k], ".3g"))
            row.append(fmt(c, ".6g"))
            rows.append(row)
        headers = ["step", "parameter", "value"] + (["std"] if self.std is not None else []) + [crit]
        lines = [table(headers, rows, title=f"localization ({self.method})")]
        if self.criterion != "average_surface" and len(self.path):
            lines.append(f"{crit} before selection: {self.path[0]:.6g}")
        lines.append(f"stopped: {self.stop_reason}")
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if np.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (str, int, bool)) or x is None:
        return x
    return json.loads(json.dumps(x, default=str))


# ---------------------------------------------------------------------------
# Identifiability
# ---------------------------------------------------------------------------


def collinear_groups(S, names, cos_tol: float = COLLINEAR_COS) -> tuple[tuple[tuple[str, ...], ...], tuple[str, ...]]:
    """Groups of (nearly) collinear columns of `S`, and the columns without effect.

    Two candidates are linked when `|cos|` of their columns is at least
    `cos_tol`; groups are the connected components with two or more members.
    A column whose norm is below `DEAD_COLUMN_RTOL` (1e-12) times the largest has no effect.

    **Returns:** `(groups, insensitive)` as names.
    """
    S = np.asarray(S, dtype=np.float64)
    S = S[np.all(np.isfinite(S), axis=1)]  # rows without a derivative (clustered modes) tell nothing
    norms = np.linalg.norm(S, axis=0)
    dead = norms <= DEAD_COLUMN_RTOL * max(float(norms.max(initial=0.0)), np.finfo(float).tiny)
    U = S / np.where(dead, 1.0, norms)
    C = np.abs(U.T @ U)
    C[dead, :] = 0.0
    C[:, dead] = 0.0
    parent = list(range(S.shape[1]))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    ii, jj = np.nonzero(np.triu(C >= cos_tol, 1))
    for i, j in zip(ii, jj):
        parent[find(i)] = find(j)
    comps: dict[int, list[int]] = {}
    for i in range(S.shape[1]):
        if not dead[i]:
            comps.setdefault(find(i), []).append(i)
    groups = tuple(tuple(names[i] for i in c) for c in comps.values() if len(c) > 1)
    return groups, tuple(names[i] for i in np.nonzero(dead)[0])


def _identifiability_warnings(groups, dead) -> list[str]:
    out = []
    for g in groups:
        out.append(
            f"candidates {', '.join(g)} have (nearly) collinear sensitivities (|cos| >= {COLLINEAR_COS}): "
            "the data cannot tell them apart; a selection of one stands for the group"
        )
    if dead:
        shown = ", ".join(dead[:8]) + (f" and {len(dead) - 8} more" if len(dead) > 8 else "")
        out.append(f"candidates with no effect on the measured data (never selected): {shown}")
    return out


# ---------------------------------------------------------------------------
# The paper's traditional method
# ---------------------------------------------------------------------------


def best_subspace(S, b, *, tol: float = 0.01, max_params: int | None = None, stop: bool = True):
    r"""Best-subspace forward selection (Lallement & Piranda 1990) by orthogonal least squares.

    **Arguments:**

    - `S`: `(row, param)` sensitivities; `b`: `(row,)` distance.
    - `tol`: stop at step `d` when `eps_{d-1} - eps_d <= tol` (that column is
      not kept), `eps_d = ||b - S_d dp_d|| / ||b||`.
    - `max_params`: most columns to select.
    - `stop`: apply the tolerance (else rank `max_params` columns and report
      where the rule would have stopped).

    **Returns:** `(order, eps, dp, stop_index)`: selected column indices, the
    residual errors `eps[0] = 1, eps[d]`, the least-squares `dp` of the
    selected columns, and the number of columns the rule keeps.
    """
    S = np.asarray(S, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    n_row, n_par = S.shape
    nb = float(np.linalg.norm(b))
    max_params = min(n_par, n_row) if max_params is None else min(int(max_params), n_par, n_row)
    norms = np.linalg.norm(S, axis=0)
    alive = norms > DEAD_COLUMN_RTOL * max(float(norms.max(initial=0.0)), np.finfo(float).tiny)
    Q = np.zeros((n_row, 0))
    r = b.copy()
    order: list[int] = []
    eps = [1.0]
    stop_index = None
    while len(order) < max_params:
        Sp = S - Q @ (Q.T @ S)
        pn = np.linalg.norm(Sp, axis=0)
        ok = alive & (pn > SPAN_RTOL * norms)
        ok[order] = False
        if not np.any(ok):
            break
        score = np.where(ok, (Sp.T @ r) ** 2 / np.where(ok, pn, 1.0) ** 2, -np.inf)
        j = int(np.argmax(score))
        q = Sp[:, j] / pn[j]
        r_new = r - q * (q @ r)
        e_new = float(np.linalg.norm(r_new)) / nb if nb > 0 else 0.0
        if stop_index is None and eps[-1] - e_new <= tol:
            stop_index = len(order)
            if stop:
                break
        order.append(j)
        eps.append(e_new)
        Q = np.column_stack([Q, q])
        r = r_new
    if stop_index is None:
        stop_index = len(order)
    dp = np.linalg.lstsq(S[:, order], b, rcond=None)[0] if order else np.zeros(0)
    return order, np.asarray(eps), dp, stop_index


# ---------------------------------------------------------------------------
# The default method
# ---------------------------------------------------------------------------


def _families(kinds) -> np.ndarray:
    return np.array([{"mass": 1, "spring": 2}.get(k, 0) for k in kinds])


def stepwise_selection(
    problem: ModalProblem,
    *,
    significance: float = 0.01,
    max_params: int | None = None,
    stop: bool = True,
    shortlist: int = 5,
    per_family: int = 2,
    bounds: bool = True,
):
    r"""Forward selection with nonlinear refits and chi-square stopping (the default method).

    At each step, at the current corrected model `p_d` (the selected set fitted
    nonlinearly, modes re-paired):

    1. the whitened distance `b(p_d)` and its exact Jacobian `S(p_d)` over all
       candidates are computed (re-linearization: after a large correction the
       nominal `S` is no longer the one that matters);
    2. every candidate is scored by the chi-square drop it gives linearly,
       `(s~^T b)^2 / ||s~||^2` with `s~` its column made orthogonal to the
       selected ones: invariant to the column's scale, so a `mass.<node>` in kg
       and a relative stiffness change compete on equal terms;
    3. the best `shortlist` candidates, and the best `per_family` of each
       family (subdomain parameters, point masses, springs) so that a
       saturating extension is not lost to its linear score, are *refitted
       nonlinearly* together with the selected set (`fit_parameters`, bounds by
       reparameterization, springs and masses on a log scale); the one with the
       smallest chi-square is taken.

    Because rows are whitened by the stated uncertainty, the criterion uses the
    discrepancy *and* its imprecision: a parameter is chosen when it explains
    the discrepancy beyond the noise the uncertainty block states.

    4. *backward elimination* (Efroymson 1960): after each addition, an
       earlier choice whose removal raises the chi-square by less than the
       `1 - alpha` quantile of `chi2(1)` is dropped (the least significant
       first, the rest refitted), so a parameter picked while the
       linearization misled gives way to the one that explains the data.
       `path[d]` is the chi-square after step `d` (additions and removals).

    **Stopping rules** (significance `alpha`, default 0.01):

    - *goodness of fit*: stop when `chi2 <= chi2_{1-alpha}(nu)`, `nu` = rows
      minus one modal scale factor per pair minus the parameters fitted: the
      remaining distance is what the stated uncertainty explains;
    - *significance of the improvement*: a candidate is kept only if its drop
      `Delta chi2` exceeds the `1 - alpha / n_c` quantile of `chi2(1)`, `n_c`
      the candidates it was chosen among (a likelihood-ratio test with a
      Bonferroni correction for taking the best of `n_c`).

    **Returns:** `(selected, fit, path, stop_reason, steps, stop_index, rule)`:
    `rule` is the selection and parameter vector where a stopping rule first
    fired (`None` if none did).
    """
    names = problem.names
    n_par = len(names)
    fam = _families(problem.kinds)
    max_params = min(n_par, 20) if max_params is None else min(int(max_params), n_par)
    p = np.zeros(n_par)
    pairs = problem.nominal_pairs
    chi2_now = problem.chi2(p, pairs)
    path = [chi2_now]
    selected: list[int] = []
    fit: CorrectionResult | None = None
    steps: list[dict] = []
    removed: list[str] = []
    n_removed = 0
    stop_reason = f"reached max_params = {max_params}"
    stop_index = None
    rule = None  # the selection and fit where the stopping rule fired (kept when `stop=False` ranks on)

    def rule_fires(reason):
        nonlocal stop_index, stop_reason, rule
        if stop_index is None:
            stop_index, stop_reason = len(selected), reason
            rule = {"selected": [names[i] for i in selected], "p": p.copy()}

    for _ in range(3 * max_params):
        if len(selected) >= max_params:
            break
        nu = problem.dof(len(selected))
        gof = float(scipy.stats.chi2.ppf(1.0 - significance, nu))
        if chi2_now <= gof:
            rule_fires(
                f"chi-square {chi2_now:.1f} <= {gof:.1f} (the {100 * (1 - significance):g} % quantile of "
                f"chi2({nu})): the remaining distance is within the stated measurement uncertainty"
            )
            if stop:
                break
        b, S = problem.distance_and_sensitivity(p, pairs)
        if not np.all(np.isfinite(S)):
            bad = ~np.all(np.isfinite(S), axis=0)
            S = np.where(np.isfinite(S), S, 0.0)
            # Said, not only logged: the linear scores of these candidates leave those rows out.
            msg = (f"non-finite sensitivities for {int(bad.sum())} candidates (modes in a cluster of close "
                   "eigenvalues): their linear screening scores leave those rows out")
            steps.append({"warning": msg})
            warnings.warn(msg, RuntimeWarning, stacklevel=2)
        norms = np.linalg.norm(S, axis=0)
        if selected:
            Q, _ = np.linalg.qr(S[:, selected])
            Sp = S - Q @ (Q.T @ S)
        else:
            Sp = S
        pn = np.linalg.norm(Sp, axis=0)
        ok = (pn > SPAN_RTOL * np.maximum(norms, np.finfo(float).tiny)) & (norms > 0)
        ok[selected] = False
        if not np.any(ok):
            stop_reason = "no candidate left that changes the distance"
            break
        g = Sp.T @ b
        score = np.where(ok, g**2 / np.where(ok, pn, 1.0) ** 2, -np.inf)
        dp_lin = np.where(ok, g / np.where(ok, pn, 1.0) ** 2, 0.0)
        order = [int(j) for j in np.argsort(-score) if ok[j]]
        short = order[:shortlist]
        for f in np.unique(fam):
            short += [j for j in order if fam[j] == f and j not in short][:per_family]
        n_c = len(order)
        tried = []
        best = None
        for j in short:
            trial = selected + [j]
            start = p[trial].copy()
            # A relative change starts where it is and lets the damped steps
            # find their length (the linear estimate overshoots when the error
            # is large); an extension starts at its linear estimate (it cannot
            # start at zero on a log scale).
            if problem.kinds[j] in ("mass", "spring"):
                start[-1] = p[j] + dp_lin[j]
            chi_j, p_j = screening_fit(problem, [names[i] for i in trial], start=start, p_base=p, pairs=pairs, bounds=bounds)
            tried.append({"name": names[j], "linear_score": float(score[j]), "chi2": chi_j, "linear_step": float(dp_lin[j])})
            if np.isfinite(chi_j) and (best is None or chi_j < best[1]):
                best = (j, chi_j, p_j[trial])
        if best is None:
            stop_reason = "no candidate fit gave a finite chi-square"
            break
        j, _, start = best
        res = fit_parameters(
            problem, [names[i] for i in selected + [j]], start=start, p_base=p, pairs=pairs, bounds=bounds, max_outer=3,
            **STEP_FIT,
        )
        drop = chi2_now - res.chi2
        thresh = float(scipy.stats.chi2.ppf(1.0 - significance / max(n_c, 1), 1))
        steps.append({"chosen": names[j], "chi2": res.chi2, "drop": drop, "threshold": thresh, "tried": tried})
        if drop <= thresh:
            rule_fires(
                f"best improvement Delta chi2 = {drop:.2f} by {names[j]} is not significant "
                f"(<= {thresh:.2f}, the chi2(1) quantile at {significance:g} / {n_c} candidates)"
            )
            if stop:
                break
        selected.append(j)
        fit = res
        p = res.p.copy()
        pairs = res.pairs_index
        chi2_now = res.chi2
        # Backward elimination (Efroymson 1960): a parameter chosen while the
        # linearization misled may be superseded by a later one; drop the
        # least significant earlier choice while its removal costs less than
        # the chi2(1) quantile, refitting the rest each time.
        while len(selected) > 1 and n_removed < max_params:
            costs = []
            for i in selected[:-1]:
                rest = [s for s in selected if s != i]
                p_rest = p.copy()
                p_rest[i] = 0.0
                chi_r, _ = screening_fit(problem, [names[s] for s in rest], start=p[rest], p_base=p_rest, pairs=pairs,
                                         bounds=bounds)
                costs.append((chi_r - chi2_now, i))
            cost, i = min(costs)
            keep = float(scipy.stats.chi2.ppf(1.0 - significance, 1))
            if cost >= keep:
                break
            selected.remove(i)
            n_removed += 1
            p_rest = p.copy()
            p_rest[i] = 0.0
            res = fit_parameters(problem, [names[s] for s in selected], start=p[selected], p_base=p_rest, pairs=pairs,
                                 bounds=bounds, max_outer=3, **STEP_FIT)
            steps.append({"removed": names[i], "chi2_increase": float(cost), "threshold": keep, "chi2": res.chi2})
            fit, p, pairs, chi2_now = res, res.p.copy(), res.pairs_index, res.chi2
            removed.append(names[i])
        path.append(chi2_now)
    if stop_index is None:
        stop_index = len(selected)
    if selected:
        fit = fit_parameters(problem, [names[i] for i in selected], start=p[selected], p_base=p, pairs=pairs, bounds=bounds)
    if removed:
        steps.append({"removed_in_total": removed})
    return [names[i] for i in selected], fit, np.asarray(path), stop_reason, steps, stop_index, rule


# ---------------------------------------------------------------------------
# The entry point
# ---------------------------------------------------------------------------


def _kinds_of(kinds) -> tuple[str, ...]:
    if kinds is None:
        return DEFAULT_KINDS
    if isinstance(kinds, str):
        kinds = [k.strip() for k in kinds.split(",") if k.strip()]
    kinds = tuple(kinds)
    for k in kinds:
        if k not in SUBDOMAIN_KINDS + EXTENSION_KINDS:
            raise InputError(
                f"unknown parameter kind {k!r} (expected {', '.join(SUBDOMAIN_KINDS + EXTENSION_KINDS)})",
                source="argument",
                field="--params",
            )
    return kinds


def candidate_model(model: LoadedModel | AffineModel, kinds=None) -> tuple[AffineModel, str | None]:
    """The `AffineModel` whose parameters are the candidates of `kinds`.

    A frame (`LoadedModel` with a spec) is rebuilt with the candidates of
    `kinds` when they are given; a matrix model or a bare `AffineModel` keeps
    its parameters, filtered by kind where the names tell it.
    """
    if isinstance(model, LoadedModel):
        if model.spec is not None and kinds is not None:
            return frame_affine_model(model.spec, kinds=_kinds_of(kinds), source=model.source), model.source
        return model.affine, model.source
    if not isinstance(model, AffineModel):
        raise TypeError(f"model: expected a LoadedModel or an AffineModel, got {type(model).__name__}")
    if kinds is None:
        return model, None
    ks = _kinds_of(kinds)
    keep = [n for n in model.param_names if param_kind(n) in ks or param_kind(n) == "other"]
    if len(keep) == len(model.param_names):
        return model, None
    return _subset_model(model, keep), None


def _subset_model(model: AffineModel, keep: Sequence[str]) -> AffineModel:
    idx = np.array([model.param_index(n) for n in keep], dtype=np.int64)
    return dataclasses.replace(
        model,
        rows=model.rows[idx],
        cols=model.cols[idx],
        k_vals=model.k_vals[idx],
        m_vals=model.m_vals[idx],
        param_names=tuple(keep),
    )


def localize(
    model: LoadedModel | AffineModel,
    measured: MeasuredModes,
    method: str = DEFAULT_METHOD,
    *,
    kinds=None,
    tol: float | None = None,
    max_params: int | None = None,
    stop: bool = True,
    weighting: str | None = None,
    mac_threshold: float = MAC_THRESHOLD,
    n_alpha: int = 11,
    fuzzy_solver: str = "hull",
    fuzzy_variant: str = "symmetric",
    shortlist: int = 5,
) -> LocalizationResult:
    """Rank correction parameters by how well they explain the measured modes.

    **Arguments:**

    - `model`: a `LoadedModel` (`load_model`) or an `AffineModel`.
    - `measured`: the measured modes (with their uncertainty block).
    - `method`: `"stepwise"` (default), `"subspace"` or `"fuzzy"` (module notes).
    - `kinds`: candidate kinds (`EA`, `EI`, `rhoA`, `A`, `mass`, `spring`;
      a list or a comma string as in `--params`); `None` keeps the model's
      parameters as loaded.
    - `tol`: the method's tolerance: residual-error drop (subspace, default
      0.01), fraction of the first average surface (fuzzy, 0.25), significance
      level of the tests (stepwise, 0.01).
    - `max_params`: most parameters to select; `stop=False` ranks `max_params`
      parameters regardless of the stopping rule (`details["stop_index"]` says
      where it would have stopped; for `stepwise`, `details["rule_selected"]`
      and `details["rule_p"]` are the selection and the fitted parameter
      vector at that point).
    - `weighting`: rows `"unit"` or `"uncertainty"` (default: `"unit"` for the
      paper's methods, as the paper; `"uncertainty"` for stepwise, required).
    - `mac_threshold`: smallest MAC for a test mode to be used.
    - `n_alpha`, `fuzzy_solver` (`"hull"` or `"fmk"`), `fuzzy_variant`
      (`"symmetric"` or `"paper"`): the fuzzy method's options (`_fuzzy`).
    - `shortlist`: candidates refitted nonlinearly per step (stepwise).

    **Returns:** a `LocalizationResult`.
    """
    t0 = time.perf_counter()
    if method not in METHODS:
        raise InputError(f"unknown method {method!r} (expected {', '.join(METHODS)})", source="argument", field="--method")
    tol = DEFAULT_TOL[method] if tol is None else open_fraction(tol, "tol")
    mac_threshold = fraction(mac_threshold, "mac_threshold")
    max_params = None if max_params is None else count(max_params, "max_params")
    shortlist, n_alpha = count(shortlist, "shortlist"), count(n_alpha, "n_alpha", minimum=2)
    affine, source = candidate_model(model, kinds)
    if affine.n_params == 0:
        raise InputError("the model has no correction parameters", source=source, field="--params")
    if weighting is None:
        weighting = "uncertainty" if method == "stepwise" else "unit"
    if method == "stepwise" and weighting != "uncertainty":
        raise ValueError("the stepwise method needs weighting='uncertainty' (its tests are chi-square tests)")
    problem = ModalProblem(affine, measured, weighting=weighting, mac_threshold=mac_threshold, model_source=source)
    names = problem.names
    p0 = np.zeros(len(names))
    pairs0 = problem.nominal_pairs
    b0, S0 = problem.distance_and_sensitivity(p0, pairs0) if method == "stepwise" else (None, None)
    S_pap, b_pap, _, _ = problem.paper_system(p0, pairs0)
    half_widths = problem.row_half_widths()
    finite_rows = np.all(np.isfinite(S_pap), axis=1) & np.isfinite(b_pap)
    if not np.all(finite_rows):
        # Shape rows of a mode in a cluster of close eigenvalues have no
        # derivative: those rows are left out of the paper's system, and said so.
        msg = (f"{int(np.sum(~finite_rows))} of {finite_rows.size} rows of the sensitivity system are not finite "
               "(shape derivatives of modes in a cluster of close eigenvalues) and are left out")
        warnings.warn(msg, RuntimeWarning, stacklevel=2)
        S_pap, b_pap, half_widths = S_pap[finite_rows], b_pap[finite_rows], half_widths[finite_rows]
    groups, dead = collinear_groups(S0 if S0 is not None else S_pap, names)
    warns = _identifiability_warnings(groups, dead)
    if not np.all(finite_rows):
        warns.append(msg)
    unused = [int(t) + 1 for t in problem.nominal_pairing.unpaired_test]
    details: dict = {
        "n_candidates": len(names),
        "used_test_modes": [int(t) + 1 for t in problem.test],
        "unpaired_test_modes": unused,
        "weighting": weighting,
        "tol": tol,
    }
    if unused:
        warns.append(f"test modes {unused} pair with no model mode at MAC >= {mac_threshold:g} and are not used")

    def group_note(sel):
        for name in sel:
            for g in groups:
                if name in g:
                    others = [x for x in g if x != name]
                    warns.append(f"selected {name} stands for its collinear group ({', '.join(others)} too)")

    if method == "subspace":
        order, eps, dp, stop_index = best_subspace(S_pap, b_pap, tol=tol, max_params=max_params, stop=stop)
        sel = [names[j] for j in order]
        group_note(sel)
        details["stop_index"] = stop_index
        if stop_index < len(order) or not stop:
            reason = f"residual-error drop <= tol = {tol:g} at step {stop_index + 1}"
        else:
            reason = f"residual-error drop <= tol = {tol:g}" if len(order) < (max_params or len(names)) else "reached max_params"
        return LocalizationResult(
            method=method, selected=tuple(sel), values=np.asarray(dp), criterion="residual_error", path=eps,
            stop_reason=reason if stop else f"ranked {len(sel)} (the rule keeps {stop_index}: {reason})",
            warnings=tuple(warns), collinear_groups=groups, details=details, time_s=time.perf_counter() - t0,
        )
    if method == "fuzzy":
        from ._fuzzy import fuzzy_selection

        out = fuzzy_selection(
            S_pap, b_pap, half_widths, names, problem.refs, tol=tol, max_params=max_params, stop=stop,
            n_alpha=n_alpha, solver=fuzzy_solver, variant=fuzzy_variant,
        )
        sel = out["selected"]
        group_note(sel)
        details.update(out["details"])
        return LocalizationResult(
            method=method, selected=tuple(sel), values=out["values"], criterion="average_surface", path=out["path"],
            stop_reason=out["stop_reason"], warnings=tuple(warns), collinear_groups=groups, fuzzy=out["fuzzy"],
            details=details, time_s=time.perf_counter() - t0,
        )
    sel, fit, path, reason, steps, stop_index, rule = stepwise_selection(
        problem, significance=tol, max_params=max_params, stop=stop, shortlist=shortlist
    )
    group_note(sel)
    details.update({"stop_index": stop_index, "steps": steps, "dof_start": problem.dof(0)})
    if rule is not None and not stop:
        # `stop=False` ranked past the stopping rule: where the rule stopped, and its fitted parameters
        details.update({"rule_selected": rule["selected"], "rule_p": rule["p"]})
    if fit is not None and not fit.converged:
        warns.append(f"the final fit did not converge ({fit.result})")
    if fit is not None:
        warns += list(fit.warnings)  # rank deficiency, ill-conditioning of the final fit
    return LocalizationResult(
        method=method, selected=tuple(sel), values=fit.values if fit is not None else np.zeros(0),
        criterion="chi2", path=path, stop_reason=reason, warnings=tuple(warns), collinear_groups=groups,
        std=fit.std if fit is not None else np.zeros(0), correction=fit, details=details,
        time_s=time.perf_counter() - t0,
    )
