"""End releases, joint springs and rigid links (floor diaphragms) of `frame3d` models."""

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np
import pytest
import scipy.linalg
from _frames3d import ALL6, E, G, line_beam

from jaxupdate.base._errors import InputError
from jaxupdate.model._frame3d import Frame3DSpec, validate3d
from jaxupdate.modal._sensitivity import _scipy_eigh
from jaxupdate.model._sparse import sparse_eigenpairs
from jaxupdate.model._frames import sparse_frame_affine_model
from jaxupdate.model._frames import frame_affine_model
from jaxupdate.model.elements.frame3d import frame3d_element_matrices

SEC = {"A": 1.0e-3, "Iy": 2.0e-7, "Iz": 8.0e-7, "J": 1.0e-7, "Iy_rot": 0.0, "Iz_rot": 0.0}


def freqs(spec, count=10):
    m = frame_affine_model(spec, params=[])
    K, M = (np.asarray(a) for a in m.matrices())
    lam, _ = _scipy_eigh(K, M, m.massless)  # massless DOFs (lumped mass) condensed
    return np.sqrt(np.abs(lam[:count])) / (2 * np.pi)


def test_released_element_is_the_propped_cantilever_matrix():
    # Local axes = global (beam along x, v = y): the moment release at end j
    # leaves 3 EI / L^3 [[1, L, -1], [L, L^2, -L], [-1, -L, 1]] on (v1, tz1, v2).
    L, EI = 1.7, 3.0
    rel = np.zeros((1, 12), bool)
    rel[0, 11] = True
    k, m, mech = frame3d_element_matrices(
        np.zeros((1, 3)), np.array([[L, 0, 0]]), np.array([[0.0, 1.0, 0.0]]), [1.0], [1.0], [1.0], [EI],
        [1.0], [0.0], [0.0], [0.0], [0.0], [0.0], rel)
    idx = [1, 5, 7, 11]
    ref = 3 * EI / L**3 * np.array([[1, L, -1, 0], [L, L**2, -L, 0], [-1, -L, 1, 0], [0, 0, 0, 0]])
    np.testing.assert_allclose(k[0, 3][np.ix_(idx, idx)], ref, rtol=1e-12, atol=1e-12)
    assert not mech[0]
    assert np.all(k[0, 3][11] == 0) and np.all(m[0][11] == 0)
    # the other planes are untouched
    k0, _, _ = frame3d_element_matrices(
        np.zeros((1, 3)), np.array([[L, 0, 0]]), np.array([[0.0, 1.0, 0.0]]), [1.0], [1.0], [1.0], [EI],
        [1.0], [0.0], [0.0], [0.0], [0.0], [0.0])
    np.testing.assert_array_equal(k[0, :3], k0[0, :3])


def test_released_beam_is_the_pinned_beam():
    # Both nodes clamped, the moments released at the element ends: a beam
    # pinned in both planes (Blevins 1979, Table 8-1: lambda_n = n pi).
    n, L = 40, 2.0
    spec = line_beam(n, L, SEC, supports=[(1, ALL6), (n + 1, ALL6)],
                     releases=[(1, "i", ("ry", "rz"), None), (n, "j", ("ry", "rz"), None)])
    f = freqs(spec, 6)
    for I in (SEC["Iy"], SEC["Iz"]):
        for j in (1, 2):
            ref = (j * np.pi) ** 2 / (2 * np.pi * L**2) * np.sqrt(E * I / (7800.0 * SEC["A"]))
            assert abs(f[np.argmin(abs(f - ref))] / ref - 1) < 1e-4


def test_release_that_makes_a_mechanism_is_refused():
    spec = line_beam(3, 1.0, SEC, supports=[(1, ALL6)], releases=[(2, "i", ("rx",), None), (2, "j", ("rx",), None)])
    with pytest.raises(InputError, match="mechanism"):
        frame_affine_model(spec, params=[])


