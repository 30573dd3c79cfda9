"""A channel the test got wrong is named and held out before the structure is blamed (issue 29).

The pinned portal frame measured at its 22 free translational DOFs, with a
hidden bending-stiffness loss of 20-40 % in one member (the seed draws which,
and how much) and noise of 0.1 % on frequencies, 1 % on shapes (half-widths):
one channel reversed, one with twice its sensitivity, or two channels swapped
(drawn among the channels that move, and for a swap, two whose data differ:
the beam's axial DOFs all read the same, so exchanging two of them changes
nothing). The check must name the channel by node and direction and say what
is wrong with it; `update` must hold it out and still name the hidden member
first. On clean data, with the same hidden losses and with model-form errors
the candidates do not contain (an unmodelled point mass and one element
30-70 % softer), it must name no channel: the false-alarm rate is measured
over 20 seeds each.
"""

import dataclasses
import json
import warnings

import numpy as np
import pytest

from jaxupdate import MeasuredModes, frame_affine_model, modal_analysis
from jaxupdate.cli._main import main
from jaxupdate.correlation._channels import check_channels
from jaxupdate.correlation._correlate import correlate
from jaxupdate.examples.garteur import add_noise
from jaxupdate.io import write_model_file, write_modes_json
from jaxupdate.model._frame import validate
from jaxupdate.model._loaded import LoadedModel
from jaxupdate.updating._update import update

from _frames import portal

MEMBERS = ("C1.EI", "C2.EI", "B1.EI")
FREQ_PCT, SHAPE_PCT = 0.1, 1.0
FAULTS = ("reversed", "scaled", "swapped")


@pytest.fixture(scope="module")
def frame():
    spec = portal(4, pinned=True)
    truth = frame_affine_model(spec, params=list(MEMBERS))
    sensors = tuple((n, d) for n, _, _ in spec.nodes[1:-1] for d in ("ux", "uy"))
    rows = [truth.dof_index(f"{n}:{d}") for n, d in sensors]
    nominal = LoadedModel(frame_affine_model(spec, kinds=("EI",)), spec, None)
    shapes = modal_analysis(truth, np.zeros(3), count=8).elastic_shapes[rows]
    rms = np.sqrt(np.mean(shapes**2, axis=1))
    moving = np.flatnonzero(rms > 0.5 * np.sqrt(np.mean(rms**2)))
    return spec, truth, sensors, rows, nominal, shapes, moving


def _measured(frame, seed: int, fault: str | None):
    """Test data with one member's EI lowered (drawn by the seed) and `fault` in the wiring; the hidden
    member, its value and the faulty sensors."""
    spec, truth, sensors, rows, _, shapes0, moving = frame
    rng = np.random.default_rng(100 + seed)
    p = np.zeros(3)
    k = int(rng.integers(3))
    p[k] = rng.uniform(-0.4, -0.2)
    md = modal_analysis(truth, p, count=8)
    f, z = add_noise(md.elastic_frequencies_hz, md.elastic_shapes[rows], 2 * FREQ_PCT, SHAPE_PCT, rng)
    z = np.array(z)
    i = int(rng.choice(moving))
    bad = [sensors[i]]
    if fault == "reversed":
        z[i] *= -1.0
    elif fault == "scaled":
        z[i] *= 2.0
    elif fault == "swapped":
        # a partner whose data differ from channel i's (by at least half their size, in the nominal shapes)
        far = [j for j in moving if j != i
               and np.linalg.norm(shapes0[j] - shapes0[i]) > 0.5 * np.linalg.norm(shapes0[i])]
        j = int(rng.choice(far))
        z[[i, j]] = z[[j, i]]
        bad.append(sensors[j])
    meas = MeasuredModes(sensors=sensors, frequencies_hz=f, shapes=z, frequency_pct=FREQ_PCT, shape_pct=SHAPE_PCT)
    return meas, MEMBERS[k], p[k], bad


def _check(frame, meas):
    corr = correlate(frame[4], meas)
    return check_channels(meas, corr.pairs, corr.model_shapes)


