r"""The sensitivity matrix `S` and the residual `b` of the sensitivity method.

With the affine parameterization `K(p) = K0 + sum_j p_j K_j`,
`M(p) = M0 + sum_j p_j M_j` (the paper's eq. 2), the first-order Taylor
expansion of the paired modes (its eqs. 3-4) is the linear system
`S dp = b` (eqs. 5-8): `S` holds the derivatives of the model's mode shapes at
the sensor DOFs and of its eigenvalues with respect to every parameter, `b`
the measured minus the computed quantities.

Row order (the paper's): first the shape rows, mode by mode and, within a
mode, sensor by sensor (`"phi[<mode>]@<dof label>"`), then one eigenvalue row
per mode (`"lambda[<mode>]"`). `SensitivityMatrix.row_labels` names every row;
`S.eigenvalue_rows` / `S.shape_rows` slice the two blocks. Mode indices are
counted with the rigid-body modes included (as in `eigenpairs`); the modes
asked for must be elastic ones.

Methods, all from the same eigenpairs (mass-normalized, largest component
positive):

- `"nelson"` (default): Nelson (1976), the derivative rule of `mode_subset`
  (`_nelson.py`): only the wanted modes are derived, one factorization per mode.
- `"jacfwd"`: `jax.jacfwd` through the plain JAX eigensolve (`condensed_eigh`,
  i.e. `jnp.linalg.eigh` after a Cholesky reduction), the reference. Its
  derivative has `1/(lambda_i - lambda_j)` factors over *all* pairs, so it is
  inf/NaN when any two eigenvalues coincide (the rigid-body modes of a
  free-free model are fine only while their numerical eigenvalues differ).
- `"modal"`: the Fox & Kapoor (1968) modal expansion over all modes, rigid
  modes included. With massless DOFs the finite modes are not complete: the
  problem is the condensed one `T^T K T`, `T = [I; -K_mm^-1 K_mt]`, whose
  derivative is `T^T dK T` (the derivative of `T` drops out since
  `(K T)_m = 0`); the modal sum of the full-length vectors gives
  `[dphi_t; G dphi_t]`, and differentiating the massless rows of the
  eigenproblem, `K_m phi = 0`, adds the static term
  `dphi_m -= K_mm^-1 (dK phi)_m`.
- `"fd"`: central finite differences on `scipy.linalg.eigh` (a check, not for
  production).

Clusters of close or repeated eigenvalues (tolerance in `_nelson.py`): the
eigenvalue rows hold the adjacent-basis derivatives (NaN for `"jacfwd"` and
`"fd"`, which cannot give them) and the shape rows of clustered modes are NaN;
with `throw=True` (default) this raises a `NumericalError` naming the modes,
with `throw=False` it warns and returns `result="cluster"`.

References: the reference paper's eqs. 3-8 (after Lallement & Piranda 1990);
Nelson, AIAA J. 14(9), 1976; Fox & Kapoor, AIAA J. 6(12), 1968; Friswell &
Mottershead, *Finite Element Model Updating in Structural Dynamics* (1995),
ch. 7.
"""

from __future__ import annotations

import dataclasses
import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np

from ..model._affine import AffineModel
from ..base._config import check_x64
from ._mac import modal_scale_factor
from ..model._loaded import sensor_indices
from ..linalg._eigen import condensation_sets, condensed_eigh
from ..base._errors import NumericalError
from ..linalg._host import host_eigh
from ._nelson import (
    CLUSTER_RTOL,
    RIGID_RTOL,
    _cluster_eigenvalue_derivatives,
    _check_which,
    close_matrix,
    cluster_flags,
    influence_products,
    influence_quadratic,
    host_sensor_parts,
    host_sensor_rows,
    nelson_sensor_rows,
    resolve_solver,
    sensor_rows_from,
)

METHODS = ("nelson", "jacfwd", "modal", "fd")


