"""A model ready for the engine, and the map from sensors to its DOFs (core types).

The readers in `jaxupdate.io` build a `LoadedModel`; the numerical modules take
one and never import the readers.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ._affine import AffineModel
from ._dofs import dof_label
from ..base._errors import InputError
from ._frame import FrameSpec
from ._limits import Limits


@dataclasses.dataclass(frozen=True)
class LoadedModel:
    """A model ready for the engine: its affine model (dense, sparse or from matrices),
    its `FrameSpec` when it is a frame, the file it came from, and what the file says of
    its parameters' ranges (`Limits`: bounds, the factors of parts)."""

    affine: AffineModel
    spec: FrameSpec | None
    source: str | None
    limits: Limits = Limits()


def sensor_rows(model: AffineModel, sensors, source: str | None = None, model_source: str | None = None) -> np.ndarray:
    """Indices of the model DOFs measured by `sensors`: the one map from sensors to DOFs.

    **Arguments:** `sensors`: `(node, dof)` pairs (what the readers give),
    `"<node>:<dof>"` labels or DOF indices; `source`, `model_source`: the
    files named in the error.

    **Returns:** `(sensor,)` int64 indices. An unknown DOF or an index out of
    range is an `InputError` (a `ValueError`) naming `sensors[k]`.
    """
    index = {lab: k for k, lab in enumerate(model.dof_labels)}
    rows = []
    for k, s in enumerate(sensors):
        if isinstance(s, (int, np.integer)):
            if not 0 <= int(s) < model.n_dof:
                raise InputError(f"DOF index {int(s)} outside [0, {model.n_dof})", source=source, field=f"sensors[{k}]")
            rows.append(int(s))
            continue
        label = s if isinstance(s, str) else dof_label(*s)
        if label not in index:
            where = f" of {model_source}" if model_source else ""
            raise InputError(
                f"DOF {label} is not a free DOF of the model{where} (unknown node, or fixed by a support)",
                source=source,
                field=f"sensors[{k}]",
            )
        rows.append(index[label])
    return np.asarray(rows, dtype=np.int64)


def sensor_indices(model: AffineModel, sensors) -> tuple[int, ...]:
    """Free-DOF indices of sensors given as indices, `"<node>:<dof>"` labels or `(node, dof)` pairs
    (`sensor_rows` for the Python API's arguments, as a tuple: a static argument of jitted code)."""
    sensors = list(sensors)
    if not sensors:
        raise ValueError("sensors: at least one sensor DOF is needed")
    return tuple(int(i) for i in sensor_rows(model, sensors))