@pytest.mark.parametrize("fault", FAULTS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_faulty_channel_is_named_with_what_is_wrong(frame, fault, seed):
    meas, _, _, bad = _measured(frame, seed, fault)
    check = _check(frame, meas)
    assert sorted(check.sensors()) == sorted(bad)
    for f in check.faults:
        assert f.fault == fault
        assert f"sensor {f.sensor[0]}:{f.sensor[1]} looks {fault}" in f.reason()
        assert f.misfit_fixed < f.misfit
    if fault == "scaled":
        assert check.faults[0].gain == pytest.approx(2.0, rel=0.15)
    if fault == "swapped":
        assert {check.faults[0].partner, check.faults[1].partner} == set(bad)


def test_no_channel_is_named_on_clean_data(frame):
    """The false-alarm rate over 20 seeds with the hidden member losses, and over 20 with model-form
    errors outside the candidates: 0 of 40 (with `ALPHA` = 1e-3, about 1e-3 per run on noise alone)."""
    spec, _, sensors, _, _, _, _ = frame
    named = []
    for seed in range(20):
        meas, _, _, _ = _measured(frame, seed, None)
        named += _check(frame, meas).sensors()
    for seed in range(20):
        rng = np.random.default_rng(seed)
        node, el = int(rng.integers(2, 12)), int(rng.integers(1, 13))
        sec = "beam" if 5 <= el <= 8 else "col"
        sections = {**spec.sections, "soft": {**spec.sections[sec], "I": spec.sections[sec]["I"] * rng.uniform(0.3, 0.7)}}
        elements = tuple((e, a, b, m, "soft" if e == el else s) for e, a, b, m, s in spec.elements)
        masses = spec.point_masses + ((node, float(rng.uniform(10.0, 40.0))),)
        truth = frame_affine_model(validate(dataclasses.replace(spec, sections=sections, elements=elements,
                                                                point_masses=masses)), params=[])
        md = modal_analysis(truth, np.zeros(0), count=8)
        rows = [truth.dof_index(f"{n}:{d}") for n, d in sensors]
        f, z = add_noise(md.elastic_frequencies_hz, md.elastic_shapes[rows], 2 * FREQ_PCT, SHAPE_PCT, rng)
        meas = MeasuredModes(sensors=sensors, frequencies_hz=f, shapes=z, frequency_pct=FREQ_PCT, shape_pct=SHAPE_PCT)
        named += _check(frame, meas).sensors()
    print(f"false alarms: {len(named)} channels named in 40 clean runs")
    assert named == []


def test_too_few_modes_to_judge_says_so(frame):
    meas, _, _, _ = _measured(frame, 0, "reversed")
    corr = correlate(frame[4], meas.select([0, 1]))
    check = check_channels(meas.select([0, 1]), corr.pairs, corr.model_shapes)
    assert check.faults == () and "at least 3 needed" in check.skipped


@pytest.mark.slow
@pytest.mark.parametrize("fault", FAULTS)
def test_update_holds_the_channel_out_and_names_the_member_first(frame, fault):
    for seed in range(3):
        meas, member, value, bad = _measured(frame, seed, fault)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            res = update(frame[4], meas, cross_validate=False)
        doc = json.loads(json.dumps(res.to_json()))
        assert sorted(tuple(h["sensor"]) for h in doc["held_out_sensors"]) == sorted(bad)
        assert all(h["fault"] == fault and "looks" in h["reason"] for h in doc["held_out_sensors"])
        assert sum("held out of the fit" in str(w.message) for w in caught) == len(bad)
        assert set(res.measured.sensors) == set(meas.sensors) - set(bad)
        first = doc["selected"][0]
        assert first["name"] == member
        assert abs(first["value"] - value) <= 3 * first["std"] + 0.01 * abs(value)


def _files(frame, meas, tmp_path) -> tuple[str, str]:
    """The portal's model file and `meas` as a modes file, for the command line."""
    write_model_file(frame[0], tmp_path / "portal.toml")
    write_modes_json(meas, tmp_path / "test.json")
    return str(tmp_path / "portal.toml"), str(tmp_path / "test.json")


@pytest.mark.slow
def test_keep_sensors_keeps_the_channel_named(frame, tmp_path, capsys):
    meas, _, _, bad = _measured(frame, 1, "reversed")
    model, test = _files(frame, meas, tmp_path)
    js = tmp_path / "u.json"
    # every candidate corrected at once: the check runs before any selection, and a stepwise search through the
    # fits a reversed channel distorts is what costs (88 s against a few)
    argv = ["update", model, test, "--out", str(tmp_path / "u.toml"), "--json", str(js), "--params", "EI",
            "--keep-sensors", "--select", "all"]
    assert main(argv) == 0
    doc = json.loads(js.read_text())
    assert doc["held_out_sensors"] == [] and doc["channel_check"]["held_out"] is False
    assert [tuple(f["sensor"]) for f in doc["channel_check"]["faults"]] == bad
    assert f"channel check: sensor {bad[0][0]}:{bad[0][1]} looks reversed" in capsys.readouterr().out
    assert len(doc["after"]["comac"]) == len(meas.sensors)


@pytest.mark.slow
def test_localize_ranks_without_the_channel(frame, tmp_path, capsys):
    meas, member, _, bad = _measured(frame, 2, "scaled")
    model, test = _files(frame, meas, tmp_path)
    js = tmp_path / "l.json"
    assert main(["localize", model, test, "--json", str(js), "--params", "EI"]) == 0
    doc = json.loads(js.read_text())
    assert [tuple(h["sensor"]) for h in doc["held_out_sensors"]] == bad and doc["channel_check"]["held_out"]
    assert doc["selected"][0]["name"] == member
    assert f"channel check: sensor {bad[0][0]}:{bad[0][1]} looks scaled by " in capsys.readouterr().out
