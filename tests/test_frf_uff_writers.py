"""Universal File datasets 58 from writers other than jaxupdate's own, with the abscissa flagged uneven.

Three writers: pyuff with its defaults and the lines given (`abscissa_spacing=0`, `x=`; 6 significant digits,
C's `%13.5e`); SDynPy 0.23.0's own dataset 58 writer (files in `tests/data`, made by `_make_sdynpy58.py`;
`%13.5E`); and one written here by hand per the published format (records 1-11, data `E13.5, 2E20.12` as Fortran
prints them: `0.16667E+02`, 5 significant digits). A grid uniform to its printed precision is re-snapped with a
warning (`jaxupdate.io._frf_grid`) and then identified as if it had been written even; one that is not uniform is
refused with one line naming the file, the field and the largest deviation.
"""

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from jaxupdate.base._errors import InputError
from jaxupdate.cli._main import main
from jaxupdate.data._identify import identify
from jaxupdate.io._frf import read_frf

from _frames import beam
from _frf_sim import simulated_frf
from test_frf_io import two_mode_frf

DATA = Path(__file__).resolve().parent / "data"
_DIR = {"ux": 1, "uy": 2, "uz": 3, "rx": 4, "ry": 5, "rz": 6}


def _pyuff_58(path, f, frf, sensors, excitations):
    """Datasets 58 written by pyuff: its defaults, the lines given and flagged uneven."""
    import pyuff

    sets = [pyuff.prepare_58(func_type=4, rsp_node=sn, rsp_dir=_DIR[sd], ref_node=en, ref_dir=_DIR[ed],
                             ordinate_spec_data_type=8, orddenom_spec_data_type=13,  # pyuff has no default for it
                             abscissa_spacing=0, x=np.asarray(f), data=np.asarray(frf[o, i], complex))
            for o, (sn, sd) in enumerate(sensors) for i, (en, ed) in enumerate(excitations)]
    pyuff.UFF(str(path)).write_sets(sets, mode="overwrite")
    return path


def _fortran_e(v: float, width: int, digits: int) -> str:
    """Fortran's `Ew.d`: `0.ddddd E+ee`, right-justified."""
    if v == 0.0:
        return f"{'0.' + '0' * digits + 'E+00':>{width}}"
    mantissa, exponent = f"{abs(v):.{digits - 1}e}".split("e")
    text = f"{'-' if v < 0 else ''}0.{mantissa.replace('.', '')}E{int(exponent) + 1:+03d}"
    return f"{text:>{width}}"


def _hand_written_58(path, f, frf, sensors, excitation):
    """Datasets 58 by hand per the format (SDRC's dataset 58 description): ordinate type 6 (complex double),
    abscissa uneven, one line `E13.5, 2E20.12` per point, 80-column records."""
    lines = []
    for (node, dof), h in zip(sensors, frf):
        lines += ["    -1", "    58",
                  f"{'FRF hand-written per the dataset 58 format':<80}", f"{'NONE':<80}", f"{'NONE':<80}",
                  f"{'NONE':<80}", f"{'NONE':<80}",
                  # Record 6: 2(I5,I10),2(1X,10A1,I10,I4)
                  (f"{4:5d}{1:10d}{1:5d}{0:10d} {'NONE':<10}{node:10d}{_DIR[dof]:4d} {'NONE':<10}"
                   f"{excitation[0]:10d}{_DIR[excitation[1]]:4d}"),
                  # Record 7: 3I10,3E13.5: complex double, uneven, no minimum or increment
                  f"{6:10d}{len(f):10d}{0:10d}" + "".join(_fortran_e(0.0, 13, 5) for _ in range(3)),
                  # Records 8-11: I10,3I5,2(1X,20A1): frequency (18) in Hz, displacement (8) m, force (13) N, none
                  f"{18:10d}{0:5d}{0:5d}{0:5d} {'Frequency':<20} {'Hz':<20}",
                  f"{8:10d}{1:5d}{0:5d}{0:5d} {'Displacement':<20} {'m':<20}",
                  f"{13:10d}{0:5d}{1:5d}{0:5d} {'Force':<20} {'N':<20}",
                  f"{0:10d}{0:5d}{0:5d}{0:5d} {'NONE':<20} {'NONE':<20}"]
        lines += [_fortran_e(x, 13, 5) + _fortran_e(v.real, 20, 12) + _fortran_e(v.imag, 20, 12) for x, v in zip(f, h)]
        lines.append("    -1")
    Path(path).write_text("\n".join(lines) + "\n")
    return path


