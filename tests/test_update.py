"""`jaxupdate update` end to end: a hidden change is found and corrected; matrix models with --select all."""

import json

import numpy as np
import pytest

from jaxupdate import frame_affine_model, modal_analysis
from jaxupdate.cli._main import main
from jaxupdate.examples.garteur import add_noise
from jaxupdate import MeasuredModes
from jaxupdate.io import read_matrix_model, read_model_file, write_matrix_model, write_model_file, write_modes_json

from _frames import portal
from test_model_file import shear_building

FREQ_PCT, SHAPE_PCT = 0.1, 2.0


def simulated_test(spec, names, values, seed, n_modes=8):
    truth = frame_affine_model(spec, params=names)
    md = modal_analysis(truth, np.asarray(values, float), count=n_modes)
    sensors = [(n, d) for n, _, _ in spec.nodes[1:-1] for d in ("ux", "uy")]
    rows = [truth.dof_index(f"{n}:{d}") for n, d in sensors]
    f, z = add_noise(md.elastic_frequencies_hz, md.elastic_shapes[rows], 2 * FREQ_PCT, SHAPE_PCT, np.random.default_rng(seed))
    return MeasuredModes(sensors=tuple(sensors), frequencies_hz=f, shapes=z, frequency_pct=FREQ_PCT, shape_pct=SHAPE_PCT)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_update_finds_and_corrects_a_hidden_stiffness_loss(tmp_path, seed, capsys):
    spec = portal(4, pinned=True)
    hidden = {0: ("C1.EI", -0.3), 1: ("B1.EI", -0.25)}[seed]
    meas = simulated_test(spec, [hidden[0]], [hidden[1]], seed)
    model_path, meas_path = tmp_path / "m.toml", tmp_path / "t.json"
    write_model_file(spec, model_path)
    write_modes_json(meas, meas_path)
    out, js, rep = tmp_path / "u.toml", tmp_path / "u.json", tmp_path / "report"
    assert main(["update", str(model_path), str(meas_path), "--out", str(out), "--json", str(js), "--report", str(rep)]) == 0
    data = json.loads(js.read_text())
    first = data["selected"][0]
    assert first["name"] == hidden[0]
    assert abs(first["value"] - hidden[1]) <= 3 * first["std"] + 0.01
    used = [r for r in data["after"]["pairs"] if r["test"] in data["used_test_modes"]]
    held = [r for r in data["after"]["pairs"] if r["test"] in data["held_out_test_modes"]]
    assert held, "some modes must be held out by default"
    assert max(abs(r["frequency_error_pct"]) for r in used) <= FREQ_PCT
    before = {r["test"]: r for r in data["before"]["pairs"]}
    assert all(abs(r["frequency_error_pct"]) < abs(before[r["test"]]["frequency_error_pct"]) for r in held)
    # the updated model file loads and reproduces the updated frequencies
    f_upd = modal_analysis(frame_affine_model(read_model_file(out), params=[]), count=8).elastic_frequencies_hz
    for r in data["after"]["pairs"]:
        assert f_upd[r["model"] - 1] == pytest.approx(r["f_model_hz"], rel=1e-9)
    assert (rep / "index.html").exists() and (rep / "mac.png").stat().st_size > 0


def test_shear_building_select_all_recovers_every_storey(tmp_path, capsys):
    K0, M0, Kj, names, labels = shear_building()
    path = tmp_path / "sb.npz"
    write_matrix_model(path, K0, M0, Kj, np.zeros_like(Kj), names, labels)
    model = read_matrix_model(path)
    truth = np.array([-0.2, 0.15, -0.1, 0.3])
    md = modal_analysis(model, truth)
    meas = MeasuredModes(sensors=tuple((j + 1, "ux") for j in range(4)), frequencies_hz=md.elastic_frequencies_hz,
                         shapes=md.elastic_shapes * 2.5)
    mpath = tmp_path / "sb_modes.json"
    write_modes_json(meas, mpath)
    out, js = tmp_path / "sb_updated.npz", tmp_path / "u.json"
    # exact data: the maximum likelihood estimate is the truth (a matrix factor's default prior, 0.5, would pull it)
    assert main(["update", str(path), str(mpath), "--select", "all", "--hold-out", "none", "--out", str(out), "--json",
                 str(js), "--prior", "none"]) == 0
    data = json.loads(js.read_text())
    got = {r["name"]: r["value"] for r in data["selected"]}
    np.testing.assert_allclose([got[n] for n in names], truth, atol=1e-4)
    updated = read_matrix_model(out)
    np.testing.assert_allclose(updated.K0, np.asarray(model.stiffness(truth)), rtol=1e-4)


def test_update_refuses_bad_out_before_working(tmp_path, capsys):
    spec = portal(2)
    model_path = tmp_path / "m.toml"
    write_model_file(spec, model_path)
    meas_path = tmp_path / "t.json"
    write_modes_json(simulated_test(spec, ["C1.EI"], [-0.1], 0, n_modes=4), meas_path)
    for out in (model_path, tmp_path / "u.npz", tmp_path / "nofolder" / "u.toml"):
        assert main(["update", str(model_path), str(meas_path), "--out", str(out)]) == 2
        assert capsys.readouterr().err.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.toml", "t.json"]


@pytest.mark.parametrize("method", ["subspace", "fuzzy"])
def test_localize_command_writes_selected(tmp_path, method, capsys):
    spec = portal(3, pinned=True)
    model_path, meas_path = tmp_path / "m.toml", tmp_path / "t.json"
    write_model_file(spec, model_path)
    write_modes_json(simulated_test(spec, ["B1.EI"], [-0.3], 3, n_modes=6), meas_path)
    out = tmp_path / "loc.json"
    assert main(["localize", str(model_path), str(meas_path), "--method", method, "--params", "EI,mass", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["selected"] and {"name", "value"} <= set(data["selected"][0])
    assert all(r["name"].endswith(".EI") or r["name"].startswith("mass.") for r in data["selected"])
    assert data["method"] == method and "stopped" in capsys.readouterr().out


def test_hold_out_for_the_ranking_defaults_to_the_modes_identified_far_from_real():
    from jaxupdate.base._errors import InputError
    from jaxupdate.updating._update import localize_hold_out

    shapes = np.array([[1.0, 0.2, 0.1], [0.3, 1.0, -0.4]])
    plain = MeasuredModes(sensors=((1, "ux"), (2, "ux")), frequencies_hz=np.array([1.0, 2.0, 3.0]), shapes=shapes)
    assert localize_hold_out(None, plain) == []  # no MPC: nothing is far from real
    merged = MeasuredModes(sensors=plain.sensors, frequencies_hz=plain.frequencies_hz, shapes=shapes,
                           mpc_per_mode=np.array([0.99, 0.59, 0.95]))
    with pytest.warns(UserWarning, match=r"test mode\(s\) 2 \(MPC 0.59\) identified far from real .* ranking"):
        assert localize_hold_out(None, merged) == [2]
    assert localize_hold_out([], merged) == [] and localize_hold_out([3, 1, 3], merged) == [1, 3]
    with pytest.raises(InputError, match="--hold-out: test mode 4 does not exist"):
        localize_hold_out([4], merged)
    with pytest.raises(InputError, match="no test mode is left for the ranking"):
        localize_hold_out([1, 2, 3], merged)
