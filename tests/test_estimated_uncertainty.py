"""An uncertainty the file does not state is estimated from the residual of a first fit (issue 29).

The portal frame with a hidden 1 % loss of C1.EI: it moves mode 4 by 0.28 %,
about 4.8 true standard deviations of the simulated noise (uniform, half-width
0.1 % on frequencies, 1 % on shapes; standard deviation 1/sqrt(3) of it), and
the other modes by 0.01-0.26 %. With the defaults assumed (0.5 %, 10 %) the
loss would be 1.7 of the assumed standard deviations: the estimate is what
lets it stand out.
"""

import json

import numpy as np
import pytest

from jaxupdate import MeasuredModes, frame_affine_model, modal_analysis
from jaxupdate.cli._main import main
from jaxupdate.examples.garteur import add_noise
from jaxupdate.io import read_modes, write_model_file, write_modes_json, write_modes_uff
from jaxupdate.base._constants import MAC_THRESHOLD
from jaxupdate.modal._pairing import FREQ_WINDOW
from jaxupdate.model._loaded import LoadedModel
from jaxupdate.updating._estimated import FREQUENCY_PCT_FLOOR, SHAPE_PCT_FLOOR, estimated_uncertainty
from jaxupdate.updating._localization import _context, _stepwise_unit, localize
from jaxupdate.updating._update import update

from _frames import portal

HIDDEN, VALUE = "C1.EI", -0.01
FREQ_PCT, SHAPE_PCT = 0.1, 1.0  # the true noise, half-widths as in the uncertainty block
PARAMS = "EI"  # with rhoA too, C1.rhoA is equally good at this noise on seeds 1 and 2 (named as the alternative)


@pytest.fixture(scope="module")
def spec():
    return portal(4, pinned=True)


