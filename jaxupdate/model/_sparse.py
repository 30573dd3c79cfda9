"""The sparse path: models whose `K0`, `M0` are never dense, for 10^4 - 10^5 DOF.

`SparseAffineModel` is the sparse counterpart of `AffineModel`: the nominal
matrices are coordinate lists too, `K(p) = K0 + sum_j p_j K_j` is assembled on
the host into one `scipy.sparse` CSC pattern (the union of all entries and the
diagonal, computed once), and the eigensolve and Nelson's pinned solves run
there, called from JAX through `jax.pure_callback` (`_nelson.py`):

- modes: the lowest `count` by shift-invert Lanczos (ARPACK through
  `scipy.sparse.linalg.eigsh`, mode 3, Ericsson & Ruhe 1980), with one sparse
  LU of `K - sigma M`; `sigma = 0` when the model has no rigid-body modes
  (`expected_rigid == 0`), else `sigma = -SHIFT_RTOL * scale` (`scale` as in
  `_host`). A singular `M` (massless DOFs) needs no condensation here: the
  infinite eigenvalues are never near the shift, and the eigenvectors satisfy
  the static relation of the massless rows by construction.
- Nelson: one sparse LU (SuperLU) of the pinned `K - lambda_i M` per mode, on
  the fixed pattern, for the `s + 1` adjoint right sides of the sensor rows
  (`_nelson.nelson_sensor_rows`) or the parameters' right sides
  (`mode_subset`'s rule).

`mode_subset`, `sensitivity_matrix` and `sensitivity_array` take a
`SparseAffineModel` unchanged (method `"nelson"` only; `"jacfwd"`, `"modal"`
and `"fd"` need dense matrices); `vmap` over parameters runs the host calls in
sequence. `_frames.select_model` picks the dense or the sparse class by size.

References: Ericsson & Ruhe, Math. Comp. 35 (1980) (spectral transformation
Lanczos); Lehoucq, Sorensen & Yang, *ARPACK Users' Guide* (1998); Nelson, AIAA
J. 14(9), 1976; Li, "An overview of SuperLU", ACM TOMS 31 (2005).
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse
import scipy.sparse.linalg
from jaxtyping import Array, Float, Int

from ._affine import AbstractAffineModel, AffineModel, kept_stiff, make_affine, pad_coo
from ..base._config import check_x64
from ..base._errors import NumericalError
from ..linalg._host import host_eigh, rayleigh_scale, sign_normalize

#: Size (DOF) from which `select_model` builds a `SparseAffineModel`. Measured on
#: the 2-core dev box, one subset eigensolve plus the pinned solves of 8-9
#: modes: the bundled frame (222 DOF) 15 ms dense, 24 ms sparse; the 960-DOF
#: storey frame of benchmarks/update.py 156 ms dense (LAPACK's O(n^3)
#: reduction), 49 ms sparse. 500 is near the crossing.
SPARSE_THRESHOLD = 500
#: Negative shift of the eigensolve, relative to `scale`, when rigid-body modes may exist.
SHIFT_RTOL = 1e-8
#: Fill-reducing ordering of SuperLU. Measured on a pinned `K - lambda M` of
#: the 10,440-DOF storey frame of benchmarks/update.py: COLAMD 0.027 s to
#: factor, 264k entries in L + U, 0.10 s for 121 right sides; the minimum
#: degree on the symmetric structure (MMD_AT_PLUS_A) 0.124 s, 580k, 0.15 s.
#: (At 960 DOF the two are within 0.5 ms.)
PERMC_SPEC = "COLAMD"


class Pattern:
    """Host-side CSC pattern of `K(p)`, `M(p)` (compared and hashed by identity: a static field)."""

    def __init__(self, n: int, rows: np.ndarray, cols: np.ndarray):
        key = np.concatenate([cols.astype(np.int64) * n + rows, np.arange(n, dtype=np.int64) * (n + 1)])
        uniq, inv = np.unique(key, return_inverse=True)  # column-major order: CSC
        self.n = n
        self.slot = inv[: rows.size].astype(np.int64)
        self.indices = (uniq % n).astype(np.int32)
        col = uniq // n
        self.col = col.astype(np.int32)
        self.indptr = np.concatenate([[0], np.cumsum(np.bincount(col, minlength=n))]).astype(np.int32)
        self.diag = inv[rows.size :].astype(np.int64)  # slot of (i, i)
        self.nnz = uniq.size

    def csc(self, entries_vals: np.ndarray) -> scipy.sparse.csc_matrix:
        data = np.bincount(self.slot, weights=entries_vals, minlength=self.nnz)
        return scipy.sparse.csc_matrix((data, self.indices, self.indptr), shape=(self.n, self.n))

    def __hash__(self):
        return id(self)

    def __eq__(self, other):
        return self is other


class SparseProblem:
    """`K phi = lambda M phi` with `scipy.sparse` CSC `K`, `M` on one pattern (host)."""

    def __init__(self, K, M, pattern: Pattern, massless=(), expected_rigid=None, stiff=()):
        self.K, self.M, self.pattern = K, M, pattern
        self.n = K.shape[0]
        self.massless = tuple(massless)
        self.expected_rigid = expected_rigid
        self.stiff = tuple(stiff)  # shift-invert needs nothing for them; the scale and the dense fallback do

    def scale(self) -> float:
        return rayleigh_scale(self.K.diagonal(), self.M.diagonal(), self.stiff)

    def eigs(self, count: int):
        """The lowest `count` eigenpairs `(lam, phi, scale)` by shift-invert Lanczos (dense LAPACK when
        `count` reaches the top of the spectrum, which ARPACK cannot give: a small model)."""
        scale = self.scale()
        if count >= self.n - len(self.massless) - len(self.stiff) - 1:
            lam, phi, _ = host_eigh(self.K.toarray(), self.M.toarray(), self.massless, (0, count - 1),
                                    check_finite=False, stiff=self.stiff)
            return lam, phi, scale
        sigma = 0.0 if self.expected_rigid == 0 else -SHIFT_RTOL * scale
        A = (self.K - sigma * self.M).tocsc()
        try:
            lu = scipy.sparse.linalg.splu(A, permc_spec=PERMC_SPEC)
        except RuntimeError as err:
            raise NumericalError(f"K - sigma M (sigma = {sigma:.3g}) is singular: {err} (a mechanism?)") from None
        op = scipy.sparse.linalg.LinearOperator(A.shape, matvec=lu.solve, dtype=np.float64)
        # the Krylov space lives in the M-inner product: no more vectors than M has rank (massless DOFs:
        # joints, rigid-link observers)
        ncv = min(self.n - len(self.massless), max(2 * count + 1, 20))
        # A fixed starting vector: ARPACK's own is drawn from a generator whose state carries over between
        # calls, so the same model would give eigenvectors differing in the last digits with the call history
        # (and a fit's path, which branches on ties, with them).
        v0 = np.random.default_rng(0).standard_normal(self.n)
        lam, phi = scipy.sparse.linalg.eigsh(self.K, count, self.M, sigma=sigma, which="LM", OPinv=op, ncv=ncv, v0=v0)
        order = np.argsort(lam)
        lam, phi = lam[order], phi[:, order]
        phi = phi / np.sqrt(np.einsum("nm,nm->m", phi, self.M @ phi))[None, :]
        return lam, sign_normalize(phi), scale

    def mass_times(self, x: np.ndarray) -> np.ndarray:
        return self.M @ x

    def solve_pinned(self, lam: np.ndarray, pins: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """As `_host.DenseProblem.solve_pinned`, with one SuperLU factorization per mode."""
        pat = self.pattern
        kd, md = self.K.data, self.M.data
        out = np.empty(rhs.shape, dtype=np.float64)
        for i, (lam_i, k) in enumerate(zip(lam, pins)):
            data = kd - lam_i * md
            data[(pat.indices == k) | (pat.col == k)] = 0.0
            data[pat.diag[k]] = 1.0
            A = scipy.sparse.csc_matrix((data, pat.indices, pat.indptr), shape=(self.n, self.n))
            try:
                lu = scipy.sparse.linalg.splu(A, permc_spec=PERMC_SPEC)
            except RuntimeError as err:
                raise NumericalError(f"pinned K - lambda M of mode {i} is singular: {err}") from None
            r = np.array(rhs[i], dtype=np.float64)
            r[k] = 0.0
            out[i] = lu.solve(r)
        return out

    def solve_deflated(self, lam: float, pc: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        r"""As `_host.DenseProblem.solve_deflated`, by the bordered system
        `[[K - \lambda M, M \Phi_c], [\Phi_c^T M, 0]] [x; \mu] = [rhs; 0]` (one SuperLU factorization;
        nonsingular when the cluster is apart from the rest of the spectrum). For a cluster of equal
        eigenvalues its `x` is the deflated one exactly; for close ones the two differ by the order of
        the eigenvalues' spread over the gap to the rest of the spectrum."""
        u = self.M @ pc
        A = scipy.sparse.bmat([[self.K - lam * self.M, scipy.sparse.csc_matrix(u)],
                               [scipy.sparse.csc_matrix(u.T), None]], format="csc")
        try:
            lu = scipy.sparse.linalg.splu(A, permc_spec=PERMC_SPEC)
        except RuntimeError as err:
            raise NumericalError(f"the bordered K - lambda M of a cluster is singular: {err}") from None
        b = np.zeros((self.n + pc.shape[1], rhs.shape[1]))
        b[: self.n] = rhs
        return lu.solve(b)[: self.n]


