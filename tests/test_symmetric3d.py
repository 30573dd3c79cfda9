"""A doubly symmetric 3-D tower (repeated bending pairs) with one damaged member: named first.

A three-storey tower on a 3 m x 3 m plan: square-tube columns (`Iy = Iz`),
edge beams with equal inertias, one brace per face whose direction turns
with the faces, rigid floors of 6 t. It is symmetric under a quarter turn,
so its two lowest bending modes in `x` and `y` share a frequency (three such
pairs among the eight lowest modes). One damaged column or brace splits
them (a brace by up to 9 %, a column, weakened about both axes, by 1e-4 at
most: the test structure then keeps near-repeated pairs). The test data
come from the damaged structure at the few sensors of the bundled tower (a
biaxial accelerometer at corner 1 of each floor, vertical ones at corners 2
and 3: 12 channels), the 8 lowest modes, noise
+-0.1 % on frequencies and +-2 % on shapes as stated. The candidates are
those of the default kinds: 95 of them (EA, EI, GJ, rhoA, floor masses).
From FRFs, two of its modes 2 % apart merge into one identified pole far
from real, which `update` holds out of its fit. (A damaged column, which
splits the pairs too little for a test to measure them apart:
`test_symmetric3d_pairs.py`.)
"""

import json

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np
import pytest
from _frf_sim import simulated_frf

from jaxupdate import Frame3DSpec, MeasuredModes, sensor_indices
from jaxupdate.cli._main import main
from jaxupdate.modal._pairing import model_clusters
from jaxupdate.correlation._distance import ModalProblem
from jaxupdate.updating._localization import localize
from jaxupdate.modal._analysis import modal_analysis
from jaxupdate.model._loaded import LoadedModel
from jaxupdate.model._frames import frame_affine_model
from jaxupdate.examples.garteur import add_noise
from jaxupdate.examples.tower import tower_nominal
from jaxupdate.io import read_modes, write_model_file
from jaxupdate.io._frf import write_frf

N_STOREYS = 3
#: hidden effect per seed: a brace, a column's bending, another storey's brace
HIDDEN = {0: ("X11.EA", -0.6), 1: ("C12.EI", -0.4), 2: ("X23.EA", -0.5)}
#: square tubes for the columns, equal inertias for the beams: nothing tells x from y
SECTIONS = {
    "column": {"A": 5.0e-3, "Iy": 2.5e-5, "Iz": 2.5e-5, "J": 4.0e-5},
    "beam": {"A": 2.85e-3, "Iy": 1.0e-5, "Iz": 1.0e-5, "J": 1.0e-6},
    "brace": {"A": 9.0e-4, "Iy": 0.0, "Iz": 0.0, "J": 0.0},
}


def square_tower(n_storeys: int = N_STOREYS) -> Frame3DSpec:
    """The bundled tower's layout on a 3 m x 3 m plan with the sections above (`examples/tower.py`)."""
    return tower_nominal(n_storeys, plan=(3.0, 3.0), sections=SECTIONS, name="square tower")


SENSORS = [(100 * s + c, d) for s in range(1, N_STOREYS + 1) for c, d in ((1, "ux"), (1, "uy"), (2, "uz"), (3, "uz"))]


@pytest.fixture(scope="module")
def tower():
    spec = square_tower()
    return spec, LoadedModel(frame_affine_model(spec), spec, "square tower")


def test_the_square_tower_has_repeated_bending_pairs(tower):
    spec, _ = tower
    f = modal_analysis(frame_affine_model(spec, params=[]), count=8).elastic_frequencies_hz
    assert model_clusters(f) == [[0, 1], [3, 4], [5, 6]], f


def test_a_test_mode_for_one_member_of_a_repeated_pair_is_named_in_a_warning(tower):
    # the nominal modes at the sensors, the second member of the first bending pair not measured
    spec, model = tower
    modes = modal_analysis(model.affine, count=8)
    rows = list(sensor_indices(model.affine, SENSORS))
    f, z = modes.elastic_frequencies_hz, modes.elastic_shapes[rows]
    keep = [0, 2, 3, 4, 5, 6]
    partial = MeasuredModes(sensors=tuple(SENSORS), frequencies_hz=f[keep], shapes=z[:, keep])
    (line,) = ModalProblem(model.affine, partial).partial_cluster_warnings()
    assert f"at {f[0]:.4g} Hz pair with (nearly) repeated model modes at {f[0]:.4g}, {f[1]:.4g} Hz" in line
    whole = MeasuredModes(sensors=tuple(SENSORS), frequencies_hz=f[:7], shapes=z[:, :7])
    assert ModalProblem(model.affine, whole).partial_cluster_warnings() == []


