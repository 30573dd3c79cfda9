"""Reliability: named bad inputs with the field they must be refused at, degenerate
numerics with a stated outcome (never NaN in the output), unit slips, and no
output left behind by a failed run.

The fuzz tests (`test_fuzz.py`) feed random corruptions; the cases here are the
hand-made ones, each with the file and field the refusal must name. With
`JAXUPDATE_TALLY=FILE` the module appends its counts to FILE (see test_fuzz).
"""

import collections
import json
import math
import os
import warnings

import numpy as np
import pytest
import scipy.io
import scipy.linalg

from jaxupdate.model._affine import make_affine
from jaxupdate.base._checks import looks_like_rad_per_s, rad_per_s_message
from jaxupdate.cli._main import main
from jaxupdate.base._errors import InputError, NumericalError
from jaxupdate.model._frame import FrameSpec, validate
from jaxupdate.modal._analysis import modal_analysis
from jaxupdate.model._frames import frame_affine_model
from jaxupdate.correlation._correlate import correlate
from jaxupdate import MeasuredModes
from jaxupdate.io import (
    load_model,
    read_matrix_model,
    read_modes,
    write_matrix_model,
    write_modes_json,
    write_modes_uff,
)

from _frames import beam
from test_model_file import GOOD, shear_building

TALLY: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)


@pytest.fixture(scope="module", autouse=True)
def _tally():
    yield
    path = os.environ.get("JAXUPDATE_TALLY")
    if path:
        with open(path, "a") as fh:
            fh.write(json.dumps({"module": "test_reliability", "counts": {k: dict(v) for k, v in TALLY.items()}}) + "\n")