def _jitter(path):
    """Largest |printed step / mean step - 1| of the first dataset, as pyuff parses it."""
    import pyuff

    x = pyuff.UFF(str(path)).read_sets(0)["x"]
    step = np.diff(x)
    return float(np.max(np.abs(step / step.mean() - 1.0)))


def _read_snapped(path):
    with pytest.warns(UserWarning, match=r"flagged uneven: .* re-snapped to 0 \+ k \* .* rounds to every printed"):
        return read_frf(path)


@pytest.fixture(scope="module")
def beam_case():
    """A pinned-roller beam's FRFs, 0-1000 Hz in 1201 lines (step 5/6 Hz, not a short decimal), and their modes."""
    spec = beam(8, 2.0, supports=[(1, ("ux", "uy")), (9, ("uy",))])
    sensors = [(n, "uy") for n in range(2, 9)]
    frf, md = simulated_frf(spec, [], [], sensors, [(3, "uy")], 1000.0, damping=0.02, n_lines=1201, noise=1e-3,
                            seed=0)
    return frf, md


def test_pyuff_uneven_abscissa_is_resnapped_and_identified(tmp_path, beam_case):
    frf, md = beam_case
    path = _pyuff_58(tmp_path / "pyuff.uff", frf.frequencies_hz, frf.frf, frf.sensors, frf.excitations)
    assert 5e-4 < _jitter(path) < 1e-3  # 8.3e-4: 2 x 5e-4 Hz rounding over a 0.83 Hz step, 8x MeasuredFRF's 1e-4
    back = _read_snapped(path)
    f = frf.frequencies_hz
    assert np.max(np.abs(back.frequencies_hz - f)) <= 1e-9 * f[-1]
    # The values are the file's (12 printed digits), not moved with the lines.
    assert np.allclose(back.frf, frf.frf, rtol=1e-10, atol=0)
    assert back.sensors == frf.sensors and back.excitations == frf.excitations and back.kind == "receptance"
    # Identified from the file as from the simulated data, and the truth inside the stated intervals.
    ident = identify(back, (20.0, 900.0), max_order=24)
    same = identify(frf, (20.0, 900.0), max_order=24)
    assert np.allclose(ident.frequencies_hz, same.frequencies_hz, rtol=1e-9, atol=0)
    # 72.1, 288.5, 647.6 (axial: no uy), 649.7 Hz ... in the band: the nearest of each identified mode.
    f_all = md.elastic_frequencies_hz
    f_true = f_all[[int(np.argmin(np.abs(f_all - f))) for f in ident.frequencies_hz]]
    assert ident.frequencies_hz.size == 3 and np.unique(f_true).size == 3, ident.frequencies_hz
    half = ident.frequencies_hz * ident.frequency_pct / 100
    # Twice the stated half-width (3.5 standard deviations), as in test_identify.
    assert np.all(np.abs(ident.frequencies_hz - f_true) <= 2 * half), (ident.frequencies_hz, f_true, half)


