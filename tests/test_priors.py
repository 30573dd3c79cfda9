"""Priors (contract v1.2): the fit is the maximum a posteriori estimate and its covariance the posterior's.

The reference is a linear-Gaussian problem, whose posterior is known in closed
form: a matrix model whose parameters scale the whole stiffness
(`K(p) = K0 (1 + sum_j p_j)`) keeps its mode shapes and moves every
eigenvalue in proportion, so the whitened residual is exactly affine in `p`,
`r(p) = b - A p`. `A` and `b` are read off the engine's own residual at a few
points (exact, as it is affine); the posterior of a Gaussian prior
`N(0, diag(s^2))` then has precision `A^T A + diag(1 / s^2)` and mean
`(A^T A + diag(1 / s^2))^{-1} A^T b`.
"""

import numpy as np
import pytest
import scipy.linalg

from jaxupdate import MeasuredModes, correct
from jaxupdate.cli._main import main
from jaxupdate.correlation._distance import ModalProblem
from jaxupdate.io import load_model, write_matrix_model, write_modes_json

from test_model_file import shear_building


def _model(tmp_path, names, priors=None):
    K0, M0, _, _, labels = shear_building()
    Kj = np.stack([K0] * len(names), axis=2)
    path = tmp_path / f"scale{len(names)}.npz"
    write_matrix_model(path, K0, M0, Kj, np.zeros_like(Kj), names, labels)
    z = dict(np.load(path))
    z["parts"] = np.zeros(len(names), dtype=bool)  # fitted plain: p itself, as the closed form
    if priors is not None:
        z["prior_std"] = np.asarray(priors, dtype=np.float64)
    np.savez(path, **z)
    return path


@pytest.fixture(scope="module")
def measured():
    """All four modes of the building 12 % stiffer, with frequency noise (0.1 % stated) and shape noise."""
    K0, M0, _, _, _ = shear_building()
    w, v = scipy.linalg.eigh(1.12 * K0, M0)
    rng = np.random.default_rng(3)
    return MeasuredModes(
        sensors=tuple((j + 1, "ux") for j in range(4)),
        frequencies_hz=np.sqrt(w) / (2 * np.pi) * (1.0 + 0.001 * rng.standard_normal(4)),
        shapes=v + 0.005 * rng.standard_normal(v.shape), frequency_pct=0.1, shape_pct=1.0,
    )


def _affine_residual(model, measured):
    """`b`, `A` of `r(p) = b - A p`, read off the engine's residual (affine here) at 0 and the unit vectors."""
    problem = ModalProblem(model.affine, measured)
    pairs = problem.nominal_pairs
    n = len(problem.names)
    b = problem.distance(np.zeros(n), pairs)
    A = np.stack([b - problem.distance(np.eye(n)[j], pairs) for j in range(n)], axis=1)
    # affine indeed: the residual at another point is b - A p
    p = np.linspace(-0.3, 0.4, n)
    np.testing.assert_allclose(problem.distance(p, pairs), b - A @ p, atol=1e-9 * np.abs(b).max())
    return b, A


def test_one_parameter_posterior_in_closed_form(tmp_path, measured):
    s = 0.05
    model = load_model(_model(tmp_path, ["all.k"], priors=[s]))
    b, A = _affine_residual(model, measured)
    precision = A.T @ A + np.diag([1.0 / s**2])
    mean = np.linalg.solve(precision, A.T @ b)
    fit = correct(model, measured, "all")
    # the estimate to the solver's convergence, in the metric the posterior determines (a millionth of its
    # standard deviation: digits beyond depend on the BLAS kernel); the covariance is exact, the residual affine
    sd = np.sqrt(np.diag(np.linalg.inv(precision)))
    assert np.all(np.abs(fit.values - mean) < 1e-6 * sd), (fit.values - mean) / sd
    np.testing.assert_allclose(fit.covariance, np.linalg.inv(precision), rtol=1e-8)
    # the prior pulled the estimate towards the nominal model: below the data-only estimate 0.12
    data_only = correct(load_model(_model(tmp_path, ["all.k"]), priors=None), measured, "all")
    assert 0.0 < fit.values[0] < data_only.values[0]
    # the objective: data rows plus the prior row, whose dof counts the prior row
    r = b - A @ fit.values
    assert fit.chi2 == pytest.approx(r @ r + (fit.values[0] / s) ** 2, rel=1e-8)
    assert fit.chi2_prior == pytest.approx((fit.values[0] / s) ** 2, rel=1e-8)
    assert fit.dof == data_only.dof + 1
    row = fit.selected()[0]
    assert row["prior_std"] == s
    assert row["posterior_to_prior"] == pytest.approx(np.sqrt(np.linalg.inv(precision)[0, 0]) / s, rel=1e-8)


