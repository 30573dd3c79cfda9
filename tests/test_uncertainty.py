"""Uncertainty from the SVD of the whitened Jacobian: rank, condition, what the data cannot see.

References are independent: `inv(J^T J)` for a well-conditioned Jacobian,
the reduced model without the redundant column for an estimable parameter,
and the portal frame's physics (`A` scales axial stiffness and mass together,
so `C1.A` is exactly `C1.EA + C1.rhoA`).
"""

import dataclasses
import json

import numpy as np
import pytest

from _frames import portal

from jaxupdate import MeasuredModes
from jaxupdate.cli._main import main
from jaxupdate.updating._correction import fit_parameters
from jaxupdate.correlation._distance import ModalProblem
from jaxupdate.modal._analysis import modal_analysis
from jaxupdate.base._output import NOT_DETERMINED, finite_or_note, fmt, json_safe
from jaxupdate.model._frames import frame_affine_model
from jaxupdate.updating._uncertainty import combination, parameter_uncertainty
from jaxupdate.examples.garteur import add_noise
from jaxupdate.io import write_model_file, write_modes_json


def test_full_rank_covariance_is_the_inverse_normal_matrix():
    rng = np.random.default_rng(0)
    J = rng.normal(size=(30, 3))
    D = np.array([1.0, 2.0, 0.5])
    u = parameter_uncertainty(J, D, ["a", "b", "c"])
    ref = np.diag(D) @ np.linalg.inv(J.T @ J) @ np.diag(D)
    np.testing.assert_allclose(u.covariance, ref, rtol=1e-10)
    np.testing.assert_allclose(u.std, np.sqrt(np.diag(ref)), rtol=1e-10)
    assert u.rank == 3 and u.unidentifiable == () and u.warnings == ()
    s = np.linalg.svd(J, compute_uv=False)
    assert u.condition == pytest.approx(s[0] / s[-1], rel=1e-12)


def test_a_redundant_column_is_named_and_gets_no_finite_std():
    rng = np.random.default_rng(1)
    a, b, c = rng.normal(size=(3, 40))
    J = np.column_stack([a, b, a + b, c])  # "A" = "EA" + "rhoA"; c independent
    u = parameter_uncertainty(J, np.ones(4), ["EA", "rhoA", "A", "EI"])
    assert u.rank == 3 and u.condition > 1e12
    assert u.unidentifiable == ("EA + rhoA - A",)
    assert np.all(np.isinf(u.std[:3])) and np.all(np.isnan(u.covariance[:3, 3]))
    # EI is orthogonal to the null space (an estimable function): its variance
    # is that of the reduced model without the redundant column.
    Jr = np.column_stack([a, b, c])
    assert u.std[3] == pytest.approx(np.sqrt(np.linalg.inv(Jr.T @ Jr)[2, 2]), rel=1e-9)
    assert u.reasons[3] is None and "EA + rhoA - A" in u.reasons[0]
    assert "rank 3 of 4" in u.warnings[0] and "EA + rhoA - A" in u.warnings[0]


def test_fewer_rows_than_parameters_and_a_non_finite_jacobian():
    u = parameter_uncertainty(np.array([[1.0, 2.0, 0.0]]), np.ones(3), ["x", "y", "z"])
    assert u.rank == 1 and len(u.unidentifiable) == 2 and np.all(np.isinf(u.std))
    bad = parameter_uncertainty(np.array([[np.nan, 1.0], [0.0, 1.0]]), np.ones(2), ["x", "y"])
    assert bad.rank is None and np.all(np.isnan(bad.std)) and "not finite" in bad.warnings[0]


def test_combination_words():
    assert combination(["p", "q", "r"], np.array([-2.0, 1.0, 0.0])) == "p - 0.5 q"
    assert combination(["p", "q"], np.array([0.0, 3.0])) == "q"


def test_non_finite_numbers_are_marked_not_written():
    assert finite_or_note("std", np.inf, "why") == {"std": None, "std_note": "why"}
    assert finite_or_note("std", 0.5) == {"std": 0.5}
    assert fmt(np.nan, ".3g") == fmt(None, ".3g") == fmt(np.inf, ".3g") == NOT_DETERMINED
    doc = json_safe({"a": float("nan"), "b": [1.0, float("inf")], "c": {"d": np.float64(2.0)}})
    assert doc == {"a": None, "a_note": NOT_DETERMINED + " (NaN)", "b": [1.0, None], "c": {"d": 2.0}}
    json.dumps(doc, allow_nan=False)


# ---------------------------------------------------------------------------
# The portal frame: C1.EA, C1.rhoA, C1.A cannot be told apart
# ---------------------------------------------------------------------------

NAMES = ["C1.EA", "C1.rhoA", "C1.A", "C1.EI", "B1.EI"]
TRUTH = {"C1.EI": -0.2}


@pytest.fixture(scope="module")
def portal_case():
    spec = portal(3)
    model = frame_affine_model(spec, params=NAMES)
    truth = np.array([TRUTH.get(n, 0.0) for n in NAMES])
    modes = modal_analysis(model, truth, count=5)
    sensors = [(n, d) for n, _, _ in spec.nodes for d in ("ux", "uy") if f"{n}:{d}" in model.dof_labels]
    rows = [model.dof_index(f"{n}:{d}") for n, d in sensors]
    f, z = add_noise(modes.elastic_frequencies_hz, modes.elastic_shapes[rows], 1.0, 10.0, np.random.default_rng(0))
    measured = MeasuredModes(sensors=tuple(sensors), frequencies_hz=f, shapes=z, frequency_pct=0.5, shape_pct=10.0)
    return spec, model, measured, ModalProblem(model, measured)


