"""The main job on the sparse path (above `SPARSE_THRESHOLD` free DOFs): every method and `--select all`.

The sparse path was once built for `S` only, and `localize`/`update` crashed
on it; this test keeps the whole chain running there. The structure is a
continuous girder over seven supports (unequal spans), meshed to 2,400 free DOFs, with one
span's bending stiffness 30 % low in the simulated test.
"""

import json

import numpy as np
import pytest

from jaxupdate import MeasuredModes, localize, update
from jaxupdate.cli._main import main
from jaxupdate.model._frame import FrameSpec, validate
from jaxupdate.modal._analysis import modal_analysis
from jaxupdate.model._sparse import SPARSE_THRESHOLD, SparseAffineModel
from jaxupdate.io import load_model, write_model_file, write_modes_json

N_EL = 800  # elements: 801 nodes x 3 DOFs, minus the supports
SPANS = 6
SPAN_ELEMENTS = (90, 160, 110, 185, 100, 155)
HIDDEN = {"S3.EI": -0.3}

pytestmark = pytest.mark.slow


def girder() -> FrameSpec:
    length = 60.0
    nodes = tuple((k + 1, length * k / N_EL, 0.0) for k in range(N_EL + 1))
    elements = tuple((k + 1, k + 1, k + 2, "steel", "box") for k in range(N_EL))
    # unequal spans: equal ones would put six nearly repeated modes in the first band
    ends = np.cumsum([0, *SPAN_ELEMENTS])
    supports = tuple((1 + int(e), ("ux", "uy") if s == 0 else ("uy",)) for s, e in enumerate(ends))
    subdomains = {f"S{s + 1}": tuple(range(int(ends[s]) + 1, int(ends[s + 1]) + 1)) for s in range(SPANS)}
    return validate(FrameSpec(
        name="girder", mass="consistent", materials={"steel": {"E": 2.1e11, "rho": 7850.0}},
        sections={"box": {"A": 0.05, "I": 4.0e-3}}, nodes=nodes, elements=elements, supports=supports,
        subdomains=subdomains,
    ))


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("girder")
    spec = girder()
    write_model_file(spec, folder / "girder.toml")
    truth = load_model(folder / "girder.toml", params=list(HIDDEN))
    modes = modal_analysis(truth.affine, np.array(list(HIDDEN.values())), count=6)
    supported = {1 + int(e) for e in np.cumsum([0, *SPAN_ELEMENTS])}
    sensors = [(n, "uy") for n in range(13, N_EL, N_EL // 24) if n not in supported]
    rows = [truth.affine.dof_index(f"{n}:{d}") for n, d in sensors]
    rng = np.random.default_rng(0)
    f = modes.elastic_frequencies_hz * (1.0 + 0.001 * rng.uniform(-1, 1, 6))
    z = modes.elastic_shapes[rows] * (1.0 + 0.01 * rng.uniform(-1, 1, (len(rows), 6)))
    measured = MeasuredModes(sensors=tuple(sensors), frequencies_hz=f, shapes=z, frequency_pct=0.1, shape_pct=1.0)
    write_modes_json(measured, folder / "measured.json")
    return folder, measured


@pytest.fixture(scope="module")
def model(files):
    folder, _ = files
    loaded = load_model(folder / "girder.toml", kinds=("EI",))
    assert isinstance(loaded.affine, SparseAffineModel)
    assert loaded.affine.n_dof >= SPARSE_THRESHOLD
    return loaded


@pytest.fixture(scope="module")
def updated(model, files):
    """`update` with every test mode in the fit: its localization is `localize(model, measured)` with the
    defaults (stepwise, the same modes, tolerances and pairing window), so the stepwise localization on
    the sparse path runs once for both tests below (a second, identical call took 60-100 s on 2 cores)."""
    _, measured = files
    return update(model, measured, hold_out=[])


@pytest.mark.parametrize("method", ["stepwise", "subspace", "fuzzy"])
def test_localize_runs_on_the_sparse_path(model, files, updated, method):
    _, measured = files
    if method == "stepwise":
        # `update`'s own call of `localize` (the public function, default arguments, all modes used)
        result = updated.localization
        assert result.method == "stepwise" and updated.held_out == [] and updated.used == list(range(1, 7))
        assert result.selected[0] == "S3.EI"
    else:  # the paper's methods, ranked (their own stopping rules may keep none at this low noise)
        result = localize(model, measured, method=method, stop=False, max_params=3)
        assert len(result.selected) == 3, method


def test_update_names_and_corrects_the_span(updated):
    result = updated
    assert result.correction.names[0] == "S3.EI"
    value = dict(zip(result.correction.names, result.correction.values))["S3.EI"]
    assert value == pytest.approx(-0.3, abs=0.02)


def test_update_select_all_from_the_command_line(files, tmp_path):
    folder, _ = files
    out = tmp_path / "updated.toml"
    code = main(["--quiet", "update", str(folder / "girder.toml"), str(folder / "measured.json"), "--params", "EI",
                 "--select", "all", "--hold-out", "none", "--out", str(out), "--json", str(tmp_path / "u.json")])
    assert code == 0
    doc = json.loads((tmp_path / "u.json").read_text())
    values = {s["name"]: s["value"] for s in doc["selected"]}
    assert values["S3.EI"] == pytest.approx(-0.3, abs=0.02)
    assert all(abs(v) < 0.05 for n, v in values.items() if n != "S3.EI")
    assert out.exists()
