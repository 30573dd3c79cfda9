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
  a reverse Cuthill-McKee ordering of the pattern of `K`, `M` (`band_ordering`)
  when the bandwidth is small, otherwise by a dense LU.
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

from ._eigen import INVERSE_SHIFT, SIGN_TIE_RTOL, condensation_sets
from ..base._errors import NumericalError

#: Use the banded LU when `(2 b + 1) * BAND_RATIO <= n` (half-bandwidth `b`).
BAND_RATIO = 4
#: Starting vertices tried by `band_ordering`.
BAND_SEARCH = 400
_PLANS: dict = {}
_MAX_PLANS = 32


def sign_normalize(phi: np.ndarray) -> np.ndarray:
    """`_eigen.normalize_sign` in numpy: the largest-magnitude component positive (ties: the first one)."""
    a = np.abs(phi)
    k = np.argmax(a >= (1.0 - SIGN_TIE_RTOL) * a.max(axis=0), axis=0)
    s = np.sign(phi[k, np.arange(phi.shape[1])])
    return phi * np.where(s == 0, 1.0, s)


def rayleigh_scale(kdiag: np.ndarray, mdiag: np.ndarray, stiff=()) -> float:
    """`max_i k_ii / m_ii` over the DOFs with mass (a lower bound of `lambda_max`), the `stiff` DOFs left
    out (their own modes are no part of the spectrum the solvers return: `host_eigh`)."""
    has = mdiag > 0
    has[list(stiff)] = False
    if not np.any(has):
        return 1.0
    return float(max(np.max(kdiag[has] / mdiag[has]), np.finfo(float).tiny))


def _half_bandwidth(perm: np.ndarray, r: np.ndarray, c: np.ndarray) -> int:
    inv = np.empty_like(perm)
    inv[perm] = np.arange(perm.size)
    return int(np.max(np.abs(inv[r] - inv[c]))) if r.size else 0


def _cuthill_mckee(graph: scipy.sparse.csr_matrix, degree: np.ndarray, start: int) -> np.ndarray | None:
    """Cuthill-McKee order from `start` (neighbours by increasing degree), reversed; `None` if not connected."""
    n = degree.size
    seen = np.zeros(n, dtype=bool)
    seen[start] = True
    order = [start]
    k = 0
    while k < len(order):
        v = order[k]
        k += 1
        nb = graph.indices[graph.indptr[v] : graph.indptr[v + 1]]
        nb = nb[~seen[nb]]
        if nb.size:
            nb = nb[np.argsort(degree[nb], kind="stable")]
            seen[nb] = True
            order.extend(nb.tolist())
    return np.asarray(order[::-1], dtype=np.int64) if len(order) == n else None


