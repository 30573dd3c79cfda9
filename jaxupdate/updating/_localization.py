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
- `"stepwise"` (default), forward selection with nonlinear refits and
  likelihood-ratio and largest-residual tests (`_stepwise.py`).

Each method is one unit (`_subspace`, `_fuzzy`, `_stepwise_unit`) taking the
shared `_Context` (the problem, the linearization at the nominal model, the
identifiability warnings) and returning a `LocalizationResult`.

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

from ..model._affine import AffineModel
from ..base._arguments import count, fraction, open_fraction
from ._correction import CorrectionResult
from ..modal._pairing import FREQ_WINDOW
from ..correlation._distance import ModalProblem, param_kind
from ..base._errors import InputError
from ..model._assembly import DEFAULT_KINDS, EXTENSION_KINDS, SUBDOMAIN_KINDS
from ..model._frames import frame_affine_model
from ..base._tables import table
from ..model._loaded import LoadedModel
from ..base._constants import COLLINEAR_COS, DEAD_COLUMN_RTOL, MAC_THRESHOLD, SPAN_RTOL
from ..base._output import finite_or_note, fmt
from ..data._measured import MeasuredModes
from ._estimated import estimated_uncertainty, stated_uncertainty, uncertainty_words, with_uncertainty
from ._stepwise import STEP_FIT, Alternative, Step, StepwiseResult, stepwise_selection  # noqa: F401 (re-exported)

METHODS = ("stepwise", "subspace", "fuzzy")
DEFAULT_METHOD = "stepwise"
#: Most selections run on data that state no uncertainty (`_estimated`): the
#: defaults, then the estimate from the last fit until the selection repeats.
MAX_PASSES = 4
#: Default tolerance of each method: the residual drop (subspace, the paper's
#: 1 %), the fraction of the first surface (fuzzy, the paper's 25 %), and the
#: significance level of the statistical tests (stepwise).
DEFAULT_TOL = {"subspace": 0.01, "fuzzy": 0.25, "stepwise": 0.01}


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
    - `alternatives`: per selected name, the candidates the data cannot tell
      from it (`_stepwise.Alternative`: refitted in its place, chi-square
      within the `chi2(1)` quantile of the pick's); empty tuples for the
      paper's methods.
    - `variance`: the estimated variance factors of the eigenvalue and shape
      rows at the final fit (`_stepwise.variance_factors`; stepwise), else `None`.
    - `steps`: the stepwise method's `Step` records.
    - `uncertainty`: the uncertainty the selection used (`uncertainty_used`:
      `frequency_pct`, `shape_pct`, `source` `"stated"` or `"estimated"`;
      `_estimated`), `None` for a result built by hand.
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
    alternatives: tuple = ()
    variance: dict | None = None
    steps: tuple = ()
    uncertainty: dict | None = None

    def alternatives_of(self, k: int) -> tuple:
        """The alternatives of the `k`-th selection (empty when none or not computed)."""
        return self.alternatives[k] if k < len(self.alternatives) else ()

    def to_json(self) -> dict:
        """The `localize --json` document: `selected` (name, value) in order, then the rest."""
        sel = []
        for k, (n, v) in enumerate(zip(self.selected, self.values)):
            row = {"name": n, "value": float(v)}
            if self.std is not None:
                why = self.correction.std_reasons[k] if self.correction is not None and self.correction.std_reasons else None
                row.update(finite_or_note("std", self.std[k], why))
            row["alternatives"] = _jsonable([a.to_json() for a in self.alternatives_of(k)])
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
        if self.variance is not None:
            out["variance_factors"] = _jsonable(self.variance)
        if self.uncertainty is not None:
            out["uncertainty_used"] = _jsonable(self.uncertainty)
        if self.steps:
            out["steps"] = _jsonable([st.to_json() for st in self.steps])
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
            row.append(", ".join(a.name for a in self.alternatives_of(k)) or "-")
            rows.append(row)
        headers = ["step", "parameter", "value"] + (["std"] if self.std is not None else []) + [crit, "equally good"]
        lines = [table(headers, rows, title=f"localization ({self.method})")]
        if self.criterion != "average_surface" and len(self.path):
            lines.append(f"{crit} before selection: {self.path[0]:.6g}")
        lines += join_lines(self.steps)
        lines.append(f"stopped: {self.stop_reason}")
        if self.uncertainty is not None:
            lines.append(uncertainty_words(self.uncertainty))
        if self.variance is not None:
            lines.append("variance factors (scatter / stated): " + ", ".join(
                f"{k} rows {v['factor']:.2f} ({v['verdict']})" for k, v in self.variance.items()))
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines)