def refused_at(fn, path, field, kind):
    """`fn()` raises an `InputError` whose one line names `path` and `field`."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(InputError) as info:
            fn()
    line = str(info.value)
    assert "\n" not in line
    assert str(path) in line, line
    assert field in line, (field, line)
    TALLY[kind]["refused"] += 1
    return line


def cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return code, out, err


def no_nan(text: str):
    return json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in the output"))


# ================================================================ named bad model files

MODEL_CASES = [
    ("E in MPa", "E = 2.1e11", "E = 2.1e5", "materials.steel.E"),
    ("E as text", "E = 2.1e11", 'E = "2.1e11"', "materials.steel.E"),
    ("E huge integer", "E = 2.1e11", "E = 1" + "0" * 400, "materials.steel.E"),
    ("rho negative", "rho = 7850.0", "rho = -7850.0", "materials.steel.rho"),
    ("rho NaN", "rho = 7850.0", "rho = nan", "materials.steel.rho"),
    ("rho missing", "rho = 7850.0", "", "materials.steel"),
    ("material not a table", "[materials.steel]\nE = 2.1e11\nrho = 7850.0", "materials = {steel = 3}", "materials.steel"),
    ("A infinite", "A = 6.0e-3", "A = inf", "sections.column.A"),
    ("A boolean", "A = 6.0e-3", "A = true", "sections.column.A"),
    ("I zero", "I = 7.56e-6", "I = 0.0", "sections.column.I"),
    ("I missing", "I = 7.56e-6", "", "sections.column"),
    ("node id zero", "[1, 0.0, 0.0]", "[0, 0.0, 0.0]", "nodes[0]"),
    ("node id float", "[1, 0.0, 0.0]", "[1.5, 0.0, 0.0]", "nodes[0]"),
    ("node coordinate text", "[3, 2.0, 1.5]", '[3, "2.0", 1.5]', "nodes[2]"),
    ("node row short", "[3, 2.0, 1.5]", "[3, 2.0]", "nodes[2]"),
    ("node row not a list", "[3, 2.0, 1.5]", "{id = 3}", "nodes[2]"),
    ("duplicate node id", "[4, 2.0, 0.0]", "[3, 2.0, 0.0]", "nodes[3]"),
    ("coincident nodes", "[4, 2.0, 0.0]", "[4, 2.0, 1.5]", "nodes[3]"),
    ("nearly coincident nodes", "[4, 2.0, 0.0]", "[4, 2.0, 1.5000000000001]", "elements[2]"),
    ("coordinate huge", "[4, 2.0, 0.0]", "[4, 2.0e12, 0.0]", "nodes[3]"),
    ("nodes not a list", "nodes = [[1, 0.0, 0.0], [2, 0.0, 1.5], [3, 2.0, 1.5], [4, 2.0, 0.0]]", "nodes = 4", "nodes"),
    ("node connected to nothing", "[4, 2.0, 0.0]]", "[4, 2.0, 0.0], [5, 9.0, 9.0]]", "nodes[4]"),
    ("element unknown node", '[3, 3, 4, "steel", "column"]', '[3, 3, 5, "steel", "column"]', "elements[2]"),
    ("element unknown material", '[1, 1, 2, "steel", "column"]', '[1, 1, 2, "stel", "column"]', "elements[0]"),
    ("element unknown section", '[1, 1, 2, "steel", "column"]', '[1, 1, 2, "steel", "beam"]', "elements[0]"),
    ("element material number", '[1, 1, 2, "steel", "column"]', '[1, 1, 2, 7, "column"]', "elements[0]"),
    ("duplicate element id", '[2, 2, 3, "steel", "column"]', '[1, 2, 3, "steel", "column"]', "elements[1]"),
    ("element zero length", '[3, 3, 4, "steel", "column"]', '[3, 3, 3, "steel", "column"]', "elements[2]"),
    ("element row long", '[3, 3, 4, "steel", "column"]', '[3, 3, 4, "steel", "column", 1]', "elements[2]"),
    ("frame falls apart", '[4, 2.0, 0.0]]\nelements = [[1, 1, 2, "steel", "column"],',
     '[4, 2.0, 0.0], [5, 5.0, 5.0], [6, 6.0, 5.0]]\nelements = [[4, 5, 6, "steel", "column"], [1, 1, 2, "steel", "column"],',
     "elements: the frame falls apart"),
    ("support unknown node", '[4, "ux uy"]]', '[9, "ux uy"]]', "supports[1]"),
    ("support unknown DOF", '[4, "ux uy"]]', '[4, "ux uz"]]', "supports[1]"),
    ("support DOFs as list", '[4, "ux uy"]]', '[4, ["ux", "uy"]]]', "supports[1]"),
    ("support no DOF", '[4, "ux uy"]]', '[4, " "]]', "supports[1]"),
    ("every DOF fixed", 'supports = [[1, "ux uy rz"], [4, "ux uy"]]',
     'supports = [[1, "ux uy rz"], [2, "ux uy rz"], [3, "ux uy rz"], [4, "ux uy rz"]]', "supports"),
    ("spring on a fixed DOF", '[4, "rz", 1.0e6]', '[4, "ux", 1.0e6]', "springs[0]"),
    ("spring negative", '[4, "rz", 1.0e6]', '[4, "rz", -1.0e6]', "springs[0]"),
    ("spring unknown DOF", '[4, "rz", 1.0e6]', '[4, "rx", 1.0e6]', "springs[0]"),
    ("point mass negative", "[3, 2.5]", "[3, -2.5]", "point_masses[0]"),
    ("point mass unknown node", "[3, 2.5]", "[8, 2.5]", "point_masses[0]"),
    ("subdomain unknown element", "B1 = [2, 3]", "B1 = [2, 9]", "subdomains.B1"),
    ("subdomain overlap", "B1 = [2, 3]", "B1 = [1, 3]", "subdomains.B1"),
    ("subdomain empty", "B1 = [2, 3]", "B1 = []", "subdomains.B1"),
    ("subdomain not a list", "B1 = [2, 3]", "B1 = 2", "subdomains.B1"),
    ("subdomain name with a dot", "C1 = [1]", '"C.1" = [1]', "subdomains.C.1"),
    ("format wrong", 'format = "jaxupdate.model/1"', 'format = "jaxupdate.model/2"', "format"),
    ("format missing", 'format = "jaxupdate.model/1"', "", "format"),
    ("kind wrong", 'kind = "frame2d"', 'kind = "shell"', "kind"),
    ("mass wrong", 'mass = "consistent"', 'mass = "diagonal"', "mass"),
    ("name not text", 'name = "portal frame"', "name = 3", "name"),
    ("candidate misspelt", 'kind = "frame2d"', 'kind = "frame2d"\ncandidates = ["sprnig.4.rz"]', "candidates[0]"),
    ("candidate unknown node", 'kind = "frame2d"', 'kind = "frame2d"\ncandidates = ["mass.99"]', "candidates[0]"),
    ("candidate unknown DOF", 'kind = "frame2d"', 'kind = "frame2d"\ncandidates = ["spring.4.uz"]', "candidates[0]"),
    ("candidates not a list", 'kind = "frame2d"', 'kind = "frame2d"\ncandidates = "mass.3"', "candidates"),
    ("TOML syntax error", 'kind = "frame2d"', 'kind = "frame2d', "TOML syntax error"),
]


@pytest.mark.parametrize("case, old, new, field", MODEL_CASES, ids=[c[0] for c in MODEL_CASES])
def test_named_bad_model_files_are_refused_at_their_field(tmp_path, case, old, new, field):
    assert old in GOOD, old
    path = tmp_path / "model.toml"
    path.write_text(GOOD.replace(old, new, 1))
    refused_at(lambda: load_model(path), path, field, "model file (named)")


@pytest.mark.parametrize(
    "case, suffix, content, message",
    [
        ("empty TOML", ".toml", b"", "format"),
        ("not UTF-8", ".toml", b"format = \"\xff\xfe\"\n", "cannot read"),
        ("JSON top level a list", ".json", b"[1, 2]", "top level"),
        ("JSON nested too deeply", ".json", b"[" * 100000 + b"]" * 100000, "nested too deeply"),
        ("JSON truncated", ".json", b'{"format": "jaxupdate.model/1", "nodes": [[1, 0', "JSON syntax error"),
        ("unknown extension", ".yaml", b"format: x", "unknown model type"),
        ("JSON key twice", ".json", b'{"format": "jaxupdate.model/1", "nodes": [[1, 0, 0]], "nodes": []}', "nodes: key"),
        ("TOML key twice", ".toml", b"name = 'again'\n" + GOOD.encode(), "TOML syntax error"),
        ("a folder", ".toml", None, "no such file"),
    ],
)
def test_unreadable_model_files_are_refused(tmp_path, case, suffix, content, message):
    path = tmp_path / f"model{suffix}"
    if content is None:
        path.mkdir()
    else:
        path.write_bytes(content)
    refused_at(lambda: load_model(path), path, message, "model file (named)")


# ================================================================ named bad matrix models


def _shear(**changes):
    K0, M0, Kj, names, labels = shear_building()
    data = {"K0": K0, "M0": M0, "Kj": Kj, "param_names": np.array(names), "dof_labels": np.array(labels)}
    for key, value in changes.items():
        if value is None:
            data.pop(key)
        else:
            data[key] = value(data[key]) if callable(value) else value
    return data


MATRIX_CASES = [
    ("K0 asymmetric", dict(K0=lambda a: a + np.triu(np.ones_like(a), 1)), "K0"),
    ("K0 NaN", dict(K0=lambda a: a * np.nan), "K0"),
    ("K0 inf", dict(K0=lambda a: np.where(a != 0, np.inf, 0.0)), "K0"),
    ("K0 complex", dict(K0=lambda a: a + 1e-3j), "K0"),
    ("K0 boolean", dict(K0=lambda a: a != 0), "K0"),
    ("K0 text", dict(K0=lambda a: a.astype(str)), "K0"),
    ("K0 not square", dict(K0=lambda a: a[:3]), "K0"),
    ("K0 a vector", dict(K0=lambda a: a.ravel()), "K0"),
    ("K0 empty", dict(K0=np.zeros((0, 0)), M0=np.zeros((0, 0)), Kj=None, param_names=None,
                      dof_labels=np.array([], dtype=str)), "K0"),
    ("K0 negative definite", dict(K0=lambda a: -a), "K0"),
    ("K0 missing", dict(K0=None), "K0"),
    ("M0 wrong size", dict(M0=lambda a: a[:3, :3]), "M0"),
    ("M0 indefinite", dict(M0=lambda a: a + 3.0 * a.max() * np.eye(4)[::-1]), "M0"),
    ("M0 all zero", dict(M0=lambda a: 0.0 * a), "M0"),
    ("M0 negative diagonal", dict(M0=lambda a: a * np.array([1.0, -1.0, 1.0, 1.0])), "M0"),
    ("M0 missing", dict(M0=None), "M0"),
    ("labels missing", dict(dof_labels=None), "dof_labels"),
    ("labels numbers", dict(dof_labels=np.arange(1, 5)), "dof_labels[0]"),
    ("labels duplicate", dict(dof_labels=np.array(["1:ux", "2:ux", "2:ux", "4:ux"])), "dof_labels"),
    ("label without node", dict(dof_labels=np.array(["1:ux", "ux", "3:ux", "4:ux"])), "dof_labels[1]"),
    ("label node zero", dict(dof_labels=np.array(["1:ux", "0:ux", "3:ux", "4:ux"])), "dof_labels[1]"),
    ("too few labels", dict(dof_labels=lambda a: a[:3]), "dof_labels"),
    ("Kj wrong size", dict(Kj=lambda a: a[:3, :3]), "Kj"),
    ("Kj NaN", dict(Kj=lambda a: a * np.nan), "Kj[0]"),
    ("Kj asymmetric", dict(Kj=lambda a: a + np.triu(np.ones((4, 4)), 1)[:, :, None]), "Kj[0]"),
    ("Kj complex", dict(Kj=lambda a: a + 0j + 1j * (a != 0)), "Kj[0]"),
    ("Kj without names", dict(param_names=None), "Kj"),
    ("names too few", dict(param_names=lambda a: a[:2]), "Kj"),
    ("names duplicate", dict(param_names=np.array(["a", "a", "b", "c"])), "param_names"),
    ("names empty", dict(param_names=np.array(["", "a", "b", "c"])), "param_names"),
    ("Mj too few", dict(Mj=np.zeros((4, 4, 2))), "Mj"),
]


@pytest.mark.parametrize("suffix", [".npz", ".mat"])
@pytest.mark.parametrize("case, changes, field", MATRIX_CASES, ids=[c[0] for c in MATRIX_CASES])
def test_named_bad_matrix_models_are_refused_at_their_field(tmp_path, suffix, case, changes, field):
    data = _shear(**changes)
    path = tmp_path / f"bad{suffix}"
    if suffix == ".npz":
        np.savez(path, **data)
    else:
        if case in ("labels missing", "K0 empty", "label node zero", "K0 text"):
            pytest.skip("the same case as in .npz: .mat stores it differently, not a different refusal")
        mat = {k: (np.array(list(v), dtype=object) if v.dtype.kind == "U" else v) for k, v in data.items()}
        scipy.io.savemat(path, mat)
    refused_at(lambda: load_model(path), path, field, "matrix model (named)")


@pytest.mark.parametrize(
    "case, suffix, content",
    [
        ("empty .npz", ".npz", b""),
        ("empty .mat", ".mat", b""),
        ("random bytes .npz", ".npz", bytes(range(256)) * 8),
        ("random bytes .mat", ".mat", np.random.default_rng(1).bytes(3000)),
        ("a .npy renamed", ".npz", "npy"),
        ("an object array", ".npz", "object"),
        ("truncated .npz", ".npz", "truncate"),
        ("truncated .mat", ".mat", "truncate"),
    ],
)
def test_unreadable_matrix_models_are_refused(tmp_path, case, suffix, content):
    path = tmp_path / f"m{suffix}"
    K0, M0, Kj, names, labels = shear_building()
    if content == "npy":
        with open(path, "wb") as fh:
            np.save(fh, K0)
    elif content == "object":
        np.savez(path, K0=np.array([K0, "x"], dtype=object), M0=M0, dof_labels=np.array(labels))
    elif content == "truncate":
        write_matrix_model(path, K0, M0, Kj, np.zeros_like(Kj), names, labels)
        path.write_bytes(path.read_bytes()[:300])
    else:
        path.write_bytes(content)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an unclosed file (ResourceWarning) is a leak, and an extra stderr line
        refused_at(lambda: read_matrix_model(path), path, "cannot read matrix model", "matrix model (named)")


# ================================================================ named bad measured files


@pytest.fixture(scope="module")
def shear_files(tmp_path_factory):
    """A 4-DOF shear building as a matrix model, and its exact modes as a measurement."""
    d = tmp_path_factory.mktemp("shear")
    K0, M0, Kj, names, labels = shear_building()
    model = d / "sb.npz"
    write_matrix_model(model, K0, M0, Kj, np.zeros_like(Kj), names, labels)
    lam, phi = scipy.linalg.eigh(K0, M0)
    meas = MeasuredModes(sensors=[(j + 1, "ux") for j in range(4)], frequencies_hz=np.sqrt(lam) / (2 * np.pi),
                         shapes=-2.0 * phi)
    good = d / "sb_modes.json"
    write_modes_json(meas, good)
    return model, good, meas


BIG = 10**400

MODES_CASES = [
    ("format missing", lambda d: d.pop("format"), "format"),
    ("format wrong", lambda d: d.__setitem__("format", "jaxupdate.model/1"), "format"),
    ("sensors not a list", lambda d: d.__setitem__("sensors", "1:ux"), "sensors"),
    ("sensors empty", lambda d: d.__setitem__("sensors", []), "sensors"),
    ("sensor a triple", lambda d: d["sensors"].__setitem__(1, [2, "ux", 0]), "sensors[1]"),
    ("sensor node negative", lambda d: d["sensors"].__setitem__(1, [-2, "ux"]), "sensors[1]"),
    ("sensor node boolean", lambda d: d["sensors"].__setitem__(1, [True, "ux"]), "sensors[1]"),
    ("sensor node float", lambda d: d["sensors"].__setitem__(1, [2.0, "ux"]), "sensors[1]"),
    ("sensor DOF a number", lambda d: d["sensors"].__setitem__(1, [2, 1]), "sensors[1]"),
    ("sensor DOF odd text", lambda d: d["sensors"].__setitem__(1, [2, "u x"]), "sensors[1]"),
    ("sensor duplicate", lambda d: d["sensors"].__setitem__(1, [1, "ux"]), "sensors[1]"),
    ("sensor not in the model", lambda d: d["sensors"].__setitem__(1, [9, "ux"]), "sensors[1]"),
    ("sensor DOF not in the model", lambda d: d["sensors"].__setitem__(1, [2, "uy"]), "sensors[1]"),
    ("modes not a list", lambda d: d.__setitem__("modes", {"frequency_hz": 1.0}), "modes"),
    ("modes empty", lambda d: d.__setitem__("modes", []), "modes"),
    ("mode not an object", lambda d: d["modes"].__setitem__(2, [1.0, [1, 2, 3, 4]]), "modes[2]"),
    ("frequency missing", lambda d: d["modes"][2].pop("frequency_hz"), "modes[2].frequency_hz"),
    ("frequency NaN", lambda d: d["modes"][2].__setitem__("frequency_hz", float("nan")), "modes[2].frequency_hz"),
    ("frequency inf", lambda d: d["modes"][2].__setitem__("frequency_hz", float("inf")), "modes[2].frequency_hz"),
    ("frequency negative", lambda d: d["modes"][2].__setitem__("frequency_hz", -1.0), "modes[2].frequency_hz"),
    ("frequency zero", lambda d: d["modes"][2].__setitem__("frequency_hz", 0), "modes[2].frequency_hz"),
    ("frequency text", lambda d: d["modes"][2].__setitem__("frequency_hz", "12.5"), "modes[2].frequency_hz"),
    ("frequency huge integer", lambda d: d["modes"][2].__setitem__("frequency_hz", BIG), "modes[2].frequency_hz"),
    ("frequency boolean", lambda d: d["modes"][2].__setitem__("frequency_hz", True), "modes[2].frequency_hz"),
    ("shape missing", lambda d: d["modes"][0].pop("shape"), "modes[0].shape"),
    ("shape short", lambda d: d["modes"][0]["shape"].pop(), "modes[0].shape"),
    ("shape long", lambda d: d["modes"][0]["shape"].append(1.0), "modes[0].shape"),
    ("shape all zero", lambda d: d["modes"][0].__setitem__("shape", [0, 0, 0, 0]), "modes[0].shape"),
    ("shape null entry", lambda d: d["modes"][0]["shape"].__setitem__(2, None), "modes[0].shape"),
    ("shape NaN entry", lambda d: d["modes"][0]["shape"].__setitem__(2, float("nan")), "modes[0].shape"),
    ("shape huge integer", lambda d: d["modes"][0]["shape"].__setitem__(2, BIG), "modes[0].shape"),
    ("shape nested", lambda d: d["modes"][0]["shape"].__setitem__(2, [1.0]), "modes[0].shape"),
    ("shape an object", lambda d: d["modes"][0].__setitem__("shape", {"1": 1.0}), "modes[0].shape"),
    ("uncertainty negative", lambda d: d.__setitem__("uncertainty", {"frequency_pct": -1.0}),
     "uncertainty.frequency_pct"),
    ("uncertainty huge integer", lambda d: d.__setitem__("uncertainty", {"shape_pct": BIG}), "uncertainty.shape_pct"),
    ("uncertainty text", lambda d: d.__setitem__("uncertainty", {"shape_pct": "10 %"}), "uncertainty.shape_pct"),
    ("uncertainty not an object", lambda d: d.__setitem__("uncertainty", [1.0, 10.0]), "uncertainty"),
]


@pytest.mark.parametrize("case, corrupt, field", MODES_CASES, ids=[c[0] for c in MODES_CASES])
def test_named_bad_modes_files_are_refused_at_their_field(tmp_path, shear_files, case, corrupt, field):
    model_path, good, _ = shear_files
    doc = json.loads(good.read_text())
    corrupt(doc)
    path = tmp_path / "modes.json"
    path.write_text(json.dumps(doc))
    model = load_model(model_path)
    refused_at(lambda: correlate(model, read_modes(path)), path, field, "modes JSON (named)")


@pytest.mark.parametrize(
    "case, content, message",
    [
        ("top level a list", b"[1, 2]", "top level"),
        ("truncated", b'{"format": "jaxupdate.modes/1", "sensors": [[1, "ux"]', "JSON syntax error"),
        ("nested too deeply", b'{"sensors": ' + b"[" * 100000 + b"]" * 100000 + b"}", "nested too deeply"),
        ("not UTF-8", b'{"format": "\xff"}', "UTF-8"),
        ("empty", b"", "JSON syntax error"),
        ("key twice", b'{"format": "jaxupdate.modes/1", "modes": [], "modes": [{"frequency_hz": 1}]}', "modes: key"),
    ],
)
def test_unreadable_modes_files_are_refused(tmp_path, case, content, message):
    path = tmp_path / "modes.json"
    path.write_bytes(content)
    refused_at(lambda: read_modes(path), path, message, "modes JSON (named)")


@pytest.fixture(scope="module")
def good_uff(tmp_path_factory, shear_files):
    path = tmp_path_factory.mktemp("uff") / "good.uff"
    write_modes_uff(shear_files[2], path)
    return path.read_bytes()


UFF_CASES = [
    ("truncated in the middle", lambda b: b[: len(b) // 2 + 100], "truncated"),
    ("truncated in the last dataset", lambda b: b[:-40], "truncated"),
    ("closing -1 lost", lambda b: b[: b.rindex(b"    -1")], "truncated"),
    ("junk after the last dataset", lambda b: b + b"trailing junk\n", "outside any dataset"),
    ("junk between datasets", lambda b: b.replace(b"    -1\n    -1\n", b"    -1\nstray\n    -1\n", 1), "outside any dataset"),
    ("frequency NaN", lambda b: b.replace(b"mode 1 frequency", b"mode 1 frequency", 1), None),
    ("shape value NaN", lambda b: _replace_value(b, b"NaN"), "NaN"),
    ("header text", lambda b: b.replace(b"         1         2         2         8", b"         1         X         2         8", 1), "Universal File"),
    ("binary", lambda b: bytes(range(256)) * 4, "not a Universal File"),
    ("empty", lambda b: b"", "not a Universal File"),
    ("other dataset only", lambda b: b"    -1\n    15\n         1         0         0         1  0.0  0.0  0.0\n    -1\n", "no dataset 55"),
]


def _replace_value(b: bytes, new: bytes) -> bytes:
    """The first shape value of the file replaced by `new` (same width)."""
    lines = b.split(b"\n")
    for k, line in enumerate(lines):
        if k > 8 and len(line) == 10 and line.strip().isdigit():  # a node number; its values follow
            lines[k + 1] = new.rjust(13) + lines[k + 1][13:]
            return b"\n".join(lines)
    raise AssertionError("no value line")


@pytest.mark.parametrize("case, damage, message", UFF_CASES, ids=[c[0] for c in UFF_CASES])
def test_named_bad_universal_files_are_refused(tmp_path, good_uff, case, damage, message):
    if message is None:
        # the frequency sits in record 8; write it as NaN there
        lines = good_uff.split(b"\n")
        rec8 = next(k for k, l in enumerate(lines) if l.startswith(b"  ") and b"e+" in l)
        lines[rec8] = b"          NaN" + lines[rec8][13:]
        content, message = b"\n".join(lines), "freq"
    else:
        content = damage(good_uff)
    path = tmp_path / "bad.uff"
    path.write_bytes(content)
    refused_at(lambda: read_modes(path), path, message, "UFF 55 (named)")


# ================================================================ the CLI: refusals leave nothing behind


def test_failed_runs_leave_no_output(tmp_path, shear_files, capsys):
    model, good, _ = shear_files
    out = tmp_path / "out.json"
    bad = tmp_path / "bad.json"
    bad.write_text(good.read_text().replace('"frequency_hz": ', '"frequency_hz": -', 1))
    # exit 2: bad measured file
    code, _, err = cli(capsys, "correlate", model, bad, "--json", out)
    assert code == 2 and err.count("\n") == 1 and str(bad) in err and "modes[0].frequency_hz" in err
    # exit 3: a mechanism (massless DOF without stiffness)
    K0, M0, Kj, names, labels = shear_building()
    K = np.zeros((5, 5)); K[:4, :4] = K0
    M = np.zeros((5, 5)); M[:4, :4] = M0
    mech = tmp_path / "mech.npz"
    write_matrix_model(mech, K, M, np.zeros((5, 5, 0)), np.zeros((5, 5, 0)), [], [*labels, "9:ux"])
    code, _, err = cli(capsys, "modes", mech, "--json", out)
    assert code == 3 and err.count("\n") == 1 and "massless" in err
    # exit 2: output over an input, and into a missing folder
    code, _, err = cli(capsys, "correlate", model, good, "--json", good)
    assert code == 2 and "overwrite" in err
    code, _, err = cli(capsys, "correlate", model, good, "--json", tmp_path / "nowhere" / "out.json")
    assert code == 2 and err.count("\n") == 1
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["bad.json", "mech.npz"]
    TALLY["CLI in-process (named)"]["refused"] += 4


# ================================================================ numerics with a stated outcome


def plus_frame(e_factor=1.0, n_arm=2) -> FrameSpec:
    """A cross of four equal arms clamped at their ends: 90-degree symmetry, so repeated eigenvalues."""
    nodes, elements, supports = [(1, 0.0, 0.0)], [], []
    nid, eid = 1, 0
    for a, (dx, dy) in enumerate([(1, 0), (0, 1), (-1, 0), (0, -1)]):
        prev = 1
        for k in range(1, n_arm + 1):
            nid += 1
            nodes.append((nid, dx * k / n_arm, dy * k / n_arm))
            eid += 1
            elements.append((eid, prev, nid, "soft" if (a == 0 and e_factor != 1.0) else "steel", "bar"))
            prev = nid
        supports.append((nid, ("ux", "uy", "rz")))
    return validate(FrameSpec(
        name="cross", mass="consistent",
        materials={"steel": {"E": 2.1e11, "rho": 7850.0}, "soft": {"E": 2.1e11 * e_factor, "rho": 7850.0}},
        sections={"bar": {"A": 1e-3, "I": 2e-7}},
        nodes=tuple(nodes), elements=tuple(elements), supports=tuple(supports),
    ))


def _measure(model, modes, sensors, shapes=None):
    rows = [model.affine.dof_labels.index(f"{n}:{d}") for n, d in sensors]
    phi = modes.elastic_shapes if shapes is None else shapes
    return MeasuredModes(sensors=tuple(sensors), frequencies_hz=modes.elastic_frequencies_hz[: phi.shape[1]],
                         shapes=phi[rows])


def test_repeated_eigenvalues_of_a_symmetric_frame_are_paired(tmp_path, capsys):
    """Outcome: each test mode of a degenerate pair finds a partner of equal frequency, MAC >= 0.5, no NaN."""
    from jaxupdate.io import write_model_file

    spec = plus_frame()
    path = tmp_path / "cross.toml"
    write_model_file(spec, path)
    model = load_model(path, params=[])
    modes = modal_analysis(model.affine, count=6)
    f = modes.elastic_frequencies_hz
    gaps = np.diff(f) / f[1:]
    k = int(np.argmin(gaps))
    assert gaps[k] < 1e-8, f  # a repeated eigenvalue
    # the test sees the pair in another basis of its eigenspace (rotated by 30 degrees)
    phi = np.array(modes.elastic_shapes)
    c, s = math.cos(math.pi / 6), math.sin(math.pi / 6)
    a, b = phi[:, k].copy(), phi[:, k + 1].copy()
    phi[:, k], phi[:, k + 1] = c * a + s * b, -s * a + c * b
    sensors = [(n, d) for n, x, y in spec.nodes for d in ("ux", "uy") if f"{n}:{d}" in model.affine.dof_labels]
    meas_path = tmp_path / "cross_modes.json"
    write_modes_json(_measure(model, modes, sensors, phi), meas_path)
    out = tmp_path / "corr.json"
    code, stdout, _ = cli(capsys, "correlate", path, meas_path, "--json", out)
    assert code == 0
    data = no_nan(out.read_text())
    assert data["unpaired_test"] == [] and len(data["pairs"]) == 6
    assert sorted(p["model"] for p in data["pairs"]) == [1, 2, 3, 4, 5, 6]
    for p in data["pairs"]:
        assert abs(p["frequency_error_pct"]) < 1e-6 and p["mac"] >= 0.5


def test_close_eigenvalues_are_paired_in_order():
    """Outcome: a slightly broken symmetry splits the pair; the modes pair one to one with MAC ~ 1."""
    spec = plus_frame(e_factor=1.001)
    from jaxupdate import LoadedModel

    model = LoadedModel(frame_affine_model(spec, params=[]), spec, None)
    modes = modal_analysis(model.affine, count=6)
    f = modes.elastic_frequencies_hz
    assert np.min(np.diff(f) / f[1:]) < 1e-3  # close, not repeated
    sensors = [(n, d) for n, _, _ in spec.nodes for d in ("ux", "uy", "rz") if f"{n}:{d}" in model.affine.dof_labels]
    corr = correlate(model, _measure(model, modes, sensors))
    assert [(p["test"], p["model"]) for p in corr.pairs] == [(k, k) for k in range(1, 7)]
    assert all(p["mac"] > 0.999999 for p in corr.pairs)


def test_rigid_body_modes_are_counted_and_left_out(tmp_path, capsys):
    """Outcome: a free-free frame reports 3 rigid-body modes; elastic ones are listed and correlated."""
    from jaxupdate.io import write_model_file

    spec = beam(4)  # no support
    path = tmp_path / "free.json"
    write_model_file(spec, path)
    out = tmp_path / "modes.json"
    code, stdout, _ = cli(capsys, "modes", path, "--count", "4", "--json", out)
    assert code == 0 and "3 rigid-body mode" in stdout
    data = no_nan(out.read_text())
    assert data["rigid_body_modes"] == 3 and len(data["modes"]) == 4
    f = [m["frequency_hz"] for m in data["modes"]]
    assert all(x > 1.0 for x in f)
    # the closed form of a free-free beam: (beta L)^2 = 22.373
    L, E, I, rho, A = 1.0, 2.1e11, 7.56e-6, 7850.0, 6.0e-3
    assert f[0] == pytest.approx(22.373 / (2 * math.pi * L**2) * math.sqrt(E * I / (rho * A)), rel=3e-3)  # 4 elements
    # a free-free matrix model: a chain of 3 masses without ground (one rigid mode)
    K = 1e4 * np.array([[1.0, -1, 0], [-1, 2, -1], [0, -1, 1]])
    mm = tmp_path / "chain.npz"
    write_matrix_model(mm, K, np.eye(3), np.zeros((3, 3, 0)), np.zeros((3, 3, 0)), [], ["1:ux", "2:ux", "3:ux"])
    modes = modal_analysis(read_matrix_model(mm))
    assert modes.n_rigid == 1
    np.testing.assert_allclose(modes.elastic_eigenvalues, [1e4, 3e4], rtol=1e-10)


def test_massless_dofs_are_condensed(tmp_path):
    """Outcome: a massless DOF with stiffness is condensed exactly; the model has n minus massless modes.

    (Lumped-mass frames, whose rotations are massless, are checked against scipy
    in `test_fuzz.py::test_random_valid_frames_build_and_solve`.)
    """
    k = 1e6
    # masses at 1 and 3, a massless node 2 between two springs, node 1 grounded
    K = k * np.array([[2.0, -1, 0], [-1, 2, -1], [0, -1, 1]])
    M = np.diag([1.0, 0.0, 2.0])
    path = tmp_path / "massless.npz"
    write_matrix_model(path, K, M, np.zeros((3, 3, 0)), np.zeros((3, 3, 0)), [], ["1:ux", "2:ux", "3:ux"])
    model = read_matrix_model(path)
    assert model.massless == (1,)
    modes = modal_analysis(model)
    assert modes.eigenvalues.size == 2 and modes.n_rigid == 0
    Kc = K[np.ix_([0, 2], [0, 2])] - np.outer(K[[0, 2], 1], K[1, [0, 2]]) / K[1, 1]
    np.testing.assert_allclose(modes.eigenvalues, scipy.linalg.eigh(Kc, np.diag([1.0, 2.0]), eigvals_only=True),
                               rtol=1e-12)
    assert np.all(np.isfinite(modes.shapes))
    # the massless DOF follows the static relation phi_2 = (phi_1 + phi_3) / 2
    np.testing.assert_allclose(modes.shapes[1], 0.5 * (modes.shapes[0] + modes.shapes[2]), rtol=1e-12)


def test_no_dof_with_mass_is_a_numerical_error():
    """Outcome: NumericalError (exit 3), not an IndexError, when no free DOF carries mass.

    A lumped-mass frame whose translations are all fixed is such a model: only
    its (massless) rotations are free.
    """
    K = 1e6 * np.array([[2.0, -1.0], [-1.0, 2.0]])
    model = make_affine(K, np.zeros((2, 2)), [], [], ("1:rz", "2:rz"), expected_rigid=0)
    with pytest.raises(NumericalError, match="no free DOF carries mass"):
        modal_analysis(model)


def test_negative_stiffness_is_a_numerical_error_not_a_rigid_mode(tmp_path):
    """Outcome: parameters that make K indefinite are diagnosed, not reported as a zero frequency."""
    K0, M0, Kj, names, labels = shear_building()
    path = tmp_path / "sb.npz"
    write_matrix_model(path, K0, M0, Kj, np.zeros_like(Kj), names, labels)
    model = read_matrix_model(path)
    assert modal_analysis(model, np.array([0.0, -0.5, 0.0, 0.0])).n_rigid == 0
    with pytest.raises(NumericalError, match="not positive semidefinite"):
        modal_analysis(model, np.array([0.0, -3.0, 0.0, 0.0]))


def test_penalty_spring_mechanism_message_names_the_scaling():
    """Outcome: a penalty-sized stiffness makes elastic modes look rigid; the diagnosis says so."""
    K = 1e6 * np.array([[2.0, -1, 0], [-1, 2, -1], [0, -1, 1]])
    K[0, 0] += 1e30
    model = make_affine(K, np.eye(3), [], [], ("1:ux", "2:ux", "3:ux"), expected_rigid=0)
    with pytest.raises(NumericalError, match="badly scaled"):
        modal_analysis(model)


def test_badly_scaled_matrices_solve_and_correlate(tmp_path, capsys):
    """Outcome: K ~ 1e12, M ~ 1e-3 solves as accurately as the unit-scaled model; correlation is exact."""
    K0, M0, Kj, names, labels = shear_building()
    K, M = K0 * (1e12 / np.abs(K0).max()), M0 * (1e-3 / np.abs(M0).max())
    path = tmp_path / "scaled.npz"
    write_matrix_model(path, K, M, Kj * (1e12 / np.abs(K0).max()), np.zeros_like(Kj), names, labels)
    modes = modal_analysis(read_matrix_model(path))
    ref = scipy.linalg.eigh(K, M, eigvals_only=True)
    assert modes.n_rigid == 0
    np.testing.assert_allclose(modes.eigenvalues, ref, rtol=1e-10)
    phi = modes.shapes
    np.testing.assert_allclose(phi.T @ M @ phi, np.eye(4), atol=1e-9)
    meas = MeasuredModes(sensors=[(j + 1, "ux") for j in range(4)], frequencies_hz=modes.frequencies_hz,
                         shapes=phi * 1e-6)
    mpath = tmp_path / "scaled_modes.json"
    write_modes_json(meas, mpath)
    out = tmp_path / "c.json"
    code, _, _ = cli(capsys, "correlate", path, mpath, "--json", out)
    assert code == 0
    pairs = no_nan(out.read_text())["pairs"]
    assert [p["model"] for p in pairs] == [1, 2, 3, 4]
    np.testing.assert_allclose([p["mac"] for p in pairs], 1.0, atol=1e-10)
    np.testing.assert_allclose([p["frequency_error_pct"] for p in pairs], 0.0, atol=1e-8)


def test_more_test_modes_than_the_model_has(tmp_path, capsys):
    """Outcome: a 3-DOF model against 5 measured modes: 3 pairs, test modes 4 and 5 reported unpaired."""
    K = 1e6 * np.array([[2.0, -1, 0], [-1, 2, -1], [0, -1, 1]])
    M = np.diag([1.0, 1.5, 2.0])
    path = tmp_path / "three.npz"
    write_matrix_model(path, K, M, np.zeros((3, 3, 0)), np.zeros((3, 3, 0)), [], ["1:ux", "2:ux", "3:ux"])
    lam, phi = scipy.linalg.eigh(K, M)
    f = np.sqrt(lam) / (2 * np.pi)
    extra = np.array([[1.0, -1.0], [0.3, 1.0], [-0.8, 0.2]])
    meas = MeasuredModes(sensors=[(1, "ux"), (2, "ux"), (3, "ux")], frequencies_hz=np.r_[f, 2 * f[-1], 3 * f[-1]],
                         shapes=np.c_[phi, extra])
    mpath = tmp_path / "five.json"
    write_modes_json(meas, mpath)
    out = tmp_path / "c.json"
    code, stdout, _ = cli(capsys, "correlate", path, mpath, "--json", out)
    assert code == 0
    data = no_nan(out.read_text())
    assert [(p["test"], p["model"]) for p in data["pairs"]] == [(1, 1), (2, 2), (3, 3)]
    assert data["unpaired_test"] == [4, 5]
    assert "test mode 4" in stdout and "test mode 5" in stdout and "3 of 5 test modes paired" in stdout


def test_a_test_mode_without_partner_is_reported(tmp_path, capsys, shear_files):
    """Outcome: a measured shape unlike every model mode (MAC below the threshold) is unpaired; no NaN."""
    model_path, _, meas = shear_files
    odd = meas.shapes[:, 1] + meas.shapes[:, 2] * (np.abs(meas.shapes[:, 1]).max() / np.abs(meas.shapes[:, 2]).max())
    data = MeasuredModes(sensors=meas.sensors, frequencies_hz=np.r_[meas.frequencies_hz[:1], 1.3 * meas.frequencies_hz[1]],
                         shapes=np.c_[meas.shapes[:, 0], odd])
    path = tmp_path / "odd.json"
    write_modes_json(data, path)
    out = tmp_path / "c.json"
    code, stdout, _ = cli(capsys, "correlate", model_path, path, "--json", out, "--mac-threshold", "0.9")
    assert code == 0
    result = no_nan(out.read_text())
    assert [(p["test"], p["model"]) for p in result["pairs"]] == [(1, 1)] and result["unpaired_test"] == [2]
    assert "test mode 2" in stdout
    # no pair at all: a JSON still without NaN (COMAC zero, empty pairs)
    none = MeasuredModes(sensors=meas.sensors, frequencies_hz=[1.0], shapes=odd[:, None])
    path2 = tmp_path / "none.json"
    write_modes_json(none, path2)
    code, _, _ = cli(capsys, "correlate", model_path, path2, "--json", out, "--mac-threshold", "0.99")
    assert code == 0
    result = no_nan(out.read_text())
    assert result["pairs"] == [] and result["unpaired_test"] == [1]


# ================================================================ unit slips


def test_E_in_MPa_is_refused(tmp_path):
    path = tmp_path / "mpa.toml"
    path.write_text(GOOD.replace("E = 2.1e11", "E = 210000.0"))
    line = refused_at(lambda: load_model(path), path, "materials.steel.E", "model file (named)")
    assert "MPa" in line


def test_looks_like_rad_per_s():
    spec = plus_frame()
    f_model = modal_analysis(frame_affine_model(spec, params=[]), count=10).elastic_frequencies_hz
    # a test of a frame that differs from the model by up to 15 %, with a repeated pair split
    f_test = f_model[:8] * np.random.default_rng(0).uniform(0.85, 1.15, size=8)
    assert not looks_like_rad_per_s(f_test, f_model)
    assert looks_like_rad_per_s(2 * np.pi * f_test, f_model)
    assert looks_like_rad_per_s(2 * np.pi * f_test[2:], f_model)  # the lowest modes missed
    assert looks_like_rad_per_s(2 * np.pi * f_test[[0, 1, 3, 5]], f_model)  # some modes missed
    # a cantilever's second frequency is 6.27 times its first: in Hz it must not look like rad/s
    beta = np.array([1.8751, 4.6941, 7.8548, 10.9955, 14.1372]) ** 2
    f_cant = 3.0 * beta / beta[0]
    assert not looks_like_rad_per_s(f_cant, f_cant)
    assert not looks_like_rad_per_s(f_cant[1:], f_cant)
    assert looks_like_rad_per_s(2 * np.pi * f_cant, f_cant)
    assert not looks_like_rad_per_s(1.15 * f_cant, f_cant)  # a model 15 % off is not a unit slip
    assert not looks_like_rad_per_s([], f_cant) and not looks_like_rad_per_s(f_cant, [np.nan])
    assert "rad/s" in rad_per_s_message("m.json") and rad_per_s_message("m.json").startswith("m.json: ")


def test_output_that_is_a_folder_is_refused_before_any_work(tmp_path, shear_files, capsys):
    model, good, _ = shear_files
    folder = tmp_path / "out"
    folder.mkdir()
    code, _, err = cli(capsys, "correlate", model, good, "--json", folder)
    assert code == 2 and err.count("\n") == 1 and "is a folder" in err and str(folder) in err
    assert list(folder.iterdir()) == [] and sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    TALLY["CLI in-process (named)"]["refused"] += 1


def test_unknown_matrix_model_keys_are_warned_about(tmp_path):
    data = _shear()
    data["k0"] = data["K0"]  # a typo beside the real key
    path = tmp_path / "extra.npz"
    np.savez(path, **data)
    with pytest.warns(UserWarning, match=r"extra.npz: unknown keys ignored: k0"):
        read_matrix_model(path)
