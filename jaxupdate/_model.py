"""A model ready for the engine, and the map from sensors to its DOFs (core types).

The readers in `jaxupdate.io` build a `LoadedModel`; the numerical modules take
one and never import the readers.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ._affine import AffineModel
from ._dofs import dof_label
from ._errors import InputError
from ._frame import FrameSpec


@dataclasses.dataclass(frozen=True)
class LoadedModel:
    """A model ready for the engine: its affine model (dense, sparse or from matrices),
    its `FrameSpec` when it is a frame, and the file it came from."""

    affine: AffineModel
    spec: FrameSpec | None
    source: str | None


def sensor_rows(model: AffineModel, sensors, source: str | None = None, model_source: str | None = None) -> np.ndarray:
    """Indices of the model DOFs measured by `sensors` (`(node, dof)` pairs)."""
    index = {lab: k for k, lab in enumerate(model.dof_labels)}
    rows = []
    for k, (node, dof) in enumerate(sensors):
        label = dof_label(node, dof)
        if label not in index:
            where = f" of {model_source}" if model_source else ""
            raise InputError(
                f"DOF {label} is not a free DOF of the model{where} (unknown node, or fixed by a support)",
                source=source,
                field=f"sensors[{k}]",
            )
        rows.append(index[label])
    return np.asarray(rows, dtype=np.int64)
