import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from jaxupdate.model._affine import coo_from_dense, make_affine  # noqa: E402
from jaxupdate.base._errors import NumericalError  # noqa: E402
from jaxupdate.model._frame import FrameSpec, validate  # noqa: E402
from jaxupdate.modal._nelson import cluster_flags, mode_derivatives, mode_subset  # noqa: E402
from jaxupdate.modal._sensitivity import (  # noqa: E402
    _scipy_eigh,
    residual_vector,
    scipy_modes,
    sensitivity_array,
    sensitivity_matrix,
    sensor_indices,
)
from jaxupdate.model._frames import frame_affine_model  # noqa: E402

TOL = 1e-7
STEEL = {"s": {"E": 2.1e11, "rho": 7850.0}}
SECTION = {"c": {"A": 6e-3, "I": 7.56e-6}}


# ---------------------------------------------------------------------------
# helpers and models
# ---------------------------------------------------------------------------


def blockwise_rel(a, b, n_modes, n_sensors):
    """Largest relative difference over the blocks of S (each mode's shape rows; the eigenvalue rows).

    A mode that hardly moves at the sensors (an axial mode seen by transverse
    sensors) is measured against 1e-3 of the largest shape derivative, not
    against its own rounding noise.
    """
    a, b = np.asarray(a), np.asarray(b)
    worst = 0.0
    floor = 1e-3 * np.max(np.abs(b[: n_modes * n_sensors]))
    for r in range(n_modes):
        sl = slice(r * n_sensors, (r + 1) * n_sensors)
        worst = max(worst, np.max(np.abs(a[sl] - b[sl])) / max(np.max(np.abs(b[sl])), floor))
    ev = slice(n_modes * n_sensors, None)
    return max(worst, np.max(np.abs(a[ev] - b[ev])) / np.max(np.abs(b[ev])))


def fd_richardson(model, p, modes, sensors, h=1e-2):
    """Sixth-order central differences on scipy (Richardson over steps h, h/2, h/4).

    Plain central differences stall near 1e-7 here: the eigenvalues carry
    absolute errors of about eps * lambda_max, which a small step amplifies;
    extrapolation allows a large step.
    """
    d = [sensitivity_matrix(model, p, modes, sensors, "fd", fd_step=h / 2**k).S for k in range(3)]
    r1, r2 = (4 * d[1] - d[0]) / 3, (4 * d[2] - d[1]) / 3
    return (16 * r2 - r1) / 15


def fd_columns(model, modes, sensors, cols, h=1e-2):
    """Columns `cols` of S by the sixth-order differences of `fd_richardson`, on scipy subsets."""
    K, M = (np.asarray(a) for a in model.matrices())
    w, s = list(modes), list(sensor_indices(model, sensors))
    _, f0 = _scipy_eigh(K, M, model.massless, (0, max(w)))

    def aligned(f):
        # the sign of the nominal shape (the convention the derivative continues), not the perturbed one's own:
        # where two components of opposite sign tie for the largest (a floor's corners in torsion, read by
        # rigid-link observers), the perturbed shapes' own signs flip between +h and -h
        return f * np.where(np.sum(f * f0, axis=0) < 0.0, -1.0, 1.0)[None, :]

    out = np.empty((len(w) * (len(s) + 1), len(cols)))
    for c, j in enumerate(cols):
        Kj, Mj = model.influence_dense(j)
        d = []
        for k in range(3):
            step = h / 2**k
            lp, fp = _scipy_eigh(K + step * Kj, M + step * Mj, model.massless, (0, max(w)))
            lm, fm = _scipy_eigh(K - step * Kj, M - step * Mj, model.massless, (0, max(w)))
            fp, fm = aligned(fp), aligned(fm)
            dz = (fp[np.ix_(s, w)] - fm[np.ix_(s, w)]).T.ravel()
            d.append(np.concatenate([dz, lp[w] - lm[w]]) / (2 * step))
        r1, r2 = (4 * d[1] - d[0]) / 3, (4 * d[2] - d[1]) / 3
        out[:, c] = (16 * r2 - r1) / 15
    return out


def random_model(seed, n=14, n_par=6, mass_params=True):
    rng = np.random.default_rng(seed)

    def spd(k):
        a = rng.standard_normal((k, k))
        return a @ a.T + k * np.eye(k)

    entries = []
    for j in range(n_par):
        d = np.sort(rng.choice(n, 4, replace=False))
        kb = spd(4) / 4
        mb = (spd(4) / 40) if (mass_params and j % 2) else np.zeros((4, 4))
        entries.append((np.repeat(d, 4), np.tile(d, 4), kb.ravel(), mb.ravel()))
    return make_affine(spd(n), spd(n) / n, entries, [f"p{j}" for j in range(n_par)], [f"{i + 1}:ux" for i in range(n)])


