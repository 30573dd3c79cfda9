r"""The modes the residuals need, with the one derivative rule of the engine.

`tracked_modes(model, p, phi_ref, use, window=, sensors=)` returns, for each
test-mode slot, the eigenvalue and the sensor rows of the window mode that
tracks the slot's reference shape: the eigenpairs of
$K(p)\phi = \lambda M(p)\phi$ (host LAPACK subset solve on CPU, pure JAX on
accelerators), each slot assigned one window mode by the largest mass-weighted
overlap $|\phi_{ref}^T M(p) \phi|$, *one-to-one* (the Hungarian method,
`scipy.optimize.linear_sum_assignment`; used slots first, so that an unused
slot never takes a used slot's mode). A pair thus follows its mode through an
eigenvalue crossing instead of its index.

Its `jax.custom_jvp` rule is Nelson's method in the adjoint, sensor-row form
(see `_nelson.py`, "Sensor rows only"), contracted with the tangent *before*
any product with the influence matrices: for a direction $t$,
$K_t = \sum_j t_j K_j$, $M_t = \sum_j t_j M_j$ and slot $i$ with mode
$(\lambda_i, \phi_i)$, pinned matrix $A_i$ and adjoint solutions
$W_i = A_i^{-1} P_i [E_s, M\phi_i]$ (one banded solve with $s + 1$ right sides
per slot, computed once per point),

- $\dot\lambda_i = \phi_i^T (K_t - \lambda_i M_t) \phi_i$ (Fox & Kapoor 1968),
- $f_i = -(K_t - \lambda_i M_t - \dot\lambda_i M) \phi_i$,
- $\dot z_i = W_i[:, :s]^T f_i + c_i \phi_i[s]$,
  $c_i = -W_i[:, s]^T f_i - \tfrac12 \phi_i^T M_t \phi_i$ (Nelson 1976).

$K_t \phi_i$ is one segment sum over the influence entries, so a tangent costs
$O(\mathrm{nnz} + n s)$ per slot, whatever the number of parameters: a full
sensitivity matrix pays one per parameter (rule `"products"`: the products
with every parameter formed once). The full-DOF eigenvector derivative is
never formed here (`_nelson.mode_subset` gives it where something needs it).

A fit (`active` given: the tangents live on `k` fitted parameters) takes the
*forward* form instead (`basis_rows`): per slot and fitted parameter one
pinned solve $v_{ij} = A_i^{-1} P_i f_{ij}$, $\dot z_{ij} = v_{ij}[s] +
c_{ij} \phi_i[s]$, $c_{ij} = -\phi_i^T M v_{ij} - \tfrac12 \phi_i^T M_j
\phi_i$: $k$ right sides per slot against the adjoint form's $s + 1$, which
is what a fit at many sensors pays at every Levenberg-Marquardt step (the
storey frame of 10,440 DOF: 121 right sides per slot, and 95 % of the job's
time). Its columns do not depend on the tangent; the tangent only contracts
them, a linear map that optimistix can transpose.

Clusters (close or repeated eigenvalues, `_nelson.cluster_flags`): a slot whose
mode lies in a cluster gets the adjacent-basis eigenvalue derivative
(per parameter, contracted with the tangent, as `mode_subset` does), flagged
in the returned `flags`. A shape derivative does not exist for an arbitrary
basis of the eigenspace; its sensor rows get the derivative of a *smooth*
basis of the cluster's eigenspace instead (`cluster_rows`): the
out-of-cluster part $v$ from the deflated solve
$(K - \lambda_i M + M\Phi_c \Phi_c^T M) v = -(I - M \Phi_c \Phi_c^T)(K_t - \lambda_i M_t)\phi_i$
($\Phi_c$ the known modes of the cluster, slots or not; in adjoint form,
`cluster_adjoint`), and inside the cluster
$-\tfrac12 \Phi_c \Phi_c^T M_t \phi_i$, which keeps the basis
mass-orthonormal. The in-cluster rotation is left out: it is arbitrary, and
the residual that uses these rows (`_distance.cluster_turn`) does not depend
on it when all of a cluster's modes are slots. Dense models solve the
deflated system (host LU or JAX); sparse ones the equivalent bordered
system `[[K - lambda_i M, M Phi_c], [Phi_c^T M, 0]]` (`SparseProblem.solve_deflated`).

The slot assignment can be guided (`order`): slots whose references span a
cluster of the reference model share its modes by the pairing of their test
modes (`assign_slots`), since the overlaps with an arbitrary basis of an
eigenspace cannot say which split mode is which.

References: Nelson, AIAA J. 14(9), 1976; Fox & Kapoor, AIAA J. 6(12), 1968;
Lee, Kim & Jung, "Adjoint method for eigenvector derivatives"; Kuhn, "The
Hungarian method for the assignment problem", 1955.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize

from ..linalg import _host
from ._pairing import FREQ_WINDOW, pair_modes
from ._nelson import (
    CLUSTER_RTOL,
    _cluster_eigenvalue_derivatives,
    adjoint_products,
    combine_sensor_rows,
    _host_parts,
    _pinned_jax,
    _sds,
    cluster_flags_of,
    close_matrix,
    influence_forms,
    known_count,
    known_modes,
    mass_times,
    pinned_solve,
    resolve_solver,
)

RULES = ("directional", "products")


def assign_slots(overlap: np.ndarray, use: np.ndarray, guide: np.ndarray | None = None,
                 z_window: np.ndarray | None = None, lam_window: np.ndarray | None = None) -> np.ndarray:
    """One window mode per slot, one-to-one, by the largest total overlap (Hungarian method).

    **Arguments:** `overlap` `(slot, window)` (non-negative), `use` `(slot,)`
    (non-zero for a used slot); optional `guide` `(2 + sensor, slot)`: per
    slot a group number (row 0, `< 0`: none), the test eigenvalue (row 1)
    and the test shape at the sensors (rows 2:), with the window modes'
    sensor rows `z_window` `(sensor, window)` and eigenvalues `lam_window`.
    Used slots are assigned first among all window modes; unused ones then
    take the modes left, in order. The used slots of one group (references
    that span a cluster of repeated eigenvalues, whose basis is arbitrary:
    their overlaps say which modes the group takes, not which slot takes
    which) then share the group's modes as the test modes pair with them
    (`_pairing.pair_modes`: MAC within the frequency window, clusters
    turned to the test shapes).

    **Returns:** `(slot,)` window positions, all distinct.
    """
    overlap = np.asarray(overlap, dtype=np.float64)
    n_slot, n_win = overlap.shape
    if n_slot > n_win:
        raise ValueError(f"{n_slot} slots cannot be tracked one-to-one in a window of {n_win} modes")
    used = np.flatnonzero(np.asarray(use) != 0)
    out = np.full(n_slot, -1, dtype=np.int32)
    # NaN overlaps (a failed eigensolve) rank last, never first.
    score = np.where(np.isfinite(overlap), overlap, -1.0)
    if used.size:
        r, c = scipy.optimize.linear_sum_assignment(score[used], maximize=True)
        out[used[r]] = c
    if guide is not None and used.size:
        _pair_groups(out, used, np.asarray(guide), np.asarray(z_window), np.asarray(lam_window))
    rest = np.flatnonzero(out < 0)
    out[rest] = np.setdiff1d(np.arange(n_win), out[out >= 0])[: rest.size]
    return out


def _pair_groups(out, used, guide, z_window, lam_window):
    """Re-share each group's modes among its slots by the pairing of their test modes (`assign_slots`)."""
    group, lam_t, z_t = guide[0], guide[1], guide[2:]
    for g in np.unique(group[used]):
        mine = used[group[used] == g] if g >= 0 else used[:0]
        modes = np.sort(out[mine])
        tested = lam_t[mine] > 0  # a companion slot (`_distance.cluster_slots`) has no test mode
        if np.count_nonzero(tested) < 1 or mine.size < 2 or not np.all(np.isfinite(z_window[:, modes])):
            continue
        f_m = np.sqrt(np.maximum(lam_window[modes], 0.0))
        mt = mine[tested]
        pr = pair_modes(z_t[:, mt], z_window[:, modes], np.sqrt(np.maximum(lam_t[mt], 0.0)), f_m,
                        mac_threshold=0.0, freq_window=FREQ_WINDOW)
        taken = np.zeros(modes.size, dtype=bool)
        new = np.full(mine.size, -1)
        new[np.flatnonzero(tested)[pr.test]] = modes[pr.model]
        taken[pr.model] = True
        # a test mode without an admissible partner takes what is left, by frequency, then the companions
        left = np.flatnonzero((new < 0) & tested)
        left = np.concatenate([left[np.argsort(lam_t[mine[left]], kind="stable")], np.flatnonzero(~tested)])
        new[left] = modes[~taken]
        out[mine] = new


