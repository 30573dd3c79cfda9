"""Eigen-derivatives by Nelson's method, as the derivative rule of the eigensolve.

`mode_subset(model, p, which)` returns the eigenpairs `which` of
`K(p) phi = lambda M(p) phi`; its `jax.custom_jvp` rule is Nelson's method, so
`jax.jacfwd` (and `jax.jvp`, `jax.grad`) of anything built on the modes (MAC,
residuals, the least-squares objective) differentiates the wanted modes only,
with one factorization per mode for all parameters, and never forms a dense
`n x n` matrix per parameter: `K_i phi` is a segment sum over the `nnz_i`
entries of `K_i` and `phi^T K_i phi` costs `O(nnz_i)`.

Derivation (all parameters at once; `K_j`, `M_j` the influence matrices of
parameter `j`, mode `(lambda, phi)` with `phi^T M phi = 1`):

- Differentiating `(K - lambda M) phi = 0` and premultiplying by `phi^T` gives
  the eigenvalue derivative (Fox & Kapoor 1968)
  `dlambda_j = phi^T (K_j - lambda M_j) phi`.
- The eigenvector derivative then solves the singular system
  `(K - lambda M) dphi_j = -(K_j - lambda M_j - dlambda_j M) phi =: f_j`.
  Nelson (1976) writes `dphi_j = v_j + c_j phi`, where `v_j` is the particular
  solution with `v_k = 0` at the index `k` of the *largest* component of `phi`:
  row and column `k` of `K - lambda M` are replaced by the identity and
  `f_j[k]` by 0. For a simple eigenvalue the pinned matrix is nonsingular
  (its kernel would be spanned by `phi`, which has `phi_k != 0`), and the row
  dropped is implied by the others because `phi^T f_j = 0`. Pinning the largest
  component keeps the pinned matrix as well conditioned as the spectral gap
  allows. Differentiating the normalization `phi^T M phi = 1` gives
  `c_j = -phi^T M v_j - 1/2 phi^T M_j phi`.
- The right sides of all parameters share one LU factorization of the pinned
  matrix per mode; the modes are batched (one batched LU, one batched solve).
- Massless DOFs (a lumped mass with rotations): the derivation never inverts
  `M`, so it holds on the full `(K, M)` with a singular `M`; the pinned
  `K - lambda M` stays nonsingular because its kernel is still `span(phi)`
  (the massless rows of `K - lambda M` are those of `K`, and `K_mm` is positive
  definite). The tests check this against the condensed problem.

Close and repeated eigenvalues: two modes are *close* when
`|lambda_i - lambda_j| <= cluster_rtol * max(|lambda_i|, |lambda_j|) +
RIGID_RTOL * max|lambda|` (default `cluster_rtol = 1e-6`; the absolute floor
puts the rigid-body modes, `lambda ~ 0`, in one cluster). Within a cluster `R`
the eigenvectors are an arbitrary basis of the eigenspace and have no
derivative; the eigenvalues have directional derivatives, the eigenvalues of
`Phi_R^T (K_j - lambda M_j) Phi_R` (the adjacent basis: Mills-Curran 1988,
Dailey 1989, Friswell 1996), sorted ascending and given to the modes of the
cluster in their order. They are computed per parameter (the directional
derivative along `e_j`), which is what `jacfwd` asks for; the rule contracts
them linearly with the tangent, so `jvp` along a combination of parameters
gives the sum of the per-parameter one-sided derivatives (there is no linear
derivative there). Eigenvector derivatives of a clustered mode are never
returned as numbers: with `on_cluster="raise"` (default) using them raises an
`EquinoxRuntimeError` naming the problem (the check is attached to the
eigenvector tangents, so under `jit` a function of the eigenvalues alone never
triggers it; called eagerly the rule runs it anyway: pass `on_cluster="nan"`
there), with `on_cluster="nan"` they are NaN *by design*
and `cluster_flags` tells which; `sensitivity_matrix` uses the latter, reports
the clusters and warns.

Rigid-body modes are not "wanted": in a free-free structure they form a
cluster (so their eigenvector derivatives are refused), and the pinned
`K - 0 M` is singular when there is more than one. Ask for elastic modes
(indices counted with the rigid modes included, as in `eigenpairs`).

Solvers (`solver=`, static): `"host"` computes the modes by LAPACK's subset
eigensolver and solves the pinned systems by a banded (reverse Cuthill-McKee)
or sparse LU on the host, through `jax.pure_callback` (`_host.py`; JAX on CPU
has neither a subset `eigh` nor a banded LU); `"jax"` is pure JAX (full
Cholesky-reduced `eigh`, batched dense LU), for accelerators; `"auto"`
(default) takes `"host"` on a CPU backend and for sparse models, `"jax"`
otherwise. The host path knows the modes `0 .. max(which) + CLUSTER_HALF_WIDTH`
only, and takes the size of the spectrum for the cluster floor from
`_host.rayleigh_scale` (a lower bound of `lambda_max`); under `vmap` over
parameters its callbacks run sequentially.

Sensor rows only (`nelson_sensor_rows`, what `S` needs): with `P` the
pinning projector and `A` the pinned matrix (symmetric, commuting with `P`),
the sensor components of `v_j = A^-1 P f_j` are `E_s^T v_j = W^T f_j` with
`W = A^-1 P E_s`, and `phi^T M v_j = u^T f_j` with `u = A^-1 P M phi`: one
solve with `s + 1` right sides per mode instead of one per parameter, then
`W^T f_j = -(W^T K_j phi - lambda W^T M_j phi) + dlambda_j W^T M phi`, sparse
forms in `O(nnz_j (s + 1))` (the adjoint method; e.g. Lee, Kim & Jung, "Adjoint
method for eigenvector derivatives", or Mottershead, Link & Friswell 2011).

References: Nelson, "Simplified calculation of eigenvector derivatives",
AIAA J. 14(9), 1976; Fox & Kapoor, "Rates of change of eigenvalues and
eigenvectors", AIAA J. 6(12), 1968; Mills-Curran, AIAA J. 26(7), 1988; Dailey,
AIAA J. 27(4), 1989; Friswell, "The derivatives of repeated eigenvalues and
their associated eigenvectors", J. Vib. Acoust. 118, 1996.
"""

