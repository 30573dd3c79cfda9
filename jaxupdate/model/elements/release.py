"""Static condensation of released element DOFs (moment releases, pinned ends), for any element width.

Shared by the plane and the space frames: a released DOF of an element is
condensed out of its stiffness, `u_c = -A^-1 B u_r`, so that the element
carries no moment there.
"""

from __future__ import annotations

import numpy as np


def release_transform(k_local, released):
    """Static condensation matrices `T_c`, `(elem, 12, 12)`, of the released local DOFs (any width `D`).

    **Arguments:** `k_local`: the total local stiffness `(elem, 12, 12)`;
    `released`: boolean `(elem, 12)`. A released DOF without stiffness (a
    moment release on an axial-only member) is left as it is.

    **Returns:** `T` with `u = T u` mapping the retained DOFs onto all twelve
    (its columns at released DOFs are zero), and a boolean `(elem,)` that is
    true where the released DOFs leave the element a mechanism.
    """
    n, D = k_local.shape[:2]  # D = 12; a plane frame's element (D = 6) is condensed here too
    I = np.eye(D)[None]
    diag = np.abs(np.einsum("eii->ei", k_local))
    scale = diag.max(axis=1, keepdims=True)
    c = released & (diag > 1e-12 * scale)
    C = c[:, :, None] & c[:, None, :]
    A = np.where(C, k_local, 0.0) + I * (~c)[:, :, None]
    B = np.where(c[:, :, None] & (~c)[:, None, :], k_local, 0.0)
    cond = np.linalg.cond(A)
    mech = ~np.isfinite(cond) | (cond > 1e12)
    X = np.linalg.solve(np.where(mech[:, None, None], I, A), B)
    T = I * (~c)[:, None, :] - X
    return np.broadcast_to(T, (n, D, D)).copy(), mech
