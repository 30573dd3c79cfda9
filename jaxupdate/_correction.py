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
- `p = theta` for matrix-model parameters.

**Re-pairing:** the test modes are paired with the model's at the start; after
each Levenberg-Marquardt solve they are re-paired by MAC at the solution and
the solve is repeated if the pairing changed (up to `max_outer` times), so a
mode swap during the correction is followed.

**Uncertainty:** with whitened residuals `r(theta)` and `J = dr/dtheta` at
the solution, `cov(theta) = (J^T J)^{-1}` and `cov(p) = D cov(theta) D`,
`D = dp/dtheta` (Friswell & Mottershead 1995, ch. 7; the Gauss-Newton
approximation of the inverse Hessian of `chi^2 / 2`).

References: the reference paper's "Parametric updating" section; Levenberg
(1944), Marquardt (1963); Friswell & Mottershead, *Finite Element Model
Updating in Structural Dynamics* (1995).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from ._affine import AffineModel
from ._correlation import FREQ_WINDOW
from ._distance import PLAIN, POSITIVE, RELATIVE, ModalProblem, pair_info, whitened_distance
from ._model import LoadedModel
from ._measured import MeasuredModes


#: `theta` is clipped to these ranges (a relative change in [-0.993, 147], a
#: point mass or a spring in [1e-11, 1.6e5] natural units) so that no trial
#: step of the solver reaches a zero mass or an overflow.
THETA_RANGE = {RELATIVE: (-5.0, 5.0), POSITIVE: (-25.0, 12.0)}


def to_parameters(theta, codes, refs, xp=jnp):
    """`p(theta)` of the module notes, elementwise (`xp=np` on the host: no dispatch, no compilation per size)."""
    rel = xp.expm1(xp.clip(theta, *THETA_RANGE[RELATIVE]))
    pos = refs * xp.exp(xp.clip(theta, *THETA_RANGE[POSITIVE]))
    return xp.where(codes == PLAIN, theta, xp.where(codes == RELATIVE, rel, pos))


def to_theta(p, codes, refs, floor: float = 1e-3) -> np.ndarray:
    """Inverse of `to_parameters`, with values outside the bounds moved inside (`floor` relative)."""
    p = np.asarray(p, dtype=np.float64)
    codes = np.asarray(codes)
    refs = np.asarray(refs, dtype=np.float64)
    rel = np.log1p(np.maximum(p, -1.0 + floor))
    pos = np.log(np.maximum(p, floor * refs) / refs)
    return np.where(codes == PLAIN, p, np.where(codes == RELATIVE, rel, pos))


#: A pass that ends above the best chi-square seen by more than this (relative)
#: is undone (round-off at an optimum is not "worse").
WORSE_RTOL = 1e-8

#: The fitted vector is padded to a multiple of this many slots (unused slots
#: scatter nowhere and have zero Jacobian columns), so that one compilation of
#: the Levenberg-Marquardt solve serves every set of up to that many parameters.
SLOTS = 8


def _fit_residual(theta, args):
    idx, codes, refs, p_base, dist_args = args
    p = p_base.at[idx].set(to_parameters(theta, codes, refs), mode="drop")
    return whitened_distance(p, *dist_args)


_fit_residual_jit = eqx.filter_jit(_fit_residual)


