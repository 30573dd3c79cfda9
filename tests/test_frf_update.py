"""`update MODEL FRF.uff` end to end: a change hidden in simulated FRFs is named first."""

import json

import pytest

from jaxupdate.cli._main import main
from jaxupdate.io import write_model_file
from jaxupdate.io._frf import write_frf

from _frames import portal
from _frf_sim import simulated_frf

# A realistic test: 7 of the 13 nodes measured in both directions, two excitation points.
SENSORS = [(n, d) for n in (2, 4, 6, 7, 8, 10, 12) for d in ("ux", "uy")]
EXCITATIONS = [(4, "ux"), (7, "uy")]


@pytest.mark.slow
@pytest.mark.parametrize("hidden, params", [(("C1.EI", -0.3), "EI,rhoA"), (("mass.7", 12.0), "EI,mass")])
def test_update_from_frfs_names_the_hidden_change_first(tmp_path, capsys, hidden, params):
    spec = portal(4, pinned=True)
    frf, _ = simulated_frf(spec, [hidden[0]], [hidden[1]], SENSORS, EXCITATIONS, 80.0, damping=0.02,
                           n_lines=481, noise=2e-3, seed=1)
    model, meas = tmp_path / "m.toml", tmp_path / "t.uff"
    write_model_file(spec, model)
    write_frf(frf, meas)
    out, js, rep = tmp_path / "u.toml", tmp_path / "u.json", tmp_path / "rep"
    argv = ["update", str(model), str(meas), "--band", "1", "75", "--params", params, "--out", str(out),
            "--json", str(js), "--report", str(rep)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "modes identified" in text
    first = json.loads(js.read_text())["selected"][0]
    assert first["name"] == hidden[0]
    assert first["value"] == pytest.approx(hidden[1], rel=0.1)
    html = (rep / "index.html").read_text()
    assert "stabilization.png" in html and "frf_measured.png" in html and "FRAC mean" in html
    assert (rep / "stabilization.png").stat().st_size > 0


def test_correlate_takes_frfs(tmp_path, capsys):
    spec = portal(4, pinned=True)
    frf, md = simulated_frf(spec, [], [], SENSORS, EXCITATIONS, 60.0, n_lines=481, noise=1e-3, seed=2)
    model, meas = tmp_path / "m.toml", tmp_path / "t.npz"
    write_model_file(spec, model)
    write_frf(frf, meas)
    js = tmp_path / "c.json"
    assert main(["correlate", str(model), str(meas), "--band", "1", "55", "--json", str(js)]) == 0
    pairs = json.loads(js.read_text())["pairs"]
    assert [p["model"] for p in pairs] == [1, 2, 3, 4]
    assert all(p["mac"] > 0.99 and abs(p["frequency_error_pct"]) < 0.05 for p in pairs)
    # --band on a modes file is refused, not ignored
    write_model_file(spec, model)
    from jaxupdate.io import write_modes_json
    from jaxupdate import MeasuredModes

    write_modes_json(MeasuredModes(sensors=((2, "ux"),), frequencies_hz=[5.0], shapes=[[1.0]]), tmp_path / "m.json")
    assert main(["correlate", str(model), str(tmp_path / "m.json"), "--band", "1", "5"]) == 2
    assert "--band: applies to FRF input only" in capsys.readouterr().err