def _overlap(phi_ref, mphi_w):
    return np.abs(np.asarray(phi_ref).T @ mphi_w)


def _host_modes(problem, count, window, phi_ref, use, guide, sensors):
    """The known modes, `M phi` of the window modes, and the slots' assignment."""
    lam, phi, scale = problem.eigs(count)
    mphi_w = problem.mass_times(phi[:, window])
    slots = assign_slots(_overlap(phi_ref, mphi_w), use, guide, phi[np.ix_(sensors, window)], lam[window])
    return lam, phi, np.float64(scale), slots, mphi_w


def _host_primal(problem, count, window, phi_ref, use, guide, sensors):
    return _host_modes(problem, count, window, phi_ref, use, guide, sensors)[:4]


def _host_rule(problem, count, window, sensors, phi_ref, use, guide):
    lam, phi, scale, slots, mphi_w = _host_modes(problem, count, window, phi_ref, use, guide, sensors)
    modes = window[slots]
    pins = _host.pin_dofs(phi[:, modes], problem.massless)
    mphi = mphi_w[:, slots]  # M phi of the slots' modes: columns of the window's
    # the pinned solves of the used slots only: an unused slot's shape derivative is zero (`tracked_modes`)
    used = np.flatnonzero(np.asarray(use) != 0)
    W = np.zeros((slots.size, phi.shape[0], len(sensors) + 1))
    W[used] = problem.solve_pinned(lam[modes[used]], pins[used], _host.adjoint_rhs(mphi[:, used], sensors))
    return lam, phi, scale, slots, W, mphi


