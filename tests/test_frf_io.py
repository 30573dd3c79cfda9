"""FRF files (`jaxupdate.frf/1` .npz, Universal File dataset 58), the MeasuredFRF type, and refusals of bad files."""

import json

import numpy as np
import pytest

from jaxupdate import MeasuredModes
from jaxupdate.cli._main import main
from jaxupdate.base._errors import InputError
from jaxupdate.data._frf_data import MeasuredFRF
from jaxupdate.io import read_modes_json, write_modes_json, write_modes_uff
from jaxupdate.io._frf import is_frf_file, read_frf, write_frf


def two_mode_frf(kind="receptance", n=401, coherence=False):
    """Receptance of two modes (20 and 45 Hz) at three sensors, one excitation, converted to `kind`."""
    f = np.linspace(0.0, 100.0, n)
    fr, z = np.array([20.0, 45.0]), np.array([0.02, 0.03])
    phi = np.array([[1.0, 0.5], [0.6, -1.0], [-0.4, 0.8]])
    w, wr = 2 * np.pi * f[:, None], 2 * np.pi * fr
    h = np.einsum("or,r,fr->of", phi, phi[0], 1.0 / (wr**2 - w**2 + 2j * z * wr * w))[:, None, :]
    rng = np.random.default_rng(0)
    h = h + 1e-3 * np.abs(h).max() * (rng.normal(size=h.shape) + 1j * rng.normal(size=h.shape))
    factor = {"receptance": 1.0, "mobility": 1j * 2 * np.pi * f, "accelerance": -((2 * np.pi * f) ** 2)}[kind]
    coh = np.full(h.shape, 0.95) if coherence else None
    return MeasuredFRF(f, h * factor, [(1, "uy"), (2, "uy"), (3, "rz")], [(1, "uy")], kind=kind, coherence=coh), h


@pytest.mark.parametrize("ext", ["npz", "uff"])
@pytest.mark.parametrize("kind", ["receptance", "mobility", "accelerance"])
def test_round_trip_and_conversion_to_receptance(tmp_path, ext, kind):
    data, h = two_mode_frf(kind, coherence=True)
    path = tmp_path / f"t.{ext}"
    write_frf(data, path)
    back = read_frf(path)
    assert is_frf_file(path)
    assert back.kind == kind and back.sensors == data.sensors and back.excitations == data.excitations
    assert np.allclose(back.frf, data.frf, rtol=1e-10, atol=0)
    assert np.allclose(back.coherence, 0.95)
    rec = back.receptance()
    assert np.allclose(rec[..., 1:], h[..., 1:], rtol=1e-9, atol=0)


def test_uff_with_modes_is_not_frf(tmp_path):
    m = MeasuredModes(sensors=((1, "uy"), (2, "uy")), frequencies_hz=[10.0], shapes=[[1.0], [0.5]])
    write_modes_uff(m, tmp_path / "m.uff")
    assert not is_frf_file(tmp_path / "m.uff")


def _npz(path, **over):
    data, _ = two_mode_frf()
    doc = {"format": "jaxupdate.frf/1", "frequencies_hz": data.frequencies_hz, "frf": data.frf,
           "sensors": np.array(["1:uy", "2:uy", "3:rz"]), "excitations": np.array(["1:uy"])}
    doc.update(over)
    doc = {k: v for k, v in doc.items() if v is not None}
    np.savez(path, **doc)
    return path


def _refused(capsys, argv, *needles):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("jaxupdate: error: ")
    for n in needles:
        assert n in err, err
    return err


