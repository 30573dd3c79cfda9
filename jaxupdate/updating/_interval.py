r"""Interval and fuzzy linear algebra for `S dp = b~` with a crisp `S` and an uncertain `b~`.

The reference paper's fuzzy localization solves, for every alpha-cut of the
fuzzy distance vector, a linear least-squares problem whose right side is an
interval vector (its eq. 19). This module gives the two solutions it may mean,
triangular fuzzy numbers and their alpha-cuts (all levels at once with
`jax.vmap`), and fuzzy-number areas.

**Exact hull** (default). For a full-column-rank `S` the least-squares
solutions `{S^+ b : b in [b_c - b_r, b_c + b_r]}` form a zonotope whose
interval hull is

$$dp_c = S^+ b_c, \qquad dp_r = |S^+|\, b_r$$

because each `b_i` enters each row of `S^+ b` once, so the extreme of row `k`
puts every `b_i` at the end that the sign of `(S^+)_{ki}` asks for. The
residual `b - S S^+ b = (I - P) b` has likewise the hull
`(I - P) b_c +- |I - P| b_r`. (Plain interval arithmetic `b~ - S dp~` would
count the spread of `b` twice.)

**Friedman, Ming & Kandel (1998) embedding** (option). With `S = S1 - S2`,
`S1 = max(S, 0)`, `S2 = max(-S, 0)`, the fuzzy system is replaced by the crisp
`2n` system

$$\begin{bmatrix} S_1 & S_2 \\ S_2 & S_1 \end{bmatrix}
\begin{bmatrix} \underline{x} \\ -\overline{x} \end{bmatrix} =
\begin{bmatrix} \underline{y} \\ -\overline{y} \end{bmatrix}$$

which decouples into `S x_c = y_c` and `|S| x_r = y_r`: the centre is the
hull's, the radius `|S|^{-1} y_r` (least squares: `|S|^+ y_r`) is narrower and
may be negative (a "weak" solution, not a fuzzy number).

A triangular fuzzy number `(a, m, b)` has the alpha-cuts
`[a + alpha (m - a), b - alpha (b - m)]` and the area
`integral_0^1 (upper - lower) d alpha = (b - a) / 2`.

References: Friedman, Ming & Kandel, "Fuzzy linear systems", *Fuzzy Sets and
Systems* 96 (1998) 201-209; Moore, Kearfott & Cloud, *Introduction to Interval
Analysis* (SIAM 2009), ch. 7; the reference paper's eqs. 10-20.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

#: Default number of alpha levels (0, 0.1, ..., 1), as in the paper's study.
DEFAULT_N_ALPHA = 11


def _pinv(S, rcond=None):
    S = jnp.asarray(S)
    if rcond is None:
        rcond = max(S.shape) * jnp.finfo(S.dtype).eps
    return jnp.linalg.pinv(S, rtol=rcond)


def interval_lstsq(S, b_c, b_r) -> tuple[Float[Array, " param"], Float[Array, " param"]]:
    r"""Exact interval hull of the least-squares solutions of `S dp = b`, `b in [b_c +- b_r]`.

    **Arguments:**

    - `S`: `(row, param)` crisp matrix of full column rank.
    - `b_c`, `b_r`: `(row,)` centre and radius (`b_r >= 0`) of the right side,
      or `(..., row)` batches.

    **Returns:** `(dp_c, dp_r)` with `dp_c = S^+ b_c` and `dp_r = |S^+| b_r`
    (see the module notes), batched like `b_c`.
    """
    P = _pinv(S)
    return jnp.asarray(b_c) @ P.T, jnp.asarray(b_r) @ jnp.abs(P).T


def residual_hull(S, b_c, b_r) -> tuple[Float[Array, " row"], Float[Array, " row"]]:
    r"""Exact hull of the least-squares residuals `b - S S^+ b` over `b in [b_c +- b_r]`.

    **Returns:** `(e_c, e_r)`: `(I - P) b_c` and `|I - P| b_r` with
    `P = S S^+` the orthogonal projector on the range of `S`.
    """
    S = jnp.asarray(S)
    R = jnp.eye(S.shape[0], dtype=S.dtype) - S @ _pinv(S)
    return jnp.asarray(b_c) @ R.T, jnp.asarray(b_r) @ jnp.abs(R).T


def fmk_embedding(S) -> Float[Array, "2row 2param"]:
    """The Friedman-Ming-Kandel `2n` crisp matrix `[[S1, S2], [S2, S1]]` of a crisp `S`."""
    S = jnp.asarray(S)
    S1 = jnp.maximum(S, 0.0)
    S2 = jnp.maximum(-S, 0.0)
    return jnp.block([[S1, S2], [S2, S1]])


def fmk_solve(S, y_lower, y_upper) -> tuple[Float[Array, " param"], Float[Array, " param"]]:
    r"""Solve the fuzzy (interval) system `S x = y` by the Friedman-Ming-Kandel embedding.

    The embedded system of the module notes is solved as written (by least
    squares when `S` is rectangular), then `x_lower = X[:n]`,
    `x_upper = -X[n:]`. For a square `S` this reproduces Friedman, Ming &
    Kandel (1998); a lower end above the upper one means a weak solution.

    **Arguments:**

    - `S`: `(row, param)` crisp matrix.
    - `y_lower`, `y_upper`: `(..., row)` ends of the right side.

    **Returns:** `(x_lower, x_upper)`, `(..., param)`.
    """
    S = jnp.asarray(S)
    n = S.shape[1]
    E = fmk_embedding(S)
    Y = jnp.concatenate([jnp.asarray(y_lower), -jnp.asarray(y_upper)], axis=-1)
    X = Y @ _pinv(E).T
    return X[..., :n], -X[..., n:]


def fmk_lstsq(S, b_c, b_r) -> tuple[Float[Array, " param"], Float[Array, " param"]]:
    """The FMK solution in centre-radius form, `(x_c, x_r)`; `x_r` may be negative (weak solution)."""
    lo, hi = fmk_solve(S, jnp.asarray(b_c) - jnp.asarray(b_r), jnp.asarray(b_c) + jnp.asarray(b_r))
    return 0.5 * (lo + hi), 0.5 * (hi - lo)


# ---------------------------------------------------------------------------
# Triangular fuzzy numbers
# ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class TriangularFuzzy:
    """Triangular fuzzy numbers `(lower, peak, upper)`, elementwise arrays of one shape.

    The membership rises linearly from 0 at `lower` to 1 at `peak` and falls to
    0 at `upper` (the paper's Fig. 1); a crisp number has all three equal.
    """

    lower: np.ndarray
    peak: np.ndarray
    upper: np.ndarray

    @classmethod
    def symmetric(cls, centre, half_width) -> "TriangularFuzzy":
        c = np.asarray(centre, dtype=np.float64)
        h = np.abs(np.asarray(half_width, dtype=np.float64)) * np.ones_like(c)
        return cls(c - h, c, c + h)

    @classmethod
    def crisp(cls, value) -> "TriangularFuzzy":
        v = np.asarray(value, dtype=np.float64)
        return cls(v, v, v)

    def __sub__(self, other) -> "TriangularFuzzy":
        # Fuzzy minus crisp (the paper's eqs. 17-18, the model's values as crisp fuzzy numbers).
        o = np.asarray(other, dtype=np.float64)
        return TriangularFuzzy(self.lower - o, self.peak - o, self.upper - o)

    def cuts(self, alphas) -> tuple[np.ndarray, np.ndarray]:
        """Alpha-cuts `(lower, upper)`, `(alpha, ...)` each."""
        lo, hi = alpha_cuts(self.lower, self.peak, self.upper, jnp.asarray(alphas))
        return np.asarray(lo), np.asarray(hi)

    @property
    def area(self) -> np.ndarray:
        return 0.5 * (self.upper - self.lower)


def alpha_levels(n_alpha: int = DEFAULT_N_ALPHA) -> np.ndarray:
    """`n_alpha` equally spaced levels from 0 (the support) to 1 (the peak)."""
    if int(n_alpha) < 2:
        raise ValueError(f"n_alpha: at least 2 alpha levels are needed, got {n_alpha}")
    return np.linspace(0.0, 1.0, int(n_alpha))


@jax.jit
def alpha_cuts(lower, peak, upper, alphas):
    """Alpha-cuts of triangular fuzzy numbers at every level at once (`vmap` over `alphas`).

    **Returns:** `(lower, upper)` with a leading `alpha` axis.
    """

    def one(a):
        return lower + a * (peak - lower), upper - a * (upper - peak)

    return jax.vmap(one)(alphas)


def fuzzy_area(alphas, lower, upper):
    r"""Area of fuzzy numbers from their alpha-cuts, $\int_0^1 (\overline{x} - \underline{x})\, d\alpha$.

    Trapezoidal rule over the levels (exact for triangular numbers, whose cut
    widths are linear in alpha).

    **Arguments:** `alphas` `(alpha,)` ascending; `lower`, `upper` `(alpha, ...)`.
    """
    w = jnp.asarray(upper) - jnp.asarray(lower)
    a = jnp.asarray(alphas)
    da = jnp.diff(a).reshape((-1,) + (1,) * (w.ndim - 1))
    return jnp.sum(0.5 * (w[1:] + w[:-1]) * da, axis=0)


def fuzzy_lstsq(S, lower, upper, alphas, *, solver: str = "hull"):
    """Interval least-squares solution of `S dp~ = b~` at every alpha-cut at once.

    **Arguments:**

    - `S`: `(row, param)` crisp matrix.
    - `lower`, `upper`: `(alpha, row)` alpha-cuts of `b~` (from `alpha_cuts`).
    - `alphas`: `(alpha,)` the levels.
    - `solver`: `"hull"` (exact hull, `interval_lstsq`) or `"fmk"` (the
      Friedman-Ming-Kandel embedding, `fmk_solve`).

    **Returns:** `(dp_lower, dp_upper, e_lower, e_upper)`: the cuts of the
    correction parameters `(alpha, param)` and of the residual
    `b~ - S dp~` `(alpha, row)`; the residual is the exact hull of the
    least-squares residual for `"hull"` and `b~ - S dp~` evaluated with the
    embedding's cuts (interval arithmetic) for `"fmk"`.
    """
    if solver not in ("hull", "fmk"):
        raise ValueError(f"solver must be 'hull' or 'fmk', got {solver!r}")
    lower = jnp.asarray(lower)
    upper = jnp.asarray(upper)
    b_c, b_r = 0.5 * (lower + upper), 0.5 * (upper - lower)
    S = jnp.asarray(S)
    if solver == "hull":
        x_c, x_r = jax.vmap(lambda c, r: interval_lstsq(S, c, r))(b_c, b_r)
        e_c, e_r = jax.vmap(lambda c, r: residual_hull(S, c, r))(b_c, b_r)
    else:
        x_c, x_r = jax.vmap(lambda c, r: fmk_lstsq(S, c, r))(b_c, b_r)
        e_c = b_c - x_c @ S.T
        e_r = b_r + jnp.abs(x_r) @ jnp.abs(S).T
    return x_c - x_r, x_c + x_r, e_c - e_r, e_c + e_r
