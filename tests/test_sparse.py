import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import scipy.linalg  # noqa: E402
import scipy.sparse  # noqa: E402
import scipy.sparse.csgraph  # noqa: E402

from jaxupdate.updating._batch import batched_fit, batched_sensitivity  # noqa: E402
from jaxupdate.linalg._host import DenseProblem, band_plan  # noqa: E402
from jaxupdate.modal._nelson import mode_subset  # noqa: E402
from jaxupdate.modal._sensitivity import scipy_modes, sensitivity_array, sensitivity_matrix, sensor_indices  # noqa: E402
from jaxupdate.model._sparse import SparseAffineModel, sparse_from_dense
from jaxupdate.model._frames import select_model, sparse_frame_affine_model
from jaxupdate.model._frames import frame_affine_model  # noqa: E402

from _frames import beam, portal  # noqa: E402

TOL = 1e-8


def rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return np.max(np.abs(a - b)) / np.max(np.abs(b))


@pytest.fixture(scope="module")
def portal_pair():
    spec = portal(4)
    return frame_affine_model(spec, kinds=("EA", "EI", "rhoA", "mass")), sparse_frame_affine_model(
        spec, kinds=("EA", "EI", "rhoA", "mass")
    )


def test_sparse_assembly_matches_dense(portal_pair):
    dense, sparse = portal_pair
    assert isinstance(sparse, SparseAffineModel) and sparse.n_dof == dense.n_dof
    K, M = sparse.matrices_sparse()
    np.testing.assert_allclose(K.toarray(), np.asarray(dense.K0), rtol=0, atol=1e-12 * np.abs(dense.K0).max())
    np.testing.assert_allclose(M.toarray(), np.asarray(dense.M0), rtol=0, atol=1e-12 * np.abs(dense.M0).max())
    assert sparse.param_names == dense.param_names and sparse.expected_rigid == dense.expected_rigid
    p = np.random.default_rng(0).uniform(-0.2, 0.2, dense.n_params)
    Kp, Mp = sparse.matrices_sparse(p)
    Kd, Md = (np.asarray(a) for a in dense.matrices(jnp.asarray(p)))
    np.testing.assert_allclose(Kp.toarray(), Kd, atol=1e-12 * np.abs(Kd).max())
    np.testing.assert_allclose(Mp.toarray(), Md, atol=1e-12 * np.abs(Md).max())
    x = jnp.asarray(np.random.default_rng(1).standard_normal((dense.n_dof, 3)))
    np.testing.assert_allclose(sparse.mass_times(jnp.asarray(p), x), Md @ np.asarray(x), rtol=1e-12, atol=1e-12)


def test_dense_and_sparse_agree(portal_pair):
    dense, sparse = portal_pair
    p = jnp.asarray(np.random.default_rng(2).uniform(-0.1, 0.1, dense.n_params))
    modes, sensors = (0, 1, 2, 3, 4), tuple(range(0, dense.n_dof, 5))
    S_d = sensitivity_matrix(dense, p, modes, sensors, "jacfwd")
    S_s = sensitivity_matrix(sparse, p, modes, sensors)
    assert S_s.result == "ok" and S_s.stats["n_rigid"] == 0
    np.testing.assert_allclose(S_s.eigenvalues, S_d.eigenvalues, rtol=1e-10)
    assert rel(S_s.S, S_d.S) < TOL
    assert rel(sensitivity_array(sparse, p, modes, sensors), S_d.S) < TOL
    with pytest.raises(ValueError, match="sparse"):
        sensitivity_matrix(sparse, p, modes, sensors, "modal")


def test_free_free_and_massless_sparse(garteur):
    # the bundled frame is free-free (negative shift); a lumped beam has massless rotations
    sm = sparse_from_dense(garteur)
    modes, sensors = tuple(range(3, 9)), tuple(range(0, garteur.n_dof, 7))
    a = sensitivity_matrix(sm, None, modes, sensors)
    b = sensitivity_matrix(garteur, None, modes, sensors, solver="jax")
    assert a.stats["n_rigid"] == 3 and rel(a.S, b.S) < TOL
    lumped = frame_affine_model(beam(12, supports=((1, ("ux", "uy", "rz")),), mass="lumped"), kinds=("EI", "rhoA"))
    assert lumped.massless
    sl = sparse_from_dense(lumped)
    assert sl.massless == lumped.massless
    modes, sensors = (0, 1, 2, 3), tuple(range(0, lumped.n_dof, 2))
    assert rel(sensitivity_matrix(sl, None, modes, sensors).S, sensitivity_matrix(lumped, None, modes, sensors).S) < TOL