@pytest.mark.slow
@pytest.mark.parametrize("seed", sorted(HIDDEN))
def test_one_damaged_member_of_a_symmetric_tower_is_named_first(tower, seed):
    spec, model = tower
    name, value = HIDDEN[seed]
    truth = frame_affine_model(spec, params=[name])
    modes = modal_analysis(truth, np.array([value]), count=8)
    # a brace's damage splits the pairs by 0.4-9 %; a column's (both axes alike) by 2e-5 to 8e-5 only,
    # so that test structure keeps near-repeated pairs: the pairing meets eigenspaces on both sides
    split = model_clusters(modes.elastic_frequencies_hz)
    assert split == ([] if name.startswith("X") else [[0, 1], [3, 4], [5, 6]]), modes.elastic_frequencies_hz
    rows = list(sensor_indices(truth, SENSORS))
    f, z = add_noise(modes.elastic_frequencies_hz, modes.elastic_shapes[rows], 0.2, 2.0, np.random.default_rng(seed))
    measured = MeasuredModes(sensors=tuple(SENSORS), frequencies_hz=f, shapes=z, frequency_pct=0.1, shape_pct=2.0)
    result = localize(model, measured)
    assert result.selected and result.selected[0] == name, (seed, result.selected, result.stop_reason)
    assert np.all(np.isfinite(result.std)), result.std
    assert abs(result.values[0] - value) <= 3 * result.std[0] + 0.03, (result.values, result.std)


def identified_from_frfs(spec, name: str, value: float, folder) -> dict[str, str]:
    """FRFs of the tower with `name` changed by `value` (two shakers at corner 1 of the top floor, 2 %
    damping, 801 lines to 40 Hz, noise 2e-3), the model file, and the modes `identify` gives in 1-35 Hz:
    the paths (`sq.toml`, `t.uff`, `modes.json`, and `u.toml`, `u.json` for an update)."""
    frf, _ = simulated_frf(spec, [name], [value], SENSORS, [(301, "ux"), (301, "uy")], 40.0, damping=0.02,
                           n_lines=801, noise=2e-3, seed=1)
    files = {k: str(folder / k) for k in ("sq.toml", "t.uff", "modes.json", "u.toml", "u.json")}
    write_model_file(spec, files["sq.toml"])
    write_frf(frf, files["t.uff"])
    assert main(["identify", files["t.uff"], "--band", "1", "35", "--out", files["modes.json"]]) == 0
    return files


@pytest.mark.slow
def test_from_frfs_a_merged_pair_is_held_out_and_the_damaged_brace_named(tower, tmp_path, capsys):
    # brace X11 at -60 %: the modes at 24.45 and 24.96 Hz, 2 % apart, are identified as one pole at
    # 24.63 Hz, MPC 0.59
    spec, model = tower
    files = identified_from_frfs(spec, "X11.EA", -0.6, tmp_path)
    measured = read_modes(files["modes.json"])
    far = np.flatnonzero(measured.mpc_per_mode < 0.9)
    assert far.tolist() == [5] and 24.4 < measured.frequencies_hz[5] < 25.0, measured.frequencies_hz
    # with the merged mode in the data, the linear scores of the symmetric start left the brace out of the
    # refitted shortlist and a floor mass of 1.2 t was named; ranked by the re-paired scan, the brace is first
    assert localize(model, measured).selected[0] == "X11.EA"
    # the command leaves the merged mode out of its ranking, as `update` does its fit, and says so
    assert main(["localize", files["sq.toml"], files["modes.json"], "--json", str(tmp_path / "l.json")]) == 0
    out = capsys.readouterr()
    assert "held out of the ranking" in out.out + out.err and "held out test modes: 6" in out.out
    ranked = json.loads((tmp_path / "l.json").read_text())
    assert ranked["held_out_test_modes"] == [6] and ranked["selected"][0]["name"] == "X11.EA"
    assert main(["localize", files["sq.toml"], files["modes.json"], "--hold-out", "99"]) != 0
    assert "--hold-out: test mode 99 does not exist" in capsys.readouterr().err
    # `update` holds the merged mode out of its fit and says so (with it in, the stepwise went on past the
    # brace to seven more parameters that absorb it)
    assert main(["update", files["sq.toml"], files["modes.json"], "--out", files["u.toml"], "--json", files["u.json"]]) == 0
    out = capsys.readouterr()
    assert "identified far from real" in out.out + out.err
    data = json.loads((tmp_path / "u.json").read_text())
    assert data["far_from_real_test_modes"] == [6] and 6 in data["held_out_test_modes"]
    (pick,) = data["selected"]
    assert pick["name"] == "X11.EA" and abs(pick["value"] + 0.6) <= 3 * pick["std"] + 0.01, pick
