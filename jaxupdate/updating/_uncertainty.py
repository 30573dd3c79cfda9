r"""The uncertainty of fitted parameters, from the SVD of the whitened Jacobian.

With whitened residuals `r(theta)` (unit variance per row under the stated
noise) and `J = dr/dtheta` at the solution, the Gauss-Newton covariance of
`theta` is `(J^T J)^{-1}` (Friswell & Mottershead 1995, ch. 7). Forming
`J^T J` squares the condition number and turns a direction the data cannot
see into a round-off eigenvalue of either sign (-1.7e-13 on a portal frame
fitted for `C1.EA`, `C1.rhoA` and `C1.A`, where `A` scales axial stiffness
and mass together and so equals the sum of the other two), whose
pseudo-inverse then prints confident standard deviations. Here the
covariance comes from the thin SVD `J = U S V^T` (Golub & Van Loan 2013,
sec. 5.5):

- the numerical rank `r` counts the singular values above
  `RANK_RTOL * s_max`; the condition number is `s_max / s_min`
  (infinite for a zero `s_min`);
- the identifiable part of the covariance is `V_r S_r^{-2} V_r^T`;
- the right singular vectors of the other singular values span the null
  space: the combinations of parameters the data cannot see. Each is named
  in the contract's parameters, `dp = D v` with `D = dp/dtheta`, scaled to a
  largest coefficient of 1;
- a parameter with a component in the null space has no finite variance: its
  standard deviation is `inf` and its covariance row NaN. A parameter
  orthogonal to the null space is an *estimable function* (Searle 1971,
  ch. 5) and keeps the finite variance of the identifiable part.

In the contract's units, `cov(p) = D cov(theta) D` (the linearized map
`p(theta)`).

References: Friswell & Mottershead, *Finite Element Model Updating in
Structural Dynamics* (1995); Golub & Van Loan, *Matrix Computations*, 4th ed.
(2013); Searle, *Linear Models* (1971).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from ..base._constants import ILL_CONDITIONED, NULL_COMPONENT_RTOL, RANK_RTOL


@dataclasses.dataclass(frozen=True)
class Uncertainty:
    """What the data say about the precision of fitted parameters.

    **Fields:**

    - `covariance`: `(k, k)` in the contract's units; NaN in the rows and
      columns of parameters that are not determined (diagonal `inf`).
    - `std`: `(k,)` standard deviations; `inf` where not determined, NaN when
      the Jacobian itself is not finite.
    - `rank`: numerical rank of the whitened Jacobian (`None` when it is not finite).
    - `condition`: `s_max / s_min` (`inf` for rank deficiency, NaN when unknown).
    - `singular_values`: of the whitened Jacobian, descending.
    - `unidentifiable`: the parameter combinations the data cannot see, in words
      (one per null-space direction, e.g. `"C1.EA + C1.rhoA - C1.A"`).
    - `reasons`: per parameter, `None` when its std is meant, else why it is not determined.
    - `warnings`: sentences for tables, JSON and report.
    """

    covariance: np.ndarray
    std: np.ndarray
    rank: int | None
    condition: float
    singular_values: np.ndarray
    unidentifiable: tuple[str, ...]
    reasons: tuple[str | None, ...]
    warnings: tuple[str, ...]


def combination(names: Sequence[str], coeffs: np.ndarray) -> str:
    """A direction in parameter space in words, its largest coefficient scaled to 1 (sign: first one positive)."""
    c = np.asarray(coeffs, dtype=np.float64)
    big = float(np.max(np.abs(c))) if c.size else 0.0
    if not big > 0.0:
        return "0"
    c = c / big
    keep = [j for j in range(c.size) if abs(c[j]) > NULL_COMPONENT_RTOL]
    if c[keep[0]] < 0.0:
        c = -c
    terms = []
    for n, j in enumerate(keep):
        a = c[j]
        mag = "" if abs(abs(a) - 1.0) < 1e-6 else f"{abs(a):.3g} "
        sign = ("- " if a < 0 else "") if n == 0 else ("- " if a < 0 else "+ ")
        terms.append(f"{sign}{mag}{names[j]}")
    return " ".join(terms)


def parameter_uncertainty(J, D, names: Sequence[str]) -> Uncertainty:
    """The covariance and standard deviations of fitted parameters (module notes).

    **Arguments:**

    - `J`: `(rows, k)` Jacobian of the whitened residual with respect to the
      fitted variables `theta`.
    - `D`: `(k,)` the derivatives `dp/dtheta` of the contract's parameters.
    - `names`: the `k` parameter names.

    **Returns:** an `Uncertainty`.
    """
    J = np.asarray(J, dtype=np.float64)
    D = np.asarray(D, dtype=np.float64)
    names = tuple(names)
    k = len(names)
    if J.ndim != 2 or J.shape[1] != k or D.shape != (k,):
        raise ValueError(f"J: expected shape (rows, {k}) and D ({k},), got {J.shape} and {D.shape}")
    if k == 0:
        empty = np.zeros((0, 0))
        return Uncertainty(empty, np.zeros(0), 0, float("nan"), np.zeros(0), (), (), ())
    if not (np.all(np.isfinite(J)) and np.all(np.isfinite(D))):
        # A paired mode in a cluster of close eigenvalues: its shape derivative
        # does not exist, and so neither does the covariance.
        why = "not determined: the Jacobian is not finite at the solution (a paired mode in a cluster of close eigenvalues)"
        return Uncertainty(
            covariance=np.full((k, k), np.nan), std=np.full(k, np.nan), rank=None, condition=float("nan"),
            singular_values=np.full(min(J.shape), np.nan), unidentifiable=(), reasons=(why,) * k,
            warnings=("the standard deviations are " + why,),
        )
    # (a full V only when there are fewer rows than parameters: U stays thin)
    _, s, Vt = np.linalg.svd(J, full_matrices=J.shape[0] < k)
    s_full = np.zeros(k)
    s_full[: s.size] = s  # fewer rows than parameters: the missing singular values are zero
    s_max = float(s_full[0])
    live = s_full > RANK_RTOL * s_max if s_max > 0.0 else np.zeros(k, dtype=bool)
    rank = int(np.sum(live))
    condition = float(s_max / s_full[-1]) if s_full[-1] > 0.0 else float("inf")
    V = Vt.T
    Vr, Vn = V[:, live], V[:, ~live]
    cov_t = (Vr / s_full[live] ** 2) @ Vr.T
    cov = D[:, None] * cov_t * D[None, :]
    # The null space in the contract's parameters: a direction v in theta is
    # the change D v in p. A parameter is determined when its own axis is
    # orthogonal to the null space (relative to that space's largest component).
    null_p = D[:, None] * Vn
    undetermined = np.zeros(k, dtype=bool)
    combos = []
    for j in range(Vn.shape[1]):
        col = Vn[:, j]
        undetermined |= np.abs(col) > NULL_COMPONENT_RTOL * float(np.max(np.abs(col)))
        combos.append(combination(names, null_p[:, j]))
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    std[undetermined] = np.inf
    cov[undetermined, :] = np.nan
    cov[:, undetermined] = np.nan
    cov[undetermined, undetermined] = np.inf
    warns = []
    reasons: list[str | None] = [None] * k
    if combos:
        warns.append(
            f"the whitened Jacobian has rank {rank} of {k} (condition number {condition:.3g}): the data cannot see "
            + "; ".join(combos)
            + f"; no standard deviation is given for {', '.join(n for n, u in zip(names, undetermined) if u)}"
        )
        for j in np.nonzero(undetermined)[0]:
            reasons[j] = "not determined: the data cannot see " + "; ".join(
                c for c, col in zip(combos, Vn.T) if abs(col[j]) > NULL_COMPONENT_RTOL * float(np.max(np.abs(col)))
            )
    elif condition > ILL_CONDITIONED:
        weak = combination(names, D * V[:, -1])
        warns.append(
            f"the whitened Jacobian is ill-conditioned (condition number {condition:.3g} > {ILL_CONDITIONED:g}): "
            f"the combination {weak} is poorly determined"
        )
    return Uncertainty(
        covariance=cov, std=std, rank=rank, condition=condition, singular_values=s_full,
        unidentifiable=tuple(combos), reasons=tuple(reasons), warnings=tuple(warns),
    )
