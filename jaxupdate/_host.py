"""Host kernels of the eigensolve and of Nelson's pinned solves (numpy/scipy).

JAX on CPU has no subset eigensolver (`jnp.linalg.eigh` computes every mode;
`subset_by_index` is TPU-only) and no banded or sparse LU. These kernels run
on the host, called from JAX through `jax.pure_callback` (`_nelson`,
`_sparse`), and are the default on a CPU backend; the pure-JAX path
(`solver="jax"`) remains for accelerators.

- `DenseProblem`: `K`, `M` as dense arrays. Modes by LAPACK's subset
  eigensolver (`scipy.linalg.eigh(..., subset_by_index=...)`, `?sygvx`) with
  static condensation of massless DOFs as in `_eigen.condensed_eigh`. The
  pinned systems of Nelson's method are solved by a banded LU (`?gbsv`) after
  a reverse Cuthill-McKee ordering of the pattern of `K`, `M` (Cuthill &
  McKee 1969; George & Liu 1981) when the bandwidth is small, otherwise by a
  dense LU.
- `SparseProblem` (in `_sparse`) has the same methods on `scipy.sparse`
  matrices.

`scale`: the cluster test needs the size of the spectrum, `max |lambda|`, to
set its absolute floor, which a subset eigensolve does not give. The kernels
return `max_i K_ii / M_ii` over the DOFs with mass instead: a Rayleigh
quotient, hence a lower bound of `lambda_max` (for the condensed problem, of
the diagonal of the condensed stiffness), in practice within a small factor
of it, which is all an order-of-magnitude floor needs.
"""

from __future__ import annotations

import hashlib

import numpy as np
import scipy.linalg
import scipy.sparse
from scipy.linalg.lapack import dgbsv
from scipy.sparse.csgraph import reverse_cuthill_mckee

from ._eigen import SIGN_TIE_RTOL

#: Use the banded LU when `(2 b + 1) * BAND_RATIO <= n` (half-bandwidth `b`).
BAND_RATIO = 4
_PLANS: dict = {}
_MAX_PLANS = 32


def sign_normalize(phi: np.ndarray) -> np.ndarray:
    """`_eigen.normalize_sign` in numpy: the largest-magnitude component positive (ties: the first one)."""
    a = np.abs(phi)
    k = np.argmax(a >= (1.0 - SIGN_TIE_RTOL) * a.max(axis=0), axis=0)
    s = np.sign(phi[k, np.arange(phi.shape[1])])
    return phi * np.where(s == 0, 1.0, s)


def condensation_sets(n: int, massless) -> tuple[np.ndarray, np.ndarray]:
    m = np.asarray(sorted(massless), dtype=np.int64)
    return np.setdiff1d(np.arange(n), m), m


def rayleigh_scale(kdiag: np.ndarray, mdiag: np.ndarray) -> float:
    """`max_i k_ii / m_ii` over the DOFs with mass (a lower bound of `lambda_max`)."""
    has = mdiag > 0
    if not np.any(has):
        return 1.0
    return float(max(np.max(kdiag[has] / mdiag[has]), np.finfo(float).tiny))


class _BandPlan:
    """RCM permutation and band indexing of one sparsity pattern."""

    def __init__(self, mask: np.ndarray):
        n = mask.shape[0]
        self.n = n
        graph = scipy.sparse.csr_matrix(mask | mask.T)
        perm = np.asarray(reverse_cuthill_mckee(graph, symmetric_mode=True), dtype=np.int64)
        inv = np.empty_like(perm)
        inv[perm] = np.arange(n)
        r, c = np.nonzero(mask)
        b = int(np.max(np.abs(inv[r] - inv[c]))) if r.size else 0
        self.perm, self.inv, self.b = perm, inv, b
        self.banded = (2 * b + 1) * BAND_RATIO <= n
        if self.banded:
            # every (i, j) of the band of the permuted matrix: source in the
            # original matrix, destination in LAPACK band storage
            # band storage ab[b + i - j, j] = A[i, j]; slots outside the matrix read a zero appended at n * n
            j = np.arange(n)
            i = j[None, :] + (np.arange(2 * b + 1) - b)[:, None]
            inside = (i >= 0) & (i < n)
            ic = np.clip(i, 0, n - 1)
            self.src = np.where(inside, perm[ic] * n + perm[j][None, :], n * n).ravel()

    def to_band(self, A: np.ndarray) -> np.ndarray:
        flat = np.concatenate([A.ravel(), [0.0]])
        return flat.take(self.src).reshape(2 * self.b + 1, self.n)


def band_plan(K: np.ndarray, M: np.ndarray) -> _BandPlan:
    """The (cached) banded-solve plan of the pattern of `K`, `M`."""
    mask = (K != 0) | (M != 0)
    key = (mask.shape[0], hashlib.blake2b(np.packbits(mask).tobytes(), digest_size=16).digest())
    plan = _PLANS.get(key)
    if plan is None:
        if len(_PLANS) >= _MAX_PLANS:
            _PLANS.pop(next(iter(_PLANS)))
        plan = _PLANS[key] = _BandPlan(mask)
    return plan


