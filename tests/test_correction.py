"""Correction by Levenberg-Marquardt (optimistix): recovery, bounds, re-pairing, uncertainty."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from test_localization import multibay_frame, simulate

from jaxupdate.updating._correction import (
    _fit_residual,
    _Slots,
    correct,
    fit_parameters,
    screening_fit,
    to_parameters,
    to_theta,
)
from jaxupdate.correlation._distance import PLAIN, POSITIVE, RELATIVE, ModalProblem
from jaxupdate.model._frames import frame_affine_model
from jaxupdate import LoadedModel
from jaxupdate.model._limits import Limits


@pytest.fixture(scope="module")
def spec():
    return multibay_frame()


@pytest.fixture(scope="module")
def model(spec):
    return LoadedModel(frame_affine_model(spec), spec, None)


def test_transforms_respect_bounds_and_invert():
    codes = np.array([PLAIN, RELATIVE, POSITIVE])
    refs = np.array([1.0, 1.0, 50.0])
    p = np.array([-3.0, -0.4, 7.0])
    th = to_theta(p, codes, refs)
    np.testing.assert_allclose(np.asarray(to_parameters(jnp.asarray(th), codes, refs)), p, rtol=1e-12)
    for t in (th, np.array([-1e3, 2.0, 1e3])):  # the host (numpy) form is the same function
        np.testing.assert_allclose(to_parameters(t, codes, refs, np), np.asarray(to_parameters(jnp.asarray(t), codes, refs)),
                                   rtol=1e-15)
    big = np.asarray(to_parameters(jnp.array([-1e3, -1e3, -1e3]), codes, refs))
    assert big[1] > -1.0 and big[2] > 0.0
    # Values outside the bounds are moved inside.
    assert np.all(np.isfinite(to_theta(np.array([0.0, -2.0, -1.0]), codes, refs)))


@pytest.mark.slow
def test_noise_free_recovery_of_two_effects(spec, model):
    truth = {"C00.EI": -0.3, "mass.25": 30.0}
    measured = simulate(spec, truth, 0, eig_pct=0.0, shape_pct=0.0, stated=(0.5, 10.0))
    # maximum likelihood: on exact data it is the truth (the point mass's default prior would pull it)
    res = correct(dataclasses.replace(model, limits=Limits(default_priors=False)), measured, list(truth))
    assert res.converged, res.result
    np.testing.assert_allclose(res.values, list(truth.values()), rtol=1e-5)
    assert res.chi2 < 1e-6 * res.chi2_start
    assert res.iterations > 0 and res.dof == ModalProblem(model.affine, measured).dof(2)
    doc = res.to_json()
    json.dumps(doc, allow_nan=False)
    assert [s["name"] for s in doc["selected"]] == list(truth)


@pytest.mark.parametrize("truth", [{"C10.EI": -0.6}, {"spring.1.rz": 2.0e6}, {"F1.rhoA": 0.8}])
def test_large_change_and_spring_on_log_scale(spec, model, truth):
    # A 60 % stiffness loss reorders modes (re-pairing); a spring starts from the
    # nominal pin (zero stiffness), which the log scale reaches from below.
    measured = simulate(spec, truth, 0, eig_pct=0.0, shape_pct=0.0, stated=(0.5, 10.0))
    res = correct(dataclasses.replace(model, limits=Limits(default_priors=False)), measured, list(truth))  # as above
    np.testing.assert_allclose(res.values, list(truth.values()), rtol=1e-4)
    assert res.converged


#: User bounds on each kind of fitted variable (`Box`): two-sided on a relative change, a mass from zero, a
#: spring between two stiffnesses (the start values below sit inside, away from the ends).
BOUNDED = Limits(bounds=(("C10.EI", -0.3, 0.2), ("mass", 0.0, 40.0), ("spring.2.rz", 1.0e4, 1.0e7)))


@pytest.mark.parametrize("limits", [None, BOUNDED], ids=["domain", "user-bounds"])
def test_jacobian_matches_finite_differences(spec, model, limits):
    measured = simulate(spec, {"C10.EI": -0.2}, 1)
    prob = ModalProblem(model.affine, measured, limits=limits)
    names = ["C10.EI", "mass.20", "spring.2.rz"]
    slots = _Slots(prob, names, True, np.zeros(len(prob.names)))
    args = slots.args(prob.jax_args(prob.nominal_pairs, np.zeros(len(prob.names))))
    th = np.asarray(slots.theta(np.array([-0.1, 5.0, 1e5])))
    pad = th.size - len(names)
    # The fits' Jacobian: jacfwd through the residual (the active-parameter rule), through the box too.
    J = np.asarray(jax.jit(jax.jacfwd(_fit_residual))(jnp.asarray(th), args))
    residual = jax.jit(_fit_residual)

    def res(t):
        return np.asarray(residual(jnp.asarray(t), args))

    for k in range(len(names)):
        e = np.zeros_like(th)
        # Five-point differences with a step of 1e-3 in theta: the eigenvectors of
        # a frame with stiff axial modes carry about 1e-9 relative round-off
        # (lambda_max / gap times machine precision), which a smaller step
        # magnifies; the truncation error of this stencil is O(h^4).
        e[k] = 1e-3
        fd = (8.0 * (res(th + e) - res(th - e)) - (res(th + 2 * e) - res(th - 2 * e))) / 12e-3
        np.testing.assert_allclose(J[:, k], fd, atol=2e-5 * np.abs(fd).max())
    assert pad > 0 and np.all(J[:, len(names):] == 0.0)
    # The covariance's Jacobian (fit_parameters): -S[:, idx] dp/dtheta from the full sensitivity matrix.
    full = slots.p(th)
    np.testing.assert_allclose(full[slots.idx], [-0.1, 5.0, 1e5], rtol=1e-12)
    b, S = prob.distance_and_sensitivity(full, prob.nominal_pairs)
    # the data rows, then one prior row per slot (their derivatives are checked by the differences above): the
    # kinds' defaults, none on C10.EI, the mass in kg over its standard deviation, log(k / ref) over 3 for the
    # spring, zero on the padding
    n = b.size
    r = res(th)
    i_m, i_s = prob.names.index("mass.20"), prob.names.index("spring.2.rz")
    want = [0.0, 5.0 / prob.prior_std[i_m], np.log(1e5 / prob.refs[i_s]) / prob.prior_std[i_s]]
    assert np.isinf(prob.prior_std[prob.names.index("C10.EI")]) and prob.prior_std[i_s] == 3.0
    assert r.size == n + th.size and np.all(r[n + len(names):] == 0.0) and np.all(J[n + len(names):] == 0.0)
    np.testing.assert_allclose(r[n:n + len(names)], want, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(b, r[:n], atol=1e-10 * np.abs(b).max())
    np.testing.assert_allclose(-S[:, slots.idx] * slots.dp_dtheta(th), J[:n, : len(names)], atol=1e-8 * np.abs(J).max())


# The covariance against the scatter over noise seeds: see
# tests/test_uncertainty.py::test_coverage_of_the_95_percent_interval (100
# seeds, the coverage inside the binomial 99 % band; the test that stood here
# accepted a spread of 0.4 to 2.5 standard deviations over 8 seeds).


def test_screening_fit_agrees_with_the_full_fit(spec, model):
    measured = simulate(spec, {"mass.20": 30.0}, 2)
    prob = ModalProblem(model.affine, measured)
    p0 = np.zeros(len(prob.names))
    screened = screening_fit(prob, ["mass.20"], start=np.array([20.0]), p_base=p0, pairs=prob.nominal_pairs)
    full = fit_parameters(prob, ["mass.20"], start=np.array([20.0]))
    assert screened.chi2 == pytest.approx(full.chi2, rel=1e-3)
    assert screened.p[prob.names.index("mass.20")] == pytest.approx(full.values[0], rel=1e-2)


def test_a_resumed_screening_continues_the_same_iteration(spec, model):
    # Two stages of 3 steps (the second resuming the first's solver state:
    # damping and trust region) must retrace one pass of 6 steps exactly; a
    # plain restart from the first stage's point would reset the damping.
    measured = simulate(spec, {"C10.EI": -0.4, "F1.rhoA": 0.2}, 3)
    prob = ModalProblem(model.affine, measured)
    p0 = np.zeros(len(prob.names))
    kw = dict(start=np.zeros(2), p_base=p0, pairs=prob.nominal_pairs, rtol=1e-12)
    one = screening_fit(prob, ["C10.EI", "F1.rhoA"], max_steps=6, **kw)
    first = screening_fit(prob, ["C10.EI", "F1.rhoA"], max_steps=3, **kw)
    two = screening_fit(prob, ["C10.EI", "F1.rhoA"], max_steps=3, resume=first, **kw)
    assert int(first.lm.num_steps) == 3 and not first.converged
    np.testing.assert_allclose(two.p, one.p, rtol=1e-12, atol=1e-14)
    assert two.chi2 == pytest.approx(one.chi2, rel=1e-12)


def test_a_start_that_reorders_modes_tracks_them_from_the_base(spec, model):
    # The stepwise localization passes the pairs of its current model and a
    # start far from it (a screening fit's result). At that start a 60 %
    # stiffness loss has reordered the modes: the pairs must be tracked from
    # the base, not read as indices at the start (which paired the wrong modes
    # and ended the fit far worse than its start: found by the GARTEUR benchmark).
    truth = {"C10.EI": -0.6}
    measured = simulate(spec, truth, 0, eig_pct=0.0, shape_pct=0.0, stated=(0.5, 10.0))
    prob = ModalProblem(model.affine, measured)
    p0 = np.zeros(len(prob.names))
    at_truth = p0.copy()
    at_truth[prob.names.index("C10.EI")] = -0.6
    assert not np.array_equal(prob.pair(at_truth)[0], prob.nominal_pairs)  # the modes did reorder
    res = fit_parameters(prob, ["C10.EI"], start=np.array([-0.55]), p_base=p0, pairs=prob.nominal_pairs)
    assert res.chi2_start < 0.1 * prob.chi2(p0, prob.nominal_pairs)
    assert res.chi2 <= res.chi2_start and res.values[0] == pytest.approx(-0.6, rel=1e-4)
    # the MACs reported are those of the pairs the fit ends with
    assert min(res.pairs.mac) > 0.99


def test_all_parameters_and_unknown_names(spec, model):
    measured = simulate(spec, {"C10.EI": -0.2}, 3)
    with pytest.raises(KeyError, match="no parameter"):
        correct(model, measured, ["C99.EI"])


def test_a_joint_is_reported_as_its_stiffness_with_or_without_bounds():
    # The L frame of tests/test_joint.py with a flexible joint (k = 4 EI / L / 2) and a beam EI change,
    # noisy data: the bounded fit (theta on log k) and the unbounded one (p = theta, k = k_0 (1 + p)) reach
    # the same minimum, and both report the joint as k in N m/rad with the same standard deviation (the
    # Gauss-Newton covariance is invariant under the reparameterization). Unbounded p sits at 1 - 1e-7, where
    # a step of 1e-7 in p is a step of k_0 1e-7 = a whole k.
    from test_joint import BEAM, E, L_SENSORS, make_l_frame, p_of

    from jaxupdate.data._measured import MeasuredModes
    from jaxupdate.modal._analysis import modal_analysis
    from jaxupdate.examples.garteur import add_noise

    affine, _ = make_l_frame()
    a = 4 * E * BEAM["Iz"] / np.hypot(0.8, 0.3)
    p_true = p_of(affine, "joint.5.i.rz", 0.5 * a)
    p_true[affine.param_names.index("beam.EI")] = -0.15
    modes = modal_analysis(affine, p_true, count=6)
    sensors = [(int(n), d) for n, d in (s.split(":") for s in L_SENSORS)]
    f, z = add_noise(modes.elastic_frequencies_hz, modes.elastic_shapes[[affine.dof_index(s) for s in L_SENSORS]],
                     0.3, 2.0, np.random.default_rng(4))
    measured = MeasuredModes(sensors=tuple(sensors), frequencies_hz=f, shapes=z, frequency_pct=0.2, shape_pct=3.0,
                             source="L frame (simulated)")
    prob = ModalProblem(affine, measured)
    names = ["joint.5.i.rz", "beam.EI"]
    start = p_of(affine, "joint.5.i.rz", 0.8 * a)[[affine.param_names.index(n) for n in names]]
    start[1] = 0.0
    bounded, plain = (fit_parameters(prob, names, start=start, bounds=b, rtol=1e-12, atol=1e-12) for b in (True, False))
    assert bounded.converged and plain.converged
    k0 = float(np.max(np.abs(np.asarray(affine.k_vals[affine.param_names.index("joint.5.i.rz")]))))
    # Compared in the metric the data determine: the joint's valley is flat (its stiffness barely moves the
    # modes), so two converged fits of the same minimum agree only as far as the stopping rule fixes the
    # position along it. At rtol = atol = 1e-12 on the step that is ~1e-5 of a standard deviation (9107162.94
    # against 9107140.92 N m/rad on one CPU, 2.4e-6 relative, with a standard deviation of ~1e6); 1e-3 of a
    # standard deviation is far inside what the data can tell and far outside the solver's stopping slack.
    assert np.all(np.abs(plain.values - bounded.values) < 1e-3 * bounded.std), (plain.values, bounded.values)
    # the covariance is invariant under the reparameterization: the same standard deviations to the
    # curvature's precision at the two (numerically) equal minima
    np.testing.assert_allclose(plain.std, bounded.std, rtol=1e-5)
    np.testing.assert_allclose(plain.values[0], k0 * (1.0 + plain.p[affine.param_names.index("joint.5.i.rz")]),
                               rtol=1e-12)
    # N m/rad near the true 0.5 a (within 4 standard deviations of the noisy data), not p ~ -1
    assert abs(plain.values[0] - 0.5 * a) < 4.0 * plain.std[0] and plain.std[0] < 0.1 * a
