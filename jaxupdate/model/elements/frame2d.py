"""Euler-Bernoulli plane frame element (u, v, theta per node).

Local DOF order `(u1, v1, t1, u2, v2, t2)`; the global matrices follow from the
rotation `T = diag(R, R)`, `R = [[c, s, 0], [-s, c, 0], [0, 0, 1]]`, as
`K = T^T K_local T` (Przemieniecki, *Theory of Matrix Structural Analysis*,
1968, ch. 5 and 11). The stiffness is returned in two parts, axial (scaled by
`EA`) and bending (scaled by `EI`), so that the affine parameters `EA`, `EI`,
`rhoA` and `A` of the contract are exact linear combinations of element
matrices.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

_U = jnp.array([0, 3])
_B = jnp.array([1, 2, 4, 5])


def frame2d_local_matrices(length: Float[Array, ""]) -> tuple[Array, Array, Array, Array]:
    """Unit local matrices of one element of length `L`.

    **Returns:** `(k_axial, k_bending, m_axial, m_bending)`, each 6 x 6, for
    `EA = 1`, `EI = 1`, `rhoA = 1`; the consistent mass (Archer 1963) is
    `rhoA (m_axial + m_bending)`.
    """
    L = length
    ka = jnp.zeros((6, 6)).at[jnp.ix_(_U, _U)].set(jnp.array([[1.0, -1.0], [-1.0, 1.0]]) / L)
    kb_local = jnp.array(
        [
            [12.0, 6.0 * L, -12.0, 6.0 * L],
            [6.0 * L, 4.0 * L**2, -6.0 * L, 2.0 * L**2],
            [-12.0, -6.0 * L, 12.0, -6.0 * L],
            [6.0 * L, 2.0 * L**2, -6.0 * L, 4.0 * L**2],
        ]
    ) / L**3
    kb = jnp.zeros((6, 6)).at[jnp.ix_(_B, _B)].set(kb_local)
    ma = jnp.zeros((6, 6)).at[jnp.ix_(_U, _U)].set(jnp.array([[2.0, 1.0], [1.0, 2.0]]) * L / 6.0)
    mb_local = jnp.array(
        [
            [156.0, 22.0 * L, 54.0, -13.0 * L],
            [22.0 * L, 4.0 * L**2, 13.0 * L, -3.0 * L**2],
            [54.0, 13.0 * L, 156.0, -22.0 * L],
            [-13.0 * L, -3.0 * L**2, -22.0 * L, 4.0 * L**2],
        ]
    ) * L / 420.0
    mb = jnp.zeros((6, 6)).at[jnp.ix_(_B, _B)].set(mb_local)
    return ka, kb, ma, mb


def _rotation(c, s):
    R = jnp.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    Z = jnp.zeros((3, 3))
    return jnp.block([[R, Z], [Z, R]])


def _one_element(xy_i, xy_j, EA, EI, rhoA, lumped: bool):
    d = xy_j - xy_i
    L = jnp.sqrt(d @ d)
    c, s = d[0] / L, d[1] / L
    T = _rotation(c, s)
    ka, kb, ma, mb = frame2d_local_matrices(L)
    k_axial = EA * (T.T @ ka @ T)
    k_bending = EI * (T.T @ kb @ T)
    if lumped:
        # Half the element's mass on each end node's translations, no rotary
        # inertia: rotation-invariant, so no transformation is needed.
        m = jnp.diag(jnp.array([1.0, 1.0, 0.0, 1.0, 1.0, 0.0])) * (rhoA * L / 2.0)
    else:
        m = rhoA * (T.T @ (ma + mb) @ T)
    return k_axial, k_bending, m


@functools.partial(jax.jit, static_argnames="lumped")
def frame2d_element_matrices(
    xy_i: Float[Array, "elem 2"],
    xy_j: Float[Array, "elem 2"],
    EA: Float[Array, " elem"],
    EI: Float[Array, " elem"],
    rhoA: Float[Array, " elem"],
    lumped: bool = False,
) -> tuple[Float[Array, "elem 6 6"], Float[Array, "elem 6 6"], Float[Array, "elem 6 6"]]:
    """Global element matrices of all elements at once (vmapped).

    **Arguments:** end-node coordinates, axial stiffness `EA`, bending stiffness
    `EI` and mass per length `rhoA` of every element; `lumped` selects the
    lumped (translational) mass instead of the consistent one.

    **Returns:** `(k_axial, k_bending, m)` in global coordinates, `(elem, 6, 6)`.
    """
    return jax.vmap(lambda a, b, ea, ei, ra: _one_element(a, b, ea, ei, ra, lumped))(xy_i, xy_j, EA, EI, rhoA)
