"""Measured FRFs from files, and the one loader of MEASURED: modes or FRFs, by extension and dataset.

`.npz` is a `jaxupdate.frf/1` file; `.uff`/`.unv` holds modes (dataset 55)
or FRFs (dataset 58); `.json` is a modes file. FRFs are identified
(`data._identify.identify`) before they are used as measured modes.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from ..base._errors import InputError
from ..data._frf_data import MeasuredFRF
from ..data._identify import IdentifiedModes, identify
from ..data._measured import MeasuredModes
from ._atomic import check_readable
from ._frf_npz import read_frf_npz, write_frf_npz
from ._frf_uff import read_frf_uff, uff_dataset_types, write_frf_uff

_UFF = (".uff", ".unv")


def is_frf_file(path) -> bool:
    """Whether `path` holds FRFs: a `.npz`, or a Universal File with dataset 58 and no dataset 55."""
    suffix = Path(path).suffix.lower()
    if suffix == ".npz":
        return True
    if suffix in _UFF:
        types = uff_dataset_types(path)
        return 58 in types and 55 not in types
    return False


def read_frf(path) -> MeasuredFRF:
    """Read FRFs from a `.npz` (`jaxupdate.frf/1`) or `.uff`/`.unv` (dataset 58) file."""
    check_readable(path)
    suffix = Path(path).suffix.lower()
    if suffix == ".npz":
        return read_frf_npz(path)
    if suffix in _UFF:
        return read_frf_uff(path)
    raise InputError(f"unknown extension {suffix or '(none)'!r} for FRFs; expected .npz (jaxupdate.frf/1) "
                     "or .uff/.unv (Universal File dataset 58)", source=str(path))


def write_frf(data: MeasuredFRF, path, inputs=()) -> None:
    """Write FRFs as `.npz` or `.uff`/`.unv`, by the extension of `path`."""
    suffix = Path(path).suffix.lower()
    if suffix == ".npz":
        write_frf_npz(data, path, inputs)
    elif suffix in _UFF:
        write_frf_uff(data, path, inputs)
    else:
        raise InputError(f"unknown extension {suffix!r} for FRFs; expected .npz or .uff/.unv", source=str(path))


@dataclasses.dataclass(frozen=True)
class MeasuredInput:
    """What MEASURED held: the modes, and where they were identified from FRFs, the FRFs and the identification."""

    modes: MeasuredModes
    frf: MeasuredFRF | None = None
    identified: IdentifiedModes | None = None


def read_measured(path, band=None, pick=None) -> MeasuredInput:
    """Read MEASURED: a modes file as it is, FRFs identified in `band` (default: all their lines).

    **Arguments:**

    - `path`: `.json`, `.uff`/`.unv` (dataset 55 modes or dataset 58 FRFs) or `.npz` (FRFs).
    - `band`: `(f_min, f_max)` Hz, FRFs only.
    - `pick`: frequencies of the poles to take instead of the automatic rule, FRFs only.
    """
    from ._modes import read_modes

    check_readable(path)
    if not is_frf_file(path):
        for name, value in (("--band", band), ("--pick", pick)):
            if value:
                raise InputError("applies to FRF input only (.npz, or .uff with dataset 58)", source=str(path), field=name)
        return MeasuredInput(read_modes(path))
    frf = read_frf(path)
    if band is None:
        band = (float(frf.frequencies_hz[0]), float(frf.frequencies_hz[-1]))
    ident = identify(frf, band, pick_hz=pick)
    return MeasuredInput(ident.to_measured(), frf, ident)
