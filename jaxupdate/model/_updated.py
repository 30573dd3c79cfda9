"""The updated model as a file: a frame's spec with the identified changes (`_updated2d.py`, `_updated3d.py`),
a matrix model's `K(p)`, `M(p)` (written with `K0 = K(p)`, `M0 = M(p)` and its influence matrices unchanged).
"""

from __future__ import annotations

import numpy as np

from ._updated2d import updated_spec2d
from ._updated3d import updated_spec3d


def updated_spec(spec, names, values, *, name_suffix: str = " (updated)"):
    """A frame spec (`FrameSpec` or `Frame3DSpec`) whose nominal model equals the affine model at `p = values`."""
    if getattr(spec, "kind", "frame2d") == "frame3d":
        return updated_spec3d(spec, names, values, name_suffix=name_suffix)
    return updated_spec2d(spec, names, values, name_suffix=name_suffix)


def updated_matrices(model, values):
    """`K(p)`, `M(p)` of a matrix model, for writing it with the nominal matrices replaced."""
    K, M = model.matrices(np.asarray(values, dtype=np.float64))
    return np.asarray(K), np.asarray(M)