@dataclasses.dataclass(frozen=True)
class SensitivityMatrix:
    """The paper's `S` for chosen modes and sensors, with what it was computed from.

    **Fields:**

    - `S`: `(row, param)`; rows as in the module notes (shapes, then eigenvalues).
    - `row_labels`, `param_names`: names of the rows and the columns.
    - `modes`: the mode indices (rigid modes counted); `sensors`: the DOF indices.
    - `eigenvalues`: `(mode,)`; `shapes`: `(sensor, mode)`, the model's modes at `p`.
    - `method`: how `S` was computed.
    - `result`: `"ok"`, or `"cluster"` when a wanted mode lies in a cluster.
    - `clusters`: the clusters touching wanted modes, as tuples of mode indices.
    - `stats`: `n_rigid`, `cluster_rtol`, `relative_gaps` (per wanted mode, the
      smallest `|lambda_i - lambda_j| / |lambda_i|` over the other modes).
    """

    S: np.ndarray
    row_labels: tuple[str, ...]
    param_names: tuple[str, ...]
    modes: tuple[int, ...]
    sensors: tuple[int, ...]
    eigenvalues: np.ndarray
    shapes: np.ndarray
    method: str
    result: str
    clusters: tuple[tuple[int, ...], ...]
    stats: dict

    @property
    def shape_rows(self) -> np.ndarray:
        """The `(mode * sensor, param)` block of shape derivatives."""
        return self.S[: len(self.modes) * len(self.sensors)]

    @property
    def eigenvalue_rows(self) -> np.ndarray:
        """The `(mode, param)` block of eigenvalue derivatives."""
        return self.S[len(self.modes) * len(self.sensors) :]

    def residual(self, measured_eigenvalues, measured_shapes, *, scale: bool = True) -> np.ndarray:
        """The paper's `b` (eq. 6) against measured modes paired with `modes`; see `residual_vector`."""
        return np.asarray(
            residual_vector(self.eigenvalues, self.shapes, measured_eigenvalues, measured_shapes, scale=scale)
        )


def residual_vector(eigenvalues, shapes, measured_eigenvalues, measured_shapes, *, scale: bool = True):
    r"""The residual `b` of `S dp = b` (the paper's eq. 6), in the rows of `S`.

    $b = [z^{(s)}_1 - z^{(m)}_1; \dots; z^{(s)}_m - z^{(m)}_m;
    \lambda^{(s)}_1 - \lambda^{(m)}_1; \dots]$, measured (`s`) minus model (`m`).

    **Arguments:**

    - `eigenvalues`, `shapes`: the model's `(mode,)` and `(sensor, mode)`.
    - `measured_eigenvalues`, `measured_shapes`: the paired measured modes, in
      the same order and at the same sensors.
    - `scale`: bring each measured shape to the model's scale and sign by its
      modal scale factor (Allemang & Brown 1982) first; measured shapes are
      not mass-normalized, so a raw difference is meaningless.

    **Returns:** `(mode * sensor + mode,)`. Plain `jax.numpy`, usable in a
    jitted residual.
    """
    lam = jnp.asarray(eigenvalues)
    z = jnp.asarray(shapes)
    lam_s = jnp.asarray(measured_eigenvalues, dtype=lam.dtype)
    z_s = jnp.asarray(measured_shapes, dtype=z.dtype)
    if z_s.ndim == 1:
        z_s = z_s[:, None]
    if z_s.shape != z.shape or lam_s.shape != lam.shape:
        raise ValueError(
            f"measured modes of shapes {lam_s.shape}, {z_s.shape} do not match the model's {lam.shape}, {z.shape}"
        )
    if scale:
        z_s = z_s * modal_scale_factor(z, z_s)[None, :]
    return jnp.concatenate([(z_s - z).T.ravel(), lam_s - lam])


# ---------------------------------------------------------------------------
# The three derivative methods (jitted, from parameters to the blocks of S)
# ---------------------------------------------------------------------------


def _nelson_blocks(model, p, which, sensors, cluster_rtol, solver="host"):
    if solver == "host" and _concrete(model, p):
        parts = host_sensor_parts(model, p, which, sensors)
        return _sensor_rows_jit(model, which, sensors, cluster_rtol, *parts)
    return _nelson_blocks_jit(model, p, which, sensors, cluster_rtol, solver)


def _concrete(*trees) -> bool:
    return not any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(trees))


_sensor_rows_jit = eqx.filter_jit(sensor_rows_from)


@eqx.filter_jit
def _nelson_blocks_jit(model, p, which, sensors, cluster_rtol, solver):
    return nelson_sensor_rows(model, p, which, sensors, cluster_rtol, solver)


def _plain_modes(model, p, which):
    lam_all, phi_all = condensed_eigh(*model.matrices(p), model.massless, model.stiff)
    w = jnp.asarray(which)
    return lam_all[w], phi_all[:, w]


