"""Clusters of repeated eigenvalues in the residual: the turn of a cluster's basis to the test shapes
(`_distance.cluster_turn`, `polar_factor`) and the derivative of a smooth eigenspace basis
(`_tracked.cluster_adjoint`, `cluster_rows`).

References: `scipy.linalg.polar` (SVD), central differences of the residual, and the residual of
the module notes written out in numpy.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from test_stepwise import _all_sensors, cross, measure

from jaxupdate.correlation._distance import ModalProblem, _modes, distance_of_modes, polar_factor, whitened_distance
from jaxupdate.modal._nelson import _cluster_eigenvalue_derivatives
from jaxupdate.model._sparse import sparse_from_dense
from jaxupdate.model._frames import frame_affine_model
from jaxupdate.modal._tracked import tracked_modes


def _random_orthogonal(rng, n):
    q, r = np.linalg.qr(rng.normal(size=(n, n)))
    return q * np.sign(np.diag(r))[None, :]


def test_polar_factor_against_scipy_and_its_derivative_at_repeated_singular_values():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(6, 6))
    np.testing.assert_allclose(np.asarray(polar_factor(jnp.asarray(A))), scipy.linalg.polar(A)[0], atol=1e-12)
    # two blocks with the same singular values: svd's derivative is NaN there, the iteration's is not
    b = rng.normal(size=(2, 2))
    B = scipy.linalg.block_diag(b, _random_orthogonal(rng, 2) @ b, np.array([[-0.3]]))
    np.testing.assert_allclose(np.asarray(polar_factor(jnp.asarray(B))), scipy.linalg.polar(B)[0], atol=1e-12)
    dB = scipy.linalg.block_diag(rng.normal(size=(2, 2)), rng.normal(size=(2, 2)), rng.normal(size=(1, 1)))
    _, jvp = jax.jvp(polar_factor, (jnp.asarray(B),), (jnp.asarray(dB),))
    h = 1e-6
    fd = (scipy.linalg.polar(B + h * dB)[0] - scipy.linalg.polar(B - h * dB)[0]) / (2 * h)
    np.testing.assert_allclose(np.asarray(jvp), fd, atol=1e-8)


def _reference_residual(lam, z, args):
    """The residual without clusters, written out (module notes of `_distance`)."""
    z, zt, used = np.asarray(z), np.asarray(args.z_t), np.asarray(args.use) > 0
    zs = zt * (np.sum(z * zt, axis=0) / np.sum(zt * zt, axis=0))[None, :]
    rz = np.where(used[None, :], (zs - z) / np.max(np.abs(z), axis=0)[None, :] * float(args.w_z), 0.0)
    lt = np.asarray(args.lam_t)
    rl = np.where(used, (lt - np.asarray(lam)) / lt * float(args.w_lam), 0.0)
    return np.concatenate([rz.T.ravel(), rl])


def test_outside_clusters_the_residual_is_the_plain_one_and_sign_free(garteur):
    from jaxupdate.examples import garteur_measured

    problem = ModalProblem(garteur, garteur_measured(seed=0))
    p0 = np.zeros(garteur.n_params)
    args = problem.jax_args(problem.nominal_pairs, p0)
    lam, z, _, flags = _modes(jnp.asarray(p0), args, "directional")
    assert not np.any(np.asarray(flags))
    b = np.asarray(distance_of_modes(lam, z, args))
    np.testing.assert_allclose(b, _reference_residual(lam, z, args), rtol=0, atol=1e-12)
    # a slot's sign flips its shape rows together (and their derivatives): no quadratic form changes
    signs = np.where(np.arange(z.shape[1]) % 2 == 0, -1.0, 1.0)
    flipped = np.asarray(distance_of_modes(lam, z * jnp.asarray(signs)[None, :], args))
    n_z = z.shape[0] * z.shape[1]
    expected = np.concatenate([(b[:n_z].reshape(z.shape[1], -1) * signs[:, None]).ravel(), b[n_z:]])
    np.testing.assert_allclose(flipped, expected, rtol=0, atol=1e-12)


@pytest.fixture(scope="module")
def symmetric_cross():
    """The fourfold cross of `test_stepwise` (pairs of repeated eigenvalues), measured with a damaged arm."""
    spec = cross()
    model = frame_affine_model(spec, kinds=("EI", "rhoA"))
    meas = measure(spec, {"arm2.EI": -0.3}, 0, _all_sensors(spec, model), n_modes=7)
    return model, ModalProblem(model, meas)


def test_the_residual_does_not_depend_on_the_basis_of_a_cluster(symmetric_cross):
    model, problem = symmetric_cross
    p0 = np.zeros(model.n_params)
    args = problem.jax_args(problem.nominal_pairs, p0)
    lam, z, _, flags = _modes(jnp.asarray(p0), args, "directional")
    flags = np.asarray(flags)
    assert flags.sum() == 4, flags  # two pairs of repeated eigenvalues, all four modes paired
    b = np.asarray(distance_of_modes(lam, z, args))
    assert np.max(np.abs(b - _reference_residual(lam, z, args))) > 1.0  # the turn does something
    rng = np.random.default_rng(1)
    lam_np = np.asarray(lam)
    for seed in range(3):
        zr = np.asarray(z).copy()
        for i in np.flatnonzero(flags):
            members = np.flatnonzero(np.abs(lam_np - lam_np[i]) <= 1e-6 * lam_np[i])
            if members[0] == i:
                zr[:, members] = zr[:, members] @ _random_orthogonal(rng, members.size)
        br = np.asarray(distance_of_modes(lam, jnp.asarray(zr), args))
        np.testing.assert_allclose(br, b, rtol=0, atol=1e-12)


def _symmetric_point(model):
    names = model.param_names
    p = np.array([-0.1 if n.endswith(".EI") else 0.05 for n in names])
    t = np.array([1.0 if n.endswith(".EI") else -0.5 for n in names])  # keeps the fourfold symmetry
    return jnp.asarray(p), jnp.asarray(t)


@pytest.fixture(scope="module")
def symmetric_cross_sparse(symmetric_cross):
    """The same cross as a sparse model (its cluster rows from the bordered solve)."""
    model, problem = symmetric_cross
    sparse = sparse_from_dense(model)
    return sparse, ModalProblem(sparse, problem.measured)


@pytest.mark.parametrize("rule", ["directional", "products", "forward", "jax", "sparse", "sparse-forward"])
def test_cluster_derivative_against_central_differences(symmetric_cross, symmetric_cross_sparse, rule):
    model, problem = symmetric_cross_sparse if rule.startswith("sparse") else symmetric_cross
    p, t = _symmetric_point(model)
    pairs, _ = problem.pair(np.asarray(p))
    args = problem.jax_args(pairs, np.asarray(p))

    def residual(q):
        if rule == "jax":
            lam, z, _, _ = tracked_modes(model, q, args.phi_ref, args.use, window=args.window, sensors=args.sensors,
                                         solver="jax", order=args.order)
            return distance_of_modes(lam, z, args)
        if rule.endswith("forward"):
            return whitened_distance(q, args, active=jnp.arange(model.n_params))
        return whitened_distance(q, args, rule="directional" if rule == "sparse" else rule)

    flags = np.asarray(_modes(p, args, "directional")[3])
    assert flags.sum() == 4, flags
    _, jvp = jax.jvp(residual, (p,), (t,))
    jvp = np.asarray(jvp)
    h = 1e-5
    fd = (np.asarray(residual(p + h * t)) - np.asarray(residual(p - h * t))) / (2 * h)
    assert np.all(np.isfinite(jvp))
    # all shape rows; the eigenvalue rows of the simple modes only: a cluster's eigenvalue rows take
    # the adjacent-basis derivative per parameter, contracted with the tangent (linear in it, as the
    # fits' transposes need), which along a combination of parameters is not the directional one
    keep = np.concatenate([np.ones(fd.size - flags.size, dtype=bool), ~flags])
    np.testing.assert_allclose(jvp[keep], fd[keep], rtol=0, atol=1e-6 * np.max(np.abs(fd[keep])))
    shape_rows = fd[: fd.size - flags.size].reshape(flags.size, -1)[flags]
    assert np.max(np.abs(shape_rows)) > 1e-2 * np.max(np.abs(fd))  # the clusters' shapes do move


def test_eigenvalue_derivatives_of_a_fivefold_cluster_do_not_turn_with_its_basis():
    # the eightfold cross: a fivefold cluster (modes 3..7) wider than the half-width of 3 the window of
    # one mode spans; each member's derivative is a sorted eigenvalue of the whole cluster's block
    from test_stepwise import cross8

    model = frame_affine_model(cross8(), kinds=("EI",))
    K, M = (np.asarray(a) for a in model.matrices(jnp.zeros(model.n_params)))
    lam, phi = scipy.linalg.eigh(K, M, subset_by_index=(0, 11))
    members = np.flatnonzero(np.abs(lam - lam[5]) <= 1e-6 * lam[5])
    assert members.tolist() == [3, 4, 5, 6, 7]
    which = tuple(range(10))
    rng = np.random.default_rng(3)
    turned = phi.copy()
    turned[:, members] = phi[:, members] @ _random_orthogonal(rng, members.size)
    for basis in (phi, turned):
        d = np.asarray(_cluster_eigenvalue_derivatives(model, jnp.asarray(lam), jnp.asarray(basis), which, 1e-6))
        for j in range(model.n_params):
            Kj, Mj = model.influence_dense(j)
            pc = basis[:, members]
            block = pc.T @ (Kj - lam[5] * Mj) @ pc
            np.testing.assert_allclose(d[j, members], np.linalg.eigvalsh(block), rtol=0,
                                       atol=1e-9 * np.max(np.abs(block)))


def test_tracking_groups_hold_repeated_eigenvalues_not_near_crossings():
    from jaxupdate.correlation._distance import tracking_groups

    pairs = np.array([0, 1, 2, 3])
    # a repeated pair (a symmetric structure): its slots share its modes by the test pairing
    g = tracking_groups(np.array([10.0, 20.0, 20.0 * (1 + 1e-12), 30.0]), pairs)
    assert g[0] < 0 and g[3] < 0 and g[1] == g[2] >= 0
    # two distinct modes 8.7e-4 apart (a crossing nearby, GARTEUR seed 4): tracked, no group
    assert np.all(tracking_groups(np.array([10.0, 20.0, 20.0 * (1 + 8.7e-4), 30.0]), pairs) < 0)


@pytest.mark.slow
def test_a_nested_fit_near_a_mode_crossing_fits_at_least_as_well():
    # GARTEUR seed 4: with D01_2.EI alone the fit reaches chi2 1694; adding D11_2.A it ends where modes 5
    # and 6 are 8.7e-4 apart. Grouped there as a cluster, the slots were re-shared by the test pairing and
    # the residual jumped (chi2 6232, worse than the nested fit); tracked, it is 835.
    from jaxupdate import LoadedModel, correct, correlate, default_hold_out
    from jaxupdate.examples.garteur import garteur_measured, garteur_model, garteur_nominal, garteur_perturbation

    model = LoadedModel(garteur_model(), garteur_nominal(), "garteur")
    meas = garteur_measured(4, perturbation=garteur_perturbation(4))
    before = correlate(model, meas, np.zeros(model.affine.n_params))
    held = default_hold_out([r["test"] for r in before.pairs])
    data = meas.select([k for k in range(meas.n_modes) if k + 1 not in held])
    one = correct(model, data, ["D01_2.EI"])
    two = correct(model, data, ["D01_2.EI", "D11_2.A"])
    assert two.converged and two.chi2 < 0.6 * one.chi2, (one.chi2, two.chi2)


def test_polar_factor_with_empty_columns_is_the_tall_polar_factor_of_the_others():
    # a block of three modes with two test columns, a companion's column zero, and a 1 x 1 block
    rng = np.random.default_rng(4)
    tall = rng.normal(size=(3, 2))
    B = scipy.linalg.block_diag(np.column_stack([tall, np.zeros(3)]), np.array([[0.7]]))
    empty = jnp.asarray([False, False, True, False])
    Q = np.asarray(polar_factor(jnp.asarray(B), empty=empty))
    np.testing.assert_allclose(Q[:3, :2], scipy.linalg.polar(tall)[0], atol=1e-12)
    np.testing.assert_allclose(Q[:, 2], 0.0, atol=0)
    assert Q[3, 3] == pytest.approx(1.0, abs=1e-14)
    dB = scipy.linalg.block_diag(np.column_stack([rng.normal(size=(3, 2)), np.zeros(3)]), np.array([[0.2]]))
    _, jvp = jax.jvp(lambda b: polar_factor(b, empty=empty), (jnp.asarray(B),), (jnp.asarray(dB),))
    h = 1e-6
    fd = (scipy.linalg.polar(tall + h * dB[:3, :2])[0] - scipy.linalg.polar(tall - h * dB[:3, :2])[0]) / (2 * h)
    np.testing.assert_allclose(np.asarray(jvp)[:3, :2], fd, atol=1e-8)


@pytest.fixture(scope="module")
def partially_measured_cross():
    """The fourfold cross, measured at every translational DOF with one mode for its first repeated pair:
    a combination of the pair (as a test identifies one mode of a pair the structure barely splits)."""
    from jaxupdate import MeasuredModes
    from jaxupdate.modal._analysis import modal_analysis

    spec = cross()
    model = frame_affine_model(spec, kinds=("EI", "rhoA"))
    sensors = _all_sensors(spec, model)
    modes = modal_analysis(model, count=7)
    f, z = modes.elastic_frequencies_hz, modes.elastic_shapes[[model.dof_index(f"{n}:{d}") for n, d in sensors]]
    (a, b), *_ = [c for c in ([i, i + 1] for i in range(6)) if abs(f[c[1]] - f[c[0]]) <= 1e-9 * f[c[0]]]
    combined = 0.6 * z[:, a] + 0.8 * z[:, b]
    keep = [i for i in range(7) if i not in (a, b)]
    meas = MeasuredModes(sensors=tuple(sensors), frequencies_hz=np.r_[f[a], f[keep]],
                         shapes=np.column_stack([combined, z[:, keep]]), frequency_pct=0.5, shape_pct=5.0)
    return model, ModalProblem(model, meas), (a, b), z


def test_a_test_mode_of_a_partially_measured_pair_is_compared_with_its_span(partially_measured_cross):
    model, problem, (a, b), z_nominal = partially_measured_cross
    p0 = np.zeros(model.n_params)
    pairs, _ = problem.pair(p0)
    args = problem.jax_args(pairs, p0)
    n_test = problem.n_slots
    assert args.phi_ref.shape[1] == n_test + 1  # the pair's other member tracked as a companion
    # one angle for the pair measured as one mode, one for the other pair's basis (measured whole)
    assert problem.n_turns == 2 and problem.dof(0) == problem.n_rows - problem.n_pairs - 2
    lam, z, _, _ = _modes(jnp.asarray(p0), args, "directional")
    b_all = np.asarray(distance_of_modes(lam, z, args))
    # the test shape is a combination of the pair: the span holds it, its shape rows vanish
    shape_rows = b_all[: n_test * problem.n_sensors].reshape(n_test, -1)
    assert np.max(np.abs(shape_rows)) < 1e-9, np.max(np.abs(shape_rows), axis=1)
    # against either member alone (the reference residual of the module notes) they do not
    for member in (a, b):
        zs = np.asarray(z).copy()
        zs[:, 0] = z_nominal[:, member]
        plain = _reference_residual(lam[:n_test], zs[:, :n_test], args)[: problem.n_sensors]
        assert np.max(np.abs(plain)) > 1.0
    # any basis of the pair's span gives the same residual
    rng = np.random.default_rng(5)
    zr = np.asarray(z).copy()
    host, comp = 0, n_test
    zr[:, [host, comp]] = zr[:, [host, comp]] @ _random_orthogonal(rng, 2)
    np.testing.assert_allclose(np.asarray(distance_of_modes(lam, jnp.asarray(zr), args)), b_all, rtol=0, atol=1e-12)


def test_the_span_residual_against_central_differences_where_the_pair_barely_splits(partially_measured_cross):
    # arm 2 stiffened by 1e-4: the pair splits by about 1e-5 (less than the 0.1 % of a cluster, more than
    # Nelson's 1e-6): the members have plain derivatives, large and turning fast, and their span a smooth one
    model, problem, _, _ = partially_measured_cross
    names = model.param_names
    p = np.zeros(model.n_params)
    p[names.index("arm2.EI")] = 1e-4
    pairs, _ = problem.pair(p)
    args = problem.jax_args(pairs, p)
    assert args.phi_ref.shape[1] == problem.n_slots + 1
    lam, _, _, flags = _modes(jnp.asarray(p), args, "directional")
    gap = np.abs(np.asarray(lam)[0] - np.asarray(lam)[-1]) / np.asarray(lam)[0]
    assert 1e-6 < gap < 1e-3 and not np.any(np.asarray(flags)), (gap, flags)
    _, S = problem.distance_and_sensitivity(p, pairs)
    assert np.all(np.isfinite(S))
    # the rows of the test mode compared with the span (its shape rows and its eigenvalue row); the
    # other pair, measured whole and split alike, has rows that turn with its members (steps <= 1e-7)
    ns = problem.n_sensors
    rows = np.r_[np.arange(ns), problem.n_slots * ns]
    for name in ("arm2.EI", "arm1.rhoA", "arm3.EI"):
        j = names.index(name)
        e = np.zeros(model.n_params)
        e[j] = 1e-6
        fd = -(problem.distance(p + e, pairs, p) - problem.distance(p - e, pairs, p))[rows] / 2e-6
        np.testing.assert_allclose(S[rows, j], fd, rtol=0, atol=1e-6 * np.max(np.abs(fd)))
        assert np.max(np.abs(fd[:ns])) > 1e-3 * np.max(np.abs(fd))  # the span's shape does move


def test_cluster_slots_take_the_companions_that_fit_and_only_at_nominal_clusters():
    from jaxupdate.correlation._distance import cluster_slots

    # three pairs (0.01 % apart) and a single mode; test modes at the first member of each pair and the single
    f = np.array([10.0, 10.001, 20.0, 20.002, 30.0, 30.003, 40.0])
    pairs = np.array([0, 2, 4, 6])
    extra, blocks = cluster_slots(f, pairs, np.ones(4, dtype=bool))
    assert extra.tolist() == [1, 3, 5]
    assert [b.tolist() for b in blocks] == [[0, 4], [1, 5], [2, 6]]  # test positions, then companion slots
    # room for two companions: the third pair is left out, not cut
    extra, blocks = cluster_slots(f, pairs, np.ones(4, dtype=bool), capacity=2)
    assert extra.tolist() == [1, 3] and [b.tolist() for b in blocks] == [[0, 4], [1, 5]]
    # a pair whose test mode paired with no nominal cluster (a near crossing): not turned
    extra, blocks = cluster_slots(f, pairs, np.array([True, False, True, False]))
    assert extra.tolist() == [1, 5] and [b.tolist() for b in blocks] == [[0, 4], [2, 5]]
    # both members measured: a block of two test modes, no companion
    extra, blocks = cluster_slots(f, np.array([0, 1, 6]), np.ones(3, dtype=bool))
    assert extra.size == 0 and [b.tolist() for b in blocks] == [[0, 1]]


def test_companions_beyond_the_window_are_left_out_and_said(partially_measured_cross):
    model, problem, _, _ = partially_measured_cross
    narrow = ModalProblem(model, problem.measured, n_extra=0)  # as many window modes as test modes
    p0 = np.zeros(model.n_params)
    pairs, _ = narrow.pair(p0)
    assert narrow.jax_args(pairs, p0).phi_ref.shape[1] == narrow.n_slots  # no room for the companion
    assert np.all(np.isfinite(narrow.distance(p0, pairs)))
    assert any("do not all fit" in w for w in narrow.partial_cluster_warnings())
    assert not any("do not all fit" in w for w in problem.partial_cluster_warnings())