def test_mode_subset_rule_on_sparse(portal_pair):
    dense, sparse = portal_pair
    # random p: the symmetric portal has antisymmetric modes whose largest components tie in size
    p = jnp.asarray(np.random.default_rng(5).uniform(-0.1, 0.1, dense.n_params))
    f = lambda m: lambda q: mode_subset(m, q, (1, 3))
    (ld, pd), (ls, ps) = f(dense)(p), f(sparse)(p)
    np.testing.assert_allclose(ls, ld, rtol=1e-10)
    np.testing.assert_allclose(ps, pd, atol=1e-9 * np.abs(pd).max())
    Jd, Js = jax.jacfwd(f(dense))(p), jax.jit(jax.jacfwd(f(sparse)))(p)
    assert rel(Js[0], Jd[0]) < TOL and rel(Js[1], Jd[1]) < TOL


def test_host_and_jax_solvers_agree(garteur):
    from jaxupdate.examples.garteur import garteur_sensors

    sensors, modes = sensor_indices(garteur, garteur_sensors()), tuple(range(3, 12))
    p = jnp.asarray(np.random.default_rng(3).uniform(-0.1, 0.1, garteur.n_params))
    host = sensitivity_array(garteur, p, modes, sensors, solver="host")
    jit_host = jax.jit(lambda q: sensitivity_array(garteur, q, modes, sensors, solver="host"))(p)
    ref = sensitivity_array(garteur, p, modes, sensors, solver="jax")
    assert rel(host, ref) < TOL and rel(jit_host, ref) < TOL
    # the banded plan: RCM gives a narrow band on the frame
    K, M = (np.asarray(a) for a in garteur.matrices())
    plan = band_plan(K, M)
    mask = (K != 0) | (M != 0)
    r, c = np.nonzero(mask)
    rcm = np.asarray(scipy.sparse.csgraph.reverse_cuthill_mckee(scipy.sparse.csr_matrix(mask), symmetric_mode=True))
    inv = np.argsort(rcm)
    assert plan.banded and plan.b <= np.max(np.abs(inv[r] - inv[c])) and plan.b <= 17  # scipy's RCM: 22
    assert sorted(plan.perm) == list(range(K.shape[0])) and np.max(np.abs(plan.inv[r] - plan.inv[c])) == plan.b
    lam, phi, scale = DenseProblem(K, M).eigs(12)
    np.testing.assert_allclose(lam[3:], scipy.linalg.eigh(K, M, subset_by_index=[3, 11])[0], rtol=1e-10)
    assert scale <= 1.0001 * scipy.linalg.eigh(K, M, eigvals_only=True)[-1]  # a lower bound of lambda_max


def test_band_ordering_of_a_pattern_with_two_components():
    # Cuthill-McKee from one vertex cannot reach a second component: scipy's
    # ordering (which handles components) is kept, and it is a permutation.
    from jaxupdate.linalg._host import band_ordering

    n = 12
    mask = np.eye(n, dtype=bool)
    for i in range(5):
        mask[i, i + 1] = mask[i + 1, i] = True
    for i in range(6, n - 1):
        mask[i, i + 1] = mask[i + 1, i] = True
    perm, b = band_ordering(mask)
    assert sorted(perm) == list(range(n)) and b == 1
    # above BAND_SEARCH vertices only candidate starts are tried: a 21 x 21 grid
    m = 21
    grid = np.eye(m * m, dtype=bool)
    for i in range(m):
        for j in range(m):
            k = i * m + j
            if j + 1 < m:
                grid[k, k + 1] = grid[k + 1, k] = True
            if i + 1 < m:
                grid[k, k + m] = grid[k + m, k] = True
    perm, b = band_ordering(grid)
    rcm = np.asarray(scipy.sparse.csgraph.reverse_cuthill_mckee(scipy.sparse.csr_matrix(grid), symmetric_mode=True))
    r, c = np.nonzero(grid)
    inv = np.argsort(rcm)
    assert sorted(perm) == list(range(m * m)) and b <= np.max(np.abs(inv[r] - inv[c])) and b >= m


def test_batched_sensitivity_and_fit(portal_pair):
    dense, sparse = portal_pair
    rng = np.random.default_rng(4)
    P = jnp.asarray(rng.uniform(-0.1, 0.1, (3, dense.n_params)))
    modes, sensors = (0, 1, 2, 3), tuple(range(0, dense.n_dof, 3))
    Sb = batched_sensitivity(sparse, P, modes, sensors)
    for k in range(3):
        assert rel(Sb[k], sensitivity_array(dense, P[k], modes, sensors)) < TOL
    # fits of noisy realizations around a true parameter vector: a few parameters, many data
    model = frame_affine_model(portal(4), params=["C1.EI", "C2.EI", "B1.EI"])
    truth = np.array([0.1, -0.15, 0.05])
    lam, phi = scipy_modes(model, truth)
    modes = (0, 1, 2, 3, 4)
    sensors = tuple(range(0, model.n_dof, 2))
    R = 4
    noise = 1e-4
    lam_m = lam[list(modes)][None] * (1 + noise * rng.uniform(-1, 1, (R, len(modes))))
    z = phi[np.ix_(sensors, modes)]
    z_m = z[None] + noise * np.abs(z).max() * rng.uniform(-1, 1, (R,) + z.shape)
    fitted = np.asarray(batched_fit(model, lam_m, z_m, modes, sensors, steps=10))
    assert fitted.shape == (R, model.n_params)
    np.testing.assert_allclose(fitted, np.broadcast_to(truth, fitted.shape), atol=2e-2 * np.abs(truth).max())
    exact = np.asarray(batched_fit(model, lam[list(modes)][None], z[None], modes, sensors, steps=12))
    np.testing.assert_allclose(exact[0], truth, atol=1e-7)


