"""Writes `tests/data/sdynpy58_*.uff` with SDynPy's own dataset 58 writer (not pyuff), for `test_frf_uff_writers.py`.

Run by hand where SDynPy is installed (`pip install --no-deps --target DIR sdynpy==0.23.0`, then
`PYTHONPATH=DIR python tests/_make_sdynpy58.py`); the files it writes are committed, so the tests need no SDynPy.
Only SDynPy's Universal File modules are loaded (its package `__init__` wants pyvista, Qt and more): the
formatting is `Sdynpy_UFF_Dataset_58.write_string` and `write_uff_line`, the framing `-1 / 58 / -1` as SDynPy's
own `to_unv` writes it.

- `sdynpy58_uneven.uff`: `two_mode_frf(n=301)` (0-100 Hz, step 1/3 Hz) with the abscissa flagged uneven, as an
  analyzer that always writes the lines does (SDynPy itself writes a uniform grid as even: its uneven branch is
  taken by making `is_abscissa_even` say no).
- `sdynpy58_geomspace.uff`: one FRF on a geometric grid, which SDynPy writes uneven by itself.
"""

import importlib.util
import sys
import types
from pathlib import Path

import numpy as np

from test_frf_io import two_mode_frf

HERE = Path(__file__).resolve().parent
_DIR = {"ux": 1, "uy": 2, "uz": 3, "rx": 4, "ry": 5, "rz": 6}


def _sdynpy_dataset_58():
    root = Path(importlib.util.find_spec("sdynpy").submodule_search_locations[0])
    for name, path in [("sdynpy", root), ("sdynpy.fileio", root / "fileio"), ("sdynpy.core", root / "core")]:
        mod = types.ModuleType(name)
        mod.__path__ = [str(path)]
        sys.modules[name] = mod
    stubs = {"sdynpy.core.sdynpy_coordinate": {"parse_coordinate_string": None},
             "sdynpy.core.sdynpy_geometry": {"_beam_elem_types": ()}, "sdynpy.core.sdynpy_colors": {}}
    for name, attrs in stubs.items():
        mod = types.ModuleType(name)
        mod.__dict__.update(attrs)
        sys.modules[name] = mod
    import sdynpy.fileio.sdynpy_uff  # noqa: F401 - loads the dataset modules
    from sdynpy.fileio.sdynpy_uff_datasets import sdynpy_uff_dataset_58 as ds58

    return ds58


def _write(ds58, path, f, h, sensors, excitation):
    with open(path, "w") as out:
        for (node, dof), row in zip(sensors, h):
            d = ds58.Sdynpy_UFF_Dataset_58(
                "jaxupdate test FRF", "written by SDynPy 0.23.0", "NONE", "NONE", "NONE",
                4, 1, 1, 0, "NONE", node, _DIR[dof], "NONE", excitation[0], _DIR[excitation[1]],
                18, 0, 0, 0, "Frequency", "Hz", 8, 1, 0, 0, "Displacement", "m", 13, 0, 1, 0, "Force", "N",
                0, 0, 0, 0, "NONE", "NONE", 0.0, np.asarray(f, float), np.asarray(row, complex),
            )
            out.write("    -1\n    58\n")
            out.write(d.write_string())
            out.write("    -1\n")


def main():
    ds58 = _sdynpy_dataset_58()
    (HERE / "data").mkdir(exist_ok=True)
    data, _ = two_mode_frf(n=301)
    even = ds58.is_abscissa_even
    ds58.is_abscissa_even = lambda abscissa: False
    try:
        _write(ds58, HERE / "data" / "sdynpy58_uneven.uff", data.frequencies_hz, data.frf[:, 0], data.sensors,
               data.excitations[0])
    finally:
        ds58.is_abscissa_even = even
    f = np.geomspace(1.0, 100.0, 64)
    w, wr = 2 * np.pi * f, 2 * np.pi * 20.0
    _write(ds58, HERE / "data" / "sdynpy58_geomspace.uff", f, [1.0 / (wr**2 - w**2 + 2j * 0.02 * wr * w)],
           [(1, "uy")], (1, "uy"))


if __name__ == "__main__":
    main()
