"""The residuals' modes and their one derivative rule (`_tracked.py`) against independent references.

References: `jax.jacfwd` through `jnp.linalg.eigh` of the Cholesky-reduced
problem (plain autodiff, no custom rule), central differences of the same
eigensolve, and the per-parameter (products) form of the rule itself.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _frames import portal

from jaxupdate.modal._nelson import mode_subset
from jaxupdate.model._sparse import sparse_from_dense
from jaxupdate.model._frames import frame_affine_model
from jaxupdate.modal._tracked import assign_slots, tracked_modes

SENSORS = (1, 4, 7, 10, 13, 16, 20, 25, 30)
WINDOW = tuple(range(0, 9))
SLOT_MODES = (0, 1, 2, 3, 5)


@pytest.fixture(scope="module")
def setup():
    model = frame_affine_model(portal(4, pinned=True))
    p = jnp.asarray(np.random.default_rng(3).normal(0.0, 0.05, model.n_params))
    # kinds mixed: relative changes, point masses and springs (large values: scale them down)
    p = jnp.where(jnp.asarray([n.startswith(("mass", "spring")) for n in model.param_names]), 0.0, p)
    lam_w, phi_w = mode_subset(model, p, WINDOW, on_cluster="nan")
    phi_ref = phi_w[:, jnp.asarray(SLOT_MODES)]
    use = jnp.asarray([1.0, 1.0, 0.0, 1.0, 1.0])
    return model, p, phi_ref, use


def _eigh_reference(model, p, modes):
    """Eigenvalues and sensor rows of `modes` by plain `jnp.linalg.eigh` (autodiff through it)."""
    K, M = model.matrices(p)
    L = jnp.linalg.cholesky(M)
    Li = jax.scipy.linalg.solve_triangular(L, jnp.eye(L.shape[0]), lower=True)
    lam, v = jnp.linalg.eigh(Li @ K @ Li.T)
    phi = Li.T @ v[:, jnp.asarray(modes)]
    # our sign convention: the largest component positive
    k = jnp.argmax(jnp.abs(jax.lax.stop_gradient(phi)), axis=0)
    phi = phi * jnp.sign(phi[k, jnp.arange(phi.shape[1])])[None, :]
    # The eigenvalues as Rayleigh quotients of those vectors: second-order accurate in the
    # vectors, so the lowest eigenvalues keep their digits next to stiff axial modes
    # (eigh's own carry about eps * lambda_max of absolute error).
    rq = jnp.sum(phi * (K @ phi), axis=0) / jnp.sum(phi * (M @ phi), axis=0)
    return rq, phi[jnp.asarray(SENSORS)]


def _unused_zero(dz, use):
    """The rule's convention: an unused slot's sensor rows have a zero derivative (its solve is skipped)."""
    mask = (np.asarray(use) != 0).reshape((1, -1) + (1,) * (np.ndim(dz) - 2))
    return np.where(mask, dz, 0.0)


def _tracked(model, p, phi_ref, use, rule="directional", solver="auto"):
    lam, z, slots, flags = tracked_modes(model, p, phi_ref, use, window=WINDOW, sensors=SENSORS, rule=rule,
                                         solver=solver)
    return lam, z


@pytest.mark.parametrize("rule", ["directional", "products"])
@pytest.mark.parametrize("solver", ["host", "jax"])
def test_values_and_derivatives_match_autodiff_through_eigh(setup, rule, solver):
    model, p, phi_ref, use = setup
    lam, z = _tracked(model, p, phi_ref, use, rule, solver)
    lam_r, z_r = _eigh_reference(model, p, SLOT_MODES)
    np.testing.assert_allclose(lam, lam_r, rtol=1e-10)
    np.testing.assert_allclose(z, z_r, atol=1e-10 * float(jnp.max(jnp.abs(z_r))))
    (dlam, dz) = jax.jit(jax.jacfwd(lambda q: _tracked(model, q, phi_ref, use, rule, solver)))(p)
    (dlam_r, dz_r) = jax.jacfwd(lambda q: _eigh_reference(model, q, SLOT_MODES))(p)
    dz_r = _unused_zero(dz_r, use)
    np.testing.assert_allclose(dlam, dlam_r, atol=1e-9 * float(jnp.max(jnp.abs(dlam_r))))
    np.testing.assert_allclose(dz, dz_r, atol=1e-9 * float(jnp.max(jnp.abs(dz_r))))


def test_directional_derivative_matches_central_differences(setup):
    model, p, phi_ref, use = setup
    t = jnp.asarray(np.random.default_rng(5).normal(size=model.n_params))
    t = jnp.where(jnp.asarray([n.startswith(("mass", "spring")) for n in model.param_names]), 0.0, t)
    t = t / jnp.linalg.norm(t)
    _, (dlam, dz) = jax.jvp(lambda q: _tracked(model, q, phi_ref, use), (p,), (t,))
    # Five-point central differences (truncation O(h^4)) with a step large enough that the
    # eigensolve's round-off (about 1e-12 of the largest eigenvalue on the lowest ones) stays small.
    h = 3e-3

    def at(s):
        return _eigh_reference(model, p + s * t, SLOT_MODES)

    (l1, z1), (l2, z2), (l3, z3), (l4, z4) = at(h), at(-h), at(2 * h), at(-2 * h)
    fd_lam = (8.0 * (l1 - l2) - (l3 - l4)) / (12.0 * h)
    fd_z = _unused_zero((8.0 * (z1 - z2) - (z3 - z4)) / (12.0 * h), use)
    np.testing.assert_allclose(dlam, fd_lam, rtol=1e-7)
    np.testing.assert_allclose(dz, fd_z, atol=1e-7 * float(jnp.max(jnp.abs(dz))))


def test_vmap_over_parameter_sets(setup):
    model, p, phi_ref, use = setup
    ps = jnp.stack([p, 0.5 * p, -p])
    f = lambda q: _tracked(model, q, phi_ref, use)  # noqa: E731
    lam_b, z_b = jax.vmap(f)(ps)
    J_b = jax.vmap(jax.jacfwd(f))(ps)
    for i in range(3):
        lam, z = f(ps[i])
        np.testing.assert_allclose(lam_b[i], lam, rtol=1e-12)
        np.testing.assert_allclose(z_b[i], z, atol=1e-12)
        J = jax.jacfwd(f)(ps[i])
        np.testing.assert_allclose(J_b[0][i], J[0], atol=1e-9 * float(jnp.max(jnp.abs(J[0]))))


def test_sparse_model_gives_the_dense_answer(setup):
    model, p, phi_ref, use = setup
    sparse = sparse_from_dense(model)
    dense = jax.jacfwd(lambda q: _tracked(model, q, phi_ref, use))(p)
    sp = jax.jacfwd(lambda q: _tracked(sparse, q, phi_ref, use))(p)
    for a, b in zip(dense, sp):
        np.testing.assert_allclose(b, a, atol=1e-9 * float(jnp.max(jnp.abs(a))))


def test_slots_follow_their_modes_and_stay_one_to_one(setup):
    model, p, phi_ref, use = setup
    # references given in shuffled order are tracked to the same modes, permuted
    perm = np.array([3, 0, 4, 1, 2])
    _, _, slots, _ = tracked_modes(model, p, phi_ref[:, perm], use[perm], window=WINDOW, sensors=SENSORS)
    assert list(np.asarray(slots)) == [SLOT_MODES[i] for i in perm]
    # three mixed references: a per-row argmax would give [2, 0, 2]
    overlap = np.array([[0.1, 0.3, 0.6, 0.0], [0.7, 0.2, 0.1, 0.0], [0.0, 0.45, 0.55, 0.0]])
    assert list(np.argmax(overlap, axis=1)) == [2, 0, 2]
    out = assign_slots(overlap, np.ones(3))
    assert sorted(out.tolist()) == sorted(set(out.tolist()))
    assert out.tolist() == [2, 0, 1]  # total 0.6 + 0.7 + 0.45 is the largest one-to-one overlap
    # an unused slot never takes a used slot's mode
    out = assign_slots(np.array([[0.9, 0.1, 0.0], [0.95, 0.0, 0.05]]), np.array([0.0, 1.0]))
    assert out.tolist() == [1, 0]
    # NaN overlaps rank last
    out = assign_slots(np.array([[np.nan, 0.2], [0.3, 0.1]]), np.ones(2))
    assert out.tolist() == [1, 0]


@pytest.mark.parametrize("sparse,solver", [(False, "auto"), (True, "auto"), (False, "jax")])
def test_active_parameters_give_the_full_rule_on_their_tangents(setup, sparse, solver):
    # A fit's tangents live on its own parameters: with `active` the rule takes
    # the forward form on their directions only, and must give the reference
    # derivative (jacfwd through eigh) there, on the host solvers and in JAX;
    # a padding index stands for none.
    model, p, phi_ref, use = setup
    m = sparse_from_dense(model) if sparse else model
    idx = jnp.asarray([2, 7, 11, model.n_params, model.n_params], dtype=jnp.int32)
    theta = jnp.asarray([0.01, -0.02, 0.03, 0.5, 0.5])

    def fit_space(tracked):
        return lambda th: tracked(p.at[idx].add(th, mode="drop"))

    def ours(q):
        lam, z, _, _ = tracked_modes(m, q, phi_ref, use, window=WINDOW, sensors=SENSORS, active=idx, solver=solver)
        return lam, z

    dlam, dz = jax.jit(jax.jacfwd(fit_space(ours)))(theta)
    dlam_r, dz_r = jax.jacfwd(fit_space(lambda q: _eigh_reference(model, q, SLOT_MODES)))(theta)
    dz_r = _unused_zero(dz_r, use)
    np.testing.assert_allclose(dlam, dlam_r, atol=1e-9 * float(jnp.max(jnp.abs(dlam_r))))
    np.testing.assert_allclose(dz, dz_r, atol=1e-9 * float(jnp.max(jnp.abs(dz_r))))
    assert float(jnp.max(jnp.abs(dz[..., 3:]))) == 0.0  # the padding columns
