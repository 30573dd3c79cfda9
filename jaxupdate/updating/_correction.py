r"""Correction: the nonlinear least-squares fit of chosen parameters to measured modes.

The residual is the whitened distance of `_distance` (eigenvalue rows
`(lambda^(s) - lambda^(m)) / lambda^(s) / sigma_lambda`, shape rows the
MSF-scaled test shape minus the model shape, relative to the model shape's
largest sensor component, over `sigma_z`), so that its squared norm is a
chi-square statistic under the stated measurement uncertainty. It is minimized
by `optimistix.least_squares` with Levenberg-Marquardt; the Jacobian is exact:
`jax.jacfwd` through `mode_subset`, whose derivative rule is Nelson's method
(Nelson 1976).

**Bounds by reparameterization** (`bounds=True`): the fitted variable
`theta` maps to the parameter `p` by

- `p = exp(theta) - 1` for a relative change of a subdomain (`EA`, `EI`,
  `rhoA`, `A`): `p > -1`, a stiffness or a mass never reaches zero;
- `p = ref * exp(theta)` for `mass.<node>` and `spring.<node>.<dof>`: positive,
  and on a log scale, which is where a spring is best fitted (its effect
  saturates as the support becomes rigid); `ref` is the natural unit of
  `_distance.parameter_references`;
- `p = exp(theta) - 1` for `joint.<element>.<end>.<dof>`, whose stiffness is
  `k = ref (1 + p) = ref exp(theta)`: the same log scale on the stiffness,
  from the nominal rigid `ref` down to a pinned joint (`_joints`); its value
  is reported as `k` (N m/rad), with or without bounds (`bounds=False`
  fits `p = theta` and reports the same `k = ref (1 + p)` and its standard
  deviation);
- `p = theta` for matrix-model parameters.

**User bounds** (contract v1.2; `model/_limits.py`) act in the natural
coordinate `u` of each parameter (`theta` above): `u = lo + softplus(theta)`,
`hi - softplus(-theta)` or `lo + (hi - lo) sigmoid(theta)` (`Box`), inside the
domain's clip range; an estimate within `AT_BOUND_RTOL` of the box (or a
relative change with `1 + p < DOMAIN_FACTOR_FLOOR`) is reported `at_bound`.

**Priors** (contract v1.2): a parameter with a prior standard deviation `s`
adds the whitened row `g / s` to the residual, `g` its relative change (or
its mass in kg; its value for a matrix parameter) and `log(k / ref)` for a
spring or a joint (`ref`: nominal rigid for a joint, the DOF's own stiffness
for a spring). The fit is then the maximum a posteriori estimate under a
Gaussian prior centred on the nominal model for a relative change, a mass
and a matrix parameter, and on `k = ref` for a spring or a joint (a joint's
rigid nominal; for a spring, which the nominal model lacks, a spring as stiff
as the structure at that DOF: `log k` is not defined at `k = 0`); `chi2` is the objective (data
rows plus `chi2_prior`), its `dof` counts the prior rows, and the covariance
is the inverse of the augmented normal matrix `J^T J + diag(g'^2 / s^2)`
(the Laplace approximation of the posterior). A combination the data cannot
see is then resolved by its prior and named so (`unidentifiable`).

**Re-pairing:** the test modes are paired with the model's at the start; after
each Levenberg-Marquardt solve they are re-paired by MAC at the solution and
the solve is repeated if the pairing changed (up to `max_outer` times), so a
mode swap during the correction is followed.

**Modes that join** (`correct`, `fit_joining`): a test mode the nominal model
cannot pair is not in the rows of the first fit; when the fitted model pairs
it (`ModalProblem.joinable`: MAC threshold and frequency window, with a model
mode no used test mode holds), it joins and the selection is fitted again
from there, until no more join (at most `MAX_JOINS` rounds). Each fit keeps
its rows fixed; `joined` names the modes that joined.

**Uncertainty:** with whitened residuals `r(theta)` and `J = dr/dtheta` at
the solution, `cov(theta) = (J^T J)^{-1}` and `cov(p) = D cov(theta) D`,
`D = dp/dtheta` (Friswell & Mottershead 1995, ch. 7; the Gauss-Newton
approximation of the inverse Hessian of `chi^2 / 2`), computed from the SVD
of `J` (never `J^T J`), with its rank, its condition number and the
combinations the data cannot see (`_uncertainty`).

References: the reference paper's "Parametric updating" section; Levenberg
(1944), Marquardt (1963); Friswell & Mottershead, *Finite Element Model
Updating in Structural Dynamics* (1995).
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from ..model._affine import AffineModel
from ..base._arguments import count, fraction
from ..base._constants import MAC_THRESHOLD
from ..base._progress import report_fit
from ..modal._pairing import FREQ_WINDOW
from ..correlation._distance import JOINT, PLAIN, POSITIVE, RELATIVE, ModalProblem, pair_info, whitened_distance
from ..model._joints import compliance_start
from ..model._loaded import LoadedModel
from ..base._output import finite_or_note
from ._uncertainty import parameter_uncertainty
from ..data._measured import MeasuredModes


#: `theta` is clipped to these ranges (a relative change in [-0.993, 147], a
#: point mass or a spring in [1e-11, 1.6e5] natural units) so that no trial
#: step of the solver reaches a zero mass or an overflow.
THETA_RANGE = {RELATIVE: (-5.0, 5.0), POSITIVE: (-25.0, 12.0), JOINT: (-40.0, 1.0)}


#: Box modes of a fitted variable under user bounds (`Box`): none, a lower bound, an upper bound, both.
FREE, LOWER, UPPER, BOTH = 0, 1, 2, 3
#: A start (or an estimate) is kept this far inside a box, as a fraction of its width (or, one-sided, in its units).
BOX_FLOOR = 1e-3
#: An estimate within this fraction of a box's width (one-sided: `AT_BOUND_RTOL * max(1, |bound|)`) of a user
#: bound, or within `AT_BOUND_THETA` of the domain's clip range (`THETA_RANGE`), is reported at that bound.
AT_BOUND_RTOL = 0.01
AT_BOUND_THETA = 0.05
#: A relative change whose factor `1 + p` is below this is at the physical domain's lower edge (the part all
#: but removed: a fit that wants to go further wants a negative stiffness or mass).
DOMAIN_FACTOR_FLOOR = 0.05
#: Most rounds of test modes joining a fit once the fitted model pairs them (`fit_joining`): each round refits.
MAX_JOINS = 3


def _natural(v, codes, refs, xp=np):
    """The natural coordinate `u` of contract values `v` (the clip range's variable): `p` for `PLAIN`,
    `log(1 + p)` for `RELATIVE`, `log(v / ref)` for `POSITIVE` and `JOINT` (whose value is `k`)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = xp.log1p(xp.maximum(v, -1.0))
        pos = xp.log(xp.maximum(v, 0.0) / refs)
    return xp.where(codes == PLAIN, v, xp.where(codes == RELATIVE, rel, pos))


class Box:
    """User bounds of the fitted parameters in their natural coordinate `u` (`_natural`), per slot.

    `u = theta` (`FREE`), `lo + softplus(theta)` (`LOWER`), `hi - softplus(-theta)`
    (`UPPER`) or `lo + (hi - lo) sigmoid(theta)` (`BOTH`), then `p(u)` as without
    bounds (module notes). A relative change or a log-scale parameter has both
    ends once the domain's clip range (`THETA_RANGE`) closes the open one; a
    matrix parameter fitted plain may stay open on one side (softplus: slope 1
    far from the bound, like the plain fit). `lo`, `hi` hold 0 where a mode does
    not use them (finite arrays: no `inf * 0` in an unused branch or its derivative).
    """

    def __init__(self, lower, upper, codes, refs):
        codes = np.asarray(codes)
        lo = _natural(np.asarray(lower, dtype=np.float64), codes, refs)
        hi = _natural(np.asarray(upper, dtype=np.float64), codes, refs)
        user = np.isfinite(lo) | np.isfinite(hi)
        clip_lo = np.array([THETA_RANGE.get(int(c), (-np.inf, np.inf))[0] for c in codes])
        clip_hi = np.array([THETA_RANGE.get(int(c), (-np.inf, np.inf))[1] for c in codes])
        lo = np.where(user, np.maximum(lo, clip_lo), -np.inf)
        hi = np.where(user, np.minimum(hi, clip_hi), np.inf)
        lo_ok, hi_ok = np.isfinite(lo), np.isfinite(hi)
        self.mode = np.where(lo_ok & hi_ok, BOTH, np.where(lo_ok, LOWER, np.where(hi_ok, UPPER, FREE))).astype(np.int64)
        self.lo = np.where(lo_ok, lo, 0.0)
        self.hi = np.where(hi_ok, hi, 0.0)
        self.user_lower = np.isfinite(np.asarray(lower, dtype=np.float64))
        self.user_upper = np.isfinite(np.asarray(upper, dtype=np.float64))

    def padded(self, pad: int) -> tuple:
        return tuple(jnp.asarray(np.concatenate([a, np.zeros(pad, dtype=a.dtype)])) for a in (self.mode, self.lo, self.hi))


def _softplus(x, xp):
    return xp.logaddexp(x, 0.0)


def _sigmoid(x, xp):
    return 0.5 * (1.0 + xp.tanh(0.5 * x))


def boxed(theta, mode, lo, hi, xp=jnp):
    """`u(theta)` of `Box` (elementwise)."""
    # both ends: from the nearer end (exact at saturation: the far one is never passed by round-off)
    both = xp.where(theta < 0.0, lo + (hi - lo) * _sigmoid(theta, xp), hi - (hi - lo) * _sigmoid(-theta, xp))
    return xp.where(mode == FREE, theta, xp.where(mode == LOWER, lo + _softplus(theta, xp), xp.where(
        mode == UPPER, hi - _softplus(-theta, xp), both)))


def unboxed(u, mode, lo, hi) -> np.ndarray:
    """Inverse of `boxed` on the host, with `u` moved `BOX_FLOOR` inside the box."""
    u = np.asarray(u, dtype=np.float64)
    width = np.where(mode == BOTH, hi - lo, 1.0)
    frac = np.clip((u - lo) / np.where(width > 0, width, 1.0), BOX_FLOOR, 1.0 - BOX_FLOOR)
    below = np.maximum(u - lo, BOX_FLOOR)
    above = np.maximum(hi - u, BOX_FLOOR)
    inv_softplus = lambda y: y + np.log(-np.expm1(-y))  # noqa: E731
    return np.where(mode == FREE, u, np.where(mode == LOWER, inv_softplus(below), np.where(
        mode == UPPER, -inv_softplus(above), np.log(frac) - np.log1p(-frac))))


def du_dtheta(theta, mode, lo, hi) -> np.ndarray:
    """`du/dtheta` of `boxed` on the host."""
    theta = np.asarray(theta, dtype=np.float64)
    s = _sigmoid(theta, np)
    return np.where(mode == FREE, 1.0, np.where(mode == LOWER, s, np.where(mode == UPPER, 1.0 - s,
                                                                             (hi - lo) * s * (1.0 - s))))


def to_parameters(theta, codes, refs, xp=jnp, box=None):
    """`p(theta)` of the module notes, elementwise (`xp=np` on the host: no dispatch, no compilation per size);
    `box`: `(mode, lo, hi)` of `Box` (user bounds), else none."""
    if box is not None:
        theta = boxed(theta, *box, xp=xp)
    rel = xp.expm1(xp.clip(theta, *THETA_RANGE[RELATIVE]))
    pos = refs * xp.exp(xp.clip(theta, *THETA_RANGE[POSITIVE]))
    jnt = xp.expm1(xp.clip(theta, *THETA_RANGE[JOINT]))
    return xp.where(codes == PLAIN, theta, xp.where(codes == RELATIVE, rel, xp.where(codes == JOINT, jnt, pos)))


def to_theta(p, codes, refs, floor: float = 1e-3, box=None) -> np.ndarray:
    """Inverse of `to_parameters`, with values outside the bounds moved inside (`floor` relative)."""
    p = np.asarray(p, dtype=np.float64)
    codes = np.asarray(codes)
    refs = np.asarray(refs, dtype=np.float64)
    rel = np.log1p(np.maximum(p, -1.0 + floor))
    pos = np.log(np.maximum(p, floor * refs) / refs)
    jnt = np.log(np.maximum(1.0 + p, np.exp(THETA_RANGE[JOINT][0])))
    u = np.where(codes == PLAIN, p, np.where(codes == RELATIVE, rel, np.where(codes == JOINT, jnt, pos)))
    return u if box is None else unboxed(u, *box)


#: A pass that ends above the best chi-square seen by more than this (relative)
#: is undone (round-off at an optimum is not "worse").
WORSE_RTOL = 1e-8

#: The fitted vector is padded to a multiple of this many slots (unused slots
#: scatter nowhere and have zero Jacobian columns), so that one compilation of
#: the Levenberg-Marquardt solve serves every set of up to that many
#: parameters. The derivative rule takes the fitted parameters' directions
#: only (`tracked_modes(active=...)`, the forward rule), and the host skips a
#: padded slot's solves (zero right sides), so a padded slot costs little; 16
#: covers the stepwise method's sets on the bundled frame (up to 9) in one size.
SLOTS = 16


#: The default step limit of a Levenberg-Marquardt pass (fits between steps, the
#: final correction). Step limits and tolerances are traced arrays: one
#: compilation of the solve per problem size serves screening fits and full
#: fits alike.
MAX_STEPS = 100
#: The step limit of a screening fit: a candidate is scored by where a few
#: damped steps take the chi-square, not by a converged fit (the chosen one gets that).
SCREEN_STEPS = 16
#: The relative tolerance of a screening fit on `theta` and the chi-square.
SCREEN_RTOL = 1e-6


class _Slots:
    """The fitted parameters of one fit, padded to `SLOTS`: indices, transforms, references, user bounds."""

    def __init__(self, problem: ModalProblem, names: Sequence[str], bounds: bool, p_base):
        index = {n: k for k, n in enumerate(problem.names)}
        missing = [n for n in names if n not in index]
        if missing:
            raise KeyError(f"no parameter {missing[0]!r} in the model")
        self.idx = np.array([index[n] for n in names], dtype=np.int64)
        self.k = k = self.idx.size
        self.codes = problem.transform_codes(bounds)[self.idx]
        self.refs = problem.refs[self.idx]
        self.pad = SLOTS * max(1, -(-k // SLOTS)) - k
        self.p_base = np.asarray(p_base, dtype=np.float64).copy()
        # user bounds apply with the reparameterization only (`bounds=False` fits p = theta, unbounded)
        inf = np.full(k, np.inf)
        lower, upper = (problem.lower[self.idx], problem.upper[self.idx]) if bounds else (-inf, inf)
        self.box = Box(lower, upper, self.codes, self.refs)
        self.host_box = (self.box.mode, self.box.lo, self.box.hi)
        # priors: weight 1 / s of the row g / s, g on a log scale for springs and joints (module notes)
        self.prior_std = problem.prior_std[self.idx]
        self.prior_w = np.where(np.isfinite(self.prior_std), 1.0 / self.prior_std, 0.0)
        kinds = np.array([problem.kinds[i] for i in self.idx], dtype=object)
        self.prior_log = np.isin(kinds, ("spring", "joint")) & (self.codes != PLAIN)
        self.n_prior = int(np.count_nonzero(self.prior_w))
        self.arrays = (
            jnp.asarray(np.concatenate([self.idx, np.full(self.pad, len(problem.names))])),
            jnp.asarray(np.concatenate([self.codes, np.zeros(self.pad, dtype=self.codes.dtype)])),
            jnp.asarray(np.concatenate([self.refs, np.ones(self.pad)])),
            jnp.asarray(self.p_base),
            self.box.padded(self.pad),
            (jnp.asarray(np.concatenate([self.prior_w, np.zeros(self.pad)])),
             jnp.asarray(np.concatenate([self.prior_log, np.zeros(self.pad, dtype=bool)]))),
        )

    def args(self, dist_args):
        return (*self.arrays, dist_args)

    def theta(self, values) -> jax.Array:
        """The padded `theta` of parameter values (contract units), moved inside the bounds."""
        return jnp.asarray(np.concatenate([to_theta(values, self.codes, self.refs, box=self.host_box), np.zeros(self.pad)]))

    def p(self, theta) -> np.ndarray:
        """The full parameter vector at `theta`."""
        p = self.p_base.copy()
        p[self.idx] = to_parameters(np.asarray(theta)[: self.k], self.codes, self.refs, np, box=self.host_box)
        return p

    def dp_dtheta(self, theta) -> np.ndarray:
        """`dp/dtheta` of the model's `p` at the fitted slots' `theta` (`(k,)`)."""
        th = np.asarray(theta, dtype=np.float64)[: self.k]
        u = boxed(th, *self.host_box, xp=np)
        c = self.codes
        dp_du = np.where(c == PLAIN, 1.0, np.where((c == RELATIVE) | (c == JOINT), np.exp(u), self.refs * np.exp(u)))
        return dp_du * du_dtheta(th, *self.host_box)

    def prior_rows(self, theta) -> np.ndarray:
        """The prior rows `g / s` at `theta` (host; zero for parameters without a prior)."""
        th = np.asarray(theta, dtype=np.float64)[: self.k]
        u = boxed(th, *self.host_box, xp=np)
        p = to_parameters(th, self.codes, self.refs, np, box=self.host_box)
        return self.prior_w * np.where(self.prior_log, u, p)

    def prior_jacobian(self, theta) -> np.ndarray:
        """`d(prior rows)/dtheta`, `(k, k)` diagonal, zero rows for parameters without a prior."""
        th = np.asarray(theta, dtype=np.float64)[: self.k]
        dg = np.where(self.prior_log, du_dtheta(th, *self.host_box), self.dp_dtheta(th))
        return np.diag(self.prior_w * dg)

    def at_bound(self, theta) -> list[str | None]:
        """Per fitted parameter: `"lower"`, `"upper"` (at a user bound, or at the domain's clip range) or `None`."""
        th = np.asarray(theta, dtype=np.float64)[: self.k]
        u = boxed(th, *self.host_box, xp=np)
        b = self.box
        width = np.where(b.mode == BOTH, b.hi - b.lo, np.nan)
        out = []
        for j in range(self.k):
            clip = THETA_RANGE.get(int(self.codes[j]))
            tol_lo = AT_BOUND_RTOL * (width[j] if b.mode[j] == BOTH else max(1.0, abs(b.lo[j])))
            tol_hi = AT_BOUND_RTOL * (width[j] if b.mode[j] == BOTH else max(1.0, abs(b.hi[j])))
            if b.mode[j] in (LOWER, BOTH) and u[j] <= b.lo[j] + tol_lo:
                out.append("lower")
            elif b.mode[j] in (UPPER, BOTH) and u[j] >= b.hi[j] - tol_hi:
                out.append("upper")
            elif self.codes[j] == RELATIVE and u[j] <= np.log(DOMAIN_FACTOR_FLOOR):
                out.append("lower")
            elif clip is not None and u[j] <= clip[0] + AT_BOUND_THETA:
                out.append("lower")
            elif clip is not None and u[j] >= clip[1] - AT_BOUND_THETA:
                out.append("upper")
            else:
                out.append(None)
        return out


class _Pass(eqx.Module):
    """The end of one Levenberg-Marquardt pass: `value`, optimistix's `result`, `num_steps`, and the
    solver's array state (`state`), from which `_lm_pass(..., resume=)` continues the same iteration."""

    value: jax.Array
    result: optx.RESULTS
    num_steps: jax.Array
    state: object


def _lm_parts(theta, args, rtol, atol):
    solver = optx.LevenbergMarquardt(rtol=rtol, atol=atol)

    def fn(y, a):
        return _fit_residual(y, a), None

    f_struct = jax.eval_shape(lambda y: fn(y, args)[0], theta)
    state0 = solver.init(fn, theta, args, {}, f_struct, None, frozenset())
    return solver, fn, state0


@eqx.filter_jit
def _lm_start(theta, args, rtol, atol):
    """The solver's initial array state (`init` evaluates nothing: a trivial program)."""
    return eqx.partition(_lm_parts(theta, args, rtol, atol)[2], eqx.is_array)[0]


@eqx.filter_jit
def _lm_loop(theta, dynamic, args, rtol, atol, max_steps):
    """`optimistix.LevenbergMarquardt` iterated as `optimistix.least_squares` does, with a traced step limit.

    `least_squares` takes its step limit as a static Python integer, so each
    limit is its own compilation of the whole solve (about 2.5 s on the bundled
    frame); this loop drives the same solver through its public
    `init`/`step`/`terminate`/`postprocess` interface in a `lax.while_loop`
    whose condition reads `max_steps` as an array. The iterates, the
    termination test and the result codes are those of `least_squares`
    (`optimistix/_iterate.py`); no reverse-mode derivative of the solve is
    needed here, so the plain `while_loop` suffices. `dynamic` is the
    solver's array state to start from (`_lm_start`, or a previous pass's
    `state`: its damping and trust region carry on, which a restart from the
    same point would reset).
    """
    solver, fn, state0 = _lm_parts(theta, args, rtol, atol)
    static = eqx.partition(state0, eqx.is_array)[1]
    tags = frozenset()

    def verdict(y, state):
        done, result = solver.terminate(fn, y, args, {}, state, tags)
        return done, optx.RESULTS.where(jnp.all(jnp.isfinite(y)), result, optx.RESULTS.nonfinite)

    def cond(carry):
        _, steps, _, done, result = carry
        return ~done & (result == optx.RESULTS.successful) & (steps < max_steps)

    def body(carry):
        y, steps, dyn, _, _ = carry
        y_new, state_new, _ = solver.step(fn, y, args, {}, eqx.combine(static, dyn), tags)
        done, result = verdict(y, state_new)
        return y_new, steps + 1, eqx.partition(state_new, eqx.is_array)[0], done, result

    done0, result0 = verdict(theta, eqx.combine(static, dynamic))
    y, steps, dynamic, done, result = jax.lax.while_loop(cond, body, (theta, jnp.array(0), dynamic, done0, result0))
    result = optx.RESULTS.where((result == optx.RESULTS.successful) & ~done, optx.RESULTS.nonlinear_max_steps_reached,
                                result)
    y, _, _ = solver.postprocess(fn, y, None, args, {}, eqx.combine(static, dynamic), tags, result)
    return _Pass(y, result, steps, dynamic)


def _lm_pass(theta, args, rtol: float, atol: float, max_steps: int = MAX_STEPS, resume: _Pass | None = None) -> _Pass:
    """One Levenberg-Marquardt solve from `theta` (optimistix; Marquardt 1963, More 1978), or the
    continuation of the pass `resume` (then `theta` is its `value`)."""
    f64 = jnp.float64
    rtol, atol = jnp.asarray(rtol, f64), jnp.asarray(atol, f64)
    dynamic = _lm_start(theta, args, rtol, atol) if resume is None else resume.state
    return _lm_loop(theta, dynamic, args, rtol, atol, jnp.asarray(max_steps, jnp.int32))


def _fit_residual(theta, args):
    """The whitened data rows, then one prior row per slot (zero without a prior; module notes)."""
    idx, codes, refs, p_base, box, (prior_w, prior_log), dist_args = args
    values = to_parameters(theta, codes, refs, box=box)
    p = p_base.at[idx].set(values, mode="drop")
    prior = prior_w * jnp.where(prior_log, boxed(theta, *box), values)
    return jnp.concatenate([whitened_distance(p, dist_args, active=idx), prior])


_fit_residual_jit = eqx.filter_jit(_fit_residual)


@dataclasses.dataclass(frozen=True)
class CorrectionResult:
    """The identified values of a set of parameters.

    **Fields:**

    - `names`: the fitted parameters; `values`: their identified values in the
      contract's units (relative change; kg for `mass.<node>`; N/m or N m/rad
      for `spring.<node>.<dof>`); `std`: one standard deviation of each, from
      the Jacobian and the stated noise; `covariance`: `(k, k)`.
    - `p`: the full parameter vector of the model (others at `p_base`).
    - `chi2`, `dof`: the whitened residual's squared norm and its degrees of
      freedom (rows minus one MSF per mode minus `k`); `chi2_start` at the start.
    - `iterations`: Levenberg-Marquardt steps over all outer passes; `outer`:
      passes (re-pairings + 1); `converged`: the last solve succeeded and the
      pairing was stable; `result`: optimistix's message.
    - `pairs`: the final pairing (1-based test and model modes, MAC).
    - `time_s`: wall time.
    - `chi2_prior`: the prior rows' part of `chi2` (0 without priors);
      `prior_std`: per parameter (`inf`: none), of the relative change, the
      mass or `log k` (`prior_log`); `prior_default`: per parameter, its
      prior is its kind's default (`_limits.DEFAULT_PRIORS`).
    - `at_bound`: per parameter `"lower"`, `"upper"` or `None`: the estimate
      sits at a user bound or at the edge of the physical domain (the data
      want more than the bound allows; `_Slots.at_bound`).
    - `joined`: the test modes (1-based, of the data fitted) in the fit's rows
      that the nominal model could not pair: they joined once a fitted model
      paired them (module notes).
    """

    names: tuple[str, ...]
    values: np.ndarray
    std: np.ndarray
    covariance: np.ndarray
    p: np.ndarray
    chi2: float
    chi2_start: float
    dof: int
    iterations: int
    outer: int
    converged: bool
    result: str
    pairs: object
    pairs_index: np.ndarray
    time_s: float
    rank: int | None = None
    condition: float = float("nan")
    unidentifiable: tuple[str, ...] = ()
    std_reasons: tuple[str | None, ...] = ()
    warnings: tuple[str, ...] = ()
    at_bound: tuple[str | None, ...] = ()
    chi2_prior: float = 0.0
    prior_std: tuple[float, ...] = ()
    prior_log: tuple[bool, ...] = ()
    prior_default: tuple[bool, ...] = ()
    joined: tuple[int, ...] = ()

    def selected(self) -> list[dict]:
        """Per parameter: name, value, std; a std that is not determined is `None` with `std_note` saying why."""
        reasons = self.std_reasons or (None,) * len(self.names)
        bound = self.at_bound or (None,) * len(self.names)
        rows = [
            {"name": n, **finite_or_note("value", v), **finite_or_note("std", s, why), "at_bound": b}
            for n, v, s, why, b in zip(self.names, self.values, self.std, reasons, bound)
        ]
        for j, row in enumerate(rows):
            s = self.prior_std[j] if self.prior_std else np.inf
            row["prior_std"] = float(s) if np.isfinite(s) else None
            row["prior_default"] = bool(self.prior_default[j]) if self.prior_default and np.isfinite(s) else False
            row["posterior_to_prior"] = self.posterior_to_prior(j)
        return rows

    def posterior_to_prior(self, j: int) -> float | None:
        """The posterior standard deviation of parameter `j` over its prior's, in the prior's coordinate (a
        log-scale prior: `std / value`); near 1 the data did not move it, near 0 the data determine it."""
        s = self.prior_std[j] if self.prior_std else np.inf
        std, value = float(self.std[j]), float(self.values[j])
        if not (np.isfinite(s) and np.isfinite(std)):
            return None
        if self.prior_log and self.prior_log[j]:
            if not value > 0.0:
                return None
            std = std / value
        return std / s

    def identifiability(self) -> dict:
        """Rank and condition of the whitened Jacobian, the combinations the data cannot see, the warnings."""
        return {
            "rank": self.rank,
            "n_parameters": len(self.names),
            **finite_or_note("condition", self.condition, "infinite: the Jacobian is rank deficient"
                             if self.condition == np.inf else "not determined: the Jacobian is not finite"),
            "unidentifiable": list(self.unidentifiable),
            "warnings": list(self.warnings),
        }

    def to_json(self) -> dict:
        return {
            "selected": self.selected(),
            **finite_or_note("chi2", self.chi2, "not determined: the residual is not finite"),
            **finite_or_note("chi2_start", self.chi2_start, "not determined: the residual is not finite"),
            "chi2_prior": self.chi2_prior,
            "dof": self.dof,
            "iterations": self.iterations,
            "converged": self.converged,
            "identifiability": self.identifiability(),
            "pairs": self.pairs.to_json(),
            "joined": list(self.joined),
        }


def modes_of(fit: CorrectionResult) -> list[int]:
    """The test modes (0-based, of the data fitted) in the rows of `fit`: a problem built with
    `join=modes_of(fit)` has the rows the fit had (`ModalProblem`)."""
    return [int(t) - 1 for t in fit.pairs.test]


def _default_start(problem: ModalProblem, slots: _Slots, pairs) -> np.ndarray:
    """Where a fit starts by default: `p_base` for relative changes, one Gauss-Newton step for extensions.

    Point masses, springs and joints start at a Gauss-Newton step from
    `p_base` (a joint's taken in its compliance): a spring's effect saturates
    as the support becomes rigid, and from a start far below the linear
    estimate the log-scale steps can overshoot onto that flat plateau. Relative changes start where they are and let the damped
    steps find their length: after a large error the linear estimate overshoots
    into another basin (the GARTEUR frame's default case: chi-square 2648 from
    the Gauss-Newton start, 631 from the nominal model, with the 12 true
    parameters).
    """
    idx, p_base = slots.idx, slots.p_base
    start = p_base[idx].copy()
    ext = (slots.codes == POSITIVE) | (slots.codes == JOINT)
    if np.any(ext):
        pairs0 = problem.pair(p_base)[0] if pairs is None else np.asarray(pairs)
        b0, S0 = problem.distance_and_sensitivity(p_base, pairs0)
        Ssel = S0[:, idx]
        finite = np.all(np.isfinite(Ssel), axis=0)
        if not np.all(finite):
            warnings.warn(
                "the linear starting estimate leaves out "
                + ", ".join(problem.names[i] for i in idx[~finite])
                + " (sensitivity not finite: a paired mode in a cluster)",
                RuntimeWarning,
                stacklevel=3,
            )
        gn = np.zeros(idx.size)
        gn[finite] = np.linalg.lstsq(Ssel[:, finite], b0, rcond=None)[0]
        start = np.where(slots.codes == POSITIVE, p_base[idx] + gn, start)
        # a joint: the linear estimate in its compliance (`_joints.compliance_start`)
        start = np.where(slots.codes == JOINT, compliance_start(p_base[idx], gn), start)
    return start


def fit_parameters(
    problem: ModalProblem,
    names: Sequence[str],
    *,
    start=None,
    p_base=None,
    pairs=None,
    bounds: bool = True,
    max_steps: int = 100,
    rtol: float = 1e-7,
    atol: float = 1e-7,
    max_outer: int = 5,
) -> CorrectionResult:
    """Fit the parameters `names` of a `ModalProblem` by Levenberg-Marquardt (module notes).

    **Arguments:**

    - `problem`: model, data and weighting.
    - `names`: the parameters to fit (others stay at `p_base`).
    - `start`: starting values in the contract's units (default: `p_base`
      for relative changes, one Gauss-Newton step from `p_base` for point
      masses and springs; moved inside the bounds).
    - `p_base`: the full parameter vector the fit starts from (default nominal).
    - `pairs`: the starting pairing (window indices; default: re-paired at the start).
    - `bounds`: reparameterize as in the module notes (else `p = theta`).
    - `max_steps`, `rtol`, `atol`: of `optimistix.LevenbergMarquardt`, per pass.
    - `max_outer`: most solve-and-re-pair passes.

    **Returns:** a `CorrectionResult`.
    """
    t0 = time.perf_counter()
    names = tuple(names)
    p_base = np.zeros(len(problem.names)) if p_base is None else np.asarray(p_base, dtype=np.float64).copy()
    slots = _Slots(problem, names, bounds, p_base)
    idx, refs, k = slots.idx, slots.refs, slots.k
    if start is None:
        start = _default_start(problem, slots, pairs)
    theta = slots.theta(np.asarray(start, dtype=np.float64))
    p_start = slots.p(theta)
    if pairs is None:
        pairs, _ = problem.pair(p_start)
        p_ref = p_start
    else:
        # `pairs` are window indices at `p_base`: the first pass tracks those
        # modes from there (a start far from `p_base` may have reordered them)
        p_ref = p_base
    pairs = np.asarray(pairs)
    chi2_start = problem.chi2(p_start, pairs, p_ref) + float(np.sum(slots.prior_rows(theta) ** 2))
    iterations = 0
    outer = 0
    p_now = p_start.copy()
    converged = False
    message = ""
    # The best state seen (chi-square, theta, p): a pass after a re-pairing
    # (modes crossing) can end worse than where it began; the fit never
    # returns a state worse than its start.
    best = (chi2_start, theta, p_start.copy())
    last_worse = False
    for outer in range(1, max_outer + 1):
        args = slots.args(problem.jax_args(pairs, p_ref))
        sol = _lm_pass(theta, args, rtol, atol, max_steps)
        iterations += int(sol.num_steps)
        ok = sol.result == optx.RESULTS.successful
        message = "successful" if ok else "not converged: " + " ".join(str(sol.result).split())[:160]
        if np.all(np.isfinite(np.asarray(sol.value))):
            theta = sol.value
        p_now = slots.p(theta)
        chi2_pass = float(np.sum(np.asarray(_fit_residual_jit(theta, args)) ** 2))
        last_worse = not (np.isfinite(chi2_pass) and chi2_pass <= best[0] * (1.0 + WORSE_RTOL))
        if np.isfinite(chi2_pass) and chi2_pass <= best[0]:
            best = (chi2_pass, theta, p_now.copy())
        new_pairs, macs = problem.pair(p_now)
        p_ref = p_now
        if np.array_equal(new_pairs, pairs):
            converged = bool(ok)
            break
        pairs = new_pairs
    if last_worse or outer == 0:  # (no pass at all: max_outer = 0)
        _, theta, p_now = best
        pairs, macs = problem.pair(p_now)
    report_fit("fit", k)
    if last_worse:
        converged = False
        message += " (kept the best state: the last pass, after the modes re-paired, ended worse than an earlier state)"
    # The residual's Jacobian in theta from the full sensitivity matrix (the
    # program the localization compiles anyway): dr/dtheta = -S[:, idx] dp/dtheta.
    r, S = problem.distance_and_sensitivity(p_now, pairs)
    # dp/dtheta of the model's p (S is d r / dp), and D of the contract's values: they differ for a
    # joint, whose value is k = k_0 (1 + p) whether p = exp(theta) - 1 (bounds) or p = theta (none)
    dp = slots.dp_dtheta(theta)
    joint = problem.transform_codes(True)[idx] == JOINT
    D = np.where(joint, refs * dp, dp)
    J = -S[:, idx] * dp[None, :]
    prior_r = slots.prior_rows(theta)
    unc = parameter_uncertainty(J, D, names)
    resolved = ()
    if slots.n_prior:
        # the Laplace approximation of the posterior: the data's Jacobian with the prior rows beneath
        data_only = unc
        unc = parameter_uncertainty(np.vstack([J, slots.prior_jacobian(theta)[slots.prior_w > 0]]), D, names)
        resolved = tuple(f"{c}: not seen by the data, resolved by the prior (its standard deviation is the prior's)"
                         for c in data_only.unidentifiable)
    if unc.rank is None:
        converged = False
        message += " (Jacobian not finite at the solution: a paired mode is in a cluster)"
    return CorrectionResult(
        names=names,
        values=np.where(joint, refs * (1.0 + p_now[idx]), p_now[idx]),
        std=unc.std,
        covariance=unc.covariance,
        p=p_now,
        chi2=float(r @ r + prior_r @ prior_r),
        chi2_start=float(chi2_start),
        dof=problem.dof(len(names), slots.n_prior),
        iterations=iterations,
        outer=outer,
        converged=converged,
        result=message,
        pairs=pair_info(problem, pairs, macs),
        pairs_index=np.asarray(pairs),
        time_s=time.perf_counter() - t0,
        rank=unc.rank,
        condition=unc.condition,
        unidentifiable=unc.unidentifiable,
        std_reasons=unc.reasons,
        warnings=unc.warnings + resolved + _bound_warnings(names, slots.at_bound(theta)),
        at_bound=tuple(slots.at_bound(theta)),
        chi2_prior=float(prior_r @ prior_r),
        prior_std=tuple(float(x) for x in slots.prior_std),
        prior_default=tuple(bool(problem.prior_default[i]) for i in slots.idx),
        prior_log=tuple(bool(x) for x in slots.prior_log),
        joined=tuple(int(t) + 1 for t in problem.joined_modes),
    )


def fit_joining(problem: ModalProblem, names: Sequence[str], **kw) -> tuple[ModalProblem, CorrectionResult]:
    """`fit_parameters`, then the test modes the fitted model pairs join and the fit runs again from its
    solution, until none join (at most `MAX_JOINS` rounds; module notes). **Returns:** `(problem, fit)`,
    the problem with the modes that joined."""
    fit = fit_parameters(problem, names, **kw)
    for _ in range(MAX_JOINS):
        new = problem.joinable(fit.p, fit.pairs_index)
        if not new:
            break
        problem = problem.joined(new)
        idx = [problem.names.index(n) for n in fit.names]
        kw = {**kw, "start": np.asarray(fit.p)[idx], "p_base": fit.p, "pairs": None}
        fit = fit_parameters(problem, names, **kw)
    return problem, fit


def _bound_warnings(names, at_bound) -> tuple[str, ...]:
    """One line for the parameters fitted to a bound (the data want more than it allows); a joint at the
    bottom of its range is said to be pinned, which is a physical answer, not a bound hit."""
    pinned = [n for n, b in zip(names, at_bound) if b == "lower" and n.startswith("joint.")]
    hit = [(n, b) for n, b in zip(names, at_bound) if b is not None and n not in pinned]
    out = []
    if pinned:
        out.append(f"{', '.join(pinned)}: fitted as pinned (the rotational stiffness at the bottom of its range)")
    if hit:
        out.append(", ".join(f"{n} at its {b} bound" for n, b in hit)
                   + ": the data want more than the bounds (or the physical domain) allow: these candidates cannot "
                   "explain the data within them")
    return tuple(out)


@dataclasses.dataclass(frozen=True)
class Screening:
    """A screening fit's end: `chi2` reached, full parameter vector `p`, and what `screening_fit(resume=)`
    needs to continue the same Levenberg-Marquardt iteration (`converged`: it terminated)."""

    chi2: float
    p: np.ndarray
    converged: bool
    lm: _Pass
    start: tuple[float, jax.Array]


def screening_fit(
    problem: ModalProblem,
    names: Sequence[str],
    *,
    start,
    p_base,
    pairs,
    bounds: bool = True,
    rtol: float = SCREEN_RTOL,
    max_steps: int = SCREEN_STEPS,
    resume: Screening | None = None,
) -> Screening:
    """A quick fit for scoring candidates: one Levenberg-Marquardt solve, no re-pairing.

    The same optimistix solve as each pass of `fit_parameters` (same residual,
    sensor-row Jacobian and reparameterization, hence the same compilation),
    with the looser tolerance `rtol` and without the re-pairing passes and
    the covariance. Used by the stepwise localization to compare candidates by
    a nonlinear fit; the chosen set is then fitted by `fit_parameters`. A
    solve that ends worse than its start (or not finite) returns the start.
    `resume`: a previous `Screening` of the same parameters, `p_base` and
    `pairs`, continued for `max_steps` more steps (`start` is then ignored).

    **Returns:** a `Screening`.
    """
    slots = _Slots(problem, tuple(names), bounds, p_base)
    args = slots.args(problem.jax_args(pairs, slots.p_base))
    if resume is None:
        theta0 = slots.theta(np.asarray(start, dtype=np.float64))
        chi0 = float(np.sum(np.asarray(_fit_residual_jit(theta0, args)) ** 2))
        sol = _lm_pass(theta0, args, rtol, rtol, max_steps)
    else:
        chi0, theta0 = resume.start
        sol = _lm_pass(resume.lm.value, args, rtol, rtol, max_steps, resume=resume.lm)
    theta = sol.value
    chi = float(np.sum(np.asarray(_fit_residual_jit(theta, args)) ** 2)) if np.all(np.isfinite(theta)) else np.inf
    if not (np.isfinite(chi) and chi <= chi0):
        theta, chi = theta0, chi0  # never worse than the start
    report_fit("screening", slots.k)
    converged = bool(sol.result == optx.RESULTS.successful)
    return Screening(chi, slots.p(theta), converged, sol, (chi0, theta0))


def correct(
    model: LoadedModel | AffineModel,
    measured: MeasuredModes,
    params: Sequence[str] | str,
    *,
    start=None,
    weighting: str = "uncertainty",
    bounds: bool = True,
    mac_threshold: float = MAC_THRESHOLD,
    max_steps: int = 100,
    max_outer: int = 5,
    freq_window: float | None = FREQ_WINDOW,
    join: bool = True,
) -> CorrectionResult:
    """Correct the parameters `params` of a model against measured modes.

    The entry point of the correction step (`jaxupdate update`): builds the
    `ModalProblem` (modes paired at the nominal model, rows weighted by the
    uncertainty block) and calls `fit_parameters`; with `join` (default), the
    test modes the fitted model pairs join and the fit runs again (`fit_joining`).

    **Arguments:**

    - `model`: a `LoadedModel` (from `load_model`) or an `AffineModel`.
    - `measured`: the measured modes.
    - `params`: the parameter names to correct, or `"all"` for every candidate.
    - `start`: starting values (contract units), default nominal.
    - `weighting`: `"uncertainty"` (whitened, default) or `"unit"`.
    - `bounds`, `mac_threshold`, `max_steps`, `max_outer`, `freq_window`: see
      `fit_parameters` and `ModalProblem`.

    **Returns:** a `CorrectionResult`.
    """
    mac_threshold = fraction(mac_threshold, "mac_threshold")
    max_steps, max_outer = count(max_steps, "max_steps"), count(max_outer, "max_outer")
    affine = model.affine if isinstance(model, LoadedModel) else model
    source = model.source if isinstance(model, LoadedModel) else None
    problem = ModalProblem(
        affine, measured, weighting=weighting, mac_threshold=mac_threshold, model_source=source, freq_window=freq_window,
        limits=model.limits if isinstance(model, LoadedModel) else None,
    )
    names = problem.names if isinstance(params, str) and params == "all" else tuple(params)
    kw = dict(start=start, bounds=bounds, max_steps=max_steps, max_outer=max_outer)
    return fit_joining(problem, names, **kw)[1] if join else fit_parameters(problem, names, **kw)
