"""The affine parameterization `K(p) = K0 + sum_i p_i K_i`, `M(p) = M0 + sum_i p_i M_i`.

Every model the engine treats (a frame built from a model file, a matrix model
exported from another FE code) ends up as an `AffineModel`. The influence
matrices are stored as padded coordinate lists, one row per parameter, so that
assembly is a scatter-add and the quadratic forms `phi^T K_i phi` that the
sensitivities need cost `O(nnz_i)`, not `O(n^2)` (Lallement & Piranda 1990 for
the subdomain parameterization; the paper's eq. 2).
"""

from __future__ import annotations

import abc
import functools
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ..base._config import check_x64


class NamedLookups:
    """Lookups by name shared by the dense and the sparse affine models
    (they hold `param_names` and `dof_labels`)."""

    def param_index(self, name: str) -> int:
        try:
            return self.param_names.index(name)
        except ValueError:
            raise KeyError(f"no parameter {name!r}") from None

    def dof_index(self, label: str) -> int:
        try:
            return self.dof_labels.index(label)
        except ValueError:
            raise KeyError(f"no DOF {label!r}") from None


class AbstractAffineModel(eqx.Module, NamedLookups):
    """What every model the engine treats gives its consumers, dense or sparse (lineax's
    `AbstractLinearOperator` pattern: consumers never ask which one they hold).

    Both keep the influence matrices as padded coordinate lists `rows`, `cols`,
    `k_vals`, `m_vals` `(param, nnz)`, the names `param_names`, `dof_labels`,
    the `massless` DOFs and `expected_rigid`. Subclasses implement:

    - `n_dof`; `nominal_diagonals()`: the diagonals of `K0`, `M0` (numpy);
    - `mass_times(p, x)`: `M(p) x` in JAX;
    - `host_parts(p)`: `(arrays, build)`: the JAX arrays a host callback needs
      and the function that builds the host eigenproblem (`_host.DenseProblem`
      or `_sparse.SparseProblem`) from them;
    - `dense`: whether `K(p)`, `M(p)` may be formed as dense arrays
      (`matrices(p)`; the pure-JAX solver and the dense reference methods
      need them).
    """

    dense: eqx.AbstractClassVar[bool]

    @property
    def n_params(self) -> int:
        return len(self.param_names)

    @property
    @abc.abstractmethod
    def n_dof(self) -> int: ...

    @abc.abstractmethod
    def nominal_diagonals(self) -> tuple[np.ndarray, np.ndarray]: ...

    @abc.abstractmethod
    def mass_times(self, p, x): ...

    @abc.abstractmethod
    def host_parts(self, p): ...