def test_not_uniform_abscissae_are_refused_with_the_deviation(tmp_path, capsys):
    data, _ = two_mode_frf(n=401)
    f = data.frequencies_hz
    geo = _pyuff_58(tmp_path / "geo.uff", np.geomspace(1.0, 100.0, f.size), data.frf, data.sensors, data.excitations)
    with pytest.raises(InputError, match=r"geo.uff: dataset\[0\].x: lines are not evenly spaced to their printed "
                                         r"precision \(6 significant digits\): line 400 \(100 Hz\) is 49.2 Hz off"):
        read_frf(geo)
    # One line missing from a uniform grid: about half a step (0.14 Hz) off, above the allowed step / 4 (0.0627 Hz).
    keep = np.arange(f.size) != 200
    gap = _pyuff_58(tmp_path / "gap.uff", f[keep], data.frf[..., keep], data.sensors, data.excitations)
    with pytest.raises(InputError, match=r"gap.uff: dataset\[0\].x: .* is 0.14 Hz off .*allowed 0.0627 Hz"):
        read_frf(gap)
    out = tmp_path / "modes.json"
    assert main(["identify", str(gap), "--band", "5", "90", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith(f"jaxupdate: error: {gap}: dataset[0].x: lines are not evenly")
    with pytest.raises(InputError, match=r"sdynpy58_geomspace.uff: dataset\[0\].x: lines are not evenly spaced"):
        read_frf(DATA / "sdynpy58_geomspace.uff")


def test_sdynpy_written_file_is_resnapped(tmp_path):
    data, _ = two_mode_frf(n=301)  # what _make_sdynpy58.py wrote: 0-100 Hz, step 1/3 Hz
    back = _read_snapped(DATA / "sdynpy58_uneven.uff")
    assert np.max(np.abs(back.frequencies_hz - data.frequencies_hz)) <= 1e-9 * 100.0
    assert np.allclose(back.frf, data.frf, rtol=1e-11, atol=0)  # 13 printed digits (E20.12, C's)
    assert back.sensors == data.sensors and back.excitations == data.excitations


def test_hand_written_fortran_file_is_resnapped_and_identified(tmp_path, capsys):
    data, _ = two_mode_frf(n=601)  # modes 20 and 45 Hz; 0-100 Hz, step 1/6 Hz
    path = _hand_written_58(tmp_path / "hand.unv", data.frequencies_hz, data.frf[:, 0], data.sensors,
                            data.excitations[0])
    # 4.0e-3: up to 2 x 5e-4 Hz of rounding to 5 digits (Fortran's 0.ddddd) over a 1/6 Hz step, 40x the 1e-4.
    assert 3e-3 < _jitter(path) < 6e-3
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(UserWarning, match="printed to 5 significant digits"):
            read_frf(path)
    back = _read_snapped(path)
    assert np.max(np.abs(back.frequencies_hz - data.frequencies_hz)) <= 1e-9 * 100.0
    assert np.allclose(back.frf, data.frf, rtol=1e-11, atol=0)
    out = tmp_path / "modes.json"
    assert main(["identify", str(path), "--band", "5", "90", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "jaxupdate: warning: " in captured.err and "re-snapped" in captured.err
    doc = json.loads(out.read_text())
    found = np.array([m["frequency_hz"] for m in doc["modes"]])
    half = found * np.array([p["frequency_pct"] for p in doc["uncertainty"]["per_mode"]]) / 100
    assert found.size == 2 and np.all(np.abs(found - [20.0, 45.0]) <= 2 * half), (found, half)


def test_lines_off_their_grid_by_less_than_two_units_go_by_the_least_squares_step(tmp_path):
    data, _ = two_mode_frf(n=401)
    f = data.frequencies_hz
    # +-1e-4 Hz (one unit of the 6th digit below 100 Hz) of scatter that no rounding explains: no step rounds to
    # every line; the least-squares step from 0 Hz is within the allowed 2 units.
    scatter = 1e-4 * np.random.default_rng(5).uniform(-1.0, 1.0, f.size)
    scatter[[0, -1]] = 0.0, -1e-4
    path = _pyuff_58(tmp_path / "scatter.uff", f + scatter, data.frf, data.sensors, data.excitations)
    with pytest.warns(UserWarning, match=r"re-snapped to .* the least-squares step, largest deviation 0.0001\d* Hz"):
        back = read_frf(path)
    assert np.max(np.abs(back.frequencies_hz - f)) <= 1e-4
    assert np.all(np.abs(np.diff(back.frequencies_hz) / 0.25 - 1.0) <= 1e-6)