def beam_spec(ne=12, mass="consistent", springs=(), point_masses=(), supports=((1, ("ux", "uy", "rz")),)):
    nodes = tuple((i + 1, 1.0 * i / ne, 0.0) for i in range(ne + 1))
    els = tuple((i + 1, i + 1, i + 2, "s", "c") for i in range(ne))
    half = ne // 2
    return validate(
        FrameSpec(
            name="beam",
            mass=mass,
            materials=STEEL,
            sections=SECTION,
            nodes=nodes,
            elements=els,
            supports=supports,
            springs=springs,
            point_masses=point_masses,
            subdomains={"a": tuple(range(1, half + 1)), "b": tuple(range(half + 1, ne + 1))},
        )
    )


def cross_spec(n_arm=3):
    """Four identical arms from a free centre node, clamped at their tips (C4 symmetric)."""
    nodes = [(1, 0.0, 0.0)]
    els, subs, tips = [], {}, []
    nid, eid = 1, 0
    for arm, (dx, dy) in enumerate(((1, 0), (0, 1), (-1, 0), (0, -1))):
        prev = 1
        ids = []
        for k in range(1, n_arm + 1):
            nid += 1
            nodes.append((nid, dx * k / n_arm, dy * k / n_arm))
            eid += 1
            els.append((eid, prev, nid, "s", "c"))
            ids.append(eid)
            prev = nid
        tips.append((prev, ("ux", "uy", "rz")))
        subs[f"arm{arm}"] = tuple(ids)
    return validate(
        FrameSpec(
            name="cross",
            mass="consistent",
            materials=STEEL,
            sections=SECTION,
            nodes=tuple(nodes),
            elements=tuple(els),
            supports=tuple(tips),
            subdomains=subs,
        )
    )


def all_three(model, p, modes, sensors):
    out = {m: sensitivity_matrix(model, p, modes, sensors, m) for m in ("nelson", "jacfwd", "modal")}
    for r in out.values():
        assert r.result == "ok" and np.all(np.isfinite(r.S))
    return out


# ---------------------------------------------------------------------------
# fixtures (compiled objects shared per module)
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def rand():
    return random_model(0)


@pytest.fixture(scope="module")
def beam():
    return frame_affine_model(beam_spec(), kinds=("EA", "EI", "rhoA"))


@pytest.fixture(scope="module")
def lumped_beam():
    return frame_affine_model(beam_spec(mass="lumped"), kinds=("EI", "rhoA", "mass"))


# ---------------------------------------------------------------------------
# agreement of the three ways and finite differences
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1])
def test_random_spd_agree(seed):
    model = random_model(seed)
    p = jnp.asarray(np.random.default_rng(seed + 10).uniform(-0.2, 0.2, model.n_params))
    modes, sensors = (0, 2, 3, 6), (0, 3, 5, 8, 11)
    out = all_three(model, p, modes, sensors)
    ref = out["jacfwd"].S
    for m in ("nelson", "modal"):
        assert blockwise_rel(out[m].S, ref, len(modes), len(sensors)) < TOL
    assert blockwise_rel(fd_richardson(model, p, modes, sensors), ref, len(modes), len(sensors)) < TOL
    assert out["nelson"].row_labels[0] == "phi[0]@1:ux" and out["nelson"].row_labels[-1] == "lambda[6]"


def test_jacfwd_of_mode_subset_is_nelson(rand):
    p = jnp.full(rand.n_params, 0.05)
    which = (1, 4)
    dlam, dphi = jax.jacfwd(lambda q: mode_subset(rand, q, which))(p)
    lam, phi, dl, dp, flags, _ = mode_derivatives(rand, p, which)
    np.testing.assert_allclose(dlam, dl, rtol=1e-12, atol=0)
    np.testing.assert_allclose(dphi, dp, rtol=1e-10, atol=1e-14)
    assert not np.any(flags)

    def reference(q):
        from jaxupdate.linalg._eigen import condensed_eigh

        lam_all, phi_all = condensed_eigh(*rand.matrices(q), rand.massless)
        return lam_all[jnp.asarray(which)], phi_all[:, jnp.asarray(which)]

    # reverse mode works too (the rule is linear in the tangent)
    obj = lambda f: lambda q: jnp.sum(f(q)[1] ** 2 * jnp.arange(rand.n_dof)[:, None]) + jnp.sum(jnp.sqrt(f(q)[0]))
    g = jax.jit(jax.grad(obj(lambda q: mode_subset(rand, q, which))))(p)
    np.testing.assert_allclose(g, jax.jit(jax.grad(obj(reference)))(p), rtol=1e-9)


