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


#: The shift of the inverted pencil in units of the largest `K_ii / M_ii` off the stiff DOFs (`_host`'s
#: `rayleigh_scale`): positive, so that `K + s M` is definite with rigid-body modes, and small, so that it
#: costs the low modes no digits (`inverted_eigh`).
INVERSE_SHIFT = 1e-6


def inverted_eigh(K: Float[Array, "dof dof"], M: Float[Array, "dof dof"], stiff: tuple[int, ...]):
    r"""The eigenpairs of `K phi = lambda M phi` where `stiff` DOFs hold penalty springs with mass.

    A joint that is nominally rigid is a spring `k_0 = 1e7 a` on a DOF that
    carries the element end's inertia (`_joints`). Its own mode sits at
    `k_0 / m`, far above the spectrum, and the Cholesky reduction by `M`
    (`generalized_eigh`) resolves every eigenvalue only to `eps k_0 / m`:
    about 7 digits of the fundamental lost on the tests' frame. The inverted
    pencil `M x = mu (K + s M) x`, `mu = 1 / (lambda + s)`, reduced by the
    Cholesky factor of `K + s M`, puts the stiff modes at `mu ~ m / k_0`,
    next to zero, and resolves the low modes to `eps mu_max`, `mu_max = 1 /
    (lambda_min + s)`: the relative error of `lambda_i` is about `eps
    (lambda_i + s)^2 / (s lambda_i)` with rigid-body modes, `eps lambda_i /
    lambda_1` without (Parlett, *The Symmetric Eigenvalue Problem*, 1998,
    sec. 15.2, on the choice of the matrix to factor). `s = INVERSE_SHIFT
    max K_ii / M_ii` (off the stiff DOFs) keeps `K + s M` definite with
    rigid-body modes and costs the low modes at most a few digits of the
    dozen left. The top `len(stiff)` modes, the stiff DOFs' own, are dropped.

    **Returns:** `(lam, phi)` of the `n - len(stiff)` lowest modes, ascending,
    mass-normalized, sign-normalized.
    """
    n = K.shape[0]
    kd, md = jnp.diag(K), jnp.diag(M)
    off = np.ones(n, dtype=bool)
    off[list(stiff)] = False
    ratio = jnp.where(md[off] > 0, kd[off] / jnp.where(md[off] > 0, md[off], 1.0), 0.0)
    s = INVERSE_SHIFT * jnp.max(ratio)
    L = jnp.linalg.cholesky(K + s * M)
    X = jsl.solve_triangular(L, M, lower=True)
    A = jsl.solve_triangular(L, X.T, lower=True)  # L^-1 M L^-T
    mu, V = jnp.linalg.eigh(0.5 * (A + A.T))
    keep = n - len(stiff)
    mu, V = mu[::-1][:keep], V[:, ::-1][:, :keep]
    x = jsl.solve_triangular(L.T, V, lower=False)
    return 1.0 / mu - s, normalize_sign(x / jnp.sqrt(mu))


def condensation_sets(n: int, massless: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Index arrays `(t, m)` of the DOFs with mass and of the massless ones."""
    m = np.asarray(sorted(massless), dtype=np.int64)
    t = np.setdiff1d(np.arange(n), m)
    return t, m


def condensed_eigh(K, M, massless: tuple[int, ...] = (), stiff: tuple[int, ...] = ()):
    """Eigenpairs of `K phi = lambda M phi` where `M` may be zero on `massless` DOFs.

    **Arguments:** `massless` is static (a tuple of DOF indices whose rows of
    `M` are zero); `stiff` (static): DOFs with mass held by penalty springs,
    solved by `inverted_eigh`.

    **Returns:** `(lam, phi)` with `n - len(massless) - len(stiff)` modes,
    `phi` on all `n` DOFs (the massless ones recovered by the condensation
    relation).
    """
    n = K.shape[0]
    t, m = condensation_sets(n, massless)
    st = tuple(int(i) for i in np.searchsorted(t, np.asarray(sorted(stiff), dtype=np.int64)))

    def solve(K_, M_):
        return inverted_eigh(K_, M_, st) if st else generalized_eigh(K_, M_)

    if not massless:
        return solve(K, M)
    Kmm = K[jnp.ix_(m, m)]
    Kmt = K[jnp.ix_(m, t)]
    G = -jsl.cho_solve(jsl.cho_factor(Kmm, lower=True), Kmt)  # phi_m = G phi_t
    Kred = K[jnp.ix_(t, t)] + Kmt.T @ G
    lam, phit = solve(0.5 * (Kred + Kred.T), M[jnp.ix_(t, t)])
    phi = jnp.zeros((n, phit.shape[1]), K.dtype).at[t].set(phit).at[m].set(G @ phit)
    return lam, normalize_sign(phi)