def _assign_callback(overlap, use, guide, z_window, lam_window):
    def cb(*a):
        return assign_slots(*(np.asarray(x) for x in a))

    return jax.pure_callback(cb, jax.ShapeDtypeStruct(use.shape, jnp.int32), overlap, use, guide, z_window,
                             lam_window, vmap_method="sequential")


def _known_and_slots(model, p, phi_ref, use, order, window, solver, with_adjoint, sensors=()):
    """The known modes, the slot assignment and (with `with_adjoint`) `W`, `M phi` of the slots' modes."""
    count = known_count(model, window)
    n, n_slot, ns = model.n_dof, phi_ref.shape[1], len(sensors)
    win = np.asarray(window)
    if solver == "jax":
        lam_k, phi_k, scale = known_modes(model, p, window, "jax")
        mphi_w = mass_times(model, p, phi_k[:, win])
        slots = _assign_callback(jnp.abs(phi_ref.T @ mphi_w), use, order,
                                 phi_k[jnp.asarray(sensors)][:, win], lam_k[win])
        if not with_adjoint:
            return lam_k, phi_k, scale, slots, None
        modes = jnp.asarray(win)[slots]
        pins = _host.pin_dofs(phi_k[:, modes], model.massless, jnp)
        mphi = mphi_w[:, slots]
        E = jnp.zeros((n, ns), p.dtype).at[jnp.asarray(sensors), jnp.arange(ns)].set(1.0)
        rhs = jnp.concatenate([jnp.broadcast_to(E, (n_slot, n, ns)), mphi.T[:, :, None]], axis=2)
        rhs = jnp.where((jnp.arange(n)[None, :] == pins[:, None])[:, :, None], 0.0, rhs)
        K, M = model.matrices(p)
        W = jnp.linalg.solve(_pinned_jax(K, M, lam_k[modes], pins), rhs)
        return lam_k, phi_k, scale, slots, (W, mphi)
    args, build = _host_parts(model, p)
    sens = np.asarray(sensors, dtype=np.int64)
    base = (_sds((count,), p), _sds((n, count), p), _sds((), p), jax.ShapeDtypeStruct((n_slot,), jnp.int32))
    if with_adjoint:
        def cb(ref, u, r, *a):
            return _host_rule(build(*a), count, win, sens, np.asarray(ref), np.asarray(u), np.asarray(r))

        shapes = base + (_sds((n_slot, n, ns + 1), p), _sds((n, n_slot), p))
        lam_k, phi_k, scale, slots, W, mphi = jax.pure_callback(cb, shapes, phi_ref, use, order, *args,
                                                                vmap_method="sequential")
        return lam_k, phi_k, scale, slots, (W, mphi)

    def cb(ref, u, r, *a):
        return _host_primal(build(*a), count, win, np.asarray(ref), np.asarray(u), np.asarray(r), sens)

    lam_k, phi_k, scale, slots = jax.pure_callback(cb, base, phi_ref, use, order, *args, vmap_method="sequential")
    return lam_k, phi_k, scale, slots, None