class SparseAffineModel(AbstractAffineModel):
    """Like `AffineModel`, with the nominal matrices as coordinate lists too.

    **Fields:**

    - `rows0`, `cols0`, `k0`, `m0`: `(nnz0,)` entries of `K0` and `M0`
      (duplicates are summed).
    - `rows`, `cols`, `k_vals`, `m_vals`: `(param, nnz)` padded entries of the
      influence matrices, as in `AffineModel`.
    - `param_names`, `dof_labels`, `massless`, `expected_rigid`, `stiff`, `suspension`: as in `AffineModel`.
    - `pattern`: the host-side CSC pattern (static).
    """

    rows0: Int[Array, " nnz0"]
    cols0: Int[Array, " nnz0"]
    k0: Float[Array, " nnz0"]
    m0: Float[Array, " nnz0"]
    rows: Int[Array, "param nnz"]
    cols: Int[Array, "param nnz"]
    k_vals: Float[Array, "param nnz"]
    m_vals: Float[Array, "param nnz"]
    param_names: tuple[str, ...] = eqx.field(static=True)
    dof_labels: tuple[str, ...] = eqx.field(static=True)
    pattern: Pattern = eqx.field(static=True)
    massless: tuple[int, ...] = eqx.field(static=True, default=())
    expected_rigid: int | None = eqx.field(static=True, default=None)
    stiff: tuple[int, ...] = eqx.field(static=True, default=())
    suspension: int = eqx.field(static=True, default=0)

    dense: ClassVar[bool] = False

    def __check_init__(self):
        if len(self.dof_labels) != self.pattern.n:
            raise ValueError(f"{len(self.dof_labels)} DOF labels for {self.pattern.n} DOFs")
        for name in ("cols", "k_vals", "m_vals"):
            if getattr(self, name).shape != self.rows.shape:
                raise ValueError(f"{name} must have the shape of rows {self.rows.shape}")

    @property
    def n_dof(self) -> int:
        return self.pattern.n

    def nominal_diagonals(self) -> tuple[np.ndarray, np.ndarray]:
        r, c = np.asarray(self.rows0), np.asarray(self.cols0)
        d = r == c
        n = self.n_dof
        return (np.bincount(r[d], np.asarray(self.k0)[d], minlength=n),
                np.bincount(r[d], np.asarray(self.m0)[d], minlength=n))

    def host_parts(self, p):
        return self.host_arrays(p), self.host_problem

    def host_arrays(self, p):
        """Values of all entries of `K(p)`, `M(p)` (nominal, then `p_j` times each influence entry)."""
        kv = jnp.concatenate([self.k0, (p[:, None] * self.k_vals).ravel()])
        mv = jnp.concatenate([self.m0, (p[:, None] * self.m_vals).ravel()])
        return kv, mv

    def host_problem(self, kv, mv) -> SparseProblem:
        pat = self.pattern
        return SparseProblem(
            pat.csc(np.asarray(kv)), pat.csc(np.asarray(mv)), pat, self.massless, self.expected_rigid, self.stiff
        )

    def matrices_sparse(self, p=None):
        """`K(p)`, `M(p)` as `scipy.sparse` CSC (numpy; outside `jit`)."""
        p = np.zeros(self.n_params) if p is None else np.asarray(p, dtype=np.float64)
        kv = np.concatenate([np.asarray(self.k0), (p[:, None] * np.asarray(self.k_vals)).ravel()])
        mv = np.concatenate([np.asarray(self.m0), (p[:, None] * np.asarray(self.m_vals)).ravel()])
        return self.pattern.csc(kv), self.pattern.csc(mv)

    def mass_times(self, p, x):
        """`M(p) x` by segment sums over the entries (JAX)."""
        n = self.n_dof
        out = jax.ops.segment_sum(self.m0[:, None] * x[self.cols0], self.rows0, num_segments=n)
        w = (p[:, None] * self.m_vals).ravel()
        return out + jax.ops.segment_sum(w[:, None] * x[self.cols.ravel()], self.rows.ravel(), num_segments=n)

    def influence_sparse(self, j: int):
        """`K_j`, `M_j` as `scipy.sparse` CSR."""
        r, c = np.asarray(self.rows[j]), np.asarray(self.cols[j])
        shape = (self.n_dof, self.n_dof)
        return (
            scipy.sparse.csr_matrix((np.asarray(self.k_vals[j]), (r, c)), shape=shape),
            scipy.sparse.csr_matrix((np.asarray(self.m_vals[j]), (r, c)), shape=shape),
        )

    def to_dense(self) -> AffineModel:
        """The same model as a dense `AffineModel` (small models, tests)."""
        K0, M0 = (a.toarray() for a in self.matrices_sparse())
        rows, cols, kv, mv = (np.asarray(a) for a in (self.rows, self.cols, self.k_vals, self.m_vals))
        entries = [(rows[j], cols[j], kv[j], mv[j]) for j in range(self.n_params)]
        return make_affine(K0, M0, entries, self.param_names, self.dof_labels, self.expected_rigid, self.stiff,
                           self.suspension)