def test_portal_unidentifiable_set_names_the_combination(portal_case):
    _, _, _, prob = portal_case
    res = fit_parameters(prob, ["C1.EA", "C1.rhoA", "C1.A"])
    assert res.rank == 2 and res.condition > 1e10
    assert res.unidentifiable == ("C1.EA + C1.rhoA - C1.A",)
    assert not np.any(np.isfinite(res.std))
    assert any("rank 2 of 3" in w and "C1.EA + C1.rhoA - C1.A" in w for w in res.warnings)
    doc = res.to_json()
    json.dumps(doc, allow_nan=False)
    assert all(r["std"] is None and "cannot see" in r["std_note"] for r in doc["selected"])
    assert doc["identifiability"]["rank"] == 2 and doc["identifiability"]["condition"] > 1e10


def test_portal_identifiable_set_keeps_finite_values(portal_case):
    _, _, _, prob = portal_case
    res = fit_parameters(prob, ["C1.EI", "B1.EI"])
    assert res.rank == 2 and res.unidentifiable == () and res.warnings == ()
    assert np.all(np.isfinite(res.std)) and np.all(res.std > 0)
    # the truth (C1.EI = -0.2, B1.EI = 0) within four standard deviations
    assert np.all(np.abs(res.values - np.array([-0.2, 0.0])) < 4 * res.std)
    # ... and the standard deviation is that of the inverse normal matrix at the solution
    J = np.asarray(prob.distance_and_sensitivity(res.p, res.pairs_index)[1])[:, [prob.names.index(n) for n in res.names]]
    np.testing.assert_allclose(res.std, np.sqrt(np.diag(np.linalg.inv(J.T @ J))), rtol=1e-3)


def test_portal_estimable_parameter_beside_a_null_direction(portal_case):
    _, _, _, prob = portal_case
    res = fit_parameters(prob, ["C1.EI", "C1.EA", "C1.rhoA", "C1.A"])
    assert res.rank == 3 and res.unidentifiable == ("C1.EA + C1.rhoA - C1.A",)
    assert np.isfinite(res.std[0]) and np.all(np.isinf(res.std[1:]))


@pytest.mark.slow
def test_update_select_all_marks_undetermined_std_in_table_json_and_report(portal_case, tmp_path, capsys):
    spec, _, measured, _ = portal_case
    # C1 the only subdomain: the candidates are C1.EA, C1.rhoA, C1.A (the fit's compile stays small)
    write_model_file(dataclasses.replace(spec, subdomains={"C1": spec.subdomains["C1"]}), tmp_path / "m.toml")
    write_modes_json(measured, tmp_path / "d.json")
    code = main([
        "update", str(tmp_path / "m.toml"), str(tmp_path / "d.json"), "--params", "EA,rhoA,A", "--select", "all",
        "--hold-out", "none", "--out", str(tmp_path / "u.toml"), "--json", str(tmp_path / "u.json"),
        "--report", str(tmp_path / "rep"),
    ])
    captured = capsys.readouterr()
    out = captured.out
    assert code == 0, captured.err[-600:]
    assert NOT_DETERMINED in out and "cannot see" in out
    doc = json.loads((tmp_path / "u.json").read_text())
    c1 = {r["name"]: r for r in doc["selected"]}
    assert c1["C1.A"]["std"] is None and "C1.EA + C1.rhoA - C1.A" in c1["C1.A"]["std_note"]
    assert doc["correction"]["identifiability"]["rank"] < len(doc["selected"])
    page = (tmp_path / "rep" / "index.html").read_text()
    assert NOT_DETERMINED in page and "cannot see" in page


@pytest.mark.slow
def test_coverage_of_the_95_percent_interval(tmp_path):
    """100 noise seeds of a hidden-effect case (benchmarks/coverage.py, noise as stated): the 95 %
    intervals hold the truth in a fraction inside the binomial 99 % band around 0.95.

    A standard deviation off by a factor of 2 gives 0.68 or 0.9999 and fails.
    Run as a subprocess with one BLAS thread (each fit is tiny; BLAS threads
    waiting for a core on a loaded machine make it a hundred times slower):
    about 20 s of CPU, 0.1-0.3 s per fit after one compilation.
    """
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "coverage.json"
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "PYTHONPATH": str(root)}
    proc = subprocess.run([sys.executable, str(root / "benchmarks" / "coverage.py"), "--seeds", "100", "--json", str(out)],
                          capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    doc = json.loads(out.read_text())
    lo, hi = doc["band_99"]
    assert doc["n_seeds"] == 100 and doc["noise"] == "gaussian"
    for name, c in doc["coverage"].items():
        assert lo <= c <= hi, (name, c, (lo, hi))
    # the whitening itself: the mean chi-square near its degrees of freedom
    assert abs(doc["mean_chi2"] - doc["dof"]) < 4 * np.sqrt(2 * doc["dof"] / 100)
