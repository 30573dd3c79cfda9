"""Bounds and the physical domain of every fitted parameter (contract v1.2), matrix models included.

A matrix model's parameters were once fitted plain: a footbridge's deck slabs
went to negative stiffness. Now a parameter whose influence matrix is a part
of the nominal one keeps its factor `1 + p` positive, user bounds (a kind, a
name, a pattern; model file, matrix file, command line) hold in every fit, and
an estimate pressed against a bound is reported as such.
"""

import json

import numpy as np
import pytest
import scipy.linalg

from jaxupdate import LoadedModel, MeasuredModes, correct, frame_affine_model
from jaxupdate.cli._main import main
from jaxupdate.io import load_model, read_matrix_model, write_matrix_model, write_model_file, write_modes_json
from jaxupdate.io._matrix_model import matrix_parts
from jaxupdate.modal._analysis import modal_analysis
from jaxupdate.updating._correction import BOTH, FREE, LOWER, UPPER, boxed, du_dtheta, unboxed

from _frames import portal
from test_model_file import shear_building


def test_the_box_inverts_and_its_derivative_is_the_differences():
    mode = np.array([FREE, LOWER, UPPER, BOTH])
    lo, hi = np.array([0.0, -2.0, 0.0, -0.7]), np.array([0.0, 0.0, 3.0, 0.4])
    u = np.array([0.3, -1.5, 2.9, 0.1])
    theta = unboxed(u, mode, lo, hi)
    np.testing.assert_allclose(boxed(theta, mode, lo, hi, np), u, rtol=1e-13)
    # central differences, h = 1e-5: truncation h^2 |u'''| / 6 < 1e-10 for these maps (|u'''| <= 1 per unit width)
    h = 1e-5
    fd = (boxed(theta + h, mode, lo, hi, np) - boxed(theta - h, mode, lo, hi, np)) / (2 * h)
    np.testing.assert_allclose(du_dtheta(theta, mode, lo, hi), fd, rtol=1e-8)
    # far out, every bounded map stays inside its bounds
    for t in (-800.0, 800.0):
        v = boxed(np.full(4, t), mode, lo, hi, np)
        assert v[1] >= lo[1] and v[2] <= hi[2] and lo[3] <= v[3] <= hi[3]


def test_parts_of_the_nominal_matrices_are_found():
    K0, M0, Kj, names, _ = shear_building()
    mats = [Kj[:, :, j] for j in range(4)]
    zero = [np.zeros_like(K0)] * 4
    assert matrix_parts(K0, M0, mats, zero, names) == frozenset(names)  # K0 = sum of the storeys
    # an influence that is not semidefinite (a difference of two storeys) is no part; the others still are
    diff = mats[:3] + [mats[3] - mats[2]]
    assert matrix_parts(K0, M0, diff, zero, names) == frozenset(names[:3])
    # a storey counted twice: the remainder K0 - sum K_j is not semidefinite; alone, each storey is a part of K0
    twice = mats[:3] + [mats[2]]
    assert matrix_parts(K0, M0, twice, zero, names) == frozenset(names)