def test_frame_agree_with_fd(beam):
    modes, sensors = (0, 1, 2, 3, 4), tuple(range(1, beam.n_dof, 4))
    out = all_three(beam, None, modes, sensors)
    ref = out["jacfwd"].S
    for m in ("nelson", "modal"):
        assert blockwise_rel(out[m].S, ref, len(modes), len(sensors)) < TOL
    assert blockwise_rel(fd_richardson(beam, None, modes, sensors), ref, len(modes), len(sensors)) < TOL
    np.testing.assert_allclose(sensitivity_array(beam, jnp.zeros(beam.n_params), modes, sensors), out["nelson"].S)


def test_lumped_massless_rotations(lumped_beam):
    model = lumped_beam
    assert len(model.massless) > 0  # the rotations carry no mass
    modes, sensors = (0, 1, 2, 3), tuple(range(1, model.n_dof, 3))  # uy: bending modes
    # Nelson on the full (K, M) with singular M: check that some mode is pinned at a massless DOF
    _, phi = scipy_modes(model)
    pins = np.argmax(np.abs(phi[:, list(modes)]), axis=0)
    assert set(pins.tolist()) & set(model.massless)
    out = all_three(model, None, modes, sensors)
    ref = out["jacfwd"].S
    for m in ("nelson", "modal"):
        assert blockwise_rel(out[m].S, ref, len(modes), len(sensors)) < TOL
    assert blockwise_rel(fd_richardson(model, None, modes, sensors), ref, len(modes), len(sensors)) < TOL
    # the massless DOFs' shape derivatives too (the modal method's static correction)
    rot = tuple(model.massless[::3])
    a = sensitivity_matrix(model, None, modes, rot, "modal").S
    b = sensitivity_matrix(model, None, modes, rot, "nelson").S
    assert blockwise_rel(a, b, len(modes), len(rot)) < TOL


def test_extension_parameters():
    spec = beam_spec(
        ne=10,
        supports=((1, ("ux", "uy")),),
        springs=((1, "rz", 2e5), (11, "uy", 1e5)),
        point_masses=((6, 3.0), (11, 1.5)),
    )
    names = ["a.EI", "b.EI", "mass.6", "mass.11", "spring.1.rz", "spring.11.uy"]
    model = frame_affine_model(spec, params=names)
    p = jnp.asarray([0.1, -0.1, 0.3, 0.2, -0.2, 0.1])
    modes, sensors = (0, 1, 2, 3), ("6:uy", "11:uy", (4, "uy"), "8:ux")
    out = all_three(model, p, modes, sensors)
    ref = out["jacfwd"].S
    for m in ("nelson", "modal"):
        assert blockwise_rel(out[m].S, ref, len(modes), len(sensors)) < TOL
    assert blockwise_rel(fd_richardson(model, p, modes, sensors), ref, len(modes), len(sensors)) < TOL
    ev = out["nelson"].eigenvalue_rows
    assert np.all(ev[:, 2:4] <= 0) and np.all(ev[:, 4:] >= 0)  # masses lower, springs raise eigenvalues


# ---------------------------------------------------------------------------
# identities
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("which_model", ["random", "lumped"])
def test_scaling_identities(which_model, rand, lumped_beam):
    base = rand if which_model == "random" else lumped_beam
    K0, M0 = (np.asarray(a) for a in base.matrices())
    rows, cols, kv, mv = coo_from_dense([K0, np.zeros_like(K0)], [np.zeros_like(M0), M0])
    model = make_affine(K0, M0, [(rows[j], cols[j], kv[j], mv[j]) for j in range(2)], ["k", "m"], base.dof_labels)
    modes = (0, 1, 3)
    sensors = tuple(range(model.n_dof))
    for method in ("nelson", "modal", "jacfwd"):
        r = sensitivity_matrix(model, None, modes, sensors, method)
        lam = r.eigenvalues
        np.testing.assert_allclose(r.eigenvalue_rows[:, 0], lam, rtol=1e-10)
        np.testing.assert_allclose(r.eigenvalue_rows[:, 1], -lam, rtol=1e-10)
        dphi = r.shape_rows.reshape(len(modes), len(sensors), 2)
        scale = np.max(np.abs(r.shapes))
        assert np.max(np.abs(dphi[:, :, 0])) < 1e-9 * scale
        np.testing.assert_allclose(dphi[:, :, 1].T, -0.5 * r.shapes, atol=1e-9 * scale)