def join_lines(steps) -> list[str]:
    """One line per `"join"` and `"exchange"` step of the stepwise method: which test modes joined its rows
    after which pick, which pick gave way to which on the new rows."""
    out = []
    for k, st in enumerate(steps):
        if st.action == "exchange":
            out.append(f"exchanged: {st.replaces} gave way to {st.name} on the rows with the modes that joined: chi-square "
                       f"{st.chi2 + st.change:.1f} -> {st.chi2:.1f}")
        elif st.action == "join":
            picks = sum(s.action.startswith("add") for s in steps[:k]) - sum(s.action == "remove" for s in steps[:k])
            them = "them" if len(st.modes) > 1 else "it"
            out.append(f"joined: {st.name} (unpaired at the nominal model) joined the fit with {picks} parameter(s) selected, "
                       f"once the fitted model paired {them}: chi-square {st.chi2:.1f} on the rows with {them}")
    return out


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


@dataclasses.dataclass
class _Context:
    """What every method unit starts from: the problem, the nominal linearization, the warnings so far."""

    problem: ModalProblem
    method: str
    tol: float
    max_params: int | None
    stop: bool
    S_pap: np.ndarray
    b_pap: np.ndarray
    half_widths: np.ndarray
    groups: tuple
    warnings: list
    details: dict
    t0: float

    def group_note(self, sel) -> None:
        for name in sel:
            for g in self.groups:
                if name in g:
                    others = [x for x in g if x != name]
                    self.warnings.append(f"selected {name} stands for its collinear group ({', '.join(others)} too)")

    def result(self, **kw) -> LocalizationResult:
        self.group_note(kw["selected"])
        return LocalizationResult(
            method=self.method, collinear_groups=self.groups, details=self.details,
            time_s=time.perf_counter() - self.t0, **kw,
        )


def _linear_values(problem, names, values) -> np.ndarray:
    """Linear estimates in the contract's units: a joint's (`k / k_0 - 1` in the model) taken in its
    compliance and given as its stiffness (`_joints.compliance_start`); the others as they are."""
    from ..model._joints import compliance_start

    out = np.asarray(values, dtype=np.float64).copy()
    for k, name in enumerate(names):
        j = problem.names.index(name)
        if problem.kinds[j] == "joint":
            out[k] = problem.refs[j] * (1.0 + compliance_start(0.0, out[k]))
    return out


def _subspace(ctx: _Context) -> LocalizationResult:
    """The paper's traditional method (best subspace) on the nominal linearization."""
    names, tol = ctx.problem.names, ctx.tol
    order, eps, dp, stop_index = best_subspace(ctx.S_pap, ctx.b_pap, tol=tol, max_params=ctx.max_params, stop=ctx.stop)
    sel = tuple(names[j] for j in order)
    ctx.details["stop_index"] = stop_index
    if stop_index < len(order) or not ctx.stop:
        reason = f"residual-error drop <= tol = {tol:g} at step {stop_index + 1}"
    else:
        reason = f"residual-error drop <= tol = {tol:g}" if len(order) < (ctx.max_params or len(names)) else "reached max_params"
    return ctx.result(
        selected=sel, values=_linear_values(ctx.problem, sel, dp), criterion="residual_error", path=eps,
        stop_reason=reason if ctx.stop else f"ranked {len(sel)} (the rule keeps {stop_index}: {reason})",
        warnings=tuple(ctx.warnings),
    )


def _fuzzy(ctx: _Context, n_alpha: int, solver: str, variant: str) -> LocalizationResult:
    """The paper's fuzzy method (`_fuzzy.fuzzy_selection`) on the nominal linearization."""
    from ._fuzzy import fuzzy_selection, fuzzy_units

    problem = ctx.problem
    out = fuzzy_selection(
        ctx.S_pap, ctx.b_pap, ctx.half_widths, problem.names, fuzzy_units(problem.refs, problem.kinds), tol=ctx.tol,
        max_params=ctx.max_params, stop=ctx.stop, n_alpha=n_alpha, solver=solver, variant=variant,
    )
    ctx.details.update(out["details"])
    if out["fuzzy"] is not None:  # a joint's cuts, in `p`, as stiffnesses (increasing in p: the order holds)
        for name, cut in out["fuzzy"]["cuts"].items():
            cut.update({key: _linear_values(problem, [name] * len(v), v).tolist() for key, v in cut.items()})
    return ctx.result(
        selected=tuple(out["selected"]), values=_linear_values(problem, out["selected"], out["values"]),
        criterion="average_surface", path=out["path"],
        stop_reason=out["stop_reason"], warnings=tuple(ctx.warnings), fuzzy=out["fuzzy"],
    )