@eqx.filter_jit
def _jacfwd_blocks(model, p, which, sensors, cluster_rtol):
    s = jnp.asarray(sensors)

    def at_sensors(p):
        lam, phi = _plain_modes(model, p, which)
        return lam, phi[s]

    lam, phi_s = at_sensors(p)
    dlam, dphi_s = jax.jacfwd(at_sensors)(p)
    lam_all = condensed_eigh(*model.matrices(p), model.massless, model.stiff)[0]
    flags = cluster_flags(lam_all, which, cluster_rtol)
    return lam, phi_s, dlam, dphi_s, flags, lam_all, jnp.max(jnp.abs(lam_all))


@eqx.filter_jit
def _modal_blocks(model, p, which, sensors, cluster_rtol):
    K, M = model.matrices(p)
    lam_all, phi_all = condensed_eigh(K, M, model.massless, model.stiff)
    w = jnp.asarray(which)
    lam, phi = lam_all[w], phi_all[:, w]
    flags = cluster_flags(lam_all, which, cluster_rtol)
    kphi, mphi = influence_products(model, phi)  # (param, dof, mode)
    qk, qm = influence_quadratic(model, phi)
    dlam = jnp.where(
        flags[None, :],
        _cluster_eigenvalue_derivatives(model, lam_all, phi_all, which, cluster_rtol),
        qk - lam[None, :] * qm,
    )
    f = kphi - lam[None, None, :] * mphi  # (dK - lam dM) phi
    g = jnp.einsum("nN,pnm->pNm", phi_all, f)
    den = lam[None, :] - lam_all[:, None]  # (all, mode)
    self_ = jnp.arange(lam_all.shape[0])[:, None] == w[None, :]
    coef = jnp.where(self_[None], 0.0, g / jnp.where(self_, 1.0, den)[None])
    dphi = jnp.einsum("nN,pNm->nmp", phi_all, coef) - 0.5 * phi[:, :, None] * qm.T[None]
    if model.massless:
        _, mi = condensation_sets(model.n_dof, model.massless)
        Kmm = K[jnp.ix_(mi, mi)]
        rhs = jnp.transpose(f[:, mi, :], (1, 2, 0)).reshape(len(mi), -1)
        corr = jsl.cho_solve(jsl.cho_factor(Kmm, lower=True), rhs).reshape(len(mi), len(which), -1)
        dphi = dphi.at[mi].add(-corr)
    dphi = jnp.where(flags[None, :, None], jnp.nan, dphi)
    s = jnp.asarray(sensors)
    return lam, phi[s], dlam.T, dphi[s], flags, lam_all, jnp.max(jnp.abs(lam_all))


def _fd_blocks(model, p, which, sensors, cluster_rtol, step=1e-4):
    """Central differences on `scipy.linalg.eigh` (condensing massless DOFs in numpy)."""
    p = np.asarray(p, dtype=np.float64)
    w = np.asarray(which)
    s = np.asarray(sensors)
    K, M = (np.asarray(a) for a in model.matrices(jnp.asarray(p)))
    lam_all, phi_all = _scipy_eigh(K, M, model.massless, stiff=model.stiff)
    subset = (0, int(w.max()))
    dlam = np.empty((len(which), model.n_params))
    dphi = np.empty((len(sensors), len(which), model.n_params))
    for j in range(model.n_params):
        Kj, Mj = model.influence_dense(j)
        lp, fp = _scipy_eigh(K + step * Kj, M + step * Mj, model.massless, subset, model.stiff)
        lm, fm = _scipy_eigh(K - step * Kj, M - step * Mj, model.massless, subset, model.stiff)
        dlam[:, j] = (lp[w] - lm[w]) / (2 * step)
        dphi[:, :, j] = (fp[np.ix_(s, w)] - fm[np.ix_(s, w)]) / (2 * step)
    flags = np.asarray(cluster_flags(jnp.asarray(lam_all), which, cluster_rtol))
    return lam_all[w], phi_all[np.ix_(s, w)], dlam, dphi, flags, lam_all, np.max(np.abs(lam_all))