def _outputs(lam_k, phi_k, scale, slots, window, sensors, cluster_rtol):
    modes = jnp.asarray(np.asarray(window))[slots]
    z = phi_k[jnp.asarray(sensors)][:, modes]
    flags = cluster_flags_of(lam_k, modes, cluster_rtol, scale=scale)
    return (lam_k[modes], z, slots, flags), modes


@eqx.filter_custom_jvp
def _tracked(model, p, phi_ref, use, order, active, *, window, sensors, cluster_rtol, solver, rule):
    known = _known_and_slots(model, p, phi_ref, use, order, window, solver, with_adjoint=False, sensors=sensors)
    return _outputs(*known[:4], window, sensors, cluster_rtol)[0]


def directional_rows(model, t, lam, phi, z, W, mphi):
    """`(dlam, dz)` of the slots' modes along the parameter direction `t` (module notes; simple modes).

    `lam` `(slot,)`, `phi` `(dof, slot)`, `z` `(sensor, slot)`, `W` `(slot, dof, sensor + 1)`,
    `mphi` `(dof, slot)`.
    """
    n, ns = model.n_dof, z.shape[0]
    rows, cols = model.rows.ravel(), model.cols.ravel()
    kt, mt = (t[:, None] * model.k_vals).ravel(), (t[:, None] * model.m_vals).ravel()
    gathered = phi[cols]  # (entry, slot)
    ktphi = jax.ops.segment_sum(kt[:, None] * gathered, rows, num_segments=n)
    mtphi = jax.ops.segment_sum(mt[:, None] * gathered, rows, num_segments=n)
    qk = jnp.sum(phi * ktphi, axis=0)
    qm = jnp.sum(phi * mtphi, axis=0)
    dlam = qk - lam * qm
    f = -(ktphi - lam[None, :] * mtphi - dlam[None, :] * mphi)
    wf = jnp.einsum("snr,ns->sr", W, f)  # (slot, sensor + 1)
    c = -wf[:, ns] - 0.5 * qm
    return dlam, wf[:, :ns].T + c[None, :] * z


def _host_forward(problem, lam, pins, rhs):
    """`A_i^-1 P_i rhs_i` for the slots and tangents with a non-zero right side only (an unused
    slot and a padded parameter slot have none): `rhs` `(slot, dof, k)`."""
    out = np.zeros(rhs.shape)
    live = np.flatnonzero(np.any(rhs != 0.0, axis=(1, 2)))
    cols = np.flatnonzero(np.any(rhs != 0.0, axis=(0, 1)))
    if live.size and cols.size:
        out[np.ix_(live, np.arange(rhs.shape[1]), cols)] = problem.solve_pinned(
            lam[live], pins[live], np.ascontiguousarray(rhs[np.ix_(live, np.arange(rhs.shape[1]), cols)]))
    return out