def test_select_model_threshold():
    spec = portal(4)
    assert select_model(spec, kinds=("EI",)).dense
    assert not select_model(spec, kinds=("EI",), threshold=10).dense


def test_sign_convention_ties_agree_across_solvers(portal_pair):
    # the symmetric portal's antisymmetric modes have two equal and opposite largest components:
    # every eigensolver must give the same sign (else S from one path and modes from another disagree)
    dense, sparse = portal_pair
    p = jnp.zeros(dense.n_params)
    modes, sensors = tuple(range(8)), tuple(range(dense.n_dof))
    ref = sensitivity_matrix(dense, p, modes, sensors, "jacfwd", throw=False)
    for model, solver in ((dense, "host"), (dense, "jax"), (sparse, "auto")):
        r = sensitivity_matrix(model, p, modes, sensors, solver=solver, throw=False)
        np.testing.assert_allclose(r.shapes, ref.shapes, atol=1e-9 * np.abs(ref.shapes).max())
        ok = ~np.isnan(r.S).any(axis=1)
        assert rel(r.S[ok], ref.S[ok]) < TOL


def test_sparse_and_dense_modal_analysis_count_rigid_modes_by_one_rule(garteur):
    # One rigid-body tolerance (RIGID_RTOL) on both paths; the sparse one against
    # a lower bound of lambda_max that needs no eigensolve.
    from jaxupdate.modal._analysis import modal_analysis

    sm = sparse_from_dense(garteur)
    for count in (1, 6):
        s, d = modal_analysis(sm, count=count), modal_analysis(garteur, count=count)
        assert s.n_rigid == d.n_rigid == 3
        np.testing.assert_allclose(s.elastic_eigenvalues, d.elastic_eigenvalues, rtol=1e-8)


def test_plane_frame_with_releases_and_joints_is_assembled_sparse(monkeypatch):
    # A pinned beam end, a releases spring and joint candidates: the sparse path builds the same K(p), M(p)
    # as the dense `frame_affine_model` from coordinate lists (no dense n x n on the way: the old route
    # through `sparse_from_dense` is shut), and the same frequencies
    import dataclasses

    import jaxupdate.model._sparse as sparse_module
    from jaxupdate.model._frame import validate
    from jaxupdate.modal._analysis import modal_analysis

    base = portal(4, pinned=True)
    spec = validate(dataclasses.replace(base, releases=((5, "i", ("rz",), None), (8, "j", ("rz",), 3.0e6))))
    kinds = ("EA", "EI", "rhoA", "mass", "spring", "joint")
    dense = frame_affine_model(spec, kinds=kinds)
    monkeypatch.setattr(sparse_module, "sparse_from_dense", lambda *a: pytest.fail("densified"))
    sparse = sparse_frame_affine_model(spec, kinds=kinds)
    assert isinstance(sparse, SparseAffineModel) and sparse.param_names == dense.param_names
    assert any(n.startswith("joint.") for n in dense.param_names) and sparse.dof_labels == dense.dof_labels
    p = np.random.default_rng(5).uniform(-0.3, 0.3, dense.n_params)
    Kp, Mp = sparse.matrices_sparse(p)
    Kd, Md = (np.asarray(a) for a in dense.matrices(jnp.asarray(p)))
    np.testing.assert_allclose(Kp.toarray(), Kd, rtol=0, atol=1e-13 * np.abs(Kd).max())
    np.testing.assert_allclose(Mp.toarray(), Md, rtol=0, atol=1e-13 * np.abs(Md).max())
    # the joint DOFs carry the element end's inertia; the rigid candidates are the stiff ones
    assert sparse.massless == dense.massless == tuple(int(i) for i in np.nonzero(np.diag(Md) == 0.0)[0])
    assert sparse.stiff == dense.stiff and len(sparse.stiff) == sum(n.startswith("joint.") for n in dense.param_names)
    for q in (None, p):
        s, d = modal_analysis(sparse, q, count=8), modal_analysis(dense, q, count=8)
        np.testing.assert_allclose(s.elastic_frequencies_hz, d.elastic_frequencies_hz, rtol=1e-10)
    # parameters without a joint, releases only: the same route
    plain = sparse_frame_affine_model(spec, params=["C1.EI", "mass.2"])
    np.testing.assert_allclose(modal_analysis(plain, count=6).elastic_frequencies_hz,
                               modal_analysis(frame_affine_model(spec, params=["C1.EI", "mass.2"]),
                                              count=6).elastic_frequencies_hz, rtol=1e-10)