def test_subdomain_eigenvalue_derivatives_sum_to_lambda(beam):
    # EA and EI of every subdomain sum to K (no springs): sum_j dlambda/dk_j = lambda at p = 0
    model = frame_affine_model(beam_spec(), kinds=("EA", "EI"))
    K0 = np.asarray(model.K0)
    total = sum(model.influence_dense(j)[0] for j in range(model.n_params))
    np.testing.assert_allclose(total, K0, atol=1e-9 * np.abs(K0).max())
    r = sensitivity_matrix(model, None, (0, 1, 2, 3, 4, 5), (0,))
    # eigh's eigenvalues carry absolute errors of about eps * lambda_max
    np.testing.assert_allclose(r.eigenvalue_rows.sum(axis=1), r.eigenvalues, rtol=1e-8)


# ---------------------------------------------------------------------------
# repeated eigenvalues
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cross():
    model = frame_affine_model(cross_spec(), kinds=("EI",))
    lam, _ = scipy_modes(model)
    pairs = [i for i in range(8) if abs(lam[i + 1] - lam[i]) < 1e-9 * lam[i]]
    assert pairs, "the C4-symmetric cross should have repeated eigenvalues"
    return model, lam, pairs[0]


def test_repeated_modes_diagnosed(cross):
    model, lam, i = cross
    modes, sensors = (i, i + 1), tuple(range(model.n_dof))
    with pytest.raises(NumericalError, match="cluster"):
        sensitivity_matrix(model, None, modes, sensors)
    with pytest.warns(RuntimeWarning, match="cluster"):
        r = sensitivity_matrix(model, None, modes, sensors, throw=False)
    assert r.result == "cluster" and r.clusters == ((i, i + 1),)
    assert np.all(np.isnan(r.shape_rows)) and np.all(np.isfinite(r.eigenvalue_rows))
    assert not np.any(np.isinf(r.S))
    # adjacent-basis eigenvalue derivatives = one-sided differences of the sorted eigenvalues
    h = 1e-7
    for j in range(model.n_params):
        e = np.zeros(model.n_params)
        e[j] = h
        lp, _ = scipy_modes(model, e)
        fd = (lp[[i, i + 1]] - lam[[i, i + 1]]) / h
        np.testing.assert_allclose(r.eigenvalue_rows[:, j], fd, rtol=1e-5, atol=1e-5 * np.abs(fd).max())
    # the modal method agrees with Nelson's adjacent basis
    with pytest.warns(RuntimeWarning, match="cluster"):
        rm = sensitivity_matrix(model, None, modes, sensors, "modal", throw=False)
    scale = np.abs(r.eigenvalue_rows).max()
    np.testing.assert_allclose(rm.eigenvalue_rows, r.eigenvalue_rows, rtol=1e-9, atol=1e-13 * scale)
    # a mode outside the cluster is unaffected in the same call
    r2 = sensitivity_matrix(model, None, (i + 2,), sensors)
    assert r2.result == "ok" and np.all(np.isfinite(r2.S))


def test_repeated_modes_in_jacfwd(cross):
    model, _, i = cross
    p = jnp.zeros(model.n_params)
    flags = cluster_flags(jnp.asarray(scipy_modes(model)[0]), (i, i + 1, i + 2))
    assert flags.tolist() == [True, True, False]
    # eigenvalue derivatives alone are fine under jit with the default on_cluster="raise"
    dlam = jax.jit(jax.jacfwd(lambda q: mode_subset(model, q, (i, i + 1))[0]))(p)
    assert np.all(np.isfinite(dlam))
    # using eigenvector derivatives there raises a clear error, never a silent NaN
    with pytest.raises(eqx.EquinoxRuntimeError, match="cluster"):
        jax.block_until_ready(jax.jacfwd(lambda q: mode_subset(model, q, (i, i + 1))[1])(p))
    dphi = jax.jacfwd(lambda q: mode_subset(model, q, (i, i + 1, i + 2), on_cluster="nan")[1])(p)
    assert np.all(np.isnan(dphi[:, :2])) and np.all(np.isfinite(dphi[:, 2]))