def _forward_solve(model, p, lam, pins, rhs, solver):
    """`A_i^-1 P_i rhs_i` of the slots' pinned matrices, `rhs` `(slot, dof, k)` (`_nelson.pinned_solve`,
    on the host skipping the zero right sides)."""
    if solver == "jax":
        return pinned_solve(model, p, lam, pins, rhs, solver)
    args, build = _host_parts(model, p)

    def cb(lam_, pins_, rhs_, *a):
        return _host_forward(build(*a), np.asarray(lam_), np.asarray(pins_), np.asarray(rhs_))

    return jax.pure_callback(cb, _sds(rhs.shape, rhs), lam, pins, rhs, *args, vmap_method="sequential")


def basis_rows(model, p, lam, phi, z, mphi, use, active, sensors, solver):
    r"""`(dlam, dz)` of the slots' modes along each fitted parameter: `(slot, k)` and `(sensor, slot, k)`.

    `lam` `(slot,)`, `phi` `(dof, slot)`, `z` `(sensor, slot)`, `mphi` `(dof,
    slot)` (`M phi`); `use` `(slot,)`: non-zero for the slots whose shape
    derivative is wanted (the caller leaves out unused slots and those in a
    cluster: they get no solve and a zero column here).

    Nelson's method in its forward form, one pinned solve per slot and *fitted
    parameter* (`v_ij = A_i^{-1} P_i f_ij`, `dz_ij = v_ij[s] + c_ij phi_i[s]`,
    `c_ij = -phi_i^T M v_ij - phi_i^T M_j phi_i / 2`), against the adjoint
    form's `s + 1` per slot: a fit of `k` parameters at `s` sensor rows needs
    `k << s + 1` (the 1e4-DOF storey frame: at most 16 against 121). The
    columns do not depend on the tangent, so they are formed once per point
    and the tangent only contracts them (a linear map, as optimistix's
    transposes need). `active` `(k,)` as for `tracked_modes`; an index `>=
    n_params` gives a zero column (no solve on the host: `_host_forward`; the
    JAX solver path solves it, a zero right side).
    """
    n = model.n_dof

    def take(a):
        return a.at[active].get(mode="fill", fill_value=0)

    rows, cols, kv, mv = take(model.rows), take(model.cols), take(model.k_vals), take(model.m_vals)

    def products(r, c, k_j, m_j):
        g = phi[c]  # (entry, slot)
        return (jax.ops.segment_sum(k_j[:, None] * g, r, num_segments=n),
                jax.ops.segment_sum(m_j[:, None] * g, r, num_segments=n))

    kphi, mphi_j = jax.vmap(products)(rows, cols, kv, mv)  # (k, dof, slot)
    qk = jnp.einsum("ns,kns->ks", phi, kphi)
    qm = jnp.einsum("ns,kns->ks", phi, mphi_j)
    dlam = qk - lam[None, :] * qm  # (k, slot)
    f = -(kphi - lam[None, None, :] * mphi_j - dlam[:, None, :] * mphi[None])
    f = jnp.where(use[None, None, :] != 0, f, 0.0)  # an unused slot's shape derivative is zero: no solve
    pins = _host.pin_dofs(phi, model.massless, jnp)
    v = _forward_solve(model, p, lam, pins, jnp.transpose(f, (2, 1, 0)), solver)  # (slot, dof, k)
    c = -jnp.einsum("ns,snk->sk", mphi, v) - 0.5 * qm.T  # (slot, k)
    dz = jnp.transpose(v[:, jnp.asarray(sensors), :], (1, 0, 2)) + c[None, :, :] * z[:, :, None]
    return dlam.T, dz


def product_rows(model, lam, phi, z, W, mphi):
    """`(dlam, dz)` per parameter, `(slot, param)` and `(sensor, slot, param)`: the products
    `W_i^T (K_j - lam_i M_j) phi_i` for every parameter once (simple modes)."""
    wkp, wm, qk, qm = adjoint_products(model, phi, lam, W, mphi)
    dlam = qk - lam[None, :] * qm  # (param, slot)
    dz = combine_sensor_rows(wkp, wm, dlam, qm, z)  # (slot, param, sensor)
    return dlam.T, jnp.transpose(dz, (2, 0, 1))


