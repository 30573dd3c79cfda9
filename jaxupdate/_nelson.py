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
from jaxtyping import Array, Bool, Float

from ._affine import AffineModel
from ._eigen import condensed_eigh

#: Relative gap below which two eigenvalues are treated as one cluster.
CLUSTER_RTOL = 1e-6
#: Relative level below which an eigenvalue is a rigid-body one (as in `_modal`).
RIGID_RTOL = 1e-10
#: Half-width of the window of neighbouring modes searched for a cluster.
CLUSTER_HALF_WIDTH = 3

_CLUSTER_MESSAGE = (
    "eigenvector derivative of a wanted mode inside a cluster of close or repeated "
    "eigenvalues (or of a rigid-body mode): it does not exist for an arbitrary basis of "
    "the eigenspace. Use the eigenvalue derivatives only, choose other modes, or call "
    "mode_subset(..., on_cluster='nan') and check cluster_flags."
)


# ---------------------------------------------------------------------------
# Cluster detection
# ---------------------------------------------------------------------------


def close_matrix(lam_a, lam_b, lam_all, cluster_rtol: float = CLUSTER_RTOL) -> Bool[Array, "a b"]:
    """`close[i, j]`: eigenvalue `lam_a[i]` and `lam_b[j]` belong to one cluster."""
    floor = RIGID_RTOL * jnp.max(jnp.abs(lam_all))
    a, b = lam_a[:, None], lam_b[None, :]
    return jnp.abs(a - b) <= cluster_rtol * jnp.maximum(jnp.abs(a), jnp.abs(b)) + floor


def cluster_flags(lam_all, which: tuple[int, ...], cluster_rtol: float = CLUSTER_RTOL) -> Bool[Array, " mode"]:
    """For each wanted mode, whether another mode is close to it (see the module notes)."""
    w = jnp.asarray(which)
    close = close_matrix(lam_all[w], lam_all, lam_all, cluster_rtol)
    close = close.at[jnp.arange(len(which)), w].set(False)
    return jnp.any(close, axis=1)


# ---------------------------------------------------------------------------
# Sparse products with the influence matrices
# ---------------------------------------------------------------------------


def influence_products(model: AffineModel, phi: Float[Array, "dof mode"]):
    """`K_j phi`, `M_j phi` as `(param, dof, mode)` by segment sums over the COO entries."""
    n_par, n = model.n_params, model.n_dof
    seg = (jnp.arange(n_par)[:, None] * n + model.rows).ravel()
    gathered = phi[model.cols.ravel()]  # (param * nnz, mode)
    kphi = jax.ops.segment_sum(model.k_vals.ravel()[:, None] * gathered, seg, num_segments=n_par * n)
    mphi = jax.ops.segment_sum(model.m_vals.ravel()[:, None] * gathered, seg, num_segments=n_par * n)
    return kphi.reshape(n_par, n, -1), mphi.reshape(n_par, n, -1)


def influence_forms(model: AffineModel, phi_a, phi_b):
    """`phi_a^T K_j phi_b`, `phi_a^T M_j phi_b` as `(param, a, b)`, `O(nnz_j)` each."""
    pa = phi_a[model.rows]  # (param, nnz, a)
    pb = phi_b[model.cols]  # (param, nnz, b)
    qk = jnp.einsum("pe,pea,peb->pab", model.k_vals, pa, pb)
    qm = jnp.einsum("pe,pea,peb->pab", model.m_vals, pa, pb)
    return qk, qm


def influence_quadratic(model: AffineModel, phi):
    """`phi^T K_j phi`, `phi^T M_j phi` per mode, `(param, mode)`."""
    pr, pc = phi[model.rows], phi[model.cols]
    qk = jnp.einsum("pe,pem,pem->pm", model.k_vals, pr, pc)
    qm = jnp.einsum("pe,pem,pem->pm", model.m_vals, pr, pc)
    return qk, qm


# ---------------------------------------------------------------------------
# Eigenvalue derivatives (simple and clustered)
# ---------------------------------------------------------------------------