from __future__ import annotations


import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from ..linalg import _host
from ..model._affine import AffineModel
from ..linalg._eigen import condensed_eigh
from ._analysis import RIGID_RTOL  # one rigid-body tolerance for the whole engine

#: Relative gap below which two eigenvalues are treated as one cluster.
CLUSTER_RTOL = 1e-6
#: Half-width of the window of neighbouring modes searched for a cluster.
CLUSTER_HALF_WIDTH = 3
SOLVERS = ("auto", "host", "jax")

_CLUSTER_MESSAGE = (
    "eigenvector derivative of a wanted mode inside a cluster of close or repeated "
    "eigenvalues (or of a rigid-body mode): it does not exist for an arbitrary basis of "
    "the eigenspace. Use the eigenvalue derivatives only, choose other modes, or call "
    "mode_subset(..., on_cluster='nan') and check cluster_flags."
)


# ---------------------------------------------------------------------------
# Cluster detection
# ---------------------------------------------------------------------------


def close_matrix(lam_a, lam_b, lam_all, cluster_rtol: float = CLUSTER_RTOL, *, scale=None, xp=jnp) -> Bool[Array, "a b"]:
    """`close[i, j]`: eigenvalue `lam_a[i]` and `lam_b[j]` belong to one cluster.

    `scale` is the size of the spectrum (default `max |lam_all|`); `xp`: `jnp`
    or `np` (the host path).
    """
    scale = xp.max(xp.abs(lam_all)) if scale is None else scale
    floor = RIGID_RTOL * scale
    a, b = lam_a[:, None], lam_b[None, :]
    return xp.abs(a - b) <= cluster_rtol * xp.maximum(xp.abs(a), xp.abs(b)) + floor


def cluster_flags(
    lam_all, which: tuple[int, ...], cluster_rtol: float = CLUSTER_RTOL, *, scale=None, xp=jnp
) -> Bool[Array, " mode"]:
    """For each wanted mode, whether another mode is close to it (see the module notes)."""
    return cluster_flags_of(lam_all, np.asarray(which), cluster_rtol, scale=scale, xp=xp)