class DenseProblem:
    """`K phi = lambda M phi` with dense `K`, `M` on the host."""

    def __init__(self, K, M, massless=()):
        self.K = np.asarray(K, dtype=np.float64)
        self.M = np.asarray(M, dtype=np.float64)
        self.n = self.K.shape[0]
        self.massless = tuple(massless)
        self._plan = None

    def eigs(self, count: int):
        """The lowest `count` eigenpairs `(lam, phi, scale)`, `phi` mass-normalized, sign-normalized."""
        K, M, n = self.K, self.M, self.n
        sub = [0, count - 1]
        if self.massless:
            t, m = condensation_sets(n, self.massless)
            Kmt = K[np.ix_(m, t)]
            G = -scipy.linalg.cho_solve(scipy.linalg.cho_factor(K[np.ix_(m, m)], lower=True), Kmt)
            Kr = K[np.ix_(t, t)] + Kmt.T @ G
            Kr = 0.5 * (Kr + Kr.T)
            Mt = M[np.ix_(t, t)]
            lam, pt = scipy.linalg.eigh(Kr, Mt, subset_by_index=sub, check_finite=False)
            phi = np.zeros((n, count))
            phi[t], phi[m] = pt, G @ pt
            scale = rayleigh_scale(np.diag(Kr), np.diag(Mt))
        else:
            lam, phi = scipy.linalg.eigh(K, M, subset_by_index=sub, check_finite=False)
            scale = rayleigh_scale(np.diag(K), np.diag(M))
        return lam, sign_normalize(phi), scale

    def mass_times(self, x: np.ndarray) -> np.ndarray:
        return self.M @ x

    def solve_pinned(self, lam: np.ndarray, pins: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """`x_i = A_i^-1 P_i rhs_i` per mode `i`: `A_i` is `K - lam_i M` with row and column
        `pins[i]` replaced by the identity, `P_i` zeroes entry `pins[i]` (so `x_i[pins[i]] = 0`).

        **Arguments:** `lam`, `pins`: `(mode,)`; `rhs`: `(mode, dof, r)`. **Returns:** `(mode, dof, r)`.
        """
        if self._plan is None:
            self._plan = band_plan(self.K, self.M)
        plan = self._plan
        out = np.empty(rhs.shape, dtype=np.float64)
        if plan.banded:
            b, n = plan.b, self.n
            abK, abM = plan.to_band(self.K), plan.to_band(self.M)
            ab = np.zeros((3 * b + 1, n))  # LAPACK's gbsv storage: b extra rows for the fill of pivoting
            for i, (lam_i, k) in enumerate(zip(lam, pins)):
                kp = int(plan.inv[k])
                band = ab[b:]
                np.multiply(abM, -lam_i, out=band)
                band += abK
                ab[:b] = 0.0
                j = np.arange(max(0, kp - b), min(n, kp + b + 1))
                band[b + kp - j, j] = 0.0  # row kp
                band[:, kp] = 0.0  # column kp
                band[b, kp] = 1.0
                r = rhs[i][plan.perm]
                r[kp] = 0.0
                _, _, x, info = dgbsv(b, b, ab, r, overwrite_ab=1, overwrite_b=1)
                if info != 0:
                    raise np.linalg.LinAlgError(f"pinned K - lambda M is singular (mode {i}, LAPACK info {info})")
                out[i] = x[plan.inv]
        else:
            for i, (lam_i, k) in enumerate(zip(lam, pins)):
                A = self.K - lam_i * self.M
                A[k, :] = 0.0
                A[:, k] = 0.0
                A[k, k] = 1.0
                r = np.array(rhs[i], dtype=np.float64)
                r[k] = 0.0
                lu = scipy.linalg.lu_factor(A, overwrite_a=True, check_finite=False)
                out[i] = scipy.linalg.lu_solve(lu, r, overwrite_b=True, check_finite=False)
        return out


def adjoint_rhs(problem, phi: np.ndarray, pins: np.ndarray, sensors: np.ndarray) -> np.ndarray:
    """Right sides `[E_s, M phi_i]` of the sensor-row (adjoint) form of Nelson's method, `(mode, dof, s + 1)`."""
    n, n_modes = phi.shape
    ns = len(sensors)
    rhs = np.zeros((n_modes, n, ns + 1))
    rhs[:, sensors, np.arange(ns)] = 1.0
    rhs[:, :, ns] = problem.mass_times(phi).T
    return rhs


def modes_and_adjoint(problem, count: int, which: np.ndarray, sensors: np.ndarray):
    """Host side of the sensor-row Nelson: modes `0..count-1` and `W_i = A_i^-1 P_i [E_s, M phi_i]`.

    **Returns:** `(lam, phi, scale, W)`: `(count,)`, `(dof, count)`, `()` and
    `(mode, dof, sensor + 1)`.
    """
    lam, phi, scale = problem.eigs(count)
    pw = phi[:, which]
    pins = np.argmax(np.abs(pw), axis=0)
    W = problem.solve_pinned(lam[which], pins, adjoint_rhs(problem, pw, pins, sensors))
    return lam, phi, np.float64(scale), W
