"""Model files `jaxupdate.model/1` (TOML or JSON, same keys): read, validate, write.

The reader works in plain Python/numpy and returns a validated `FrameSpec` or
`Frame3DSpec` (`_model_file2d.py`, `_model_file3d.py`, on `kind`);
every problem is an `InputError` naming the file and the field. Unknown keys
are warned about, not ignored silently.
"""

from __future__ import annotations

import json
from pathlib import Path

import tomli_w

from ..base._errors import InputError, excerpt
from ..model._frame import FrameSpec
from ._atomic import atomic_write_text
from ._model_fields import FORMAT, load_document
from ._model_file2d import spec2d_from_dict, spec2d_to_dict
from ._model_file3d import spec3d_from_dict, spec3d_to_dict


def spec_from_dict(data: dict, source: str | None = None) -> FrameSpec:
    """Parse and validate the keys of a model file."""
    src = source
    fmt = data.get("format")
    if fmt != FORMAT:
        raise InputError(f"expected {FORMAT!r}, got {excerpt(fmt)}", source=src, field="format")
    if data.get("kind") == "frame3d":
        return spec3d_from_dict(data, src)
    return spec2d_from_dict(data, src)


def read_model_file(path) -> FrameSpec:
    """Read a `jaxupdate.model/1` TOML or JSON file into a validated `FrameSpec`."""
    path = Path(path)
    return spec_from_dict(load_document(path), str(path))


def spec_to_dict(spec: FrameSpec) -> dict:
    """The keys of a model file for `spec` (TOML- and JSON-ready)."""
    if getattr(spec, "kind", "frame2d") == "frame3d":
        return spec3d_to_dict(spec)
    return spec2d_to_dict(spec)


def write_model_file(spec: FrameSpec, path, inputs=()) -> None:
    """Write `spec` as TOML or JSON (by extension), atomically, never over an input."""
    path = Path(path)
    data = spec_to_dict(spec)
    suffix = path.suffix.lower()
    if suffix == ".toml":
        text = tomli_w.dumps(data)
    elif suffix == ".json":
        text = json.dumps(data, indent=1) + "\n"
    else:
        raise InputError(f"unknown model file type {suffix!r} (expected .toml or .json)", source=str(path), field="output")
    atomic_write_text(path, text, inputs)
