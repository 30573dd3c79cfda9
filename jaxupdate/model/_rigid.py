"""How many rigid-body modes a frame has, counted from its physics: supports and springs alike.

A frame's elements store no energy in a rigid-body motion, so the rigid-body
modes of the model are the rigid-body motions of its nodes that (a) keep
every supported DOF at zero and (b) stretch no spring. (a) is a null space
of the motions' rows at the fixed DOFs; (b) is the null space of the
stiffness restricted to what is left, `G = Q^T K Q`, `Q` an orthonormal basis
of the admitted motions on the model's DOFs. A joint DOF (a relative rotation
`delta`) is zero in a rigid-body motion; a rigid link's dependent DOFs follow
their master rigidly, so the independent DOFs carry the motion unchanged.

`G` is formed in floating point from elements that cancel only to round-off;
an eigenvalue of `G` is zero when it is below `RANK_RTOL` times the largest
eigenvalue of `|Q|^T |K| |Q|`, the bound of that round-off (Higham 2002,
sec. 3.5: `|fl(K q) - K q| <= gamma_m |K| |q|`, `m` the entries of a row:
some 30 `eps`, 7e-15), a hundred times above it and far below a spring that
restrains a test structure: a bungee of 1e3 N/m on a frame of 1e10 N/m members
gives `k q_i^2 / 1e10 = 1e-7 / n_nodes`, 3e-11 for 3000 nodes.

The motions the supports admit but springs restrain are the frame's
suspension: on a structure with no supports at all (a test structure hung on
bungees, set on soft mounts) their modes are the suspension modes, which
`modal/_analysis.py` tells from the elastic ones by frequency. With supports,
springs are joint or support flexibility and their modes are elastic.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse

#: Zero eigenvalue of `G`, relative to its round-off bound (module notes).
RANK_RTOL = 1e-12


def _motions(spec) -> tuple[dict[int, np.ndarray], int]:
    """Per node id, its rows `(dofs per node, r)` of the rigid-body motions (`r` = 3 plane, 6 space),
    about the frame's centroid and with the rotations scaled by its size, so that the columns are of one
    magnitude whatever the coordinates."""
    xyz = np.array([n[1:] for n in spec.nodes], dtype=np.float64)
    c = xyz.mean(axis=0)
    size = max(float(np.max(np.ptp(xyz, axis=0))), np.finfo(float).tiny) if len(xyz) > 1 else 1.0
    rows = {}
    for (nid, *_), x in zip(spec.nodes, (xyz - c) / size):
        if xyz.shape[1] == 2:  # ux uy rz; columns: translation x, y, rotation z
            rows[nid] = np.array([[1.0, 0.0, -x[1]], [0.0, 1.0, x[0]], [0.0, 0.0, 1.0 / size]])
        else:  # ux uy uz rx ry rz; columns: translations x y z, rotations about x y z (u = a cross x)
            t = np.eye(3)
            rot = np.array([np.cross(a, x) for a in np.eye(3)]).T
            rows[nid] = np.block([[t, rot], [np.zeros((3, 3)), np.eye(3) / size]])
    return rows, 3 if xyz.shape[1] == 2 else 6


def rigid_body_modes(spec, dof_keys, K) -> tuple[int, int]:
    """The rigid-body modes of a frame and the motions its springs restrain (module notes).

    **Arguments:** `spec`: a validated `FrameSpec` or `Frame3DSpec`; `dof_keys`: `(node, dof)` of each
    DOF of the model in order (a joint DOF's "node" is its `joint_key`, a string); `K`: the nominal
    stiffness on those DOFs (dense, `scipy.sparse`, or a coordinate triple `(rows, cols, values)`).

    **Returns:** `(expected_rigid, suspension)`: the rigid-body modes the model has, and the number of
    rigid-body motions that springs alone restrain when the frame has no supports (0 with supports).
    """
    rows, r = _motions(spec)
    index = {d: k for k, d in enumerate(spec.dofs)}
    fixed = spec.fixed
    at_fixed = [rows[nid][index[d]] for nid, ds in fixed.items() for d in ds]
    if at_fixed:
        _, s, vt = np.linalg.svd(np.array(at_fixed), full_matrices=True)
        rank = int(np.sum(s > 1e-10 * max(s[0], 1.0)))
        admitted = vt[rank:].T  # (r, r_a)
    else:
        admitted = np.eye(r)
    if admitted.shape[1] == 0:
        return 0, 0
    R = np.array([rows[n][index[d]] if isinstance(n, (int, np.integer)) else np.zeros(r) for n, d in dof_keys])
    Q, _ = np.linalg.qr(R @ admitted)
    if isinstance(K, tuple):
        kr, kc, kv = (np.asarray(a) for a in K)
        K = scipy.sparse.coo_matrix((kv, (kr, kc)), shape=(len(dof_keys),) * 2).tocsr()
    G = Q.T @ (K @ Q)
    bound = np.abs(Q).T @ (abs(K) @ np.abs(Q))
    g = np.linalg.eigvalsh(0.5 * (G + G.T))
    scale = max(float(np.max(np.linalg.eigvalsh(0.5 * (bound + bound.T)))), np.finfo(float).tiny)
    rigid = int(np.sum(g < RANK_RTOL * scale))
    return rigid, 0 if fixed else admitted.shape[1] - rigid


def rigid_fields(spec, dof_keys, K) -> dict:
    """`rigid_body_modes` as the keyword arguments `expected_rigid`, `suspension` of `make_affine` and
    `make_sparse_affine`."""
    rigid, suspension = rigid_body_modes(spec, dof_keys, K)
    return {"expected_rigid": rigid, "suspension": suspension}
