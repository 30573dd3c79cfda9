"""Measured modes from and to files: the format is chosen by the extension."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from ..base._errors import InputError
from ..data._measured import MeasuredModes
from ._atomic import check_readable
from ._modes_json import read_modes_json, write_modes_json
from ._modes_uff import read_modes_uff, write_modes_uff

_JSON_SUFFIXES = (".json",)
_UFF_SUFFIXES = (".uff", ".unv")


def _kind(path) -> str:
    suffix = Path(path).suffix.lower()
    if suffix in _JSON_SUFFIXES:
        return "json"
    if suffix in _UFF_SUFFIXES:
        return "uff"
    raise InputError(
        f"unknown extension {suffix or '(none)'!r} for measured modes; expected .json "
        "(jaxupdate.modes/1) or .uff/.unv (Universal File dataset 55)",
        source=str(path),
    )


def read_modes(path, sensors: Sequence[tuple[int, str]] | None = None) -> MeasuredModes:
    """Read measured modes from a `.json` (`jaxupdate.modes/1`) or `.uff`/`.unv` (dataset 55) file.

    **Arguments:**

    - `path`: the file; the extension decides the format.
    - `sensors`: optional `(node, dof)` pairs to keep, in this order.

    **Returns:**

    A `MeasuredModes`.

    **Raises:**

    `InputError` for a missing file, an unknown extension, or any problem of the file.
    """
    check_readable(path)
    kind = _kind(path)
    if kind == "json":
        return read_modes_json(path, sensors)
    return read_modes_uff(path, sensors)


def write_modes(data: MeasuredModes, path) -> None:
    """Write measured modes as `.json` or `.uff`/`.unv`, by the extension of `path`."""
    kind = _kind(path)
    if kind == "json":
        write_modes_json(data, path)
    else:
        write_modes_uff(data, path)