def test_the_matrix_file_may_say_parts_and_bounds(tmp_path, capsys):
    K0, M0, Kj, names, labels = shear_building()
    path = tmp_path / "sb.npz"
    write_matrix_model(path, K0, M0, Kj, np.zeros_like(Kj), names, labels)
    z = dict(np.load(path))
    z["parts"] = np.array([True, False, True, False])
    z["bounds"] = np.array([[-0.5, 1.0], [np.nan, 0.3], [-0.2, np.inf], [np.nan, np.nan]])
    np.savez(path, **z)
    limits = load_model(path).limits
    assert limits.parts == {"storey1.k", "storey3.k"}
    assert limits.bound_of("storey1.k", "other") == (-0.5, 1.0)
    assert limits.bound_of("storey2.k", "other") == (-np.inf, 0.3)
    # the command line's rules win over the file's, a name over a pattern
    over = load_model(path, bounds=(("storey*", -0.1, 0.1), ("storey2.k", -0.9, 0.9))).limits
    assert over.bound_of("storey2.k", "other") == (-0.9, 0.9)
    assert over.bound_of("storey1.k", "other") == (-0.5, 1.0)  # the file names it: a name wins over a pattern
    assert over.bound_of("storey4.k", "other") == (-0.1, 0.1)
    z["bounds"] = np.array([[0.5, -0.5], [0, 1], [0, 1], [0, 1]])
    np.savez(path, **z)
    assert main(["modes", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"jaxupdate: error: {path}: bounds[0]: bound of 'storey1.k': expected LO < HI, got [0.5, -0.5]"]


@pytest.fixture(scope="module")
def reversed_roof():
    """The shear building (four storeys) with its roof accelerometer mounted the wrong way round:
    no positive storey stiffness reproduces the shapes, a negative one does."""
    K0, M0, Kj, names, labels = shear_building()
    w, v = scipy.linalg.eigh(K0, M0)
    v[3] *= -1.0
    rng = np.random.default_rng(0)
    measured = MeasuredModes(
        sensors=tuple((j + 1, "ux") for j in range(4)),
        frequencies_hz=np.sqrt(w) / (2 * np.pi) * (1.0 + 0.001 * rng.standard_normal(4)),
        shapes=v + 0.01 * np.abs(v).max(axis=0) * rng.standard_normal(v.shape), frequency_pct=0.1, shape_pct=1.0,
    )
    return (K0, M0, Kj, names, labels), measured


def test_the_data_alone_would_drive_a_storey_negative(reversed_roof, tmp_path):
    (K0, M0, Kj, names, labels), measured = reversed_roof
    path = tmp_path / "sb.npz"
    write_matrix_model(path, K0, M0, Kj, np.zeros_like(Kj), names, labels)
    z = dict(np.load(path))
    z["parts"] = np.zeros(4, dtype=bool)  # today's plain fit: no domain
    plain_path = tmp_path / "plain.npz"
    np.savez(plain_path, **z)
    plain = correct(load_model(plain_path), measured, "all")
    assert plain.values.min() < -1.0  # what the data alone want: a negative storey stiffness
    fit = correct(load_model(path), measured, "all")
    assert np.all(fit.values > -1.0)
    worst = int(np.argmin(fit.values))
    assert fit.at_bound[worst] == "lower"
    assert any("cannot explain the data" in w for w in fit.warnings)


def test_the_default_command_stays_physical_and_says_so(reversed_roof, tmp_path):
    (K0, M0, Kj, names, labels), measured = reversed_roof
    path, mpath = tmp_path / "sb.npz", tmp_path / "modes.json"
    write_matrix_model(path, K0, M0, Kj, np.zeros_like(Kj), names, labels)
    write_modes_json(measured, mpath)
    out, js = tmp_path / "updated.npz", tmp_path / "u.json"
    assert main(["--quiet", "update", str(path), str(mpath), "--select", "all", "--hold-out", "none",
                 "--out", str(out), "--json", str(js)]) == 0
    doc = json.loads(js.read_text())
    at = {s["name"]: s["at_bound"] for s in doc["selected"]}
    assert "lower" in at.values() and set(at.values()) <= {None, "lower"}
    assert all(s["value"] > -1.0 for s in doc["selected"])
    # the updated model is a model the reader accepts (a negative storey would be refused as indefinite)
    updated = read_matrix_model(out)
    assert np.linalg.eigvalsh(np.asarray(updated.K0)).min() > -1e-10 * np.abs(K0).max()


@pytest.fixture(scope="module")
def portal_case(tmp_path_factory):
    folder = tmp_path_factory.mktemp("portal")
    spec = portal(4, pinned=True)
    path = folder / "portal.toml"
    write_model_file(spec, path)
    with open(path, "a") as fh:
        fh.write('\n[bounds]\nEI = [-0.5, 1.0]\n"C1.EI" = [-0.2, 0.5]\nmass = [0.0, 40.0]\n')
    truth = frame_affine_model(spec, params=["C1.EI"])
    md = modal_analysis(truth, np.array([-0.3]), count=6)
    sensors = [(n, d) for n, _, _ in spec.nodes[1:-1] for d in ("ux", "uy")]
    rows = [truth.dof_index(f"{n}:{d}") for n, d in sensors]
    measured = MeasuredModes(sensors=tuple(sensors), frequencies_hz=md.elastic_frequencies_hz,
                             shapes=md.elastic_shapes[rows], frequency_pct=0.1, shape_pct=1.0)
    return path, measured


def test_model_file_bounds_hold_in_the_fit(portal_case):
    path, measured = portal_case
    loaded = load_model(path, kinds=("EI", "mass"))
    assert loaded.limits.bound_of("C1.EI", "EI") == (-0.2, 0.5)  # the name wins over its kind
    assert loaded.limits.bound_of("B1.EI", "EI") == (-0.5, 1.0)
    free = correct(LoadedModel(loaded.affine, loaded.spec, loaded.source), measured, ["C1.EI"])
    assert free.values[0] == pytest.approx(-0.3, abs=1e-6) and free.at_bound == (None,)
    held = correct(loaded, measured, ["C1.EI"])
    assert held.values[0] == pytest.approx(-0.2, abs=0.2 * 0.7 * 0.01 + 1e-9) and held.at_bound == ("lower",)
    assert held.chi2 > 10 * max(free.chi2, 1.0)


def test_command_line_bounds_are_checked(portal_case, tmp_path, capsys):
    path, measured = portal_case
    mpath = tmp_path / "m.json"
    write_modes_json(measured, mpath)
    for text, why in (("EI=0.5:-0.5", "bound of 'EI': expected LO < HI"), ("EI=0.5", "expected KEY=LO:HI"),
                      ("EI=a:1", "expected numbers")):
        with pytest.raises(SystemExit) as exc:
            main(["localize", str(path), str(mpath), "--bounds", text])
        assert exc.value.code == 2 and why in capsys.readouterr().err