def test_host_fast_path_on_a_cluster(cross):
    # sensitivity_array forms S on the host unless a wanted mode is in a cluster;
    # there it falls back to the adjacent-basis rows (shape rows NaN), and the
    # host's cluster test (numpy) says what the JAX one says.
    model, lam, i = cross
    modes, sensors = (i, i + 1, i + 2), tuple(range(0, model.n_dof, 2))
    for which in [(i, i + 1, i + 2), (i + 2,)]:
        assert cluster_flags(lam, which, xp=np).tolist() == cluster_flags(jnp.asarray(lam), which).tolist()
    S = np.asarray(sensitivity_array(model, jnp.zeros(model.n_params), modes, sensors))
    with pytest.warns(RuntimeWarning, match="cluster"):
        ref = sensitivity_matrix(model, None, modes, sensors, throw=False)
    ns = len(sensors)
    assert np.all(np.isnan(S[: 2 * ns])) and np.all(np.isfinite(S[2 * ns :]))
    np.testing.assert_allclose(S[2 * ns :], ref.S[2 * ns :], rtol=1e-12, atol=1e-12 * np.abs(ref.S[3 * ns :]).max())


def test_rigid_modes_refused():
    spec = beam_spec(ne=6, supports=())
    model = frame_affine_model(spec, kinds=("EI",))
    with pytest.raises(ValueError, match="rigid-body"):
        sensitivity_matrix(model, None, (0, 3), (0, 1))
    r = sensitivity_matrix(model, None, (3, 4), (0, 1, 2))
    assert r.stats["n_rigid"] == 3 and r.result == "ok"


# ---------------------------------------------------------------------------
# the residual b
# ---------------------------------------------------------------------------


def test_residual_linearizes(beam):
    modes, sensors = (0, 1, 2), tuple(range(2, beam.n_dof, 5))
    r = sensitivity_matrix(beam, None, modes, sensors)
    assert np.allclose(r.residual(r.eigenvalues, 2.5 * r.shapes), 0.0)  # measured shapes at another scale
    dp = 1e-4 * np.random.default_rng(3).standard_normal(beam.n_params)
    lam, phi = scipy_modes(beam, dp)
    b = r.residual(lam[list(modes)], -3.0 * phi[np.ix_(sensors, modes)])
    lin = r.S @ dp
    assert np.linalg.norm(b - lin) < 1e-3 * np.linalg.norm(lin)
    assert b.shape == (len(r.row_labels),)
    with pytest.raises(ValueError, match="do not match"):
        residual_vector(r.eigenvalues, r.shapes, lam[:2], phi[np.ix_(sensors, modes)])


def test_bad_arguments(beam):
    with pytest.raises(ValueError, match="method"):
        sensitivity_matrix(beam, None, (0,), (0,), "adjoint")
    with pytest.raises(ValueError, match="sensors"):
        sensitivity_matrix(beam, None, (0,), ("999:ux",))
    with pytest.raises(ValueError, match="which"):
        sensitivity_matrix(beam, None, (0, 0), (0,))


# ---------------------------------------------------------------------------
# the bundled 222-DOF frame
# ---------------------------------------------------------------------------


def test_garteur_agree():
    from jaxupdate.examples.garteur import garteur_model, garteur_sensors

    model = garteur_model()
    assert model.n_dof == 222 and model.n_params == 66
    modes, sensors = tuple(range(3, 12)), garteur_sensors()
    out = all_three(model, None, modes, sensors)
    ref = out["jacfwd"].S
    assert ref.shape == (9 * 41, 66)
    for m in ("nelson", "modal"):
        assert blockwise_rel(out[m].S, ref, 9, len(sensors)) < TOL
    # finite differences on every 6th parameter (all 66 would cost ~800 scipy eigensolves)
    cols = list(range(0, model.n_params, 6))
    fd, ref = fd_columns(model, modes, sensors, cols), ref[:, cols]
    assert np.max(np.abs(fd[-9:] - ref[-9:])) / np.max(np.abs(ref[-9:])) < TOL  # eigenvalue rows
    # Shape rows: the first elastic modes sit next to the rigid cluster (lambda = 0), and
    # scipy's eigenvectors of them are accurate to only about eps * lambda_max / lambda_3
    # (a few 1e-9), which bounds any finite difference at a few 1e-8 .. 1e-7.
    assert blockwise_rel(fd, ref, 9, len(sensors)) < 2e-7
