"""The updated model as a file: a frame's spec with the identified changes (`_updated2d.py`, `_updated3d.py`),
a matrix model's `K(p)`, `M(p)` with its influence matrices (`updated_matrices`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ._updated2d import updated_spec2d
from ._updated3d import updated_spec3d


def updated_spec(spec, names, values, *, name_suffix: str = " (updated)"):
    """A frame spec (`FrameSpec` or `Frame3DSpec`) whose nominal model equals the affine model at `p = values`."""
    if getattr(spec, "kind", "frame2d") == "frame3d":
        return updated_spec3d(spec, names, values, name_suffix=name_suffix)
    return updated_spec2d(spec, names, values, name_suffix=name_suffix)


def updated_matrices(model, values, parts=()):
    """`K(p)`, `M(p)` and the influence matrices of a matrix model (dense or sparse), as `scipy.sparse` CSR.

    The parameters named in `parts` (each a factor `1 + p` of a part of `K0`,
    `M0`: `_matrix_model.matrix_domains`) get `(1 + p_j) K_j`, `(1 + p_j) M_j`, so
    that the written model's `p_j = -1` still removes the updated part and its
    `K0` still contains it; the other influence matrices are written unchanged.

    **Returns:** `(K, M, Kj, Mj)`, `Kj` and `Mj` lists of `n_params` matrices.
    """
    p = np.asarray(values, dtype=np.float64)
    if hasattr(model, "matrices_sparse"):
        K, M = model.matrices_sparse(p)
        pairs = [model.influence_sparse(j) for j in range(model.n_params)]
    else:
        K, M = (sp.csr_matrix(np.asarray(a)) for a in model.matrices(p))
        pairs = [tuple(sp.csr_matrix(a) for a in model.influence_dense(j)) for j in range(model.n_params)]
    scale = [1.0 + p[j] if name in parts else 1.0 for j, name in enumerate(model.param_names)]
    Kj = [s * k for s, (k, _) in zip(scale, pairs)]
    Mj = [s * m for s, (_, m) in zip(scale, pairs)]
    return sp.csr_matrix(K), sp.csr_matrix(M), Kj, Mj