def _host_cluster_adjoint(problem, lam, phi_k, member, live, sensors):
    """`W'_i` of `cluster_adjoint` on the host: one deflated solve per slot in a cluster (a dense LU, or a
    sparse model's bordered system: `solve_deflated`)."""
    n, ns = phi_k.shape[0], len(sensors)
    out = np.zeros((lam.size, n, ns))
    E = np.zeros((n, ns))
    E[sensors, np.arange(ns)] = 1.0
    for i in np.flatnonzero(live):
        out[i] = problem.solve_deflated(lam[i], phi_k[:, member[i]], E)
    return out


def cluster_adjoint(model, p, lam, phi_k, member, live, sensors, solver):
    r"""`W'_i = (I - \Phi_c \Phi_c^T M) (K - \lambda_i M + M \Phi_c \Phi_c^T M)^{-1} E_s` per slot, `(slot, dof, s)`.

    `\Phi_c` the known modes of slot `i`'s cluster (`member` `(slot, known)`,
    the slot's own mode included); zero for a slot not `live`. The deflated
    matrix is nonsingular when the cluster is separated from the rest of the
    spectrum, and symmetric, so that `W'_i^T r` is the out-of-cluster part `v`
    of the eigenspace's derivative, `(K - \lambda_i M) v = r`, `\Phi_c^T M v =
    0`, for any right side `r` with `\Phi_c^T r = 0` (module notes).
    """
    ns = len(sensors)
    if solver == "jax":
        K, M = model.matrices(p)
        n = K.shape[0]
        E = jnp.zeros((n, ns), p.dtype).at[jnp.asarray(sensors), jnp.arange(ns)].set(1.0)
        mphi = M @ phi_k

        def one(lam_i, m_i):
            pc, u = jnp.where(m_i[None, :], phi_k, 0.0), jnp.where(m_i[None, :], mphi, 0.0)
            x = jnp.linalg.solve(K - lam_i * M + u @ u.T, E)
            return x - pc @ (u.T @ x)

        W = jax.vmap(one)(lam, member)
        return jnp.where(live[:, None, None], W, 0.0)
    args, build = _host_parts(model, p)
    sens = np.asarray(sensors, dtype=np.int64)

    def cb(lam_, phi_, member_, live_, *a):
        return _host_cluster_adjoint(build(*a), np.asarray(lam_), np.asarray(phi_), np.asarray(member_),
                                     np.asarray(live_), sens)

    return jax.pure_callback(cb, _sds((lam.shape[0], model.n_dof, ns), p), lam, phi_k, member, live, *args,
                             vmap_method="sequential")


def cluster_products(model, lam, phi, phi_k, Wc, member, sensors):
    """`cluster_rows` per parameter, `(sensor, slot, param)`, for the full sensitivity matrix: formed once,
    the tangent contracted after (under `jacfwd` over every parameter, `cluster_rows` would form each
    tangent's products with every parameter: 337 GB on the 1e4-DOF storey frame)."""
    ns = len(sensors)
    W1 = jnp.concatenate([Wc, jnp.zeros(Wc.shape[:2] + (1,), Wc.dtype)], axis=2)
    wkp, _, _, _ = adjoint_products(model, phi, lam, W1, jnp.zeros_like(phi))  # (slot, param, s + 1)
    _, qm = influence_forms(model, phi_k, phi)  # (param, known, slot)
    second = jnp.einsum("ek,pks->esp", phi_k[jnp.asarray(sensors)], jnp.where(member.T[None], qm, 0.0))
    return -jnp.transpose(wkp[:, :, :ns], (2, 0, 1)) - 0.5 * second