def cluster_flags_of(lam_all, modes, cluster_rtol: float = CLUSTER_RTOL, *, scale=None, xp=jnp):
    """`cluster_flags` for mode indices `modes` that may be traced (an array, not a static tuple)."""
    close = close_matrix(lam_all[modes], lam_all, lam_all, cluster_rtol, scale=scale, xp=xp)
    itself = modes[:, None] == xp.arange(lam_all.shape[0])[None, :]
    return xp.any(close & ~itself, axis=1)


# ---------------------------------------------------------------------------
# Sparse products with the influence matrices
# ---------------------------------------------------------------------------


def influence_products(model, phi: Float[Array, "dof mode"]):
    """`K_j phi`, `M_j phi` as `(param, dof, mode)` by segment sums over the COO entries."""
    n_par, n = model.n_params, model.n_dof
    seg = (jnp.arange(n_par)[:, None] * n + model.rows).ravel()
    gathered = phi[model.cols.ravel()]  # (param * nnz, mode)
    kphi = jax.ops.segment_sum(model.k_vals.ravel()[:, None] * gathered, seg, num_segments=n_par * n)
    mphi = jax.ops.segment_sum(model.m_vals.ravel()[:, None] * gathered, seg, num_segments=n_par * n)
    return kphi.reshape(n_par, n, -1), mphi.reshape(n_par, n, -1)


def influence_forms(model, phi_a, phi_b):
    """`phi_a^T K_j phi_b`, `phi_a^T M_j phi_b` as `(param, a, b)`, `O(nnz_j)` each."""
    pa = phi_a[model.rows]  # (param, nnz, a)
    pb = phi_b[model.cols]  # (param, nnz, b)
    qk = jnp.einsum("pe,pea,peb->pab", model.k_vals, pa, pb)
    qm = jnp.einsum("pe,pea,peb->pab", model.m_vals, pa, pb)
    return qk, qm


def influence_quadratic(model, phi):
    """`phi^T K_j phi`, `phi^T M_j phi` per mode, `(param, mode)`."""
    pr, pc = phi[model.rows], phi[model.cols]
    qk = jnp.einsum("pe,pem,pem->pm", model.k_vals, pr, pc)
    qm = jnp.einsum("pe,pem,pem->pm", model.m_vals, pr, pc)
    return qk, qm


# ---------------------------------------------------------------------------
# Solver back-ends: the modes, M x, and the pinned solves
# ---------------------------------------------------------------------------


