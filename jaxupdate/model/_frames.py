"""A frame of either family: its candidate parameters and its affine model, dense or sparse.

The plane frames (`_structure.py`) and the space frames (`_structure3d.py`)
each build their own models; these functions take a `FrameSpec` or a
`Frame3DSpec` and call the family's, so that no consumer asks which family
it holds, and neither family imports the other.
"""

from __future__ import annotations

from ._affine import AffineModel
from ._assembly import DEFAULT_KINDS
from ._sparse import SPARSE_THRESHOLD, SparseAffineModel
from ._structure import candidate_names2d, frame2d_affine_model, frame2d_sparse_model
from ._structure3d import candidate_names3d, frame3d_affine_model


def _is_3d(spec) -> bool:
    return getattr(spec, "kind", "frame2d") == "frame3d"


def candidate_names(spec, kinds=DEFAULT_KINDS, source: str | None = None) -> list[str]:
    """The correction parameters of a frame for the chosen kinds, in a stable order.

    Subdomain kinds come subdomain by subdomain; `mass.<node>` stands at every
    node with a free translation, `spring.<node>.<dof>` at every free DOF of a
    supported node, and the model file's `candidates` add others.
    """
    if _is_3d(spec):
        return candidate_names3d(spec, kinds, source)
    return candidate_names2d(spec, kinds, source)


def frame_affine_model(spec, params: list[str] | None = None, *, kinds=DEFAULT_KINDS,
                       source: str | None = None) -> AffineModel:
    """The `AffineModel` of a frame with the named parameters (default: candidates of `kinds`)."""
    if _is_3d(spec):
        return frame3d_affine_model(spec, params, kinds=kinds, source=source)
    return frame2d_affine_model(spec, params, kinds=kinds, source=source)


def sparse_frame_affine_model(spec, params=None, *, kinds=DEFAULT_KINDS, source=None) -> SparseAffineModel:
    """The `SparseAffineModel` of a frame: as `frame_affine_model`, never forming a dense `n x n`.

    A space frame is `frame3d_affine_model(sparse=True)`; a plane frame is
    `_structure.frame2d_sparse_model`.
    """
    if _is_3d(spec):
        return frame3d_affine_model(spec, params, kinds=kinds, source=source, sparse=True)
    return frame2d_sparse_model(spec, params, kinds=kinds, source=source)


def select_model(spec, params=None, *, kinds=DEFAULT_KINDS, threshold=SPARSE_THRESHOLD,
                 source=None):
    """`frame_affine_model` below `threshold` free DOFs, `sparse_frame_affine_model` from it."""
    n = len(spec.free_dofs())
    if n >= threshold:
        return sparse_frame_affine_model(spec, params, kinds=kinds, source=source)
    return frame_affine_model(spec, params, kinds=kinds, source=source)