def _cluster_eigenvalue_derivatives(model, lam_all, phi_all, which, cluster_rtol):
    """Adjacent-basis eigenvalue derivatives `(param, mode)` of every wanted mode.

    For wanted mode `i` a window of `2h + 1` neighbouring modes is taken; the
    members of `i`'s cluster keep their block of `Phi_W^T (K_j - lambda_i M_j)
    Phi_W`, the others are decoupled onto the diagonal at `-B` (before `i`) or
    `+B` (after `i`), `B` above the spectral radius of the block. The sorted
    eigenvalue in the window position of `i` is then `i`'s derivative.
    """
    h = CLUSTER_HALF_WIDTH
    n_modes = lam_all.shape[0]
    w = jnp.asarray(which)
    offsets = jnp.arange(-h, h + 1)
    win = w[:, None] + offsets[None, :]  # (mode, 2h+1)
    valid = (win >= 0) & (win < n_modes)
    win_c = jnp.clip(win, 0, n_modes - 1)
    lam_w = lam_all[w]
    member = valid & close_matrix(lam_w, lam_all, lam_all, cluster_rtol)[jnp.arange(len(which))[:, None], win_c]

    def one_mode(win_i, member_i, lam_i):
        phi_w = phi_all[:, win_i]
        qk, qm = influence_forms(model, phi_w, phi_w)  # (param, 2h+1, 2h+1)
        d = qk - lam_i * qm
        keep = member_i[:, None] & member_i[None, :]
        d = jnp.where(keep, d, 0.0)
        big = 1.0 + 2.0 * jnp.max(jnp.abs(d), axis=(1, 2))  # (param,)
        pad = jnp.where(member_i, 0.0, jnp.where(offsets < 0, -1.0, 1.0))
        d = d + big[:, None, None] * jnp.diag(pad)[None]
        return jnp.linalg.eigvalsh(d)[:, h]

    return jax.vmap(one_mode, out_axes=1)(win_c, member, lam_w)


# ---------------------------------------------------------------------------
# Nelson's method
# ---------------------------------------------------------------------------


def nelson_jacobian(
    model: AffineModel,
    K: Float[Array, "dof dof"],
    M: Float[Array, "dof dof"],
    lam_all: Float[Array, " all"],
    phi_all: Float[Array, "dof all"],
    which: tuple[int, ...],
    cluster_rtol: float = CLUSTER_RTOL,
):
    """Derivatives of the wanted modes with respect to every parameter.

    **Arguments:**

    - `model`: the affine model (its COO influence matrices are used).
    - `K`, `M`: `K(p)`, `M(p)`; `lam_all`, `phi_all`: all eigenpairs at `p`.
    - `which`: static tuple of wanted mode indices (rigid modes counted).
    - `cluster_rtol`: relative tolerance of the cluster test.

    **Returns:** `(dlam, dphi, flags)`: `(mode, param)`, `(dof, mode, param)`
    and the `(mode,)` cluster flags. Eigenvector derivatives of flagged modes
    are NaN; their eigenvalue derivatives are the adjacent-basis ones.
    """
    w = jnp.asarray(which)
    lam, phi = lam_all[w], phi_all[:, w]
    n = K.shape[0]
    flags = cluster_flags(lam_all, which, cluster_rtol)

    kphi, mphi = influence_products(model, phi)  # (param, dof, mode)
    qk, qm = influence_quadratic(model, phi)  # (param, mode)
    dlam_simple = qk - lam[None, :] * qm
    dlam = jax.lax.cond(
        jnp.any(flags),
        lambda: jnp.where(
            flags[None, :],
            _cluster_eigenvalue_derivatives(model, lam_all, phi_all, which, cluster_rtol),
            dlam_simple,
        ),
        lambda: dlam_simple,
    )

    Mphi = M @ phi  # (dof, mode)
    # f_j = -(K_j - lam M_j - dlam_j M) phi, per mode: (mode, dof, param)
    f = -(kphi - lam[None, None, :] * mphi - dlam_simple[:, None, :] * Mphi[None])
    f = jnp.transpose(f, (2, 1, 0))
    pin = jnp.argmax(jnp.abs(phi), axis=0)  # (mode,)

    def pinned(lam_i, k):
        A = K - lam_i * M
        e = jnp.arange(n) == k
        A = jnp.where(e[:, None] | e[None, :], 0.0, A)
        return A + jnp.diag(e.astype(A.dtype))

    A = jax.vmap(pinned)(lam, pin)  # (mode, dof, dof)
    f = jnp.where((jnp.arange(n)[None, :] == pin[:, None])[:, :, None], 0.0, f)
    v = jnp.linalg.solve(A, f)  # (mode, dof, param)
    c = -jnp.einsum("nm,mnp->mp", Mphi, v) - 0.5 * qm.T  # (mode, param)
    dphi = v + c[:, None, :] * phi.T[:, :, None]
    dphi = jnp.where(flags[:, None, None], jnp.nan, dphi)
    return dlam.T, jnp.transpose(dphi, (1, 0, 2)), flags


# ---------------------------------------------------------------------------
# The eigensolve with Nelson's method as its derivative rule
# ---------------------------------------------------------------------------


