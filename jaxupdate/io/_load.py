"""Load a model (model file or matrix model) and map sensors onto its DOFs."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from .._affine import AffineModel
from .._dofs import dof_label
from .._errors import InputError
from .._frame import FrameSpec
from .._sparse import select_model
from .._structure import DEFAULT_KINDS
from ._matrix_model import read_matrix_model
from ._model_file import read_model_file

MATRIX_SUFFIXES = (".npz", ".mat")
MODEL_SUFFIXES = (".toml", ".json")


@dataclasses.dataclass(frozen=True)
class LoadedModel:
    """A model ready for the engine: its `AffineModel`, and its `FrameSpec` when it is a frame."""

    affine: AffineModel
    spec: FrameSpec | None
    source: str | None

    @property
    def is_frame(self) -> bool:
        return self.spec is not None


def load_model(path, kinds=DEFAULT_KINDS, params=None) -> LoadedModel:
    """Read a `jaxupdate.model/1` file or a `jaxupdate.matrices/1` file.

    **Arguments:**

    - `kinds`: parameter kinds that become candidates (frames only; a matrix
      model's candidates are its named parameters).
    - `params`: explicit parameter names instead of the candidates of `kinds`.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in MATRIX_SUFFIXES:
        affine = read_matrix_model(path)
        return LoadedModel(affine, None, str(path))
    if suffix in MODEL_SUFFIXES:
        spec = read_model_file(path)
        # dense below SPARSE_THRESHOLD free DOFs, sparse (shift-invert eigsh, sparse Nelson) from it
        return LoadedModel(select_model(spec, params, kinds=kinds, source=str(path)), spec, str(path))
    if not path.is_file():
        raise InputError("no such file", source=str(path))
    raise InputError(
        f"unknown model type {suffix or '(none)'!r} (expected .toml, .json, .npz or .mat)", source=str(path)
    )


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