def band_ordering(mask: np.ndarray) -> tuple[np.ndarray, int]:
    """A bandwidth-reducing permutation of a symmetric pattern, and its half-bandwidth.

    Reverse Cuthill-McKee (Cuthill & McKee 1969; George & Liu 1981) depends
    on its starting vertex; scipy's picks one, and on the frames here a
    search over starting vertices finds narrower bands (the bundled frame:
    half-bandwidth 17 instead of 22, which makes each banded LU and solve
    about 1.3-1.7 times cheaper). Every vertex is tried up to `BAND_SEARCH`
    vertices (0.3 s for the bundled frame's 222), else `BAND_SEARCH`
    candidates: the farthest from a minimum-degree vertex (pseudo-peripheral)
    and an even spread. The plan is cached per pattern.
    """
    n = mask.shape[0]
    graph = scipy.sparse.csr_matrix(mask | mask.T)
    r, c = graph.nonzero()
    best = np.asarray(reverse_cuthill_mckee(graph, symmetric_mode=True), dtype=np.int64)
    best_b = _half_bandwidth(best, r, c)
    degree = np.diff(graph.indptr)
    if n <= BAND_SEARCH:
        starts = np.arange(n)
    else:  # the farthest from a minimum-degree vertex, and an even spread over the rest
        depth = scipy.sparse.csgraph.shortest_path(graph, unweighted=True, indices=int(np.argmin(degree)))
        depth = np.where(np.isfinite(depth), depth, -1.0)
        far = np.argsort(-depth, kind="stable")[: BAND_SEARCH // 8]
        starts = np.unique(np.concatenate([far, np.linspace(0, n - 1, BAND_SEARCH // 8 * 7).astype(np.int64)]))
    for s0 in starts:
        perm = _cuthill_mckee(graph, degree, int(s0))
        if perm is None:  # more than one component: keep scipy's order
            break
        b = _half_bandwidth(perm, r, c)
        if b < best_b:
            best, best_b = perm, b
    return best, best_b


class _BandPlan:
    """Bandwidth-reducing permutation and band indexing of one sparsity pattern."""

    def __init__(self, mask: np.ndarray):
        n = mask.shape[0]
        self.n = n
        perm, b = band_ordering(mask)
        inv = np.empty_like(perm)
        inv[perm] = np.arange(n)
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
    return pattern_plan((K != 0) | (M != 0))


def pattern_plan(mask: np.ndarray) -> _BandPlan:
    """The (cached) banded-solve plan of a boolean pattern."""
    key = (mask.shape[0], hashlib.blake2b(np.packbits(mask).tobytes(), digest_size=16).digest())
    plan = _PLANS.get(key)
    if plan is None:
        if len(_PLANS) >= _MAX_PLANS:
            _PLANS.pop(next(iter(_PLANS)))
        plan = _PLANS[key] = _BandPlan(mask)
    return plan


def host_eigh(K, M, massless=(), subset: tuple[int, int] | None = None, *, check_finite: bool = True,
              stiff=()):
    """Eigenpairs of dense `K phi = lambda M phi` by LAPACK (`scipy.linalg.eigh`), massless DOFs condensed.

    The host's one condensed eigensolve (`DenseProblem.eigs`, the finite
    differences and `scipy_modes` of `_sensitivity`): the static condensation
    of `_eigen.condensed_eigh` (Guyan 1965), `phi_m = G phi_t` with
    `G = -K_mm^-1 K_mt`, then the reduced problem on the DOFs with mass; with
    `stiff` DOFs, by the inverted pencil (`_eigh_inverted`).

    **Arguments:** `massless`: DOF indices whose rows of `M` are zero;
    `subset`: `(first, last)` mode indices (`subset_by_index`), all when `None`;
    `stiff`: DOFs held by a penalty spring far stiffer than the structure
    (`_eigen.inverted_eigh`): a model with them has `n - len(massless) -
    len(stiff)` modes, their own modes far above the spectrum left out.

    **Returns:** `(lam, phi, scale)`: ascending eigenvalues, shapes on all DOFs
    (mass-normalized, sign-normalized) and `rayleigh_scale` of the (reduced)
    problem.
    """
    n = K.shape[0]
    t, m = condensation_sets(n, massless)
    if massless:
        Kmt = K[np.ix_(m, t)]
        G = -scipy.linalg.cho_solve(scipy.linalg.cho_factor(K[np.ix_(m, m)], lower=True), Kmt)
        Kr = K[np.ix_(t, t)] + Kmt.T @ G
        Kr = 0.5 * (Kr + Kr.T)
        Mt = M[np.ix_(t, t)]
    else:
        Kr, Mt = K, M
    st = np.searchsorted(t, np.asarray(sorted(stiff), dtype=np.int64))  # the stiff DOFs among the kept ones
    scale = rayleigh_scale(np.diag(Kr), np.diag(Mt), st)
    if len(st):
        lam, pt = _eigh_inverted(Kr, Mt, subset, len(st), INVERSE_SHIFT * scale)
    else:
        lam, pt = _eigh(Kr, Mt, subset, check_finite)
    if massless:
        phi = np.zeros((n, lam.size))
        phi[t], phi[m] = pt, G @ pt
    else:
        phi = pt
    return lam, sign_normalize(phi), scale


def _eigh_inverted(K, M, subset, n_stiff: int, s: float):
    """The lowest eigenpairs from the inverted pencil `M x = mu (K + s M) x`, `lambda = 1 / mu - s`
    (`_eigen.inverted_eigh`, which says why); the top `n_stiff` modes are never returned."""
    n = K.shape[0]
    first, last = (0, n - n_stiff - 1) if subset is None else subset
    if last >= n - n_stiff:
        raise NumericalError(f"mode {last + 1} asked of a model with {n - n_stiff} modes "
                             f"({n_stiff} stiff joint DOF(s))")
    try:
        mu, x = scipy.linalg.eigh(M, K + s * M, subset_by_index=(n - 1 - last, n - 1 - first), check_finite=False)
    except np.linalg.LinAlgError:
        raise NumericalError("K + s M is not positive definite (a negative stiffness)") from None
    mu, x = mu[::-1], x[:, ::-1]
    return 1.0 / mu - s, x / np.sqrt(mu)


#: A direction `v` of the mass matrix with `v^T M v <= NULL_RTOL * max eig(M)` carries no mass.
NULL_RTOL = 1e-12


def _eigh(K, M, subset, check_finite):
    """`scipy.linalg.eigh(K, M)`; where `M` is only semi-definite along directions that are no DOF, those
    directions condensed (`massless_directions`)."""
    try:
        return scipy.linalg.eigh(K, M, subset_by_index=subset, check_finite=check_finite)
    except np.linalg.LinAlgError:
        return _eigh_semidefinite(K, M, subset)


def massless_directions(M: np.ndarray):
    """`(V_m, w_m, V_0)`: an orthonormal basis of the directions with mass, their masses, and of the null
    space of a semi-definite `M`; `None` where `M` has a negative direction beyond round-off."""
    w, V = np.linalg.eigh(M)
    top = max(float(w[-1]), np.finfo(float).tiny)
    if w[0] < -NULL_RTOL * top:
        return None
    null = w <= NULL_RTOL * top
    return V[:, ~null], w[~null], V[:, null]


def _eigh_semidefinite(K, M, subset):
    r"""The eigenproblem with a mass matrix singular along directions that are no DOF.

    A bar without torsional inertia (Nastran's CBAR mass, `PARAM,COUPMASS`)
    leaves the rotation about its axis without mass; on a skewed bar that
    axis is no coordinate direction, so the condensation of massless DOFs
    cannot take it and `?sygvx` refuses `M`. In the basis `[V_m, V_0]` of
    `massless_directions` the null block is condensed statically as the
    massless DOFs are (Guyan 1965): `q_0 = -K_00^{-1} K_0m q_m`, exact for
    a massless direction. Only when LAPACK refuses `M` (one `eigh` of `M`).
    """
    parts = massless_directions(M)
    if parts is None or parts[2].shape[1] == 0:
        raise NumericalError("mass matrix is not positive semi-definite")
    Vm, wm, V0 = parts
    KV0, KVm = K @ V0, K @ Vm
    K00, K0m = V0.T @ KV0, V0.T @ KVm
    try:
        G = -scipy.linalg.cho_solve(scipy.linalg.cho_factor(K00, lower=True), K0m)
    except np.linalg.LinAlgError:
        raise NumericalError(f"{V0.shape[1]} massless direction(s) of the mass matrix without stiffness "
                             "(a mechanism)") from None
    Kr = Vm.T @ KVm + K0m.T @ G
    Kr = 0.5 * (Kr + Kr.T)
    if subset is not None and subset[1] >= Kr.shape[0]:
        raise NumericalError(f"mode {subset[1] + 1} asked of a model with {Kr.shape[0]} modes "
                             f"({V0.shape[1]} massless direction(s) of the mass matrix)")
    lam, y = scipy.linalg.eigh(Kr, np.diag(wm), subset_by_index=subset)
    return lam, Vm @ y + V0 @ (G @ y)


class DenseProblem:
    """`K phi = lambda M phi` with dense `K`, `M` on the host."""

    def __init__(self, K, M, massless=(), plan=None, stiff=()):
        self.K = np.asarray(K, dtype=np.float64)
        self.M = np.asarray(M, dtype=np.float64)
        self.n = self.K.shape[0]
        self.massless = tuple(massless)
        self.stiff = tuple(stiff)
        self._plan = plan  # of the pattern of K, M or of a superset of it; found from K, M when None

    def eigs(self, count: int):
        """The lowest `count` eigenpairs `(lam, phi, scale)`, `phi` mass-normalized, sign-normalized."""
        return host_eigh(self.K, self.M, self.massless, (0, count - 1), check_finite=False, stiff=self.stiff)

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
            for i, (lam_i, k) in enumerate(zip(lam, pins)):
                kp = int(plan.inv[k])
                # LAPACK's gbsv storage: b extra rows for the fill of pivoting (np.empty: no fresh zero pages)
                ab = np.empty((3 * b + 1, n), order="F")
                ab[:b] = 0.0
                band = ab[b:]
                np.multiply(abM, -lam_i, out=band)
                band += abK
                j = np.arange(max(0, kp - b), min(n, kp + b + 1))
                band[b + kp - j, j] = 0.0  # row kp
                band[:, kp] = 0.0  # column kp
                band[b, kp] = 1.0
                r = np.asfortranarray(rhs[i][plan.perm])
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

    def solve_deflated(self, lam: float, pc: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        r"""`(I - \Phi_c \Phi_c^T M) (K - \lambda M + M \Phi_c \Phi_c^T M)^{-1} rhs`: the out-of-cluster
        solution of `(K - \lambda M) x = (I - M \Phi_c \Phi_c^T) rhs`, `\Phi_c^T M x = 0` (a cluster's
        modes `pc` `(dof, c)`, mass-normalized; `rhs` `(dof, r)`). Dense LU."""
        u = self.M @ pc
        x = scipy.linalg.solve(self.K - lam * self.M + u @ u.T, rhs, assume_a="sym", check_finite=False)
        return x - pc @ (u.T @ x)


def adjoint_rhs(mphi: np.ndarray, sensors: np.ndarray) -> np.ndarray:
    """Right sides `[E_s, M phi_i]` of the sensor-row (adjoint) form of Nelson's method, `(mode, dof, s + 1)`."""
    n, n_modes = mphi.shape
    ns = len(sensors)
    rhs = np.zeros((n_modes, n, ns + 1))
    rhs[:, sensors, np.arange(ns)] = 1.0
    rhs[:, :, ns] = mphi.T
    return rhs


def pin_dofs(phi, massless=(), xp=np):
    """The DOF pinned in each mode's Nelson system: its largest component among the DOFs with mass.

    A massless DOF (a rigid link's observer, a lumped-mass joint's relative
    rotation) is never pinned: the observer's row is `k (v - C u)`, so pinning it leaves a
    matrix singular up to its spring, and round-off then lands on exactly the
    DOF a sensor reads (3 digits of the shape derivatives lost on a floor's
    corners in torsion). `phi` `(dof, mode)`, numpy or (`xp=jax.numpy`)
    traced; **returns** `(mode,)` indices.
    """
    a = xp.abs(phi)
    if massless:
        mask = np.zeros(phi.shape[0], dtype=bool)
        mask[np.asarray(massless)] = True
        a = xp.where(mask[:, None], 0.0, a)
    return xp.argmax(a, axis=0)


def modes_and_adjoint(problem, count: int, which: np.ndarray, sensors: np.ndarray):
    """Host side of the sensor-row Nelson: modes `0..count-1` and `W_i = A_i^-1 P_i [E_s, M phi_i]`.

    **Returns:** `(lam, phi, scale, W, mphi)`: `(count,)`, `(dof, count)`, `()`,
    `(mode, dof, sensor + 1)` and `M phi_i` `(dof, mode)`.
    """
    lam, phi, scale = problem.eigs(count)
    pw = phi[:, which]
    pins = pin_dofs(pw, problem.massless)
    mphi = problem.mass_times(pw)
    W = problem.solve_pinned(lam[which], pins, adjoint_rhs(mphi, sensors))
    return lam, phi, np.float64(scale), W, mphi


class Influence:
    """An affine model's influence entries on the host: assembly, and the products of the sensor-row Nelson.

    The JAX side forms the same products by scatters and gathers over the
    padded COO entries (`_nelson.adjoint_products`), which XLA on a CPU runs
    an order of magnitude slower than `scipy.sparse` does here; this is the
    concrete (eager) hot path of `sensitivity_array`. Only the rows that some
    `K_j` or `M_j` touches are kept (`_dof`, grouped by parameter), so no
    product is formed over a dense `(param, dof)` array.
    """

    def __init__(self, K0, M0, rows, cols, k_vals, m_vals):
        self.K0 = np.asarray(K0, dtype=np.float64)
        self.M0 = np.asarray(M0, dtype=np.float64)
        rows, cols = np.asarray(rows, dtype=np.int64), np.asarray(cols, dtype=np.int64)
        k_vals, m_vals = np.asarray(k_vals, dtype=np.float64), np.asarray(m_vals, dtype=np.float64)
        self.n_par, n = rows.shape[0], self.K0.shape[0]
        self.n = n
        self._flat = (rows * n + cols).ravel()
        self._k, self._m = k_vals, m_vals
        # rows (param, dof) of the stacked influence matrices that hold an entry, param-major
        stacked = (np.arange(self.n_par)[:, None] * n + rows).ravel()
        live = (k_vals != 0).ravel() | (m_vals != 0).ravel()
        keys, row_of = np.unique(stacked[live], return_inverse=True)
        self._dof = keys % n
        owner = keys // n
        shape = (keys.size, n)
        self.K_rows = scipy.sparse.csr_matrix((k_vals.ravel()[live], (row_of, cols.ravel()[live])), shape=shape)
        self.M_rows = scipy.sparse.csr_matrix((m_vals.ravel()[live], (row_of, cols.ravel()[live])), shape=shape)
        self._indptr = np.searchsorted(owner, np.arange(self.n_par + 1))
        self._owner = scipy.sparse.csr_matrix((np.ones(keys.size), np.arange(keys.size), self._indptr),
                                              shape=(self.n_par, keys.size))
        self._blocks: dict = {}
        mask = (self.K0 != 0) | (self.M0 != 0)
        mask[rows.ravel(), cols.ravel()] = True
        self.plan = pattern_plan(mask)  # every K(p), M(p) lies in this pattern

    def matrices(self, p) -> tuple[np.ndarray, np.ndarray]:
        """`K(p)`, `M(p)`."""
        p = np.asarray(p, dtype=np.float64)[:, None]
        nn = self.n * self.n
        K = self.K0 + np.bincount(self._flat, (p * self._k).ravel(), minlength=nn).reshape(self.n, self.n)
        M = self.M0 + np.bincount(self._flat, (p * self._m).ravel(), minlength=nn).reshape(self.n, self.n)
        return K, M

    def _block(self, m: int):
        """CSR indices and row pointers of `m` copies of the `(param, dof)` pattern on the block diagonal."""
        if m not in self._blocks:
            c = self._dof.size
            indices = (self._dof[None, :] + self.n * np.arange(m)[:, None]).ravel()
            indptr = np.concatenate([[0], (self._indptr[1:][None, :] + c * np.arange(m)[:, None]).ravel()])
            self._blocks[m] = (indices, indptr)
        return self._blocks[m]

    def sensor_products(self, phi: np.ndarray, lam: np.ndarray, W: np.ndarray, mphi: np.ndarray):
        """The products `_nelson.sensor_rows_from` combines, for modes `phi` `(dof, mode)`.

        **Returns:** `(wkp, wm, qk, qm)`: `W_i^T (K_j - lam_i M_j) phi_i` `(mode,
        param, s + 1)`, `W_i^T M phi_i` `(mode, s + 1)`, `phi_i^T K_j phi_i` and
        `phi_i^T M_j phi_i` `(param, mode)`.
        """
        m, r = phi.shape[1], W.shape[2]
        kp, mp = self.K_rows @ phi, self.M_rows @ phi  # (row, mode)
        at = phi[self._dof]
        qk, qm = self._owner @ (kp * at), self._owner @ (mp * at)
        g = kp - mp * lam[None, :]
        G = scipy.sparse.csr_matrix((g.T.ravel(), *self._block(m)), shape=(m * self.n_par, m * self.n))
        wkp = (G @ W.reshape(m * self.n, r)).reshape(m, self.n_par, r)
        wm = np.matmul(W.transpose(0, 2, 1), mphi.T[:, :, None])[..., 0]
        return wkp, wm, qk, qm


_INFLUENCE: dict = {}


def influence_of(model) -> Influence:
    """The (cached) `Influence` of a dense affine model with concrete arrays."""
    arrays = (model.K0, model.M0, model.rows, model.cols, model.k_vals, model.m_vals)
    key = tuple(id(a) for a in arrays)
    hit = _INFLUENCE.get(key)
    if hit is None or any(a is not b for a, b in zip(hit[0], arrays)):
        if len(_INFLUENCE) >= _MAX_PLANS:
            _INFLUENCE.pop(next(iter(_INFLUENCE)))
        hit = _INFLUENCE[key] = (arrays, Influence(*arrays))
    return hit[1]