@pytest.fixture(scope="module")
def model_path(spec, tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "portal.toml"
    write_model_file(spec, path)
    return path


def simulate(spec, seed: int, stated: bool) -> MeasuredModes:
    truth = frame_affine_model(spec, params=[HIDDEN])
    md = modal_analysis(truth, np.array([VALUE]), count=8)
    sensors = [(n, d) for n, _, _ in spec.nodes[1:-1] for d in ("ux", "uy")]
    rows = [truth.dof_index(f"{n}:{d}") for n, d in sensors]
    f, z = add_noise(md.elastic_frequencies_hz, md.elastic_shapes[rows], 2 * FREQ_PCT, SHAPE_PCT,
                     np.random.default_rng(seed))
    if stated:
        return MeasuredModes(sensors=tuple(sensors), frequencies_hz=f, shapes=z, frequency_pct=FREQ_PCT,
                             shape_pct=SHAPE_PCT)
    return MeasuredModes(sensors=tuple(sensors), frequencies_hz=f, shapes=z, uncertainty_stated=False)


# ---------------------------------------------------------------------------
# The readers and writers say whether the file stated it (fast)
# ---------------------------------------------------------------------------


def _small(stated: bool) -> MeasuredModes:
    kw = {"frequency_pct": 0.2, "shape_pct": 3.0} if stated else {"uncertainty_stated": False}
    return MeasuredModes(sensors=((2, "ux"), (3, "uy")), frequencies_hz=np.array([3.0, 9.0]),
                         shapes=np.array([[1.0, 0.5], [0.2, -1.0]]), **kw)


@pytest.mark.parametrize("suffix", [".json", ".uff"])
@pytest.mark.parametrize("stated", [True, False])
def test_round_trip_keeps_whether_the_uncertainty_was_stated(tmp_path, suffix, stated):
    path = tmp_path / f"m{suffix}"
    (write_modes_json if suffix == ".json" else write_modes_uff)(_small(stated), path)
    back = read_modes(path)
    assert back.uncertainty_stated is stated
    assert (back.frequency_pct, back.shape_pct) == ((0.2, 3.0) if stated else (0.5, 10.0))
    if suffix == ".json":
        assert ("uncertainty" in json.loads(path.read_text())) is stated


def test_a_modes_file_without_the_block_states_none(tmp_path):
    doc = {"format": "jaxupdate.modes/1", "sensors": [[2, "ux"]], "modes": [{"frequency_hz": 3.0, "shape": [1.0]}]}
    path = tmp_path / "m.json"
    path.write_text(json.dumps(doc))
    assert read_modes(path).uncertainty_stated is False
    path.write_text(json.dumps({**doc, "uncertainty": {"frequency_pct": 0.5}}))
    assert read_modes(path).uncertainty_stated is True
    path.write_text(json.dumps({**doc, "uncertainty": {}}))
    assert read_modes(path).uncertainty_stated is False
    assert MeasuredModes(sensors=((2, "ux"),), frequencies_hz=[3.0], shapes=[1.0]).uncertainty_stated is True


def test_estimate_scales_the_half_widths_with_a_floor():
    data = _small(False)
    v = {"eigenvalue": {"factor": 0.04, "dof": 5.0}, "shape": {"factor": 1e-6, "dof": 40.0}}
    used = estimated_uncertainty(data, v, 1, ["C1.EI"])
    assert used["source"] == "estimated"
    assert used["frequency_pct"] == pytest.approx(0.5 * 0.2)
    assert used["shape_pct"] == SHAPE_PCT_FLOOR and used["estimate"]["shape"]["at_floor"]
    v["eigenvalue"]["factor"] = 1e-8
    assert estimated_uncertainty(data, v, 1)["frequency_pct"] == FREQUENCY_PCT_FLOOR


# ---------------------------------------------------------------------------
# End to end on the portal frame
# ---------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_unstated_uncertainty_is_estimated_and_finds_the_hidden_loss(spec, model_path, tmp_path, capsys, seed):
    meas = tmp_path / "test.uff"
    write_modes_uff(simulate(spec, seed, stated=False), meas)
    assert read_modes(meas).uncertainty_stated is False
    js = tmp_path / "u.json"
    assert main(["update", str(model_path), str(meas), "--out", str(tmp_path / "u.toml"), "--json", str(js),
                 "--params", PARAMS]) == 0
    printed = capsys.readouterr().out
    data = json.loads(js.read_text())
    used = data["uncertainty_used"]
    print(f"seed {seed}: estimated {used['frequency_pct']:.4f} % / {used['shape_pct']:.3f} % "
          f"(true {FREQ_PCT} / {SHAPE_PCT}); selected {[r['name'] for r in data['selected']]}; "
          f"passes {[q['selected'] for q in used['estimate']['passes']]}")
    assert used["source"] == "estimated"
    # the first selection, at the assumed defaults, is what `update` gave before: nothing
    assert used["estimate"]["passes"][0]["selected"] == []
    assert FREQ_PCT / 2 <= used["frequency_pct"] <= 2 * FREQ_PCT
    assert SHAPE_PCT / 2 <= used["shape_pct"] <= 2 * SHAPE_PCT
    assert data["localization"]["uncertainty_used"] == used
    assert "no uncertainty stated; estimated" in printed
    assert data["selected"][0]["name"] == HIDDEN
    assert abs(data["selected"][0]["value"] - VALUE) <= 3 * data["selected"][0]["std"]


@pytest.mark.slow
def test_stated_uncertainty_stays_the_users_and_gives_todays_result(spec, model_path, tmp_path, capsys):
    data = simulate(spec, 0, stated=True)
    meas = tmp_path / "test.json"
    write_modes_json(data, meas)
    js = tmp_path / "u.json"
    assert main(["update", str(model_path), str(meas), "--out", str(tmp_path / "u.toml"), "--json", str(js),
                 "--params", PARAMS]) == 0
    out = json.loads(js.read_text())
    assert out["uncertainty_used"] == {"frequency_pct": FREQ_PCT, "shape_pct": SHAPE_PCT, "source": "stated"}
    assert "uncertainty stated: 0.1 % on frequencies, 1 % on shapes" in capsys.readouterr().out
    # the selection is the one localization pass of before (the body `localize` ran until issue 29)
    model = LoadedModel(frame_affine_model(spec, kinds=tuple(PARAMS.split(","))), spec, str(model_path))
    used = data.select([t - 1 for t in out["used_test_modes"]])
    new = localize(model, used)
    old = _stepwise_unit(_context(model, used, "stepwise", None, None, None, True, None, MAC_THRESHOLD,
                                FREQ_WINDOW, 0.0), 5)
    assert new.selected == old.selected == tuple(r["name"] for r in out["selected"])
    np.testing.assert_array_equal(new.values, old.values)
    assert new.uncertainty["source"] == "stated"


@pytest.mark.slow
def test_select_all_and_the_paper_method_estimate_too(spec):
    model = LoadedModel(frame_affine_model(spec, kinds=tuple(PARAMS.split(","))), spec, None)
    data = simulate(spec, 0, stated=False)
    res = update(model, data, select="all", cross_validate=False)
    used = res.uncertainty
    assert used["source"] == "estimated" and "passes" not in used["estimate"]
    assert res.to_json(data.sensors)["uncertainty_used"] == used
    assert FREQ_PCT / 2 <= used["frequency_pct"] <= 2 * FREQ_PCT and SHAPE_PCT / 2 <= used["shape_pct"] <= 2 * SHAPE_PCT
    loc = localize(model, data.select(range(6)), "subspace")
    assert loc.uncertainty["source"] == "estimated" and loc.selected[0] == HIDDEN
    assert "no uncertainty stated; estimated" in loc.format_table()