def resolve_solver(model, solver: str) -> str:
    """`"host"` or `"jax"` for `solver` in `SOLVERS` (see the module notes)."""
    if solver not in SOLVERS:
        raise ValueError(f"solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
    if not model.dense:
        if solver == "jax":
            raise ValueError("solver='jax' needs dense matrices; a sparse model is solved on the host")
        return "host"
    if solver == "auto":
        return "host" if jax.default_backend() == "cpu" else "jax"
    return solver


def _host_parts(model, p):
    """Arrays that the host needs, and the host-side builder of the problem from them."""
    return model.host_parts(p)


def _sds(shape, like):
    return jax.ShapeDtypeStruct(shape, like.dtype)


def _n_modes(model) -> int:
    return model.n_dof - len(model.massless)


def known_count(model, which) -> int:
    """How many of the lowest modes the host path computes for `which` (window included)."""
    return min(max(which) + 1 + CLUSTER_HALF_WIDTH, _n_modes(model))


def host_eigs(model, p, count: int):
    """The lowest `count` eigenpairs on the host: `(lam, phi, scale)`."""
    args, build = _host_parts(model, p)

    def cb(*a):
        lam, phi, scale = build(*a).eigs(count)
        return lam, phi, np.float64(scale)

    shapes = (_sds((count,), p), _sds((model.n_dof, count), p), _sds((), p))
    return jax.pure_callback(cb, shapes, *args, vmap_method="sequential")


def mass_times(model, p, x):
    """`M(p) x`."""
    return model.mass_times(p, x)


def _pinned_jax(K, M, lam, pins):
    n = K.shape[0]

    def pinned(lam_i, k):
        A = K - lam_i * M
        e = jnp.arange(n) == k
        A = jnp.where(e[:, None] | e[None, :], 0.0, A)
        return A + jnp.diag(e.astype(A.dtype))

    return jax.vmap(pinned)(lam, pins)  # (mode, dof, dof)


def pinned_solve(model, p, lam, pins, rhs, solver: str):
    """`A_i^-1 P_i rhs_i` per mode (pinned `K - lam_i M`; `rhs` `(mode, dof, r)`)."""
    n = model.n_dof
    rhs = jnp.where((jnp.arange(n)[None, :] == pins[:, None])[:, :, None], 0.0, rhs)
    if solver == "jax":
        K, M = model.matrices(p)
        return jnp.linalg.solve(_pinned_jax(K, M, lam, pins), rhs)
    args, build = _host_parts(model, p)

    def cb(lam_, pins_, rhs_, *a):
        return build(*a).solve_pinned(np.asarray(lam_), np.asarray(pins_), np.asarray(rhs_))

    return jax.pure_callback(cb, _sds(rhs.shape, rhs), lam, pins, rhs, *args, vmap_method="sequential")


def known_modes(model, p, which, solver: str):
    """Modes known to the solver: `(lam_known, phi_known, scale)` (all modes for `"jax"`)."""
    if solver == "jax":
        K, M = model.matrices(p)
        lam_all, phi_all = condensed_eigh(K, M, model.massless, model.stiff)
        return lam_all, phi_all, jnp.max(jnp.abs(lam_all))
    return host_eigs(model, p, known_count(model, which))


# ---------------------------------------------------------------------------
# Eigenvalue derivatives (simple and clustered)
# ---------------------------------------------------------------------------


def _cluster_eigenvalue_derivatives(model, lam_all, phi_all, which, cluster_rtol, scale=None):
    """Adjacent-basis eigenvalue derivatives `(param, mode)` of every wanted mode.

    For wanted mode `i` a window of `2h + 1` consecutive modes is taken that
    holds `i`'s whole cluster (the cluster centred in it, clipped to the spectrum); the
    members keep their block of `Phi_W^T (K_j - lambda_i M_j) Phi_W`, the
    others are decoupled onto the diagonal at `-B` (before `i`) or `+B`
    (after `i`), `B` twice the block's Frobenius norm, above its spectral
    radius (twice its largest entry was not: a rank-one block over five
    modes has eigenvalue five times its entries). The sorted
    eigenvalue in the window position of `i` is then `i`'s derivative: the
    eigenvalues of the cluster's block do not depend on the basis of the
    eigenspace. A cluster of more than `2h + 1` modes is cut to the window (a
    window centred on `i` alone cut a fivefold cluster's end members, whose
    derivatives then turned with the eigensolver's basis).
    """
    n_modes = lam_all.shape[0]
    width = min(2 * CLUSTER_HALF_WIDTH + 1, n_modes)
    w = jnp.asarray(which)
    lam_w = lam_all[w]
    close = close_matrix(lam_w, lam_all, lam_all, cluster_rtol, scale=scale)  # (mode, all), itself included
    index = jnp.arange(n_modes)
    first = jnp.min(jnp.where(close, index, n_modes), axis=1)
    last = jnp.max(jnp.where(close, index, -1), axis=1)
    start = jnp.clip(first - (width - (last - first + 1)) // 2, 0, n_modes - width)
    win = start[:, None] + jnp.arange(width)[None, :]  # (mode, width)
    member = close[jnp.arange(w.shape[0])[:, None], win]

    def one_mode(win_i, member_i, lam_i, w_i, start_i):
        phi_w = phi_all[:, win_i]
        qk, qm = influence_forms(model, phi_w, phi_w)  # (param, width, width)
        d = qk - lam_i * qm
        keep = member_i[:, None] & member_i[None, :]
        d = jnp.where(keep, d, 0.0)
        big = 1.0 + 2.0 * jnp.sqrt(jnp.sum(d * d, axis=(1, 2)))  # (param,) above the spectral radius
        pad = jnp.where(member_i, 0.0, jnp.where(win_i < w_i, -1.0, 1.0))
        d = d + big[:, None, None] * jnp.diag(pad)[None]
        return jnp.linalg.eigvalsh(d)[:, w_i - start_i]

    return jax.vmap(one_mode, out_axes=1)(win, member, lam_w, w, start)


def eigenvalue_derivatives(model, lam_all, phi_all, which, cluster_rtol, scale=None, quadratic=None):
    """`(dlam, dlam_simple, qm, flags)`: `(param, mode)` adjacent-basis and Fox-Kapoor derivatives.

    `quadratic`: `(qk, qm)` = `phi^T K_j phi`, `phi^T M_j phi` when already formed.
    """
    w = jnp.asarray(which)
    lam, phi = lam_all[w], phi_all[:, w]
    flags = cluster_flags(lam_all, which, cluster_rtol, scale=scale)
    qk, qm = influence_quadratic(model, phi) if quadratic is None else quadratic  # (param, mode)
    dlam_simple = qk - lam[None, :] * qm
    dlam = jax.lax.cond(
        jnp.any(flags),
        lambda: jnp.where(
            flags[None, :],
            _cluster_eigenvalue_derivatives(model, lam_all, phi_all, which, cluster_rtol, scale),
            dlam_simple,
        ),
        lambda: dlam_simple,
    )
    return dlam, dlam_simple, qm, flags


# ---------------------------------------------------------------------------
# Nelson's method
# ---------------------------------------------------------------------------


def nelson_jacobian(
    model,
    p,
    lam_all: Float[Array, " all"],
    phi_all: Float[Array, "dof all"],
    which: tuple[int, ...],
    cluster_rtol: float = CLUSTER_RTOL,
    *,
    scale=None,
    solver: str = "jax",
):
    """Derivatives of the wanted modes with respect to every parameter.

    **Arguments:**

    - `model`: the affine model (its COO influence matrices are used); `p`: the parameters.
    - `lam_all`, `phi_all`: the known eigenpairs at `p` (all, or the lowest ones).
    - `which`: static tuple of wanted mode indices (rigid modes counted).
    - `cluster_rtol`: relative tolerance of the cluster test; `scale`: the
      size of the spectrum (default `max |lam_all|`).
    - `solver`: `"host"` or `"jax"` (see the module notes).

    **Returns:** `(dlam, dphi, flags)`: `(mode, param)`, `(dof, mode, param)`
    and the `(mode,)` cluster flags. Eigenvector derivatives of flagged modes
    are NaN; their eigenvalue derivatives are the adjacent-basis ones.
    """
    w = jnp.asarray(which)
    lam, phi = lam_all[w], phi_all[:, w]
    dlam, dlam_simple, qm, flags = eigenvalue_derivatives(model, lam_all, phi_all, which, cluster_rtol, scale)
    kphi, mphi = influence_products(model, phi)  # (param, dof, mode)
    Mphi = mass_times(model, p, phi)  # (dof, mode)
    # f_j = -(K_j - lam M_j - dlam_j M) phi, per mode: (mode, dof, param)
    f = -(kphi - lam[None, None, :] * mphi - dlam_simple[:, None, :] * Mphi[None])
    f = jnp.transpose(f, (2, 1, 0))
    pins = _host.pin_dofs(phi, model.massless, jnp)  # (mode,)
    v = pinned_solve(model, p, lam, pins, f, solver)  # (mode, dof, param)
    c = -jnp.einsum("nm,mnp->mp", Mphi, v) - 0.5 * qm.T  # (mode, param)
    dphi = v + c[:, None, :] * phi.T[:, :, None]
    dphi = jnp.where(flags[:, None, None], jnp.nan, dphi)
    return dlam.T, jnp.transpose(dphi, (1, 0, 2)), flags


def nelson_sensor_rows(model, p, which: tuple[int, ...], sensors: tuple[int, ...], cluster_rtol=CLUSTER_RTOL,
                       solver: str = "host"):
    """Nelson's derivatives at the sensor DOFs only, by the adjoint form (module notes).

    **Returns:** `(lam, phi_s, dlam, dphi_s, flags, lam_known, scale)`:
    `(mode,)`, `(sensor, mode)`, `(mode, param)`, `(sensor, mode, param)`,
    `(mode,)`, the known eigenvalues and the size of the spectrum.
    """
    w = jnp.asarray(which)
    s = jnp.asarray(sensors)
    ns, n = len(sensors), model.n_dof
    if solver == "jax":
        lam_k, phi_k, scale = known_modes(model, p, which, "jax")
        phi = phi_k[:, w]
        pins = _host.pin_dofs(phi, model.massless, jnp)
        Mphi = mass_times(model, p, phi)
        E = jnp.zeros((n, ns), p.dtype).at[s, jnp.arange(ns)].set(1.0)
        rhs = jnp.concatenate([jnp.broadcast_to(E, (len(which), n, ns)), Mphi.T[:, :, None]], axis=2)
        W = pinned_solve(model, p, lam_k[w], pins, rhs, "jax")
        adjoint = (W, Mphi)
    else:
        args, build = _host_parts(model, p)
        count = known_count(model, which)
        wh, sh = np.asarray(which), np.asarray(sensors)

        def cb(*a):
            return _host.modes_and_adjoint(build(*a), count, wh, sh)

        shapes = (_sds((count,), p), _sds((n, count), p), _sds((), p), _sds((len(which), n, ns + 1), p),
                  _sds((n, len(which)), p))
        lam_k, phi_k, scale, *adjoint = jax.pure_callback(cb, shapes, *args, vmap_method="sequential")
    return sensor_rows_from(model, which, sensors, cluster_rtol, lam_k, phi_k, scale, tuple(adjoint))


def host_sensor_parts(model, p, which: tuple[int, ...], sensors: tuple[int, ...]):
    """The host part of `nelson_sensor_rows` called directly, for concrete `model` and `p`.

    Outside `jit` this skips the callback's round trip between threads (on a
    loaded machine, each hand-over costs a scheduling delay); for a dense
    model the products of `sensor_rows_from` are formed here too
    (`_host.Influence`). **Returns:** the arguments of `sensor_rows_from`
    after `cluster_rtol`: `(lam, phi, scale, adjoint, products)`, `adjoint` =
    `(W, M phi)` for a sparse model and `None` where the products are formed
    (it is then not needed, nor sent to the device).
    """
    which_, sensors_ = np.asarray(which), np.asarray(sensors)
    count = known_count(model, which)
    if not model.dense:
        problem = model.host_problem(*(np.asarray(a) for a in model.host_arrays(jnp.asarray(p))))
        lam, phi, scale, W, mphi = _host.modes_and_adjoint(problem, count, which_, sensors_)
        return lam, phi, scale, (W, mphi), None
    influence = _host.influence_of(model)
    problem = _host.DenseProblem(*influence.matrices(p), model.massless, plan=influence.plan,
                                 stiff=model.stiff)
    lam, phi, scale, W, mphi = _host.modes_and_adjoint(problem, count, which_, sensors_)
    return lam, phi, scale, None, influence.sensor_products(phi[:, which_], lam[which_], W, mphi)


def adjoint_products(model, phi, lam, W, Mphi):
    """`(wkp, wm, qk, qm)` of `sensor_rows_from` in JAX, as `_host.Influence.sensor_products`."""
    ns = W.shape[2] - 1
    n_par, n = model.n_params, model.n_dof
    qk, qm = influence_quadratic(model, phi)
    # dense (param, dof) scatter + matmul while it is small, else a gather over the COO entries
    dense_forms = n_par * n <= 2**20
    pidx = jnp.broadcast_to(jnp.arange(n_par)[:, None], model.rows.shape)

    def one_mode(args):
        W_i, phi_i, lam_i = args
        g = (model.k_vals - lam_i * model.m_vals) * phi_i[model.cols]
        if dense_forms:
            G = jnp.zeros((n_par, n), g.dtype).at[pidx, model.rows].add(g)
            return G @ W_i
        Wg = jnp.take(W_i, model.rows.ravel(), axis=0).reshape(*model.rows.shape, ns + 1)
        return jnp.einsum("pe,per->pr", g, Wg)

    work = (n_par * n if dense_forms else model.rows.size) * (ns + 1)
    batch = len(lam) if work * len(lam) <= 2**24 else max(1, 2**24 // max(work, 1))
    wkp = jax.lax.map(one_mode, (W, phi.T, lam), batch_size=min(batch, len(lam)))  # (mode, param, s + 1)
    wm = jnp.einsum("mdr,dm->mr", W, Mphi)
    return wkp, wm, qk, qm


def sensor_rows_from(model, which, sensors, cluster_rtol, lam_k, phi_k, scale, adjoint, products=None):
    """The JAX part of `nelson_sensor_rows`, from the known modes and the adjoint solutions.

    `adjoint`: `(W, M phi)`, the adjoint solutions and the mass products of
    the wanted modes; `products`: `(wkp, wm, qk, qm)` formed on the host
    (`host_sensor_parts`; `adjoint` is then not needed), else formed here
    from `adjoint` (`adjoint_products`). With `W_i = A_i^-1 P_i [E_s, M
    phi_i]` and `f_j = -(K_j - lam_i M_j - dlam_j M) phi_i`, the sensor rows
    are `W_i[:, :s]^T f_j + c_j phi_i[s]`, `c_j = -W_i[:, s]^T f_j - phi_i^T M_j
    phi_i / 2` (module notes).
    """
    w = jnp.asarray(which)
    s = jnp.asarray(sensors)
    phi = phi_k[:, w]
    lam = lam_k[w]
    wkp, wm, qk, qm = adjoint_products(model, phi, lam, *adjoint) if products is None else products
    dlam, dlam_simple, qm, flags = eigenvalue_derivatives(model, lam_k, phi_k, which, cluster_rtol, scale, (qk, qm))
    dphi_s = combine_sensor_rows(wkp, wm, dlam_simple, qm, phi[s])
    dphi_s = jnp.where(flags[:, None, None], jnp.nan, dphi_s)
    return lam, phi[s], dlam.T, jnp.transpose(dphi_s, (2, 0, 1)), flags, lam_k, scale


def combine_sensor_rows(wkp, wm, dlam, qm, phi_s):
    """Nelson's sensor rows `(mode, param, sensor)` from the products (numpy or JAX arrays).

    `wkp` `(mode, param, s + 1)`, `wm` `(mode, s + 1)`, `dlam` and `qm`
    `(param, mode)`, `phi_s` `(sensor, mode)`; see `sensor_rows_from`.
    """
    ns = phi_s.shape[0]
    wf = -wkp + dlam.T[:, :, None] * wm[:, None, :]  # W^T f_j: (mode, param, s + 1)
    c = -wf[:, :, ns] - 0.5 * qm.T  # (mode, param)
    return wf[:, :, :ns] + c[:, :, None] * phi_s.T[:, None, :]


def host_sensor_rows(parts, which, sensors, cluster_rtol: float = CLUSTER_RTOL):
    """`(dlam, dphi_s)` as `sensor_rows_from` in numpy from `host_sensor_parts`, or `None` when the
    products were not formed on the host (sparse model) or a wanted mode is in a cluster (then
    `sensor_rows_from` gives its adjacent-basis rows)."""
    lam_k, phi_k, scale, _, products = parts
    if products is None or np.any(cluster_flags(lam_k, which, cluster_rtol, scale=scale, xp=np)):
        return None
    wkp, wm, qk, qm = products
    w = np.asarray(which)
    dlam = qk - lam_k[w][None, :] * qm  # (param, mode)
    dphi_s = combine_sensor_rows(wkp, wm, dlam, qm, phi_k[np.asarray(sensors)][:, w])
    return dlam.T, np.transpose(dphi_s, (2, 0, 1))


# ---------------------------------------------------------------------------
# The eigensolve with Nelson's method as its derivative rule
# ---------------------------------------------------------------------------


# Jitted cores, so that eager `jax.jacfwd(mode_subset)` runs compiled code.
@eqx.filter_jit
def _primal_core(model, p, which, solver):
    w = jnp.asarray(which)
    if solver == "jax":
        lam_all, phi_all, _ = known_modes(model, p, which, "jax")
    else:
        lam_all, phi_all, _ = host_eigs(model, p, max(which) + 1)
    return lam_all[w], phi_all[:, w]


@eqx.filter_jit
def _rule_core(model, p, which, cluster_rtol, solver):
    lam_all, phi_all, scale = known_modes(model, p, which, solver)
    dlam, dphi, flags = nelson_jacobian(model, p, lam_all, phi_all, which, cluster_rtol, scale=scale, solver=solver)
    w = jnp.asarray(which)
    return lam_all[w], phi_all[:, w], dlam, dphi, flags, lam_all, scale


@eqx.filter_custom_jvp
def _mode_subset(model, p, *, which, cluster_rtol, on_cluster, solver):
    return _primal_core(model, p, which, solver)


@_mode_subset.def_jvp
def _mode_subset_jvp(primals, tangents, *, which, cluster_rtol, on_cluster, solver):
    # Nelson's method (see the module docstring for the derivation). The
    # derivatives with respect to all parameters are formed from the primal
    # factorizations only, then contracted with the tangent: under `jacfwd`
    # (a vmap over basis tangents) they are computed once, not per column,
    # and the rule stays linear in the tangent, so reverse mode works too.
    model, p = primals
    t_model, t_p = tangents
    if jax.tree_util.tree_leaves(t_model):
        raise ValueError(
            "mode_subset differentiates with respect to the parameters p only; "
            "make a changing part of the model a parameter of the AffineModel"
        )
    if t_p is None:
        return _primal_core(model, p, which, solver), (None, None)
    lam, phi, dlam, dphi, flags, _, _ = _rule_core(model, p, which, cluster_rtol, solver)
    out = (lam, phi)
    if on_cluster == "raise":
        dphi = eqx.error_if(dphi, jnp.any(flags), _CLUSTER_MESSAGE)
    return out, (dlam @ t_p, dphi @ t_p)


def mode_subset(
    model: AffineModel,
    p: Float[Array, " param"],
    which: tuple[int, ...],
    *,
    cluster_rtol: float = CLUSTER_RTOL,
    on_cluster: str = "raise",
    solver: str = "auto",
) -> tuple[Float[Array, " mode"], Float[Array, "dof mode"]]:
    r"""Eigenpairs `which` of $K(p)\phi = \lambda M(p)\phi$, differentiated by Nelson's method.

    **Arguments:**

    - `model`: an `AffineModel` or a `SparseAffineModel` (not differentiated).
    - `p`: `(param,)` parameters (differentiated).
    - `which`: mode indices, counted with the rigid-body modes included as in
      `eigenpairs`; elastic modes only (see the module notes).
    - `cluster_rtol`: relative gap under which eigenvalues count as a cluster.
    - `on_cluster`: `"raise"` (eigenvector derivatives of clustered modes raise
      at run time when used) or `"nan"` (they are NaN; see `cluster_flags`).
    - `solver`: `"auto"`, `"host"` (scipy subset eigensolve and banded/sparse
      LU through `jax.pure_callback`) or `"jax"` (pure JAX, for accelerators).

    **Returns:** `(lam, phi)`, `(mode,)` and mass-normalized `(dof, mode)`
    (largest component positive). `jax.jacfwd` of any function of them uses
    Nelson's method (Nelson 1976) with adjacent-basis eigenvalue derivatives in
    clusters.
    """
    which = _check_which(model, which)
    if on_cluster not in ("raise", "nan"):
        raise ValueError(f"on_cluster must be 'raise' or 'nan', got {on_cluster!r}")
    solver = resolve_solver(model, solver)
    return _mode_subset(model, p, which=which, cluster_rtol=float(cluster_rtol), on_cluster=on_cluster, solver=solver)


def _check_which(model, which) -> tuple[int, ...]:
    if isinstance(which, int):
        which = (which,)
    which = tuple(int(i) for i in which)
    n_modes = _n_modes(model)
    if not which:
        raise ValueError("which: at least one mode is needed")
    if any(i < 0 or i >= n_modes for i in which):
        raise ValueError(f"which: mode indices must lie in [0, {n_modes}), got {which}")
    if len(set(which)) != len(which):
        raise ValueError(f"which: repeated mode indices in {which}")
    return which


def mode_derivatives(
    model, p, which: tuple[int, ...], cluster_rtol: float = CLUSTER_RTOL, solver: str = "auto"
):
    """All of Nelson's derivatives at `p` in one jitted call.

    **Returns:** `(lam, phi, dlam, dphi, flags, lam_known)`: the wanted
    eigenpairs, their derivatives `(mode, param)` and `(dof, mode, param)`
    (NaN eigenvector derivatives in clusters), the cluster flags and the
    eigenvalues the solver knows (all for `"jax"`, the lowest ones for `"host"`).
    """
    solver = resolve_solver(model, solver)
    return _rule_core(model, p, tuple(which), float(cluster_rtol), solver)[:6]