def _all_modes(model: AffineModel, p):
    K, M = model.matrices(p)
    lam_all, phi_all = condensed_eigh(K, M, model.massless)
    return K, M, lam_all, phi_all


# Jitted cores, so that eager `jax.jacfwd(mode_subset)` runs compiled code.
@eqx.filter_jit
def _primal_core(model, p, which):
    _, _, lam_all, phi_all = _all_modes(model, p)
    w = jnp.asarray(which)
    return lam_all[w], phi_all[:, w]


@eqx.filter_jit
def _rule_core(model, p, which, cluster_rtol):
    K, M, lam_all, phi_all = _all_modes(model, p)
    dlam, dphi, flags = nelson_jacobian(model, K, M, lam_all, phi_all, which, cluster_rtol)
    w = jnp.asarray(which)
    return lam_all[w], phi_all[:, w], dlam, dphi, flags


@eqx.filter_custom_jvp
def _mode_subset(model, p, *, which, cluster_rtol, on_cluster):
    return _primal_core(model, p, which)


@_mode_subset.def_jvp
def _mode_subset_jvp(primals, tangents, *, which, cluster_rtol, on_cluster):
    # Nelson's method (see the module docstring for the derivation). The
    # derivatives with respect to all parameters are formed from the primal
    # factorizations only, then contracted with the tangent: under `jacfwd`
    # (a vmap over basis tangents) they are computed once, not per column.
    model, p = primals
    t_model, t_p = tangents
    if jax.tree_util.tree_leaves(t_model):
        raise ValueError(
            "mode_subset differentiates with respect to the parameters p only; "
            "make a changing part of the model a parameter of the AffineModel"
        )
    if t_p is None:
        return _primal_core(model, p, which), (None, None)
    lam, phi, dlam, dphi, flags = _rule_core(model, p, which, cluster_rtol)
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
) -> tuple[Float[Array, " mode"], Float[Array, "dof mode"]]:
    r"""Eigenpairs `which` of $K(p)\phi = \lambda M(p)\phi$, differentiated by Nelson's method.

    **Arguments:**

    - `model`: an `AffineModel` (not differentiated).
    - `p`: `(param,)` parameters (differentiated).
    - `which`: mode indices, counted with the rigid-body modes included as in
      `eigenpairs`; elastic modes only (see the module notes).
    - `cluster_rtol`: relative gap under which eigenvalues count as a cluster.
    - `on_cluster`: `"raise"` (eigenvector derivatives of clustered modes raise
      at run time when used) or `"nan"` (they are NaN; see `cluster_flags`).

    **Returns:** `(lam, phi)`, `(mode,)` and mass-normalized `(dof, mode)`
    (largest component positive). `jax.jacfwd` of any function of them uses
    Nelson's method (Nelson 1976) with adjacent-basis eigenvalue derivatives in
    clusters.
    """
    which = _check_which(model, which)
    if on_cluster not in ("raise", "nan"):
        raise ValueError(f"on_cluster must be 'raise' or 'nan', got {on_cluster!r}")
    return _mode_subset(model, p, which=which, cluster_rtol=float(cluster_rtol), on_cluster=on_cluster)


def _check_which(model: AffineModel, which) -> tuple[int, ...]:
    if isinstance(which, int):
        which = (which,)
    which = tuple(int(i) for i in which)
    n_modes = model.n_dof - len(model.massless)
    if not which:
        raise ValueError("which: at least one mode is needed")
    if any(i < 0 or i >= n_modes for i in which):
        raise ValueError(f"which: mode indices must lie in [0, {n_modes}), got {which}")
    if len(set(which)) != len(which):
        raise ValueError(f"which: repeated mode indices in {which}")
    return which


@eqx.filter_jit
def mode_derivatives(model: AffineModel, p, which: tuple[int, ...], cluster_rtol: float = CLUSTER_RTOL):
    """All of Nelson's derivatives at `p` in one jitted call.

    **Returns:** `(lam, phi, dlam, dphi, flags, lam_all)`: the wanted
    eigenpairs, their derivatives `(mode, param)` and `(dof, mode, param)`
    (NaN eigenvector derivatives in clusters), the cluster flags and all
    eigenvalues (for reports).
    """
    K, M, lam_all, phi_all = _all_modes(model, p)
    dlam, dphi, flags = nelson_jacobian(model, K, M, lam_all, phi_all, which, cluster_rtol)
    w = jnp.asarray(which)
    return lam_all[w], phi_all[:, w], dlam, dphi, flags, lam_all