def make_sparse_affine(K0, M0, entries, param_names, dof_labels, expected_rigid=None,
                       stiff=(), suspension=0) -> SparseAffineModel:
    """A `SparseAffineModel` from sparse (or COO-convertible) `K0`, `M0` and per-parameter COO entries.

    **Arguments:** `K0`, `M0`: `scipy.sparse` matrices (or `(rows, cols, vals)`
    triples); `entries`: per parameter `(rows, cols, k, m)` as for
    `make_affine`; names and labels as there.
    """
    check_x64("SparseAffineModel")
    Kc = _coo(K0)
    Mc = _coo(M0)
    n = len(dof_labels)
    if Kc.shape != (n, n) or Mc.shape != (n, n):
        raise ValueError(f"K0 and M0 must be ({n}, {n}) for {n} DOF labels, got {Kc.shape} and {Mc.shape}")
    r0 = np.concatenate([Kc.row, Mc.row]).astype(np.int64)
    c0 = np.concatenate([Kc.col, Mc.col]).astype(np.int64)
    k0 = np.concatenate([Kc.data, np.zeros(Mc.nnz)])
    m0 = np.concatenate([np.zeros(Kc.nnz), Mc.data])
    if entries:
        rows, cols, kv, mv = pad_coo(entries)
    else:
        rows, cols = np.zeros((0, 0), np.int32), np.zeros((0, 0), np.int32)
        kv, mv = np.zeros((0, 0)), np.zeros((0, 0))
    pattern = Pattern(n, np.concatenate([r0, rows.ravel()]), np.concatenate([c0, cols.ravel()]))
    has_mass = np.zeros(n, bool)
    has_mass[r0[m0 != 0]] = True
    has_mass[rows[np.abs(mv) > 0]] = True
    massless = tuple(int(i) for i in np.nonzero(~has_mass)[0])
    return SparseAffineModel(
        rows0=jnp.asarray(r0.astype(np.int32)),
        cols0=jnp.asarray(c0.astype(np.int32)),
        k0=jnp.asarray(k0),
        m0=jnp.asarray(m0),
        rows=jnp.asarray(rows),
        cols=jnp.asarray(cols),
        k_vals=jnp.asarray(kv),
        m_vals=jnp.asarray(mv),
        param_names=tuple(param_names),
        dof_labels=tuple(dof_labels),
        pattern=pattern,
        massless=massless,
        expected_rigid=expected_rigid,
        stiff=kept_stiff(stiff, massless),
        suspension=int(suspension),
    )


