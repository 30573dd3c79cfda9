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
