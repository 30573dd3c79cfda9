r"""The default localization method: stepwise selection with nonlinear refits and significance tests.

One step, at the current corrected model `p_d` (the selected set fitted
nonlinearly, modes re-paired):

1. *score* (`_linear_scores`): the whitened distance `b(p_d)` and its exact
   Jacobian `S(p_d)` over all candidates (re-linearization: after a large
   correction the nominal `S` is no longer the one that matters); each
   candidate is scored by the chi-square drop it gives linearly,
   `(s~^T b)^2 / ||s~||^2` with `s~` its column made orthogonal to the
   selected ones (invariant to the column's scale, so a `mass.<node>` in kg
   and a relative stiffness change compete on equal terms);
2. *refit* (`_refit_shortlist`): the best `shortlist` candidates, and the best
   `per_family` of each family (subdomain parameters, point masses, springs,
   joints, so that a saturating extension is not lost to its linear score), are
   refitted nonlinearly with the selected set (`screening_fit`, in two stages:
   `SCREEN_FIRST`); the one with
   the smallest chi-square is fitted properly (`fit_parameters`);
3. *test* (`_test_step`): the pick is kept when its improvement is
   significant (below); else the rule fires;
4. *eliminate* (`_backward`, Efroymson 1960): an earlier choice whose removal
   raises the chi-square by less than the `1 - alpha` quantile of `chi2(1)`
   is dropped (the least significant first, the rest refitted), so a
   parameter picked while the linearization misled gives way. Only up to
   the rule's stop: with `stop=False` the picks past it are a ranking of
   insignificant candidates, which elimination would only make cycle.

**Modes that join** (`_join`): a test mode the nominal model cannot pair
(MAC threshold, frequency window) is not in the first rows. When the rule
stops, the modes the fitted model pairs with a model mode no used test mode
holds join (`ModalProblem.joinable`); the selection is refitted on the rows
with them, a `"join"` step says which modes joined and what the chi-square is
on the new rows, and the selection goes on from there with the same tests
until the rule stops again with no mode left to join. Every test below
compares two fits of the same rows: the rows change between steps only, never
inside one. The modes join at the stop, not after every step: a mode that a
model still far from the data pairs is poorly fitted there, and its rows then
steer the next picks (on the GARTEUR frame, seed 7: a mode joined after the
first pick raised the chi-square from 3595 to 5004, and the selection ended
6 % above the truly perturbed parameters' fit on the same rows).

The picks made before a join were chosen on fewer rows, and a located change
seen through few modes is easily taken for its neighbour's (a tip mass for
the one next to it, which the arm modes that join then contradict). So after
a join each earlier pick of a mass, a spring or a joint is *exchanged*
(`_exchange`; the replacement step of Miller, *Subset Selection in
Regression*, 2002, ch. 3) for the candidate refitted in its place on the new
rows (those refitted with it at its step, and every candidate of its kind),
when that lowers the chi-square by more than the `1 - alpha` quantile of
`chi2(1)`: an `"exchange"` step names both. A subdomain pick stays; the
selection goes on after the join, and backward elimination drops what the
new rows make superfluous.

**Significance** (level `alpha`, default 0.01). The omnibus chi-square is
reported, not a gate: a single clear discrepancy must not hide behind many
rows that agree. A pick is kept when

- its *likelihood-ratio* statistic `Delta chi2 / f` exceeds the
  `1 - alpha / n_c` quantile of `chi2(1)`, `n_c` the candidates it was the
  best of (a Bonferroni correction for taking the best of `n_c`); or
- a *single standardized residual* is significant: the largest `|b_i| /
  sqrt(f)` exceeds the two-sided Bonferroni bound `z_{1 - alpha / (2 n)}`
  over the `n` rows, and the pick brings it under the bound with
  `Delta chi2 / f` above the plain `1 - alpha` quantile of `chi2(1)`.

`f = max(1, chi2 / nu)` of the pick's fit is the *estimated variance factor*
(the residual variance of the F-to-enter test, Efroymson 1960; Draper &
Smith, *Applied Regression Analysis*, ch. 15): where the stated uncertainty
is too small the statistics are scaled down by the scatter actually seen, so
that noise is not taken for causes; it is never below 1, so a conservative
statement keeps the stated scale (the tests are then conservative, not blind).

**Variance factors** (`variance_factors`): at the final fit, the scatter of
the eigenvalue rows and of the shape rows over the stated variance, each
with its degrees of freedom (rows less the fit's leverage, and one modal
scale factor per mode on the shape rows); a warning says when either lies
outside the two-sided `1 - alpha` range of `chi2(nu) / nu`.

**Alternatives** (`_alternatives`): for every pick, the candidates refitted
with it at its step whose chi-square came within the `1 - alpha` quantile of
`chi2(1)` of the pick's, confirmed by a refit in the pick's place at the
final selection: the data cannot tell them from the pick.

References: Efroymson, "Multiple regression analysis", in *Mathematical
Methods for Digital Computers* (1960); Friswell & Mottershead, *Finite
Element Model Updating in Structural Dynamics* (1995), ch. 7; Draper &
Smith, *Applied Regression Analysis* (1998), ch. 15.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.stats

from ._correction import MAX_JOINS, SCREEN_STEPS, CorrectionResult, Screening, fit_parameters, screening_fit
from ..correlation._distance import EXTENSIONS, ModalProblem
from ..model._joints import compliance_start

#: Tolerances of the fits between steps (the final fit uses
#: `fit_parameters`' own, 1e-7): parameters to 1e-5 relative are far inside
#: their standard deviations, and the chi-square they reach agrees to about
#: 1e-8 relative while the Levenberg-Marquardt tail takes a third of the steps.
STEP_FIT = {"rtol": 1e-5, "atol": 1e-5}
#: The shortlist's screening fits run in two stages: every candidate takes
#: `SCREEN_FIRST` Levenberg-Marquardt steps, and the contenders (a chi-square
#: within `SCREEN_MARGIN` of the best, relative, or within twice the chi2(1)
#: quantile) continue from there to the full `SCREEN_STEPS`. The candidates
#: far behind after a few steps are not worth the rest (the bundled frame:
#: the order of the leaders at 4, 6, 8, 11 and 16 steps was the same at every
#: step), while a slow one near the lead can still overtake it (the symmetric
#: cross of tests/test_stepwise.py: the true arm trails by 2 % after 8 steps
#: and leads by 9 % after 16).
SCREEN_FIRST = 8
SCREEN_MARGIN = 0.1
#: Relative changes a candidate is tried at from a symmetric point (paired modes of repeated
#: eigenvalues), its fit starting at the best of them (`_scan_start`).
CLUSTER_SCAN = (-0.5, -0.25, 0.25, 0.5)


@dataclasses.dataclass(frozen=True)
class Trial:
    """One candidate refitted at a step: its linear score and step, and the chi-square of its refit."""

    name: str
    linear_score: float
    linear_step: float
    chi2: float

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class Alternative:
    """A candidate the data cannot tell from a pick: refitted in its place at the final selection.

    `chi2_increase` is its chi-square minus the pick's (negative: slightly
    better than the pick there); `value` its fitted value (contract units).
    """

    name: str
    chi2_increase: float
    value: float

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class Step:
    """One step of the stepwise method.

    **Fields:**

    - `action`: `"add"` (the pick kept), `"remove"` (backward elimination),
      `"reject"` (the best candidate failed the tests: the rule fired here;
      with `stop=False` it is added all the same, `"add past rule"`),
      `"join"` (test modes the model now pairs joined the rows: `modes`),
      `"exchange"` (after a join, `replaces` gave way to `name`).
    - `name`: the parameter (a join: the modes in words); `chi2`: the
      chi-square after the step (a join: on the new rows, the selection refitted).
    - `change`: the chi-square drop (add) or increase (remove; a join: the
      increase from the new rows).
    - `statistic`, `threshold`: the test (`change / factor` against the
      quantile); `factor`: the variance factor `f` used.
    - `route`: `"likelihood ratio"`, `"largest residual"` or `""`.
    - `n_candidates`: candidates the pick was the best of.
    - `max_z`, `z_bound`: the largest standardized residual before the step
      and its Bonferroni bound.
    - `tried`: the candidates refitted (`Trial`).
    - `warnings`: what went wrong at this step, in words.
    - `modes`: the test modes that joined (1-based, of the data given; a join only).
    - `replaces`: the pick an exchange replaced.
    """

    action: str
    name: str
    chi2: float
    change: float
    statistic: float = float("nan")
    threshold: float = float("nan")
    factor: float = 1.0
    route: str = ""
    n_candidates: int = 0
    max_z: float = float("nan")
    z_bound: float = float("nan")
    tried: tuple[Trial, ...] = ()
    warnings: tuple[str, ...] = ()
    modes: tuple[int, ...] = ()
    replaces: str = ""

    def to_json(self) -> dict:
        out = dataclasses.asdict(self)
        out["modes"] = list(self.modes)
        out["tried"] = [t.to_json() for t in self.tried]
        out["warnings"] = list(self.warnings)
        return out


@dataclasses.dataclass(frozen=True)
class StepwiseResult:
    """What `stepwise_selection` returns.

    `selected` (names, in order) and `fit` (their final `CorrectionResult`,
    `None` if none), `path[d]` the chi-square after step `d`, `stop_reason`,
    `steps` (`Step` records), `stop_index` (selections kept where the rule
    fired), `rule_selected` / `rule_p` (the selection and parameters there),
    `alternatives` (one tuple of `Alternative` per selected name),
    `variance` (`variance_factors` at the final fit), `warnings`.
    """

    selected: tuple[str, ...]
    fit: CorrectionResult | None
    path: np.ndarray
    stop_reason: str
    steps: tuple[Step, ...]
    stop_index: int
    rule_selected: tuple[str, ...] | None
    rule_p: np.ndarray | None
    alternatives: tuple[tuple[Alternative, ...], ...]
    variance: dict
    warnings: tuple[str, ...]


@dataclasses.dataclass
class _State:
    """The current corrected model: parameters, pairing, chi-square, selection and its fit."""

    p: np.ndarray
    pairs: np.ndarray
    chi2: float
    selected: list[int]
    fit: CorrectionResult | None = None

    def take(self, res: CorrectionResult) -> None:
        self.fit, self.p, self.pairs, self.chi2 = res, res.p.copy(), res.pairs_index, res.chi2


@dataclasses.dataclass(frozen=True)
class _Setup:
    problem: ModalProblem
    alpha: float
    shortlist: int
    per_family: int
    bounds: bool

    @property
    def names(self):
        return self.problem.names

    def fit(self, idx, start, p_base, pairs, **kw) -> CorrectionResult:
        return fit_parameters(self.problem, [self.names[i] for i in idx], start=start, p_base=p_base, pairs=pairs,
                              bounds=self.bounds, **kw)

    def screen(self, idx, start, p_base, pairs, max_steps: int = SCREEN_STEPS, resume=None) -> Screening:
        return screening_fit(self.problem, [self.names[i] for i in idx], start=start, p_base=p_base, pairs=pairs,
                             bounds=self.bounds, max_steps=max_steps, resume=resume)


def _families(kinds) -> np.ndarray:
    return np.array([{"mass": 1, "spring": 2, "joint": 3}.get(k, 0) for k in kinds])


# ---------------------------------------------------------------------------
# Statistics
# ---------------------------------------------------------------------------


def _variance_factor(chi2: float, dof: int) -> float:
    """`f = max(1, chi2 / nu)`: the scatter seen over the stated, never below the statement."""
    return max(1.0, float(chi2) / max(int(dof), 1))


def largest_residual(problem: ModalProblem, b, factor: float = 1.0, alpha: float = 0.01) -> tuple[float, float, int]:
    """`(max |z|, bound, row)`: the largest standardized residual `|b_i| / sqrt(factor)` and its
    two-sided Bonferroni bound `z_{1 - alpha / (2 n)}` over the `n` used rows."""
    b = np.asarray(b, dtype=np.float64)
    z = np.abs(np.where(np.isfinite(b), b, 0.0)) / np.sqrt(factor)
    n = max(problem.n_rows, 1)
    bound = float(scipy.stats.norm.isf(alpha / (2.0 * n)))
    i = int(np.argmax(z)) if z.size else 0
    return (float(z[i]) if z.size else 0.0), bound, i


def _row_groups(problem: ModalProblem, b):
    """Masks of the used shape rows and eigenvalue rows of `b` (shape rows first, as `whitened_distance`)."""
    n_z = problem.n_slots * problem.n_sensors
    use = np.zeros(problem.n_slots, dtype=bool)
    use[problem.test] = True
    shape = np.zeros(b.size, dtype=bool)
    shape[:n_z] = np.repeat(use, problem.n_sensors)
    eig = np.zeros(b.size, dtype=bool)
    eig[n_z:] = use
    return shape, eig


def variance_factors(problem: ModalProblem, b, S_sel=None, alpha: float = 0.01) -> dict:
    """The scatter of the eigenvalue rows and of the shape rows over the stated variance (module notes).

    **Arguments:** `b` the whitened distance at the fit; `S_sel` its Jacobian
    columns of the fitted parameters (their leverage is taken off each
    group's degrees of freedom; `None`: no parameters).

    **Returns:** `{"eigenvalue": {...}, "shape": {...}}`, each with `factor`
    (chi-square over `dof`), `chi2`, `dof`, `low`, `high` (the two-sided
    `1 - alpha` range of the factor) and `verdict`: `"consistent"`,
    `"uncertainty stated too large"` or `"uncertainty stated too small"`.
    """
    b = np.asarray(b, dtype=np.float64)
    shape, eig = _row_groups(problem, b)
    lev = np.zeros(b.size)
    if S_sel is not None and np.size(S_sel):
        J = np.where(np.isfinite(S_sel), S_sel, 0.0)
        lev = np.einsum("ij,ji->i", J, np.linalg.pinv(J))
    out = {}
    for name, mask, msf in (("eigenvalue", eig, 0), ("shape", shape, problem.n_pairs)):
        dof = max(float(mask.sum()) - float(lev[mask].sum()) - msf, 1.0)
        chi2 = float(np.sum(np.where(np.isfinite(b[mask]), b[mask], 0.0) ** 2))
        lo = float(scipy.stats.chi2.ppf(alpha / 2.0, dof)) / dof
        hi = float(scipy.stats.chi2.ppf(1.0 - alpha / 2.0, dof)) / dof
        f = chi2 / dof
        verdict = "consistent" if lo <= f <= hi else ("uncertainty stated too large" if f < lo else
                                                      "uncertainty stated too small")
        out[name] = {"factor": f, "chi2": chi2, "dof": dof, "low": lo, "high": hi, "verdict": verdict}
    return out


def variance_warnings(v: dict, alpha: float) -> list[str]:
    """One warning per row group whose variance factor lies outside its range (`variance_factors`)."""
    out = []
    for name, g in v.items():
        if g["verdict"] == "consistent":
            continue
        side = "below" if g["factor"] < g["low"] else "above"
        what = {"eigenvalue": "frequency_pct", "shape": "shape_pct"}[name]
        hint = (
            "the data scatter less than stated: the statement looks conservative (the tests stay at the stated scale)"
            if side == "below" else
            "the data scatter more than stated (or a modelling error the candidates do not explain remains): the "
            "statement looks too small; the selection's tests used the estimated variance factor of each fit"
        )
        out.append(
            f"{name} rows: scatter {g['factor']:.2f} x the stated variance ({g['chi2']:.1f} on {g['dof']:.1f} dof), "
            f"{side} the {100 * (1 - alpha):g} % range [{g['low']:.2f}, {g['high']:.2f}]: {hint} (uncertainty.{what})"
        )
    return out


# ---------------------------------------------------------------------------
# The steps
# ---------------------------------------------------------------------------


def _linear_scores(setup: _Setup, state: _State):
    """Step 1: `(order, score, dp_lin, b, warnings)` at the current model (module notes)."""
    problem = setup.problem
    b, S = problem.distance_and_sensitivity(state.p, state.pairs)
    warns = []
    bad_rows = ~(np.all(np.isfinite(S), axis=1) & np.isfinite(b))
    if np.any(bad_rows):
        bad_cols = int(np.sum(~np.all(np.isfinite(S), axis=0)))
        warns.append(
            f"{int(bad_rows.sum())} rows have no derivative for {bad_cols} candidates (a paired mode in a cluster of "
            "repeated eigenvalues: its shape derivative does not exist); those rows were left out of the linear "
            "scores, the candidates were refitted all the same"
        )
        S = np.where(bad_rows[:, None], 0.0, S)
        b = np.where(bad_rows, 0.0, b)
    norms = np.linalg.norm(S, axis=0)
    Sp = S
    if state.selected:
        Q, _ = np.linalg.qr(S[:, state.selected])
        Sp = S - Q @ (Q.T @ S)
    pn = np.linalg.norm(Sp, axis=0)
    ok = (pn > 1e-8 * np.maximum(norms, np.finfo(float).tiny)) & (norms > 0)
    ok[state.selected] = False
    g = Sp.T @ b
    score = np.where(ok, g**2 / np.where(ok, pn, 1.0) ** 2, -np.inf)
    dp_lin = np.where(ok, g / np.where(ok, pn, 1.0) ** 2, 0.0)
    order = [int(j) for j in np.argsort(-score) if ok[j]]
    return order, score, dp_lin, b, warns


def _screen_in_stages(setup: _Setup, jobs: dict) -> dict:
    """Screening fits of `jobs` (`key -> (indices, start, p_base, pairs)`) in the two stages of `SCREEN_FIRST`.

    Every job takes `SCREEN_FIRST` steps; those that did not terminate and
    are within the margin of the lowest chi-square continue the same
    iteration for the rest of `SCREEN_STEPS`. **Returns:** `key -> Screening`.
    """
    fits = {key: setup.screen(idx, start, p_base, pr, max_steps=SCREEN_FIRST)
            for key, (idx, start, p_base, pr) in jobs.items()}
    lead = min((f.chi2 for f in fits.values() if np.isfinite(f.chi2)), default=np.inf)
    if not np.isfinite(lead):
        return fits
    margin = max(SCREEN_MARGIN * lead, 2.0 * float(scipy.stats.chi2.ppf(1.0 - setup.alpha, 1)))
    for key, f in fits.items():
        if not f.converged and f.chi2 - lead <= margin:
            idx, _, p_base, pr = jobs[key]
            fits[key] = setup.screen(idx, None, p_base, pr, max_steps=SCREEN_STEPS - SCREEN_FIRST, resume=f)
    return fits


def _scan_start(setup: _Setup, state: _State, j: int):
    """`(chi2, value, p_base, pairs)`: where candidate `j` (a relative change) starts at a symmetric point.

    The best of its current value and `CLUSTER_SCAN` by the chi-square with
    the modes re-paired there; the fit then starts there, its references the
    modes at that point. At repeated eigenvalues the modes split, the pairing
    of the symmetric model is not that of the split one and the linear
    estimate holds on one side only: on the eightfold cross with a weakened
    arm, a fit of that arm from the symmetric point kept the nominal pairing
    and stopped at +1 % with chi-square 4540, against 131 at -29 %.
    """
    problem = setup.problem
    best = (state.chi2, state.p[j], state.p, state.pairs)
    for delta in CLUSTER_SCAN:
        p = state.p.copy()
        p[j] += delta
        pairs, _ = problem.pair(p)
        chi = problem.chi2(p, pairs)
        if np.isfinite(chi) and chi < best[0]:
            best = (chi, p[j], p, pairs)
    return best


def _scan_starts(setup: _Setup, state: _State, order) -> dict:
    """`j -> _scan_start(j)` for the relative-change candidates of `order` at a symmetric point (paired
    modes of repeated eigenvalues), else `{}`."""
    problem = setup.problem
    if not problem.paired_in_cluster(state.p, state.pairs):
        return {}
    return {j: _scan_start(setup, state, j) for j in order if problem.kinds[j] not in EXTENSIONS}


def _refit_shortlist(setup: _Setup, state: _State, order, score, dp_lin, scans=None):
    """Step 2: refit the shortlist; `(tried, best)` with `best = (j, chi2, start, p_base, pairs)` or `None`.

    `scans`: `_scan_starts` at a symmetric point. The relative changes are
    then ranked by their scan's chi-square, not by the linear scores (which
    hold on one side of the split only: on the symmetric tower of
    `tests/test_symmetric3d.py` with FRF data, they left the damaged brace
    out of the shortlist and a floor mass was named), and start where their
    scan puts them, off the symmetric point, where the modes are split.
    """
    scans = scans or {}
    if scans:
        order = sorted(scans, key=lambda j: scans[j][0]) + [j for j in order if j not in scans]
    problem = setup.problem
    fam = _families(problem.kinds)
    short = order[: setup.shortlist]
    for f in np.unique(fam):
        short += [j for j in order if fam[j] == f and j not in short][: setup.per_family]
    jobs = {}
    for j in short:
        trial = state.selected + [j]
        start = state.p[trial].copy()
        p_base, pairs = state.p, state.pairs
        # A relative change starts where it is and lets the damped steps find
        # their length (the linear estimate overshoots when the error is
        # large); an extension starts at its linear estimate (it cannot start
        # at zero on a log scale; a joint's in its compliance).
        if problem.kinds[j] in ("mass", "spring"):
            start[-1] = state.p[j] + dp_lin[j]
        elif problem.kinds[j] == "joint":
            start[-1] = compliance_start(state.p[j], dp_lin[j])
        elif j in scans:
            _, start[-1], p_base, pairs = scans[j]
        jobs[j] = (trial, start, p_base, pairs)
    fits = _screen_in_stages(setup, jobs)
    tried, best = [], None
    for j, f in fits.items():
        tried.append(Trial(setup.names[j], float(score[j]), float(dp_lin[j]), float(f.chi2)))
        if np.isfinite(f.chi2) and (best is None or f.chi2 < best[1]):
            best = (j, f.chi2, f.p[state.selected + [j]], *jobs[j][2:])
    return tuple(tried), best


def _test_step(setup: _Setup, state: _State, res: CorrectionResult, j: int, n_c: int, b_now, tried) -> Step:
    """Step 3: the significance tests of the pick `j` fitted as `res` (module notes)."""
    problem, alpha = setup.problem, setup.alpha
    drop = state.chi2 - res.chi2
    f = _variance_factor(res.chi2, res.dof)
    stat = drop / f
    lr = float(scipy.stats.chi2.ppf(1.0 - alpha / max(n_c, 1), 1))
    dof_now = problem.dof(len(state.selected), problem.n_prior(state.selected))
    z, bound, _ = largest_residual(problem, b_now, _variance_factor(state.chi2, dof_now), alpha)
    common = dict(name=setup.names[j], chi2=res.chi2, change=drop, statistic=stat, factor=f, n_candidates=n_c,
                  max_z=z, z_bound=bound, tried=tried)
    if stat > lr:
        return Step("add", route="likelihood ratio", threshold=lr, **common)
    plain = float(scipy.stats.chi2.ppf(1.0 - alpha, 1))
    if z > bound and stat > plain:
        b_new = problem.distance(res.p, res.pairs_index)
        z_new, _, _ = largest_residual(problem, b_new, f, alpha)
        if z_new <= bound:
            return Step("add", route="largest residual", threshold=plain, **common)
    return Step("reject", threshold=lr, **common)


def _backward(setup: _Setup, state: _State, max_removals: int) -> list[Step]:
    """Step 4: backward elimination (Efroymson 1960) of earlier picks that the latest makes superfluous."""
    keep = float(scipy.stats.chi2.ppf(1.0 - setup.alpha, 1))
    steps: list[Step] = []
    while len(state.selected) > 1 and len(steps) < max_removals:
        jobs = {}
        for i in state.selected[:-1]:
            rest = [s for s in state.selected if s != i]
            p_rest = state.p.copy()
            p_rest[i] = 0.0
            jobs[i] = (rest, state.p[rest], p_rest, state.pairs)
        costs = [(f.chi2 - state.chi2, i) for i, f in _screen_in_stages(setup, jobs).items()]
        cost, i = min(costs)
        if cost >= keep:
            break
        state.selected.remove(i)
        p_rest = state.p.copy()
        p_rest[i] = 0.0
        res = setup.fit(state.selected, state.p[state.selected], p_rest, state.pairs, max_outer=3, **STEP_FIT)
        state.take(res)
        steps.append(Step("remove", setup.names[i], res.chi2, float(cost), statistic=float(cost), threshold=keep))
    return steps


def _join(setup: _Setup, state: _State, steps: list) -> _Setup:
    """The test modes the current model pairs join the rows (module notes): `setup` with the problem that
    has them, the selection refitted there (`state`) and its picks exchanged where the new rows say so
    (`_exchange`), a `"join"` step in `steps` per round (an exchange may let more modes pair); `setup`
    when none join."""
    for _ in range(MAX_JOINS):
        new = setup.problem.joinable(state.p, state.pairs)
        if not new:
            break
        setup = dataclasses.replace(setup, problem=setup.problem.joined(new))
        before = state.chi2
        pairs = setup.problem.pair(state.p)[0]
        if state.selected:
            state.take(setup.fit(state.selected, state.p[state.selected], state.p, pairs, max_outer=3, **STEP_FIT))
        else:
            state.pairs, state.chi2 = pairs, setup.problem.chi2(state.p, pairs)
        modes = tuple(int(k) + 1 for k in sorted(new))
        words = f"test mode{'s' if len(modes) > 1 else ''} {', '.join(map(str, modes))}"
        steps.append(Step("join", words, state.chi2, state.chi2 - before, modes=modes))
        _exchange(setup, state, steps)
    return setup


def _start_in_place(setup: _Setup, state: _State, i: int, j: int, linear_step: float, value=None):
    """`(trial, start, p_base)`: the selection with pick `i` replaced by candidate `j`, from the current
    model with `i` at nominal; `j` starts at `value` (the model's `p`) when given, an extension else at the
    linear step it had when it was tried."""
    trial = [s if s != i else j for s in state.selected]
    p_base = state.p.copy()
    p_base[i] = 0.0
    start = p_base[trial].copy()
    if value is not None:
        start[trial.index(j)] = value
    elif setup.problem.kinds[j] in ("mass", "spring"):
        start[trial.index(j)] = max(linear_step, 0.0)
    elif setup.problem.kinds[j] == "joint":
        start[trial.index(j)] = compliance_start(0.0, linear_step)
    return trial, start, p_base


def _exchange(setup: _Setup, state: _State, steps: list) -> None:
    """After a join: each located pick (a mass, a spring, a joint) made on fewer rows gives way to the
    candidate refitted in its place that lowers the chi-square significantly (module notes), an
    `"exchange"` step each."""
    names, kinds = setup.names, setup.problem.kinds
    limit = float(scipy.stats.chi2.ppf(1.0 - setup.alpha, 1))
    added = {s.name: s for s in steps if s.action.startswith("add") or s.action == "exchange"}
    for i in list(state.selected):
        step = added.get(names[i])
        # located physics only (a mass, a spring, a joint), whose neighbour's stands in for it through few
        # modes: the rivals are those refitted with it at its step and every candidate of its kind (its
        # linear score on the rows of its step may have left the right one out: the tip mass of a mast's
        # arm ranked below the mass next to it), started where the pick is (the mass moved to its node). A
        # subdomain pick stays: the selection goes on after the join, and backward elimination drops what
        # the new rows make superfluous (exchanging the GARTEUR demo's eight picks cost 8-36 s)
        if kinds[i] not in EXTENSIONS:
            continue
        rivals = [t for t in (step.tried if step is not None else ()) if names.index(t.name) not in state.selected]
        seen = {t.name for t in rivals}
        rivals += [Trial(n, float("nan"), float(state.p[i]), float("nan")) for j, n in enumerate(names)
                   if kinds[j] == kinds[i] and j not in state.selected and n not in seen]
        if not rivals:
            continue
        jobs = {}
        for t in rivals:
            j = names.index(t.name)
            value = state.p[i] if kinds[j] == kinds[i] else None
            trial, start, p_base = _start_in_place(setup, state, i, j, t.linear_step, value)
            # tracked from the modes at its start, paired there: with the pick removed and the rival in,
            # the current pairs (window indices at the current model) need not hold
            p_base[trial] = start
            jobs[j] = (trial, start, p_base, setup.problem.pair(p_base)[0])
        fits = _screen_in_stages(setup, jobs)
        # the rivals' linear figures are those of their step (an alternative's start, `_alternatives`)
        tried = tuple(dataclasses.replace(t, chi2=float(fits[names.index(t.name)].chi2)) for t in rivals)
        j, f = min(fits.items(), key=lambda kv: kv[1].chi2 if np.isfinite(kv[1].chi2) else np.inf)
        if not (np.isfinite(f.chi2) and f.chi2 < state.chi2 - limit):
            continue
        trial, _, p_base, pairs = jobs[j]
        res = setup.fit(trial, f.p[trial], p_base, pairs, max_outer=3, **STEP_FIT)
        if not res.chi2 < state.chi2 - limit:
            continue
        before = state.chi2
        state.selected[state.selected.index(i)] = j
        state.take(res)
        steps.append(Step("exchange", names[j], res.chi2, before - res.chi2, statistic=before - res.chi2,
                          threshold=limit, tried=tried, replaces=names[i]))


def _alternatives(setup: _Setup, state: _State, steps) -> tuple[tuple[Alternative, ...], ...]:
    """For each pick of the final selection, the candidates the data cannot tell from it (module notes)."""
    names = setup.names
    limit = float(scipy.stats.chi2.ppf(1.0 - setup.alpha, 1))
    chosen = {s.name: s for s in steps if s.action.startswith("add") or s.action == "exchange"}
    out = []
    for i in state.selected:
        step = chosen.get(names[i])
        near = [] if step is None else [t for t in step.tried if t.name != names[i] and t.chi2 <= step.chi2 + limit]
        found = []
        for t in near:
            j = names.index(t.name)
            if j in state.selected:
                continue
            trial, start, p_base = _start_in_place(setup, state, i, j, t.linear_step)
            screened = setup.screen(trial, start, p_base, state.pairs)
            chi_j, p_j = screened.chi2, screened.p
            if np.isfinite(chi_j) and chi_j - state.chi2 <= limit:
                value = p_j[j] if setup.problem.kinds[j] != "joint" else setup.problem.refs[j] * (1.0 + p_j[j])
                found.append(Alternative(t.name, float(chi_j - state.chi2), float(value)))
        out.append(tuple(sorted(found, key=lambda a: a.chi2_increase)))
    return tuple(out)


def _stop_words(setup: _Setup, state: _State, step: Step) -> str:
    """The stop reason when the best candidate fails the tests: what the remaining distance looks like."""
    problem, alpha = setup.problem, setup.alpha
    nu = problem.dof(len(state.selected), problem.n_prior(state.selected))
    gof = float(scipy.stats.chi2.ppf(1.0 - alpha, nu))
    head = (
        f"best improvement Delta chi2 = {step.change:.2f} by {step.name} is not significant "
        f"({step.statistic:.2f} <= {step.threshold:.2f}, the chi2(1) quantile at {alpha:g} / {step.n_candidates} "
        f"candidates, variance factor {step.factor:.2f})"
    )
    if state.chi2 <= gof and step.max_z <= step.z_bound:
        return (f"{head}; chi-square {state.chi2:.1f} <= {gof:.1f} (the {100 * (1 - alpha):g} % quantile of "
                f"chi2({nu})) and largest |z| {step.max_z:.2f} <= {step.z_bound:.2f}: the remaining distance is "
                "within the stated measurement uncertainty")
    return (f"{head}; the remaining distance (chi-square {state.chi2:.1f} against {gof:.1f} for chi2({nu}), largest "
            f"|z| {step.max_z:.2f} against {step.z_bound:.2f}) is not explained by one more candidate: a modelling "
            "error outside the candidates, or an uncertainty stated too small")


def _one_step(setup: _Setup, state: _State):
    """Steps 1-3 at the current model: `(step, res)`, or `(reason, None)` when no candidate can be tried."""
    order, score, dp_lin, b, warns = _linear_scores(setup, state)
    if not order:
        return "no candidate left that changes the distance", None, warns
    tried, best = _refit_shortlist(setup, state, order, score, dp_lin, _scan_starts(setup, state, order))
    if best is None:
        return "no candidate fit gave a finite chi-square", None, warns
    j, _, start, p_base, pairs = best
    res = setup.fit(state.selected + [j], start, p_base, pairs, max_outer=3, **STEP_FIT)
    step = _test_step(setup, state, res, j, len(order), b, tried)
    return dataclasses.replace(step, warnings=tuple(warns)), res, warns


def stepwise_selection(
    problem: ModalProblem,
    *,
    significance: float = 0.01,
    max_params: int | None = None,
    stop: bool = True,
    shortlist: int = 5,
    per_family: int = 2,
    bounds: bool = True,
) -> StepwiseResult:
    r"""Forward selection with nonlinear refits and significance tests (the default method; module notes).

    **Arguments:** `problem` (model, data, whitened rows); `significance` the
    level `alpha` of the tests; `max_params` the most selections (default
    `min(20, candidates)`); `stop=False` ranks on past the rule (the rule's
    selection and parameters are kept in the result); `shortlist`,
    `per_family`: candidates refitted per step; `bounds`: reparameterize.

    **Returns:** a `StepwiseResult`.
    """
    names = problem.names
    setup = _Setup(problem, float(significance), int(shortlist), int(per_family), bool(bounds))
    max_params = min(len(names), 20) if max_params is None else min(int(max_params), len(names))
    p0 = np.zeros(len(names))
    state = _State(p0, problem.nominal_pairs, problem.chi2(p0, problem.nominal_pairs), [])
    path, steps, warns = [state.chi2], [], []
    stop_reason, stop_index, rule = f"reached max_params = {max_params}", None, None
    for _ in range(3 * max_params):
        if len(state.selected) >= max_params:
            break
        step, res, step_warns = _one_step(setup, state)
        warns += [w for w in step_warns if w not in warns]
        if res is None:
            stop_reason = step
            break
        if step.action == "reject":
            if stop:
                steps.append(step)
                grown = _join(setup, state, steps)
                if grown is not setup:
                    # the rows grew: the selection goes on from the fit on them, with the same tests
                    setup = grown
                    continue
            if stop_index is None:
                stop_index, stop_reason = len(state.selected), _stop_words(setup, state, step)
                rule = (tuple(names[i] for i in state.selected), state.p.copy())
            if stop:
                break
            step = dataclasses.replace(step, action="add past rule")
        steps.append(step)
        state.selected.append(names.index(step.name))
        state.take(res)
        if stop_index is None:
            # past its own rule the search only ranks: every pick there is insignificant, so backward
            # elimination had nothing to test and made the ranking cycle (GARTEUR seed 4: D10_3.EI and
            # D01_3.EI added and removed in turn for 20 steps)
            steps += _backward(setup, state, max_params - sum(s.action == "remove" for s in steps))
        path.append(state.chi2)
    return _finish(setup, state, path, steps, warns, stop_reason, stop_index, rule)


def _finish(setup, state, path, steps, warns, stop_reason, stop_index, rule) -> StepwiseResult:
    """The final fit of the selection, its variance factors and the alternatives of every pick."""
    problem, names = setup.problem, setup.names
    if state.selected:
        state.take(setup.fit(state.selected, state.p[state.selected], state.p, state.pairs))
    b, S = problem.distance_and_sensitivity(state.p, state.pairs)
    variance = variance_factors(problem, b, S[:, state.selected] if state.selected else None, setup.alpha)
    warns = list(warns) + variance_warnings(variance, setup.alpha)
    return StepwiseResult(
        selected=tuple(names[i] for i in state.selected),
        fit=state.fit if state.selected else None,
        path=np.asarray(path),
        stop_reason=stop_reason,
        steps=tuple(steps),
        stop_index=len(state.selected) if stop_index is None else stop_index,
        rule_selected=None if rule is None else rule[0],
        rule_p=None if rule is None else rule[1],
        alternatives=_alternatives(setup, state, steps),
        variance=variance,
        warnings=tuple(warns),
    )


def extend_selection(problem: ModalProblem, base, p_start, *, significance: float = 0.01, max_added: int = 3,
                     shortlist: int = 5, per_family: int = 2, bounds: bool = True):
    """Forward steps from the selection `base` (names, fitted at `p_start`) over the problem's other
    candidates, with the stepwise tests (`_extension`: the families a run lacked, added to what it found).

    Each addition is followed by the backward elimination of the earlier picks it makes superfluous; at
    the stop, the test modes the model then pairs join its rows and the steps go on (`_join`).

    **Returns:** `(names, fit)`: the selection and its final fit.
    """
    names = problem.names
    setup = _Setup(problem, float(significance), int(shortlist), int(per_family), bool(bounds))
    p0 = np.asarray(p_start, dtype=np.float64).copy()
    pairs = problem.pair(p0)[0]
    state = _State(p0, pairs, problem.chi2(p0, pairs), [names.index(n) for n in base])
    if state.selected:
        state.take(setup.fit(state.selected, p0[state.selected], p0, pairs, max_outer=3, **STEP_FIT))
    added = 0
    while added < int(max_added):  # a join adds test modes, so it ends: each mode joins once
        step, res, _ = _one_step(setup, state)
        if res is None or step.action == "reject":
            grown = _join(setup, state, []) if res is not None else setup
            if grown is setup:
                break
            setup = grown  # modes joined at the stop: on from the fit on the rows with them
            continue
        added += 1
        state.selected.append(names.index(step.name))
        state.take(res)
        # what the addition makes superfluous goes (two point masses standing in for a joint)
        _backward(setup, state, len(state.selected))
    if state.selected:
        state.take(setup.fit(state.selected, state.p[state.selected], state.p, state.pairs))
    return tuple(names[i] for i in state.selected), state.fit