def _stepwise_unit(ctx: _Context, shortlist: int) -> LocalizationResult:
    """The default method (`_stepwise.stepwise_selection`)."""
    problem = ctx.problem
    out = stepwise_selection(problem, significance=ctx.tol, max_params=ctx.max_params, stop=ctx.stop, shortlist=shortlist)
    ctx.details.update({"stop_index": out.stop_index, "dof_start": problem.dof(0)})
    if out.rule_selected is not None and not ctx.stop:
        # `stop=False` ranked past the stopping rule: where the rule stopped, and its fitted parameters
        ctx.details.update({"rule_selected": list(out.rule_selected), "rule_p": out.rule_p})
    ctx.warnings += list(out.warnings)
    fit = out.fit
    if fit is not None and not fit.converged:
        ctx.warnings.append(f"the final fit did not converge ({fit.result})")
    if fit is not None:
        ctx.warnings += [w for w in fit.warnings if w not in ctx.warnings]  # rank deficiency, ill-conditioning
    joined = [m for st in out.steps if st.action == "join" for m in st.modes]
    if joined:
        ctx.details["joined_test_modes"] = joined
    return ctx.result(
        selected=out.selected, values=fit.values if fit is not None else np.zeros(0), criterion="chi2",
        path=out.path, stop_reason=out.stop_reason, warnings=tuple(ctx.warnings),
        std=fit.std if fit is not None else np.zeros(0), correction=fit, alternatives=out.alternatives,
        variance=out.variance, steps=out.steps,
    )