def test_joint_spring_in_series_static():
    # Cantilever with a rotational spring k at its root (a semi-rigid joint):
    # tip deflection P L^3 / (3 EI) + P L^2 / k (cubic elements are exact).
    n, L, k = 4, 1.5, 2.0e4
    spec = line_beam(n, L, SEC, supports=[(1, ALL6)], releases=[(1, "i", ("rz",), k)])
    m = frame_affine_model(spec, params=[])
    f = np.zeros(m.n_dof)
    tip = m.dof_labels.index(f"{n + 1}:uz")  # v = global z lies in the local x-y plane: local y = global z
    f[tip] = 1.0
    u = np.linalg.solve(np.asarray(m.K0), f)
    EIz = E * SEC["Iz"]
    np.testing.assert_allclose(u[tip], L**3 / (3 * EIz) + L**2 / k, rtol=1e-10)
    # the other plane is rigidly connected
    tipz = m.dof_labels.index(f"{n + 1}:uy")
    f[:] = 0.0
    f[tipz] = 1.0
    u = np.linalg.solve(np.asarray(m.K0), f)
    np.testing.assert_allclose(u[tipz], L**3 / (3 * E * SEC["Iy"]), rtol=1e-10)


# ---------------------------------------------------------------------------
# rigid floor: analytic storey model and very stiff members
# ---------------------------------------------------------------------------

H, AX, AY = 3.0, 4.0, 3.0
COL = {"A": 5e-3, "Iy": 3e-5, "Iz": 1e-5, "J": 2e-7}
MASS, IZZ = 3000.0, 6000.0
CORNERS = [(0.0, 0.0), (AX, 0.0), (AX, AY), (0.0, AY)]
RHO_COL = 1.0


def storey(link=True, stiff=None):
    nodes = [(c, x, y, 0.0) for c, (x, y) in enumerate(CORNERS, 1)]
    nodes += [(10 + c, x, y, H) for c, (x, y) in enumerate(CORNERS, 1)] + [(20, AX / 2, AY / 2, H)]
    els = [(c, c, 10 + c, "c", "col", (1.0, 0.0, 0.0)) for c in range(1, 5)]
    mats = {"c": {"E": E, "rho": RHO_COL, "nu": 0.3}}
    secs = {"col": COL}
    links = ()
    if link:
        links = ((20, (11, 12, 13, 14), ("ux", "uy", "rz")),)
    else:
        mats["r"] = {"E": E * stiff, "rho": 1e-9, "nu": 0.3}
        secs["r"] = {"A": 1e-2, "Iy": 1e-4, "Iz": 1e-4, "J": 1e-4}
        els += [(4 + c, 20, 10 + c, "r", "r", None) for c in range(1, 5)]
        els += [(8 + c, 10 + c, 10 + c % 4 + 1, "r", "r", None) for c in range(1, 5)]
    supports = [(c, ALL6) for c in range(1, 5)] + [(10 + c, ("rx", "ry")) for c in range(1, 5)]
    if link:  # the master's DOFs outside the diaphragm carry nothing
        supports.append((20, ("uz", "rx", "ry")))
    return validate3d(Frame3DSpec(
        name="storey", mass="lumped", materials=mats, sections=secs, nodes=tuple(nodes), elements=tuple(els),
        supports=tuple(supports), rigid_links=links, point_masses=((20, MASS, (0.0, 0.0, IZZ)),)))


def analytic_storey():
    # Columns fixed at the base and guided at the top (12 EI / h^3); local
    # y = global x for a vertical column with v = global x, so Iz acts in x.
    kx, ky = 12 * E * COL["Iz"] / H**3, 12 * E * COL["Iy"] / H**3
    mc = RHO_COL * COL["A"] * H / 2  # lumped column mass at each top corner
    r = [(x - AX / 2, y - AY / 2) for x, y in CORNERS]
    m = MASS + 4 * mc
    Kt = sum(kx * y**2 + ky * x**2 for x, y in r) + 4 * G * COL["J"] / H
    It = IZZ + sum(mc * (x**2 + y**2) for x, y in r)
    return np.sort(np.sqrt([4 * kx / m, 4 * ky / m, Kt / It]) / (2 * np.pi))


def test_rigid_diaphragm_is_the_analytic_storey():
    np.testing.assert_allclose(freqs(storey(), 3), analytic_storey(), rtol=1e-10)


def test_rigid_diaphragm_is_the_limit_of_stiff_members():
    # The gap closes as 1 / (the floor's stiffness): torsion, the mode that
    # strains the floor most, 2.2e-3, 2.2e-4, 2.0e-5 at 1e2, 1e3, 1e4 times
    # the columns' modulus (beyond 1e5 round-off of the ill-conditioned
    # stiff model takes over).
    ref = freqs(storey(), 3)
    d = [np.abs(freqs(storey(link=False, stiff=s), 3) / ref - 1) for s in (1e2, 1e3, 1e4)]
    assert np.max(d[2]) < 3e-5
    assert 8 < d[0][2] / d[1][2] < 12 and 8 < d[1][2] / d[2][2] < 12