def test_bad_frf_files_are_refused_with_one_line(tmp_path, capsys):
    out = tmp_path / "modes.json"
    nan = two_mode_frf()[0].frf.copy()
    nan[1, 0, 7] = np.nan
    short = two_mode_frf()[0].frf[..., :-3]
    cases = [
        (_npz(tmp_path / "a.npz", format=np.array("jaxupdate.modes/1")), "format"),
        (_npz(tmp_path / "b.npz", frf=short), "frf: shape"),
        (_npz(tmp_path / "c.npz", frf=nan), "frf: value at sensor 1, excitation 0, line 7"),
        (_npz(tmp_path / "d.npz", sensors=np.array(["1:uy", "2:uy"])), "frf: shape"),
        (_npz(tmp_path / "e.npz", sensors=np.array(["1:uy", "2", "3:rz"])), "sensors[1]"),
        (_npz(tmp_path / "f.npz", kind=np.array("force")), "kind"),
        (_npz(tmp_path / "g.npz", frequencies_hz=np.geomspace(1, 100, 401)), "evenly spaced"),
    ]
    for path, needle in cases:
        _refused(capsys, ["identify", str(path), "--band", "5", "90", "--out", str(out)], str(path), needle)
    good = _npz(tmp_path / "good.npz")
    _refused(capsys, ["identify", str(good), "--band", "5", "150", "--out", str(out)], "--band", "outside the data")
    _refused(capsys, ["identify", str(good), "--band", "60", "95", "--out", str(out)], "--band", "no stable pole")
    _refused(capsys, ["identify", str(good), "--out", str(tmp_path / "m.txt")], "--out", ".json")
    modes = tmp_path / "m.uff"
    write_modes_uff(MeasuredModes(sensors=((1, "uy"),), frequencies_hz=[10.0], shapes=[[1.0]]), modes)
    _refused(capsys, ["identify", str(modes), "--out", str(out)], str(modes), "holds modes, not FRFs")
    (tmp_path / "x.uff").write_text("    -1\n   151\nnot really\n    -1\n")
    _refused(capsys, ["identify", str(tmp_path / "x.uff"), "--out", str(out)], "x.uff")
    assert not out.exists() and not (tmp_path / "modes.stabilization.png").exists()


def test_uff_with_inconsistent_frf_lengths_is_refused(tmp_path):
    import pyuff

    data, _ = two_mode_frf()
    path = tmp_path / "t.uff"
    write_frf(data, path)
    sets = pyuff.UFF(str(path)).read_sets()
    sets[1]["x"] = sets[1]["x"][:-5]
    sets[1]["data"] = sets[1]["data"][:-5]
    sets[1]["num_pts"] = len(sets[1]["x"])
    bad = tmp_path / "bad.uff"
    pyuff.UFF(str(bad)).write_sets(sets, mode="overwrite")
    with pytest.raises(InputError, match=r"bad.uff: dataset\[1\]: frequency axis \(396 lines"):
        read_frf(bad)


def test_identify_writes_modes_with_uncertainty_and_the_diagram(tmp_path, capsys):
    data, _ = two_mode_frf()
    src, out = tmp_path / "t.uff", tmp_path / "modes.json"
    write_frf(data, src)
    assert main(["identify", str(src), "--band", "5", "90", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "2 modes identified" in text
    doc = json.loads(out.read_text())
    assert [round(m["frequency_hz"], 1) for m in doc["modes"]] == [20.0, 45.0]
    per_mode = doc["uncertainty"]["per_mode"]
    assert len(per_mode) == 2 and all(p["frequency_pct"] > 0 and p["shape_pct"] > 0 for p in per_mode)
    assert doc["identification"]["modes"][1]["damping_ratio"] == pytest.approx(0.03, rel=0.05)
    assert (tmp_path / "modes.stabilization.png").stat().st_size > 0
    back = read_modes_json(out)  # the identification block is information, read without a word
    assert np.allclose(back.frequency_pct_per_mode, [p["frequency_pct"] for p in per_mode])
    assert back.frequency_pct == pytest.approx(doc["uncertainty"]["frequency_pct"])


def test_per_mode_uncertainty_round_trips_and_old_files_keep_their_meaning(tmp_path):
    m = MeasuredModes(sensors=((1, "uy"), (2, "uy")), frequencies_hz=[10.0, 20.0], shapes=[[1.0, 0.2], [0.5, -1.0]],
                      frequency_pct=0.3, shape_pct=4.0, frequency_pct_per_mode=[0.1, 0.4], shape_pct_per_mode=[2.0, 5.0])
    write_modes_json(m, tmp_path / "m.json")
    back = read_modes_json(tmp_path / "m.json")
    assert back.frequency_pct_per_mode.tolist() == [0.1, 0.4] and back.shape_pct_per_mode.tolist() == [2.0, 5.0]
    old = MeasuredModes(sensors=((1, "uy"),), frequencies_hz=[10.0, 20.0], shapes=[[1.0, 0.2]], frequency_pct=0.3)
    write_modes_json(old, tmp_path / "old.json")
    assert "per_mode" not in (tmp_path / "old.json").read_text()
    again = read_modes_json(tmp_path / "old.json")
    assert again.frequency_pct_per_mode is None and again.frequency_pct_of_modes().tolist() == [0.3, 0.3]
    with pytest.raises(InputError, match=r"uncertainty.per_mode.frequency_pct: needs one value per mode"):
        MeasuredModes(sensors=((1, "uy"),), frequencies_hz=[10.0], shapes=[[1.0]], frequency_pct_per_mode=[0.1, 0.2])