def _context(model, measured, method, kinds, tol, max_params, stop, weighting, mac_threshold, freq_window, t0):
    """The problem and the nominal linearization every method unit shares, with identifiability warnings."""
    if method not in METHODS:
        raise InputError(f"unknown method {method!r} (expected {', '.join(METHODS)})", source="argument", field="--method")
    tol = DEFAULT_TOL[method] if tol is None else open_fraction(tol, "tol")
    mac_threshold = fraction(mac_threshold, "mac_threshold")
    max_params = None if max_params is None else count(max_params, "max_params")
    affine, source = candidate_model(model, kinds)
    if affine.n_params == 0:
        raise InputError("the model has no correction parameters", source=source, field="--params")
    if weighting is None:
        weighting = "uncertainty" if method == "stepwise" else "unit"
    if method == "stepwise" and weighting != "uncertainty":
        raise ValueError("the stepwise method needs weighting='uncertainty' (its tests are chi-square tests)")
    problem = ModalProblem(affine, measured, weighting=weighting, mac_threshold=mac_threshold, model_source=source,
                           freq_window=freq_window, limits=model.limits if isinstance(model, LoadedModel) else None)
    p0, pairs0 = np.zeros(len(problem.names)), problem.nominal_pairs
    S_pap, b_pap, _, _ = problem.paper_system(p0, pairs0)
    half_widths = problem.row_half_widths()
    finite_rows = np.all(np.isfinite(S_pap), axis=1) & np.isfinite(b_pap)
    dropped = None
    if not np.all(finite_rows):
        # Shape rows of a mode in a cluster of close eigenvalues have no
        # derivative: those rows are left out of the paper's system, and said so.
        dropped = (f"{int(np.sum(~finite_rows))} of {finite_rows.size} rows of the sensitivity system are not finite "
                   "(shape derivatives of modes in a cluster of close eigenvalues) and are left out")
        warnings.warn(dropped, RuntimeWarning, stacklevel=3)
        S_pap, b_pap, half_widths = S_pap[finite_rows], b_pap[finite_rows], half_widths[finite_rows]
    S0 = problem.distance_and_sensitivity(p0, pairs0)[1] if method == "stepwise" else S_pap
    groups, dead = collinear_groups(np.where(np.isfinite(S0), S0, 0.0), problem.names)
    warns = _identifiability_warnings(groups, dead) + problem.partial_cluster_warnings()
    if dropped:
        warns.append(dropped)
    pairing = problem.nominal_pairing
    unused = [int(t) + 1 for t in pairing.unpaired_test]
    details: dict = {
        "n_candidates": len(problem.names),
        "used_test_modes": [int(t) + 1 for t in problem.test],
        "unpaired_test_modes": unused,
        "weighting": weighting,
        "tol": tol,
        "freq_window": freq_window,
    }
    if unused:
        window = f" within {100 * freq_window:g} % in frequency (or MAC >= {pairing.mac_override:g} within a factor 2)" if freq_window else ""
        later = " until a fitted model pairs them" if method == "stepwise" else ""
        warns.append(f"test modes {unused} pair with no model mode at MAC >= {mac_threshold:g}{window} at the nominal "
                     f"model and are not used{later}")
    if pairing.out_of_window.size:
        warns.append(f"test modes {[int(t) + 1 for t in pairing.out_of_window]} have a MAC partner outside the "
                     "frequency window (spatial aliasing through the sensors?): left unpaired")
    return _Context(problem, method, tol, max_params, stop, S_pap, b_pap, half_widths, groups, warns, details, t0)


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
    freq_window: float | None = FREQ_WINDOW,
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
    - `freq_window`: the pairing's relative frequency window (`pair_modes`).

    **Returns:** a `LocalizationResult`; its `uncertainty` says which
    uncertainty the selection used. Data that state none
    (`measured.uncertainty_stated` false) are localized with the defaults,
    then again with the uncertainty estimated from the residual of the last
    selection's fit, until the selection repeats (at most `MAX_PASSES`
    selections; `_estimated`); the last is returned.
    """
    shortlist, n_alpha = count(shortlist, "shortlist"), count(n_alpha, "n_alpha", minimum=2)

    def once(data):
        ctx = _context(model, data, method, kinds, tol, max_params, stop, weighting, mac_threshold, freq_window,
                       time.perf_counter())
        if method == "subspace":
            return _subspace(ctx), ctx
        if method == "fuzzy":
            return _fuzzy(ctx, n_alpha, fuzzy_solver, fuzzy_variant), ctx
        return _stepwise_unit(ctx, shortlist), ctx

    t0 = time.perf_counter()
    first, ctx = once(measured)
    if measured.uncertainty_stated:
        return dataclasses.replace(first, uncertainty=stated_uncertainty(measured))
    result, data, passes = first, measured, []
    while True:
        variance = result.variance
        if variance is None:  # the paper's methods fit nothing: the selection's fit gives the residual
            variance = _variance_of_selection(model, kinds, data, result.selected, mac_threshold, freq_window)
        used = estimated_uncertainty(data, variance, len(result.selected), result.selected)
        passes.append({"selected": list(result.selected), "frequency_pct": data.frequency_pct,
                       "shape_pct": data.shape_pct})
        data = with_uncertainty(measured, used)
        previous = result.selected
        result, _ = once(data)
        if result.selected == previous or len(passes) + 1 >= MAX_PASSES:
            break
    used["estimate"]["passes"] = passes + [{"selected": list(result.selected), "frequency_pct": data.frequency_pct,
                                            "shape_pct": data.shape_pct}]
    return dataclasses.replace(result, uncertainty=used, time_s=time.perf_counter() - t0)


def _variance_of_selection(model, kinds, measured, selected, mac_threshold, freq_window, fit=None) -> dict:
    """`variance_factors` at the nonlinear fit of `selected` (none: at the nominal model; `fit`: that fit,
    made already), rows weighted by `measured`'s uncertainty."""
    from ._correction import correct, modes_of
    from ._stepwise import variance_factors

    affine, source = candidate_model(model, kinds)
    limits = model.limits if isinstance(model, LoadedModel) else None
    if selected and fit is None:
        spec = model.spec if isinstance(model, LoadedModel) else None
        loaded = LoadedModel(affine, spec, source, model.limits) if isinstance(model, LoadedModel) else affine
        fit = correct(loaded, measured, list(selected),
                      mac_threshold=mac_threshold, freq_window=freq_window)
    problem = ModalProblem(affine, measured, weighting="uncertainty", mac_threshold=mac_threshold,
                           model_source=source, freq_window=freq_window, limits=limits,
                           join=modes_of(fit) if selected else ())
    p, pairs = np.zeros(len(problem.names)), problem.nominal_pairs
    if selected:
        p, pairs = np.asarray(fit.p, dtype=np.float64), fit.pairs_index
    b, S = problem.distance_and_sensitivity(p, pairs)
    idx = [problem.names.index(n) for n in selected]
    return variance_factors(problem, b, S[:, idx] if idx else None)