def _coo(A):
    if isinstance(A, tuple):
        r, c, v = (np.asarray(a) for a in A)
        n = int(max(r.max(initial=-1), c.max(initial=-1)) + 1)
        return scipy.sparse.coo_matrix((v, (r, c)), shape=(n, n))
    return scipy.sparse.coo_matrix(A)


def sparse_from_dense(model: AffineModel) -> SparseAffineModel:
    """The `SparseAffineModel` of a dense `AffineModel` (tests, and `.mat` models)."""
    K0, M0 = (scipy.sparse.coo_matrix(np.asarray(a)) for a in (model.K0, model.M0))
    rows, cols, kv, mv = (np.asarray(a) for a in (model.rows, model.cols, model.k_vals, model.m_vals))
    entries = [(rows[j], cols[j], kv[j], mv[j]) for j in range(model.n_params)]
    return make_sparse_affine(K0, M0, entries, model.param_names, model.dof_labels, model.expected_rigid,
                              model.stiff, model.suspension)


def sparse_eigenpairs(model: SparseAffineModel, p=None, count: int = 10):
    """The lowest `count` eigenpairs `(lam, phi)` of a sparse model at `p` (numpy, outside `jit`).

    The hook for `modal_analysis` on a `SparseAffineModel` (rigid-body modes
    included in `count`, as `eigenpairs` counts them).
    """
    p = np.zeros(model.n_params) if p is None else np.asarray(p, dtype=np.float64)
    K, M = model.matrices_sparse(p)
    count = min(int(count), model.n_dof - len(model.massless) - len(model.stiff) - 1)
    lam, phi, _ = SparseProblem(K, M, model.pattern, model.massless, model.expected_rigid, model.stiff).eigs(count)
    return lam, phi
