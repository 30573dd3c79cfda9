"""The generalized symmetric eigenproblem `K phi = lambda M phi` in JAX.

JAX has no generalized `eigh`: `M` is reduced by its Cholesky factor,
`A = L^-1 K L^-T`, and the back-transformed vectors `phi = L^-T v` are
mass-normalized (`phi^T M phi = I`) by construction (Golub & Van Loan,
*Matrix Computations*, 4th ed., sec. 8.7.2). DOFs that carry no mass (the
rotations of a lumped-mass frame) are condensed out first; for massless DOFs
static (Guyan) condensation is exact: `phi_m = -K_mm^-1 K_mt phi_t`.

Sign convention: in each mode the component of largest magnitude is positive
(among near-equal largest components, within `SIGN_TIE_RTOL`, the first).
"""

from __future__ import annotations

import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np
from jaxtyping import Array, Float


#: Components within this relative distance of a mode's largest magnitude tie
#: for the sign convention (the antisymmetric modes of a symmetric structure
#: have two equal and opposite largest components, told apart by round-off
#: only); the first of them is made positive, so that every eigensolver
#: (LAPACK, `jnp.linalg.eigh`, Lanczos) gives the same sign.
SIGN_TIE_RTOL = 1e-6


def normalize_sign(phi: Float[Array, "dof mode"]) -> Float[Array, "dof mode"]:
    """Flip each column so that its largest-magnitude component is positive (ties: the first one)."""
    a = jnp.abs(phi)
    k = jnp.argmax(a >= (1.0 - SIGN_TIE_RTOL) * jnp.max(a, axis=0), axis=0)
    s = jnp.sign(phi[k, jnp.arange(phi.shape[1])])
    return phi * jnp.where(s == 0, 1.0, s)


def generalized_eigh(K: Float[Array, "dof dof"], M: Float[Array, "dof dof"]):
    """All eigenpairs of `K phi = lambda M phi` for a positive-definite `M`.

    **Returns:** `(lam, phi)`, eigenvalues ascending and mass-normalized
    eigenvectors as columns, sign-normalized.
    """
    L = jnp.linalg.cholesky(M)
    X = jsl.solve_triangular(L, K, lower=True)  # L^-1 K
    A = jsl.solve_triangular(L, X.T, lower=True)  # L^-1 K L^-T
    A = 0.5 * (A + A.T)
    lam, V = jnp.linalg.eigh(A)
    phi = jsl.solve_triangular(L.T, V, lower=False)
    return lam, normalize_sign(phi)


def condensation_sets(n: int, massless: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Index arrays `(t, m)` of the DOFs with mass and of the massless ones."""
    m = np.asarray(sorted(massless), dtype=np.int64)
    t = np.setdiff1d(np.arange(n), m)
    return t, m


def condensed_eigh(K, M, massless: tuple[int, ...] = ()):
    """Eigenpairs of `K phi = lambda M phi` where `M` may be zero on `massless` DOFs.

    **Arguments:** `massless` is static (a tuple of DOF indices whose rows of
    `M` are zero).

    **Returns:** `(lam, phi)` with `n - len(massless)` modes, `phi` on all
    `n` DOFs (the massless ones recovered by the condensation relation).
    """
    if not massless:
        return generalized_eigh(K, M)
    n = K.shape[0]
    t, m = condensation_sets(n, massless)
    Kmm = K[jnp.ix_(m, m)]
    Kmt = K[jnp.ix_(m, t)]
    G = -jsl.cho_solve(jsl.cho_factor(Kmm, lower=True), Kmt)  # phi_m = G phi_t
    Kred = K[jnp.ix_(t, t)] + Kmt.T @ G
    lam, phit = generalized_eigh(0.5 * (Kred + Kred.T), M[jnp.ix_(t, t)])
    phi = jnp.zeros((n, phit.shape[1]), K.dtype).at[t].set(phit).at[m].set(G @ phit)
    return lam, normalize_sign(phi)