def cluster_rows(model, t, lam, phi, phi_k, Wc, member, sensors, active=None):
    r"""Sensor rows `(sensor, slot)` of the derivative of a smooth basis of each slot's cluster along `t`.

    `dz_i = W'_i^T f_i - \tfrac12 \sum_{j \in c} (\phi_j^T M_t \phi_i) \phi_j[s]`,
    `f_i = -(K_t - \lambda_i M_t) \phi_i` (`cluster_adjoint`): the
    out-of-cluster part, and inside the cluster the symmetric part that keeps
    the basis mass-orthonormal (the Loewdin basis of the projected modes; the
    skew part, a rotation of the basis, is left zero: the residual of
    `_distance.cluster_turn` does not depend on it).
    """
    n = model.n_dof
    if active is None:
        rows, cols, kv, mv = model.rows, model.cols, model.k_vals, model.m_vals
    else:  # a fit's tangents live on `active` (as for `basis_rows`): their entries only
        rows, cols, kv, mv, t = (a.at[active].get(mode="fill", fill_value=0)
                                 for a in (model.rows, model.cols, model.k_vals, model.m_vals, t))
    rows, cols = rows.ravel(), cols.ravel()
    kt, mt = (t[:, None] * kv).ravel(), (t[:, None] * mv).ravel()
    gathered = phi[cols]
    ktphi = jax.ops.segment_sum(kt[:, None] * gathered, rows, num_segments=n)
    mtphi = jax.ops.segment_sum(mt[:, None] * gathered, rows, num_segments=n)
    f = -(ktphi - lam[None, :] * mtphi)
    out = jnp.einsum("snr,ns->rs", Wc, f)
    G = phi_k.T @ mtphi  # (known, slot)
    return out - 0.5 * phi_k[jnp.asarray(sensors)] @ jnp.where(member.T, G, 0.0)


@_tracked.def_jvp
def _tracked_jvp(primals, tangents, *, window, sensors, cluster_rtol, solver, rule):
    model, p, phi_ref, use, order, active = primals
    t_model, t_p, t_ref, _, _, _ = tangents
    if jax.tree_util.tree_leaves(t_model) or jax.tree_util.tree_leaves(t_ref):
        raise ValueError("tracked_modes differentiates with respect to the parameters p only")
    kw = dict(window=window, sensors=sensors, cluster_rtol=cluster_rtol, solver=solver, rule=rule)
    if t_p is None:
        return _tracked(model, p, phi_ref, use, order, active, **kw), (None, None, None, None)
    forward = rule == "directional" and active is not None
    lam_k, phi_k, scale, slots, adjoint = _known_and_slots(model, p, phi_ref, use, order, window, solver,
                                                           not forward, sensors)
    out, modes = _outputs(lam_k, phi_k, scale, slots, window, sensors, cluster_rtol)
    lam, z, _, flags = out
    phi = phi_k[:, modes]
    if forward:
        # a slot in a cluster has no shape derivative (NaN below): no pinned solve for it either
        solve_for = jnp.where(flags, 0, use)
        dlam_b, dz_b = basis_rows(model, p, lam, phi, z, mass_times(model, p, phi), solve_for, active, sensors,
                                  solver)
        t_act = t_p.at[active].get(mode="fill", fill_value=0)
        dlam, dz = dlam_b @ t_act, dz_b @ t_act
    elif rule == "directional":
        W, mphi = adjoint
        dlam, dz = directional_rows(model, t_p, lam, phi, z, W, mphi)
    else:
        W, mphi = adjoint
        # Computed once for all parameters (they do not depend on the tangent), then contracted.
        dlam_all, dz_all = product_rows(model, lam, phi, z, W, mphi)
        dlam, dz = dlam_all @ t_p, dz_all @ t_p
    dlam = jax.lax.cond(
        jnp.any(flags),
        lambda: jnp.where(
            flags, t_p @ _cluster_eigenvalue_derivatives(model, lam_k, phi_k, modes, cluster_rtol, scale), dlam
        ),
        lambda: dlam,
    )
    live = flags & (use != 0)
    member = close_matrix(lam, lam_k, lam_k, cluster_rtol, scale=scale)  # (slot, known), itself included
    # (inside the `cond`: without a cluster nothing of size dof x sensor per slot is formed)
    def adjoint_c():
        return cluster_adjoint(model, p, lam, phi_k, member, live, sensors, solver)

    if rule == "products":
        dz_c = jax.lax.cond(
            jnp.any(live),
            lambda: cluster_products(model, lam, phi, phi_k, adjoint_c(), member, sensors),
            lambda: jnp.zeros((len(sensors), lam.shape[0], model.n_params), p.dtype),
        ) @ t_p
    else:
        dz_c = jax.lax.cond(
            jnp.any(live),
            lambda: cluster_rows(model, t_p, lam, phi, phi_k, adjoint_c(), member, sensors,
                                 active if forward else None),
            lambda: jnp.zeros_like(dz),
        )
    dz = jnp.where(flags[None, :], dz_c, dz)
    dz = jnp.where(use[None, :] != 0, dz, 0.0)
    return out, (dlam, dz, None, None)


