r"""The reference paper's fuzzy localization (its eqs. 10-20), faithfully.

The measured eigenvalues and shape components become triangular fuzzy numbers,
the model's values crisp ones, so the distance `b~` (eqs. 17-18) is a vector of
triangular fuzzy numbers and `S dp~ = b~` (eq. 19) is solved at every alpha-cut
(default 11 levels, all at once with `vmap`, and all candidates of a step at
once) by the exact interval hull (default) or the Friedman-Ming-Kandel
embedding (`_interval`).

**Fuzzy distance** (`variant=`), with `h` the stated imprecision of a row
(`ModalProblem.row_half_widths`: `shape_pct` % of the largest component, twice
`frequency_pct` % of an eigenvalue):

- `"symmetric"`: `(b - h, b, b + h)`, the measured value at the peak;
- `"paper"`: the paper's eqs. 13-14 give a support of width `h` on one side
  of the measured value, the side where the true value lies (its simulation
  knew the noise draw `r_i`). Without the truth the side is taken towards the
  model's value: `(b, b, b + h)` when `b < 0`, `(b - h, b, b)` otherwise
  (`b` = measured minus model), the measured value at the peak.

**Selection** (the paper's "Dominant Modeling Errors Localization"): at each
step every remaining candidate is appended to the selected columns, the fuzzy
system is solved, and the candidate whose fuzzy corrections have the largest
*average surface* (mean area over the components of `dp~`) is retained. The
selection stops at step `i` when `Surf_{i-1} - Surf_i <= tol * Surf_1`
(default `tol = 0.25`), `Surf_d` the average surface of the fuzzy residual
`b~ - S_d dp~_d` (eq. 20); that candidate is not kept.

**What this criterion measures.** With the exact hull the spread of `dp~` is
`|S_d^+| b_r`: it depends on `S` and on the imprecision, *not* on the centre
`b_c`, i.e. not on the measured discrepancy. The ranking is the same for both
variants (`b_r` differs by a constant factor) and for data that agree with the
model. It picks the parameters the data are *least* able to determine
(smallest sensitivities, once orthogonalized), wherever the error is; the tests
measure it against the truth. Candidate columns are expressed in the natural
units of `_distance.parameter_references` (relative changes as they are, a
point mass in units of the node's mass, a spring in units of the DOF's
stiffness) so that kg and N/m do not decide the ranking by their size; columns
without effect are excluded (their surface is infinite).

**Joints** (`fuzzy_units`). A joint's model parameter is `p = k / k_0 - 1`
at a nominally rigid `k_0 = RIGID_JOINT a` (`_joints`), so its column is
`~ a / k_0` of a pinned joint's effect; scaled by `k_0` as if `p` were a
stiffness in N m/rad, it was `RIGID_JOINT`-fold too large, its fuzzy
correction `1e7`-fold too narrow, and a joint was never chosen (and its value
read `k_0` times too far). Its column is taken in the joint's *compliance* in
units of the member's own end compliance, `q = a / k - a / k_0` (`q = 1`: a
joint as flexible as the member's end, `k ~ a`, as a spring's unit is the
stiffness its DOF already has): `dp / dq = -k_0 / a = -RIGID_JOINT` at the
nominal. The fuzzy correction in `q` is returned in `p` (so that
`_localization` maps it to a stiffness through the compliance, as the other
methods' linear steps).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..base._constants import FUZZY_DEAD_COLUMN_RTOL
from ._interval import alpha_cuts, alpha_levels, fuzzy_area, fuzzy_lstsq
from ..model._joints import RIGID_JOINT

VARIANTS = ("symmetric", "paper")


def fuzzy_units(refs, kinds) -> np.ndarray:
    """The unit of each candidate's column (module notes): `refs` (`_distance.parameter_references`), and
    for a joint `dp / dq = -RIGID_JOINT`, `q` its compliance in units of the member's end compliance."""
    units = np.asarray(refs, dtype=np.float64).copy()
    units[np.array([k == "joint" for k in kinds], dtype=bool)] = -RIGID_JOINT
    return units