def test_dof_without_stiffness_is_refused():
    spec = storey()
    spec = validate3d(spec.replace(supports=spec.supports[:-1]))
    with pytest.raises(InputError, match="20:uz, 20:rx, 20:ry have no stiffness"):
        frame_affine_model(spec, params=[])


def test_sparse_model_equals_dense_with_links():
    spec = storey()
    dense = frame_affine_model(spec, params=["mass.20", "spring.11.uz"])
    sp = sparse_frame_affine_model(spec, params=["mass.20", "spring.11.uz"])
    np.testing.assert_allclose(sp.to_dense().K0, dense.K0, rtol=1e-13, atol=1e-6)
    lam, _ = sparse_eigenpairs(sp, count=4)
    ref = scipy.linalg.eigh(*_without_massless(dense.K0, dense.M0, dense.massless), eigvals_only=True)[:4]
    np.testing.assert_allclose(lam, ref, rtol=1e-9)
    assert dense.dof_labels == sp.dof_labels and dense.dof_labels.index("11:ux") in dense.massless


def _without_massless(K, M, massless):
    """`K`, `M` with the massless DOFs (the links' observers) condensed out by the Schur complement."""
    K, M = np.asarray(K), np.asarray(M)
    m = np.asarray(massless)
    t = np.setdiff1d(np.arange(K.shape[0]), m)
    Ktm = K[np.ix_(t, m)]
    return K[np.ix_(t, t)] - Ktm @ np.linalg.solve(K[np.ix_(m, m)], Ktm.T), M[np.ix_(t, t)]


def test_sparse_path_of_a_meshed_tower():
    # 10 storeys, columns meshed by 6 elements: 1350 independent DOFs (and the
    # floors' dependent DOFs as massless observers), built as a
    # SparseAffineModel (threshold lowered) without any dense n x n.
    from _frames3d import storey_frame

    from jaxupdate.model._sparse import SparseAffineModel
    from jaxupdate.model._frames import select_model

    spec = storey_frame(n_storeys=10, n_col=6)
    names = ["C11.EI", "X52.EA", "B3.rhoA", "mass.509"]
    sp = select_model(spec, names, threshold=500)
    assert isinstance(sp, SparseAffineModel) and sp.n_dof - len(sp.massless) == 1350
    dense = frame_affine_model(spec, params=names)
    K, M = sp.matrices_sparse(np.full(4, 0.1))
    Kd, Md = (np.asarray(a) for a in dense.matrices(np.full(4, 0.1)))
    assert abs(K.toarray() - Kd).max() <= 1e-12 * abs(Kd).max()
    assert abs(M.toarray() - Md).max() <= 1e-12 * abs(Md).max()
    lam, _ = sparse_eigenpairs(sp, np.full(4, 0.1), count=6)
    ref = scipy.linalg.eigh(*_without_massless(Kd, Md, dense.massless), eigvals_only=True, subset_by_index=(0, 5))
    np.testing.assert_allclose(lam, ref, rtol=1e-8)


def test_sparse_eigensolve_at_the_top_of_a_small_spectrum():
    # ARPACK cannot give the last modes of a problem (k < ncv <= rank M); a window that reaches them,
    # as a small model's can, falls back to dense LAPACK (the reviewer's case: a one-storey tower)
    from jaxupdate.model._sparse import sparse_from_dense
    from jaxupdate.examples.tower import tower_nominal

    dense = frame_affine_model(tower_nominal(n_storeys=1), params=[])
    n_mass = dense.n_dof - len(dense.massless)
    sp = sparse_from_dense(dense)
    K, M = (np.asarray(a) for a in sp.to_dense().matrices())
    ref = scipy.linalg.eigh(*_without_massless(K, M, dense.massless), eigvals_only=True)
    problem = sp.host_problem(*sp.host_arrays(np.zeros(0)))
    lam, phi, _ = problem.eigs(n_mass)
    np.testing.assert_allclose(lam, ref, rtol=1e-9, atol=1e-9 * ref.max())