def tracked_modes(model, p, phi_ref, use, *, window: tuple[int, ...], sensors: tuple[int, ...],
                  cluster_rtol: float = CLUSTER_RTOL, solver: str = "auto", rule: str = "directional",
                  active=None, order=None):
    r"""Eigenvalues and sensor rows of the window modes that track `phi_ref`, one per slot.

    **Arguments:**

    - `model`: a dense or sparse affine model (not differentiated); `p`: `(param,)` (differentiated).
    - `phi_ref`: `(dof, slot)` reference shapes the slots track (not differentiated).
    - `use`: `(slot,)`, non-zero for the slots that matter (assigned first);
      an unused slot's sensor rows have a zero derivative (its pinned solve,
      the costly part of the rule, is skipped), its eigenvalue the true one.
    - `window`: static model mode indices (rigid modes counted) the slots choose from.
    - `sensors`: static DOF indices of the sensor rows.
    - `cluster_rtol`, `solver`: as for `_nelson.mode_subset`.
    - `rule`: `"directional"` (each tangent contracted before the influence
      products: for fits of a few parameters) or `"products"` (the products
      with every parameter formed once and contracted after: for the full
      sensitivity matrix). Both are exact; they differ in cost only.
    - `active`: optional `(k,)` parameter indices (an index `>= n_params`
      stands for none) outside which the caller promises every tangent of `p`
      is zero, as in a fit of those parameters (`p = p_base.at[idx].set(...)`):
      the directional rule then takes the forward form on their basis
      (`basis_rows`: one pinned solve per slot and fitted parameter). A tangent
      outside `active` gets a wrong derivative; leave it `None` otherwise.
    - `order`: optional `(2 + sensor, slot)` guide of `assign_slots` (group
      numbers, test eigenvalues, test shapes at `sensors`): the used slots
      whose references span one cluster share its modes by the pairing of
      their test modes. Not differentiated.

    **Returns:** `(lam, z, slots, flags)`: `(slot,)` eigenvalues, `(sensor, slot)`
    sensor rows of the mass-normalized shapes, `(slot,)` window positions
    (distinct) and `(slot,)` cluster flags. Under `jax.jvp`/`jax.jacfwd` the
    rules of the module notes (adjoint, or forward with `active`) give the derivatives of `lam` and `z`.
    """
    solver = resolve_solver(model, solver)
    window = tuple(int(i) for i in window)
    sensors = tuple(int(s) for s in sensors)
    if phi_ref.shape[1] > len(window):
        raise ValueError(f"{phi_ref.shape[1]} slots cannot be tracked in a window of {len(window)} modes")
    if rule not in RULES:
        raise ValueError(f"rule must be one of {', '.join(RULES)}, got {rule!r}")
    if active is not None:
        active = jnp.asarray(active, dtype=jnp.int32)
    if order is None:
        order = jnp.zeros((2 + len(sensors), phi_ref.shape[1])).at[0].set(-1.0)
    return _tracked(model, p, phi_ref, jnp.asarray(use), jnp.asarray(order, dtype=phi_ref.dtype), active,
                    window=window, sensors=sensors,
                    cluster_rtol=float(cluster_rtol), solver=solver, rule=rule)