def fuzzy_distance(b, h, variant: str = "symmetric") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The triangular fuzzy distance `(lower, peak, upper)` of the module notes."""
    b = np.asarray(b, dtype=np.float64)
    h = np.asarray(h, dtype=np.float64) * np.ones_like(b)
    if variant == "symmetric":
        return b - h, b, b + h
    if variant == "paper":
        up = b < 0
        return np.where(up, b, b - h), b, np.where(up, b + h, b)
    raise ValueError(f"variant must be one of {', '.join(VARIANTS)}, got {variant!r}")


@functools.partial(jax.jit, static_argnames="solver")
def _candidate_surfaces(S_sel, S_cand, lo, hi, alphas, solver):
    def one(col):
        Sd = jnp.concatenate([S_sel, col[:, None]], axis=1)
        x_lo, x_hi, e_lo, e_hi = fuzzy_lstsq(Sd, lo, hi, alphas, solver=solver)
        return jnp.mean(fuzzy_area(alphas, x_lo, x_hi)), jnp.mean(fuzzy_area(alphas, e_lo, e_hi))

    return jax.vmap(one, in_axes=1)(S_cand)


def _selected_cuts(S, selected, lo, hi, alphas, solver, variant, names, refs):
    """The fuzzy least squares of the selected columns: `(peak values, the "fuzzy" block)` in
    contract units (`(np.zeros(0), None)` when nothing is selected)."""
    if not selected:
        return np.zeros(0), None
    x_lo, x_hi, _, _ = (np.asarray(a) for a in fuzzy_lstsq(jnp.asarray(S[:, selected]), lo, hi, alphas, solver=solver))
    r = np.asarray(refs)[selected]
    x_lo, x_hi = np.minimum(x_lo * r[None, :], x_hi * r[None, :]), np.maximum(x_lo * r[None, :], x_hi * r[None, :])
    values = 0.5 * (x_lo[-1] + x_hi[-1])
    fuzzy = {
        "alphas": np.asarray(alphas).tolist(),
        "solver": solver,
        "variant": variant,
        "cuts": {names[j]: {"lower": x_lo[:, k].tolist(), "upper": x_hi[:, k].tolist()} for k, j in enumerate(selected)},
    }
    return values, fuzzy


def fuzzy_selection(
    S,
    b,
    h,
    names,
    refs,
    *,
    tol: float = 0.25,
    max_params: int | None = None,
    stop: bool = True,
    n_alpha: int = 11,
    solver: str = "hull",
    variant: str = "symmetric",
) -> dict:
    """The paper's fuzzy forward selection (module notes).

    **Arguments:**

    - `S`: `(row, param)` sensitivities in contract units; `b`: `(row,)` crisp distance.
    - `h`: `(row,)` stated imprecision of each row; `names`, `refs`: the
      parameters and their natural units (columns are scaled by `refs`;
      `fuzzy_units` for a joint's, which may be negative).
    - `tol`, `max_params`, `stop`: the stopping rule (see `localize`).
    - `n_alpha`, `solver`, `variant`: alpha levels, `"hull"`/`"fmk"`, fuzzy distance.

    **Returns:** a dict with `selected`, `values` (peak values, contract units),
    `path` (the average residual surface after each step), `stop_reason`,
    `fuzzy` (alpha-cuts of the corrections) and `details`.
    """
    S = np.asarray(S, dtype=np.float64) * np.asarray(refs)[None, :]
    lower, peak, upper = fuzzy_distance(b, h, variant)
    alphas = jnp.asarray(alpha_levels(n_alpha))
    lo, hi = alpha_cuts(jnp.asarray(lower), jnp.asarray(peak), jnp.asarray(upper), alphas)
    n_par = S.shape[1]
    max_params = min(n_par, S.shape[0] - 1) if max_params is None else min(int(max_params), n_par)
    norms = np.linalg.norm(S, axis=0)
    alive = norms > FUZZY_DEAD_COLUMN_RTOL * max(float(norms.max(initial=0.0)), np.finfo(float).tiny)
    selected: list[int] = []
    path: list[float] = []
    areas: list[float] = []
    stop_index = None
    reason = f"reached max_params = {max_params}"
    while len(selected) < max_params:
        cand = np.array([j for j in range(n_par) if alive[j] and j not in selected], dtype=np.int64)
        if cand.size == 0:
            reason = "no candidate left"
            break
        S_sel = jnp.asarray(S[:, selected]) if selected else jnp.zeros((S.shape[0], 0))
        x_area, e_area = (np.asarray(a) for a in _candidate_surfaces(S_sel, jnp.asarray(S[:, cand]), lo, hi, alphas, solver))
        x_area = np.where(np.isfinite(x_area), x_area, -np.inf)
        k = int(np.argmax(x_area))
        j, surf = int(cand[k]), float(e_area[k])
        if len(path) >= 1 and stop_index is None and path[-1] - surf <= tol * path[0]:
            stop_index = len(selected)
            reason = (
                f"average surface drop {path[-1] - surf:.4g} <= {tol:g} x first surface {path[0]:.4g} "
                f"at step {len(selected) + 1}"
            )
            if stop:
                break
        selected.append(j)
        path.append(surf)
        areas.append(float(x_area[k]))
    if stop_index is None:
        stop_index = len(selected)
    values, fuzzy = _selected_cuts(S, selected, lo, hi, alphas, solver, variant, names, refs)
    if not stop:
        reason = f"ranked {len(selected)} (the rule keeps {stop_index}: {reason})"
    return {
        "selected": [names[j] for j in selected],
        "values": values,
        "path": np.asarray(path),
        "stop_reason": reason,
        "fuzzy": fuzzy,
        "details": {"stop_index": stop_index, "candidate_surface": areas, "n_alpha": int(n_alpha)},
    }