def scipy_modes(model: AffineModel, p=None, subset: tuple[int, int] | None = None):
    """All eigenpairs (or `subset_by_index`) of `K(p), M(p)` by `scipy.linalg.eigh`.

    Massless DOFs are condensed statically as in `condensed_eigh`; shapes are
    mass-normalized with the largest component positive.
    """
    K, M = (np.asarray(a) for a in model.matrices(None if p is None else jnp.asarray(p)))
    return _scipy_eigh(K, M, model.massless, subset, model.stiff)


def _scipy_eigh(K, M, massless, subset=None, stiff=()):
    lam, phi, _ = host_eigh(K, M, tuple(massless), subset, stiff=tuple(stiff))
    return lam, phi


_BLOCKS = {"nelson": _nelson_blocks, "jacfwd": _jacfwd_blocks, "modal": _modal_blocks, "fd": _fd_blocks}


def stack_rows(dlam, dphi_s, xp=jnp):
    """`S` from `(mode, param)` eigenvalue and `(sensor, mode, param)` shape derivatives."""
    n_par = dlam.shape[-1]
    return xp.concatenate([xp.transpose(dphi_s, (1, 0, 2)).reshape(-1, n_par), dlam])


@eqx.filter_jit
def _sensor_S_jit(model, modes, sensors, cluster_rtol, *parts):
    _, _, dlam, dphi_s, _, _, _ = sensor_rows_from(model, modes, sensors, cluster_rtol, *parts)
    return stack_rows(dlam, dphi_s)


def sensitivity_array(
    model: AffineModel,
    p,
    modes: tuple[int, ...],
    sensors: tuple[int, ...],
    method: str = "nelson",
    *,
    solver: str = "auto",
):
    """`S` alone, jitted from `p` (the hot path of localization and correction).

    **Arguments:** as `sensitivity_matrix`, but `modes` and `sensors` are static
    tuples of indices and `method` is `"nelson"`, `"jacfwd"` or `"modal"`;
    `solver` as in `mode_subset` (`"nelson"` only). No cluster checks:
    clustered shape rows are NaN (see `sensitivity_matrix`). Works under
    `jax.vmap` over `p` (see `batched_sensitivity`).

    **Returns:** `(mode * (sensor + 1), param)`, rows as in the module notes.
    """
    if method not in ("nelson", "jacfwd", "modal"):
        raise ValueError(f"method must be 'nelson', 'jacfwd' or 'modal' inside jit, got {method!r}")
    solver = resolve_solver(model, solver)
    if not model.dense and method != "nelson":
        raise ValueError(f"method {method!r} needs dense matrices; a sparse model supports 'nelson' only")
    modes, sensors = tuple(modes), tuple(sensors)
    if method == "nelson" and solver == "host" and _concrete(model, p):
        parts = host_sensor_parts(model, p, modes, sensors)
        rows = host_sensor_rows(parts, modes, sensors)
        if rows is not None:  # dense, no cluster: all on the host
            return jnp.asarray(stack_rows(*rows, xp=np))
        return _sensor_S_jit(model, modes, sensors, CLUSTER_RTOL, *parts)
    return _sensitivity_array(model, p, modes, sensors, method, solver)


@eqx.filter_jit
def _sensitivity_array(model, p, modes, sensors, method, solver):
    extra = {"solver": solver} if method == "nelson" else {}
    _, _, dlam, dphi_s, _, _, _ = _BLOCKS[method](model, p, modes, sensors, CLUSTER_RTOL, **extra)
    return stack_rows(dlam, dphi_s)


# ---------------------------------------------------------------------------
# The public entry point
# ---------------------------------------------------------------------------


def _clusters_and_gaps(lam, lam_all, which, flags, cluster_rtol, scale):
    """The clusters (tuples of mode indices) of the flagged wanted modes, and each wanted mode's
    relative gap to its nearest other eigenvalue."""
    close = np.asarray(
        close_matrix(jnp.asarray(lam), jnp.asarray(lam_all), jnp.asarray(lam_all), cluster_rtol, scale=scale)
    )
    clusters = tuple(sorted({tuple(int(j) for j in np.nonzero(close[a])[0]) for a in range(len(which)) if flags[a]}))
    others = np.abs(lam[:, None] - lam_all[None, :])
    others[np.arange(len(which)), list(which)] = np.inf
    gaps = others.min(axis=1) / np.maximum(np.abs(lam), np.finfo(float).tiny)
    return clusters, gaps