@eqx.filter_jit
def _fit_jacobian(theta, args):
    return _fit_residual(theta, args), jax.jacfwd(_fit_residual)(theta, args)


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

    def to_json(self) -> dict:
        return {
            "selected": [
                {"name": n, "value": float(v), "std": float(s)} for n, v, s in zip(self.names, self.values, self.std)
            ],
            "chi2": self.chi2,
            "chi2_start": self.chi2_start,
            "dof": self.dof,
            "iterations": self.iterations,
            "converged": self.converged,
            "pairs": self.pairs.to_json(),
        }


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
    index = {n: k for k, n in enumerate(problem.names)}
    missing = [n for n in names if n not in index]
    if missing:
        raise KeyError(f"no parameter {missing[0]!r} in the model")
    idx = np.array([index[n] for n in names], dtype=np.int64)
    codes = problem.transform_codes(bounds)[idx]
    refs = problem.refs[idx]
    p_base = np.zeros(len(problem.names)) if p_base is None else np.asarray(p_base, dtype=np.float64).copy()
    if start is None:
        # Point masses and springs start at a Gauss-Newton step from p_base: a
        # spring's effect saturates as the support becomes rigid, and from a
        # start far below the linear estimate the log-scale steps can
        # overshoot onto that flat plateau. Relative changes start where they
        # are and let the damped steps find their length: after a large error
        # the linear estimate overshoots into another basin (the GARTEUR
        # frame's default case: chi-square 2648 from the Gauss-Newton start,
        # 631 from the nominal model, with the 12 true parameters).
        start = p_base[idx].copy()
        if np.any(codes == POSITIVE):
            pairs0 = problem.pair(p_base)[0] if pairs is None else np.asarray(pairs)
            b0, S0 = problem.distance_and_sensitivity(p_base, pairs0)
            Ssel = np.where(np.isfinite(S0[:, idx]), S0[:, idx], 0.0)
            gn = p_base[idx] + np.linalg.lstsq(Ssel, b0, rcond=None)[0]
            start = np.where(codes == POSITIVE, gn, start)
    start = np.asarray(start, dtype=np.float64)
    k = len(names)
    n_slots = SLOTS * max(1, -(-k // SLOTS))
    pad = n_slots - k
    theta_k = to_theta(start, codes, refs)
    p_start = p_base.copy()
    p_start[idx] = to_parameters(theta_k, codes, refs, np)
    theta = jnp.asarray(np.concatenate([theta_k, np.zeros(pad)]))
    if pairs is None:
        pairs, _ = problem.pair(p_start)
        p_ref = p_start
    else:
        # `pairs` are window indices at `p_base`: the first pass tracks those
        # modes from there (a start far from `p_base` may have reordered them)
        p_ref = p_base
    pairs = np.asarray(pairs)
    chi2_start = problem.chi2(p_start, pairs, p_ref)
    solver = optx.LevenbergMarquardt(rtol=rtol, atol=atol)
    j_idx = jnp.asarray(np.concatenate([idx, np.full(pad, len(problem.names))]))
    j_codes = jnp.asarray(np.concatenate([codes, np.zeros(pad, dtype=codes.dtype)]))
    j_refs = jnp.asarray(np.concatenate([refs, np.ones(pad)]))
    j_base = jnp.asarray(p_base)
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
        args = (j_idx, j_codes, j_refs, j_base, problem.jax_args(pairs, p_ref))
        sol = optx.least_squares(_fit_residual, solver, theta, args=args, max_steps=max_steps, throw=False)
        iterations += int(sol.stats["num_steps"])
        ok = sol.result == optx.RESULTS.successful
        message = "successful" if ok else "not converged: " + " ".join(str(sol.result).split())[:160]
        if np.all(np.isfinite(np.asarray(sol.value))):
            theta = sol.value
        p_now = p_base.copy()
        p_now[idx] = to_parameters(np.asarray(theta)[:k], codes, refs, np)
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
    if last_worse:
        converged = False
        message += " (kept the best state: the last pass, after the modes re-paired, ended worse than an earlier state)"
    args = (j_idx, j_codes, j_refs, j_base, problem.jax_args(pairs, p_now))
    r, J = (np.asarray(a) for a in _fit_jacobian(theta, args))
    J = J[:, :k]
    th = np.asarray(theta)[:k]
    D = np.where(codes == PLAIN, 1.0, np.where(codes == RELATIVE, np.exp(th), refs * np.exp(th)))
    finite = bool(np.all(np.isfinite(J)))
    if not finite:
        # A paired mode in a cluster of close eigenvalues: its shape derivative
        # does not exist; the covariance is then unknown, not a number.
        cov_t = np.full((k, k), np.nan)
        converged = False
        message += " (Jacobian not finite at the solution: a paired mode is in a cluster)"
    else:
        cov_t = np.linalg.pinv(J.T @ J)
    cov = D[:, None] * cov_t * D[None, :]
    return CorrectionResult(
        names=names,
        values=p_now[idx],
        std=np.sqrt(np.abs(np.diag(cov))),
        covariance=cov,
        p=p_now,
        chi2=float(r @ r),
        chi2_start=float(chi2_start),
        dof=problem.dof(len(names)),
        iterations=iterations,
        outer=outer,
        converged=converged,
        result=message,
        pairs=pair_info(problem, pairs, macs),
        pairs_index=np.asarray(pairs),
        time_s=time.perf_counter() - t0,
    )


def screening_fit(
    problem: ModalProblem,
    names: Sequence[str],
    *,
    start,
    p_base,
    pairs,
    bounds: bool = True,
    max_iter: int = 12,
    rtol: float = 1e-6,
) -> tuple[float, np.ndarray]:
    """A quick Levenberg-Marquardt fit in numpy for scoring candidates (no re-pairing).

    Same residual, Jacobian (Nelson) and reparameterization as
    `fit_parameters`, with Marquardt's diagonal scaling and a damping that is
    divided by 10 on success and multiplied by 10 on failure (Marquardt 1963);
    it stops when the chi-square drops by less than `rtol` relative. Used by
    the stepwise localization to compare candidates by a nonlinear fit at a
    fraction of the cost of a full solve; the chosen set is then fitted by
    `fit_parameters`.

    **Returns:** `(chi2, p)`: the chi-square reached and the full parameter vector.
    """
    index = {n: k for k, n in enumerate(problem.names)}
    idx = np.array([index[n] for n in names], dtype=np.int64)
    k = idx.size
    codes = problem.transform_codes(bounds)[idx]
    refs = problem.refs[idx]
    n_slots = SLOTS * max(1, -(-k // SLOTS))
    pad = n_slots - k
    p_base = np.asarray(p_base, dtype=np.float64)
    args = (
        jnp.asarray(np.concatenate([idx, np.full(pad, len(problem.names))])),
        jnp.asarray(np.concatenate([codes, np.zeros(pad, dtype=codes.dtype)])),
        jnp.asarray(np.concatenate([refs, np.ones(pad)])),
        jnp.asarray(p_base),
        problem.jax_args(pairs, p_base),
    )

    def evaluate(th):
        r, J = _fit_jacobian(jnp.asarray(np.concatenate([th, np.zeros(pad)])), args)
        return np.asarray(r), np.asarray(J)[:, :k]

    th = to_theta(start, codes, refs)
    r, J = evaluate(th)
    chi = float(r @ r)
    damping = 1e-3
    for _ in range(max_iter):
        if not np.all(np.isfinite(J)):
            break
        A = J.T @ J
        g = J.T @ r
        d = np.maximum(np.diag(A), 1e-12 * max(float(np.max(np.diag(A))), 1e-300))
        try:
            step = -np.linalg.solve(A + damping * np.diag(d), g)
        except np.linalg.LinAlgError:
            damping *= 10.0
            continue
        step = step * min(1.0, 1.0 / max(float(np.max(np.abs(step))), 1e-300))  # at most 1 in theta per step
        try:
            r2, J2 = evaluate(th + step)
            chi2 = float(r2 @ r2)
        except Exception:  # a trial model the eigensolver refuses: a failed step
            chi2 = np.inf
        if np.isfinite(chi2) and chi2 < chi:
            th, r, J = th + step, r2, J2
            done = chi - chi2 <= rtol * chi
            chi = chi2
            damping = max(damping / 10.0, 1e-12)
            if done:
                break
        else:
            damping *= 10.0
            if damping > 1e8:
                break
    p = p_base.copy()
    p[idx] = to_parameters(th, codes, refs, np)
    return chi, p


def correct(
    model: LoadedModel | AffineModel,
    measured: MeasuredModes,
    params: Sequence[str] | str,
    *,
    start=None,
    weighting: str = "uncertainty",
    bounds: bool = True,
    mac_threshold: float = 0.5,
    max_steps: int = 100,
    max_outer: int = 5,
    freq_window: float | None = FREQ_WINDOW,
) -> CorrectionResult:
    """Correct the parameters `params` of a model against measured modes.

    The entry point of the correction step (`jaxupdate update`): builds the
    `ModalProblem` (modes paired at the nominal model, rows weighted by the
    uncertainty block) and calls `fit_parameters`.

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
    affine = model.affine if isinstance(model, LoadedModel) else model
    source = model.source if isinstance(model, LoadedModel) else None
    problem = ModalProblem(
        affine, measured, weighting=weighting, mac_threshold=mac_threshold, model_source=source, freq_window=freq_window
    )
    names = problem.names if isinstance(params, str) and params == "all" else tuple(params)
    return fit_parameters(problem, names, start=start, bounds=bounds, max_steps=max_steps, max_outer=max_outer)
