"""Rigid links (RBE2-like) and floor diaphragms as a master-slave constraint transformation.

The listed DOFs of a dependent node `s` follow the rigid-body motion of its
master `m`: with `d = x_s - x_m`,

    u_s = u_m + r_m x d,        r_s = r_m,

so `u = T u_ind` with `T` sparse (identity on the independent DOFs, the rows
above on the dependent ones). The reduced matrices are `T^T K(p) T` and
`T^T M(p) T`; since `T` does not depend on `p`, `K(p) = K0 + sum p_i K_i`
becomes `T^T K0 T + sum p_i T^T K_i T`: still affine, and sparse (Cook,
Malkus, Plesha & Witt, *Concepts and Applications of FEA*, 4th ed., 2002,
sec. 9.2; MSC Nastran's RBE2 with its dependent DOFs `CM`). A floor
diaphragm rigid in its plane is a link with DOFs `ux uy rz` (Wilson,
*Three-Dimensional Static and Dynamic Analysis of Structures*, 2002, ch. 4).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse

from ._dofs import FRAME3D_DOFS

_AXIS = {"ux": 0, "uy": 1, "uz": 2, "rx": 3, "ry": 4, "rz": 5}


def rigid_body_row(dof: str, d) -> np.ndarray:
    """Coefficients of the master's six DOFs in the dependent DOF `dof` at offset `d`."""
    dx, dy, dz = (float(c) for c in d)
    row = np.zeros(6)
    a = _AXIS[dof]
    row[a] = 1.0
    if dof == "ux":
        row[4], row[5] = dz, -dy
    elif dof == "uy":
        row[3], row[5] = -dz, dx
    elif dof == "uz":
        row[3], row[4] = dy, -dx
    return row


def link_transform(spec, free: list[tuple[int, str]], independent: list[tuple[int, str]]) -> scipy.sparse.csr_matrix:
    """`T` (free x independent), `u_free = T u_ind`, of the rigid links of a `Frame3DSpec`.

    A master DOF fixed by a support contributes nothing (its value is zero).
    """
    col = {nd: k for k, nd in enumerate(independent)}
    pos = {nid: np.array(xyz, dtype=np.float64) for nid, *xyz in spec.nodes}
    master_of = {}
    for master, slaves, dofs in spec.rigid_links:
        for s in slaves:
            for d in dofs:
                master_of[(s, d)] = master
    rows, cols, vals = [], [], []
    for i, (nid, dof) in enumerate(free):
        if (nid, dof) in col:
            rows.append(i), cols.append(col[(nid, dof)]), vals.append(1.0)
            continue
        m = master_of[(nid, dof)]
        coeff = rigid_body_row(dof, pos[nid] - pos[m])
        for a, c in enumerate(coeff):
            key = (m, FRAME3D_DOFS[a])
            if c != 0.0 and key in col:
                rows.append(i), cols.append(col[key]), vals.append(c)
    return scipy.sparse.csr_matrix((vals, (rows, cols)), shape=(len(free), len(independent)))


def reduce_entries(T: scipy.sparse.csr_matrix, r, c, k, m):
    """COO entries `(rows, cols, k, m)` of `T^T A T` for the entries of one parameter."""
    n, n_ind = T.shape
    out = []
    for vals in (k, m):
        A = scipy.sparse.coo_matrix((vals, (r, c)), shape=(n, n)).tocsr()
        out.append((T.T @ A @ T).tocoo())
    K, M = out
    keys = np.unique(np.concatenate([K.row.astype(np.int64) * n_ind + K.col, M.row.astype(np.int64) * n_ind + M.col]))
    kk = scipy.sparse.csr_matrix(K)
    mm = scipy.sparse.csr_matrix(M)
    rr, cc = keys // n_ind, keys % n_ind
    kv = np.asarray(kk[rr, cc]).ravel() if keys.size else np.zeros(0)
    mv = np.asarray(mm[rr, cc]).ravel() if keys.size else np.zeros(0)
    keep = (kv != 0.0) | (mv != 0.0)
    return rr[keep], cc[keep], kv[keep], mv[keep]


#: Stiffness of an observer's spring (below): a constant, not a measure of the model's stiffness, so that
#: an updated model file assembles to the same matrices as the affine model at `p` (a scale taken from
#: `K0` would change with the update). Its value does not enter the modes; with Nelson's pins kept off
#: the observers (`_host.pin_dofs`) the shape derivatives at corner sensors agree with `jacfwd` to 1e-11.
OBSERVER_STIFFNESS = 1.0


def observer_entries(T: scipy.sparse.csr_matrix, dependent_rows, k: float = OBSERVER_STIFFNESS):
    r"""COO entries `(rows, cols, vals)` of the stiffness of *observers* of dependent DOFs.

    A sensor on a dependent DOF (a floor corner of a diaphragm, `u_s = C
    u_ind` with `C` the rows `dependent_rows` of `T`) must read `C u_ind`,
    but `T` has eliminated that DOF. An observer brings it back as a
    *massless* DOF `v` tied to `C u_ind` by a spring, energy `k (v - C
    u_ind)^2 / 2`: stiffness `k [[C^T C, -C^T], [-C, I]]`. It carries no
    load, so the static condensation of the massless DOFs that every solver
    of the engine applies (or needs not apply: the pinned and shift-invert
    solves have `v = C u_ind` as their own row) gives `v = C u_ind` exactly
    and removes `k C^T C` again: the modes, their derivatives and the
    affine parameters are those of the reduced model, and the dependent
    DOF is a DOF like any other for sensors, shapes and pictures. (A force
    *on* an observer would see the spring's compliance `1 / k`; the engine
    applies none: its FRFs are modal superpositions.) `k` does not enter the
    modes; the cancellation of `k C^T C` costs about `1e-16 k |C|^2` against
    stiffnesses of `1e5` and more. Nelson's pins never fall on an observer
    (`_host.pin_dofs`): with one there, the pinned matrix would be singular
    up to `k` and the corner rows would lose digits.

    **Returns:** entries on `n_ind + len(dependent_rows)` DOFs, the observers last.
    """
    C = T[np.asarray(dependent_rows, dtype=np.int64)].tocoo()
    n_ind = T.shape[1]
    ctc = (C.T @ C).tocoo()
    obs = n_ind + C.row.astype(np.int64)
    rows = np.concatenate([ctc.row, obs, C.col, n_ind + np.arange(C.shape[0])])
    cols = np.concatenate([ctc.col, C.col, obs, n_ind + np.arange(C.shape[0])])
    vals = k * np.concatenate([ctc.data, -C.data, -C.data, np.ones(C.shape[0])])
    return rows.astype(np.int64), cols.astype(np.int64), vals