def _cluster_message(clusters, lam_all, cluster_rtol, method) -> str:
    text = "; ".join(
        "modes " + ", ".join(str(j) for j in c) + " (eigenvalues " + ", ".join(f"{lam_all[j]:.6g}" for j in c) + ")"
        for c in clusters
    )
    return (
        f"wanted modes lie in clusters of close eigenvalues (relative gap < {cluster_rtol:g}): {text}; "
        "their shape derivatives do not exist (rows set to NaN)"
        + ("" if method in ("nelson", "modal") else f", and method {method!r} gives no eigenvalue derivatives there")
    )


def sensitivity_matrix(
    model: AffineModel,
    p=None,
    modes=(),
    sensors=(),
    method: str = "nelson",
    *,
    cluster_rtol: float = CLUSTER_RTOL,
    throw: bool = True,
    fd_step: float = 1e-4,
    solver: str = "auto",
) -> SensitivityMatrix:
    r"""The sensitivity matrix `S` of the paper's eq. 8 at parameters `p`.

    **Arguments:**

    - `model`: an `AffineModel`; `p`: `(param,)` parameters (`None`: nominal).
    - `modes`: mode indices (rigid modes counted, as in `eigenpairs`), elastic only.
    - `sensors`: DOF indices, `"<node>:<dof>"` labels or `(node, dof)` pairs.
    - `method`: `"nelson"`, `"jacfwd"`, `"modal"` or `"fd"` (module notes).
    - `cluster_rtol`: relative gap under which eigenvalues form a cluster.
    - `throw`: raise `NumericalError` when a wanted mode is in a cluster;
      otherwise warn and return `result="cluster"` with NaN shape rows there.
    - `fd_step`: the step of `method="fd"` (central differences in `p`).
    - `solver`: for `"nelson"`, as in `mode_subset` (`"auto"`: LAPACK subset
      eigensolve and banded/sparse LU on the host on a CPU backend).

    **Returns:** a `SensitivityMatrix`: `S` of shape
    `(len(modes) * (len(sensors) + 1), n_params)`, shape rows first.
    """
    check_x64("sensitivity_matrix")
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    which = _check_which(model, modes)
    sens = sensor_indices(model, sensors)
    p = jnp.zeros(model.n_params) if p is None else jnp.asarray(p, dtype=jnp.float64)
    if p.shape != (model.n_params,):
        raise ValueError(f"p: expected shape ({model.n_params},), got {p.shape}")
    if not model.dense and method != "nelson":
        raise ValueError(f"method {method!r} needs dense matrices; a sparse model supports 'nelson' only")
    extra = {"step": float(fd_step)} if method == "fd" else {}
    if method == "nelson":
        extra = {"solver": resolve_solver(model, solver)}
    lam, phi_s, dlam, dphi_s, flags, lam_all, scale = (
        np.asarray(a) for a in _BLOCKS[method](model, p, which, sens, float(cluster_rtol), **extra)
    )
    scale = max(float(scale), np.finfo(float).tiny)
    n_rigid = int(np.sum(lam_all < RIGID_RTOL * scale))
    rigid = [i for i in which if i < n_rigid]
    if rigid:
        raise ValueError(f"modes: {rigid} are rigid-body modes (the model has {n_rigid}); ask for elastic modes")
    clusters, gaps = _clusters_and_gaps(lam, lam_all, which, flags, cluster_rtol, scale)
    if method in ("jacfwd", "fd"):
        dlam = np.where(flags[:, None], np.nan, dlam)
    dphi_s = np.where(flags[None, :, None], np.nan, dphi_s)
    if clusters:
        msg = _cluster_message(clusters, lam_all, cluster_rtol, method)
        if throw:
            raise NumericalError(msg)
        warnings.warn(msg, RuntimeWarning, stacklevel=2)
    S = np.asarray(stack_rows(dlam, dphi_s))
    labels = tuple(f"phi[{i}]@{model.dof_labels[s]}" for i in which for s in sens) + tuple(
        f"lambda[{i}]" for i in which
    )
    return SensitivityMatrix(
        S=S,
        row_labels=labels,
        param_names=model.param_names,
        modes=which,
        sensors=sens,
        eigenvalues=lam,
        shapes=phi_s,
        method=method,
        result="cluster" if clusters else "ok",
        clusters=clusters,
        stats={"n_rigid": n_rigid, "cluster_rtol": float(cluster_rtol), "relative_gaps": gaps},
    )