def test_a_pair_the_data_cannot_tell_apart_is_resolved_by_the_prior(tmp_path, measured):
    names = ["left.k", "right.k"]  # both scale the whole stiffness: the data see only their sum
    plain = correct(load_model(_model(tmp_path, names), priors=None), measured, "all")  # no prior, no default
    assert plain.rank == 1 and plain.unidentifiable
    assert not np.all(np.isfinite(plain.std))
    s = np.array([0.1, 0.2])
    model = load_model(_model(tmp_path, names, priors=s))
    b, A = _affine_residual(model, measured)
    precision = A.T @ A + np.diag(1.0 / s**2)
    fit = correct(model, measured, "all")
    sd = np.sqrt(np.diag(np.linalg.inv(precision)))  # as above: to the solver's convergence, in standard deviations
    assert np.all(np.abs(fit.values - np.linalg.solve(precision, A.T @ b)) < 1e-6 * sd)
    np.testing.assert_allclose(fit.covariance, np.linalg.inv(precision), rtol=1e-8, atol=1e-14)
    # finite and prior-sized: the difference is known only from the priors, the sum from the data
    assert np.all(np.isfinite(fit.std)) and np.all(fit.std > 0.3 * s) and np.all(fit.std < s)
    total = np.array([1.0, 1.0])
    assert np.sqrt(total @ fit.covariance @ total) < 0.05 * s.min()
    assert any("resolved by the prior" in w and "left.k" in w for w in fit.warnings)
    # the prior moves each in proportion to its variance: the better-known one less
    assert fit.values[1] / fit.values[0] == pytest.approx((s[1] / s[0]) ** 2, rel=1e-6)


def test_the_command_line_lays_priors_over_the_file_and_none_drops_them(tmp_path, measured, capsys):
    import json

    path = _model(tmp_path, ["all.k"], priors=[0.05])
    mpath = tmp_path / "m.json"
    write_modes_json(measured, mpath)
    out = {}
    for label, extra in (("file", []), ("cli", ["--prior", "all.k=0.01"]), ("none", ["--prior", "none"])):
        js = tmp_path / f"{label}.json"
        assert main(["--quiet", "update", str(path), str(mpath), "--select", "all", "--hold-out", "none",
                     "--out", str(tmp_path / f"{label}.npz"), "--json", str(js)] + extra) == 0
        out[label] = json.loads(js.read_text())["selected"][0]
    assert out["file"]["prior_std"] == 0.05 and out["cli"]["prior_std"] == 0.01 and out["none"]["prior_std"] is None
    assert out["cli"]["value"] < out["file"]["value"] < out["none"]["value"]
    assert out["none"]["posterior_to_prior"] is None
    with pytest.raises(SystemExit):
        main(["update", str(path), str(mpath), "--out", str(tmp_path / "x.npz"), "--prior", "EI=-1"])
    assert "expected a positive standard deviation" in capsys.readouterr().err


def test_every_kind_takes_its_default_prior_unless_a_rule_or_none_says_otherwise():
    """The defaults of `_limits.DEFAULT_PRIORS` by kind; a point mass's from the structure's mass, here a
    free-free steel beam of 1 m whose mass is `rho A L` (every DOF free: the unit translation is a
    rigid-body mode and `r^T M r` its mass)."""
    from jaxupdate import frame_affine_model, modal_analysis
    from jaxupdate.correlation._distance import structure_mass
    from jaxupdate.model._limits import DEFAULT_PRIORS, MASS_PRIOR_FRACTION, Limits

    from _frames import A, RHO, beam

    spec = beam(4)
    model = frame_affine_model(spec, kinds=("EA", "EI", "rhoA", "mass"))
    assert structure_mass(model) == pytest.approx(RHO * A * 1.0, rel=1e-12)
    modes = modal_analysis(model, count=4)
    rows = [model.dof_index(f"{n}:uy") for n in range(1, 6)]
    meas = MeasuredModes(sensors=tuple((n, "uy") for n in range(1, 6)), frequencies_hz=modes.elastic_frequencies_hz[:3],
                         shapes=modes.elastic_shapes[rows, :3], frequency_pct=0.5, shape_pct=5.0)
    # no default on member stiffness, sections and smeared mass; a quarter of the beam's mass on a point mass
    expect = {"EA": np.inf, "EI": np.inf, "rhoA": np.inf, "mass": MASS_PRIOR_FRACTION * RHO * A * 1.0}
    problem = ModalProblem(model, meas)
    assert set(problem.kinds) == set(expect)
    for name, kind, s, default in zip(problem.names, problem.kinds, problem.prior_std, problem.prior_default):
        assert s == pytest.approx(expect[kind], rel=1e-12) and default == np.isfinite(s), name
    # springs 3 in log k, matrix factors 0.5, joints none (a free beam has no support to spring)
    assert Limits().prior_of("spring.1.uy", "spring") == DEFAULT_PRIORS["spring"] == 3.0
    assert Limits().prior_of("slab1.k", "other") == DEFAULT_PRIORS["other"] == 0.5
    assert Limits().prior_of("joint.3.i.rz", "joint") is None
    # a stated rule wins for its kind, its parameter or its pattern, and is not a default
    stated = ModalProblem(model, meas, limits=Limits(priors=(("EI", 0.1), ("mass.3", 2.0))))
    for name, kind, s, default in zip(stated.names, stated.kinds, stated.prior_std, stated.prior_default):
        want = 2.0 if name == "mass.3" else 0.1 if kind == "EI" else expect[kind]
        assert s == pytest.approx(want, rel=1e-12), name
        assert default == (kind == "mass" and name != "mass.3"), name
    # `--prior none`: no rule, no default
    none = ModalProblem(model, meas, limits=Limits(priors=(("EI", 0.1),)).with_priors(None))
    assert np.all(np.isinf(none.prior_std)) and not none.prior_default.any()