class AffineModel(AbstractAffineModel):
    """Nominal matrices and sparse influence matrices on the free DOFs.

    **Fields:**

    - `K0`, `M0`: nominal stiffness and mass, `(dof, dof)`.
    - `rows`, `cols`: `(param, nnz)` coordinates of the entries of `K_i`, `M_i`
      (padded with zero entries at `(0, 0)`).
    - `k_vals`, `m_vals`: `(param, nnz)` values of `K_i` and `M_i` there.
    - `param_names`, `dof_labels`: names of the parameters and of the DOFs
      (`"<node>:<dof>"`).
    - `massless`: DOFs with no mass in `M0` nor in any `M_i` (condensed out of
      the eigenproblem).
    - `expected_rigid`: number of rigid-body modes the supports and springs
      leave (3 for a free-free plane frame, 1 for one hung on two vertical
      springs, 0 for a supported one: `_rigid.rigid_body_modes`), or `None`
      when unknown (matrix models).
    - `suspension`: number of rigid-body motions that springs alone restrain
      on a frame without supports (a test structure on bungees: 2 for a plane
      frame on two vertical springs); their modes may be suspension modes
      (`modal/_analysis.py`). 0 with supports and for matrix models.
    - `stiff`: DOFs with mass held by a penalty spring far stiffer than the
      structure (a frame's nominally rigid joint candidates, `_joints`): the
      eigensolvers take the inverted pencil for them and leave their own modes
      out (`_eigen.inverted_eigh`). Never a massless DOF (condensed exactly).
    """

    K0: Float[Array, "dof dof"]
    M0: Float[Array, "dof dof"]
    rows: Int[Array, "param nnz"]
    cols: Int[Array, "param nnz"]
    k_vals: Float[Array, "param nnz"]
    m_vals: Float[Array, "param nnz"]
    param_names: tuple[str, ...] = eqx.field(static=True)
    dof_labels: tuple[str, ...] = eqx.field(static=True)
    massless: tuple[int, ...] = eqx.field(static=True, default=())
    expected_rigid: int | None = eqx.field(static=True, default=None)
    stiff: tuple[int, ...] = eqx.field(static=True, default=())
    suspension: int = eqx.field(static=True, default=0)

    def __check_init__(self):
        n = self.K0.shape[0]
        if self.K0.shape != (n, n) or self.M0.shape != (n, n):
            raise ValueError(f"K0 and M0 must be square and of one size, got {self.K0.shape} and {self.M0.shape}")
        if self.rows.shape != (len(self.param_names), self.rows.shape[1] if self.rows.ndim == 2 else 0):
            raise ValueError("rows must be (param, nnz)")
        for name in ("cols", "k_vals", "m_vals"):
            if getattr(self, name).shape != self.rows.shape:
                raise ValueError(f"{name} must have the shape of rows {self.rows.shape}")
        if len(self.dof_labels) != n:
            raise ValueError(f"{len(self.dof_labels)} DOF labels for {n} DOFs")

    dense: ClassVar[bool] = True

    @property
    def n_dof(self) -> int:
        return self.K0.shape[0]

    def nominal_diagonals(self) -> tuple[np.ndarray, np.ndarray]:
        return np.diag(np.asarray(self.K0)).copy(), np.diag(np.asarray(self.M0)).copy()

    def mass_times(self, p, x):
        return self.mass(p) @ x

    def host_parts(self, p):
        from ..linalg._host import DenseProblem

        return self.matrices(p), functools.partial(DenseProblem, massless=self.massless, stiff=self.stiff)

    def stiffness(self, p: Float[Array, " param"]) -> Float[Array, "dof dof"]:
        return self.K0.at[self.rows, self.cols].add(p[:, None] * self.k_vals)

    def mass(self, p: Float[Array, " param"]) -> Float[Array, "dof dof"]:
        return self.M0.at[self.rows, self.cols].add(p[:, None] * self.m_vals)

    def matrices(self, p=None) -> tuple[Array, Array]:
        """`K(p)`, `M(p)`; `p = None` gives the nominal model."""
        if p is None:
            p = jnp.zeros(self.n_params, dtype=self.K0.dtype)
        return self.stiffness(p), self.mass(p)

    def influence_dense(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        """Dense `K_j`, `M_j` (for tests and small models)."""
        n = self.n_dof
        Kj = np.zeros((n, n))
        Mj = np.zeros((n, n))
        r, c = np.asarray(self.rows[j]), np.asarray(self.cols[j])
        np.add.at(Kj, (r, c), np.asarray(self.k_vals[j]))
        np.add.at(Mj, (r, c), np.asarray(self.m_vals[j]))
        return Kj, Mj


def coo_from_dense(
    Kj: list[np.ndarray], Mj: list[np.ndarray], atol: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Padded coordinate lists of a list of dense influence matrices (pairs)."""
    entries = []
    for K, M in zip(Kj, Mj, strict=True):
        mask = (np.abs(K) > atol) | (np.abs(M) > atol)
        r, c = np.nonzero(mask)
        entries.append((r, c, K[r, c], M[r, c]))
    return pad_coo(entries)


def pad_coo(entries) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Stack per-parameter `(rows, cols, k, m)` into padded `(param, nnz)` arrays."""
    p = len(entries)
    nnz = max((len(e[0]) for e in entries), default=0)
    rows = np.zeros((p, nnz), dtype=np.int32)
    cols = np.zeros((p, nnz), dtype=np.int32)
    kv = np.zeros((p, nnz))
    mv = np.zeros((p, nnz))
    for j, (r, c, k, m) in enumerate(entries):
        n = len(r)
        rows[j, :n], cols[j, :n], kv[j, :n], mv[j, :n] = r, c, k, m
    return rows, cols, kv, mv


def find_massless(M0: np.ndarray, rows: np.ndarray, m_vals: np.ndarray) -> tuple[int, ...]:
    """DOFs with no mass in the nominal model nor in any parameter's `M_i`."""
    has_mass = np.abs(np.asarray(M0)).sum(axis=1) > 0.0
    touched = np.asarray(rows)[np.abs(np.asarray(m_vals)) > 0.0]
    has_mass[touched] = True
    return tuple(int(i) for i in np.nonzero(~has_mass)[0])


def kept_stiff(stiff, massless) -> tuple[int, ...]:
    """The `stiff` DOFs of a model, sorted, less the massless ones (those are condensed exactly)."""
    return tuple(sorted(set(int(i) for i in stiff) - set(massless)))


def make_affine(
    K0, M0, entries, param_names, dof_labels, expected_rigid=None, stiff=(), suspension=0
) -> AffineModel:
    """Build an `AffineModel` from numpy matrices and per-parameter COO entries."""
    check_x64("AffineModel")
    rows, cols, kv, mv = pad_coo(entries)
    K0 = np.asarray(K0, dtype=np.float64)
    M0 = np.asarray(M0, dtype=np.float64)
    massless = find_massless(M0, rows, mv)
    return AffineModel(
        K0=jnp.asarray(K0),
        M0=jnp.asarray(M0),
        rows=jnp.asarray(rows),
        cols=jnp.asarray(cols),
        k_vals=jnp.asarray(kv),
        m_vals=jnp.asarray(mv),
        param_names=tuple(param_names),
        dof_labels=tuple(dof_labels),
        massless=massless,
        expected_rigid=expected_rigid,
        stiff=kept_stiff(stiff, massless),
        suspension=int(suspension),
    )
