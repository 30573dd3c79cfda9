"""The 3-D beam element and its assembly against closed forms and an independent assembly.

Closed forms: Blevins, *Formulas for Natural Frequency and Mode Shape* (1979),
Table 8-1 (cantilever `lambda_1 = 1.87510407`, `lambda_2 = 4.69409113`;
simply supported `lambda_n = n pi`) and Table 8-16 / eq. 8-... (bars and
shafts: `f = (2n - 1) / (4 L) sqrt(E / rho)`, `sqrt(G J / (rho Ip))`); the
Timoshenko simply supported beam's frequency equation (Timoshenko 1921; Han,
Benaroya & Wei, J. Sound Vib. 225 (1999) 935-988, eq. 75).
"""

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np
import pytest
import scipy.linalg
from _frames3d import ALL6, RHO, STEEL, E, G, line_beam, rotation, storey_frame

from jaxupdate.model._frame3d import Frame3DSpec, validate3d
from jaxupdate.model._frames import frame_affine_model
from jaxupdate.model.elements.frame3d import _shape_functions, bending_mass, bending_stiffness

LAMBDA_CANTILEVER = (1.87510407, 4.69409113)  # Blevins (1979), Table 8-1
SEC = {"A": 1.0e-3, "Iy": 2.0e-7, "Iz": 8.0e-7, "J": 1.0e-7, "Iy_rot": 0.0, "Iz_rot": 0.0}


def freqs(spec, count=12, p=None):
    m = frame_affine_model(spec, params=[])
    K, M = (np.asarray(a) for a in m.matrices())
    lam = scipy.linalg.eigh(K, M, eigvals_only=True, subset_by_index=(0, count - 1))
    return np.sqrt(np.abs(lam)) / (2 * np.pi)


def nearest(f, target):
    return f[np.argmin(np.abs(f - target))]


# ---------------------------------------------------------------------------
# element matrices
# ---------------------------------------------------------------------------


def test_euler_bernoulli_matrices_are_the_textbook_ones():
    L = 0.7
    k = bending_stiffness(np.array([L]), np.array([0.0]))[0]
    ref = np.array([[12, 6 * L, -12, 6 * L], [6 * L, 4 * L**2, -6 * L, 2 * L**2],
                    [-12, -6 * L, 12, -6 * L], [6 * L, 2 * L**2, -6 * L, 4 * L**2]]) / L**3
    np.testing.assert_allclose(k, ref, rtol=1e-14)
    mt, mr = (a[0] for a in bending_mass(np.array([L]), np.array([0.0])))
    mt_ref = np.array([[156, 22 * L, 54, -13 * L], [22 * L, 4 * L**2, 13 * L, -3 * L**2],
                       [54, 13 * L, 156, -22 * L], [-13 * L, -3 * L**2, -22 * L, 4 * L**2]]) * L / 420
    mr_ref = np.array([[36, 3 * L, -36, 3 * L], [3 * L, 4 * L**2, -3 * L, -L**2],
                       [-36, -3 * L, 36, -3 * L], [3 * L, -L**2, -3 * L, 4 * L**2]]) / (30 * L)  # Archer 1965
    np.testing.assert_allclose(mt, mt_ref, rtol=1e-13)
    np.testing.assert_allclose(mr, mr_ref, rtol=1e-13, atol=1e-15)


def test_timoshenko_stiffness_is_the_energy_of_its_shape_functions():
    # K = int EI R'^T R' + kGA (N' - R)^T (N' - R) dx with the same shape
    # functions that give the mass: the closed-form stiffness and the mass
    # belong to one interpolation.
    L, EI, phi = 1.3, 2.0, 0.37
    kGA = 12 * EI / (phi * L**2)
    xg, wg = np.polynomial.legendre.leggauss(6)
    xi, w = (xg + 1) / 2, wg / 2 * L
    h = 1e-6
    _, R = _shape_functions(np.array([L]), np.array([phi]), xi)
    Np, Rp = (_shape_functions(np.array([L]), np.array([phi]), xi + h)[k] for k in (0, 1))
    Nm, Rm = (_shape_functions(np.array([L]), np.array([phi]), xi - h)[k] for k in (0, 1))
    dN, dR = (Np - Nm)[0] / (2 * h * L), (Rp - Rm)[0] / (2 * h * L)
    gamma = dN - R[0]
    K = EI * np.einsum("q,qi,qj->ij", w, dR, dR) + kGA * np.einsum("q,qi,qj->ij", w, gamma, gamma)
    np.testing.assert_allclose(K, EI * bending_stiffness(np.array([L]), np.array([phi]))[0], rtol=1e-7, atol=1e-7)


# ---------------------------------------------------------------------------
# closed forms
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cantilever():
    return freqs(line_beam(40, 2.0, SEC, supports=[(1, ALL6)]), 12)


def test_cantilever_bending_in_both_planes(cantilever):
    L, A = 2.0, SEC["A"]
    for lam in LAMBDA_CANTILEVER:
        for I in (SEC["Iy"], SEC["Iz"]):
            f = lam**2 / (2 * np.pi * L**2) * np.sqrt(E * I / (RHO * A))
            assert abs(nearest(cantilever, f) / f - 1) < 2e-5


def test_bar_axial_and_torsion(cantilever):
    L = 2.0
    fa = np.sqrt(E / RHO) / (4 * L)
    ft = np.sqrt(G * SEC["J"] / (RHO * (SEC["Iy"] + SEC["Iz"]))) / (4 * L)  # Ip defaults to Iy + Iz
    assert abs(nearest(cantilever, fa) / fa - 1) < 1e-4
    assert abs(nearest(cantilever, ft) / ft - 1) < 1e-4


def test_torsional_mass_from_ip():
    sec = dict(SEC, Ip=3.0e-6)
    f = freqs(line_beam(40, 2.0, sec, supports=[(1, ALL6)]), 12)
    ft = np.sqrt(G * sec["J"] / (RHO * sec["Ip"])) / (4 * 2.0)
    assert abs(nearest(f, ft) / ft - 1) < 1e-4


def _ss_supports(n):
    # pinned-pinned in both planes of a beam along global x, torsion held at node 1
    return [(1, ("ux", "uy", "uz", "rx")), (n + 1, ("ux", "uy", "uz"))]


def test_rayleigh_beam_rotary_inertia():
    # rotary inertia alone (no shear): omega^2 = EI k^4 / (rhoA + rho I k^2)
    L, n = 1.0, 40
    sec = {"A": 4e-3, "Iy": 2e-6, "Iz": 5e-6, "J": 1e-6}
    f = freqs(line_beam(n, L, sec, supports=_ss_supports(n)), 10)
    for I in (sec["Iy"], sec["Iz"]):
        for j in (1, 2):
            k = j * np.pi / L
            ref = np.sqrt(E * I * k**4 / (RHO * sec["A"] + RHO * I * k**2)) / (2 * np.pi)
            eb = np.sqrt(E * I * k**4 / (RHO * sec["A"])) / (2 * np.pi)
            assert abs(nearest(f, ref) / ref - 1) < 5e-5 < abs(ref / eb - 1)


def timoshenko_ss(k, EI, kGA, rhoA, rhoI):
    """Lowest root of (kGA k^2 - rhoA w^2)(EI k^2 + kGA - rhoI w^2) = (kGA k)^2."""
    a = rhoA * rhoI
    b = -(rhoA * (EI * k**2 + kGA) + rhoI * kGA * k**2)
    c = kGA * k**2 * (EI * k**2 + kGA) - (kGA * k) ** 2
    return np.sqrt((-b - np.sqrt(b * b - 4 * a * c)) / (2 * a)) / (2 * np.pi)


def test_timoshenko_simply_supported_both_planes():
    # A deep beam (L / h ~ 4): shear and rotary inertia lower the first
    # frequencies by several per cent; the element must follow the closed form.
    L, n = 1.0, 60
    b, hgt = 0.1, 0.25
    sec = {"A": b * hgt, "Iy": b * hgt**3 / 12, "Iz": hgt * b**3 / 12, "J": 1e-4,
           "Ay": 5 / 6 * b * hgt, "Az": 5 / 6 * b * hgt}
    f = freqs(line_beam(n, L, sec, supports=_ss_supports(n), beam="timoshenko", v=(0.0, 0.6, 0.8)), 12)
    for I, As in ((sec["Iy"], sec["Az"]), (sec["Iz"], sec["Ay"])):
        for j in (1, 2):
            k = j * np.pi / L
            ref = timoshenko_ss(k, E * I, G * As, RHO * sec["A"], RHO * I)
            eb = np.sqrt(E * I * k**4 / (RHO * sec["A"])) / (2 * np.pi)
            assert abs(ref / eb - 1) > 0.015  # shear and rotary inertia matter here
            assert abs(nearest(f, ref) / ref - 1) < 1e-4 * j**2  # the mesh's error, O((j h)^2)


def test_rotated_frame_has_the_same_frequencies():
    base = storey_frame(n_storeys=2, diaphragm=False)
    f0 = freqs(base, 15)
    for seed in (1, 2):
        Q = rotation(seed)
        nodes = tuple((nid, *(Q @ np.array(xyz))) for nid, *xyz in base.nodes)
        elements = tuple((e, a, b, m, s, None if v is None else tuple(Q @ np.array(v))) for e, a, b, m, s, v in base.elements)
        # members along global z kept their default v (global x): give it explicitly, rotated
        xyz = {nid: np.array(c) for nid, *c in base.nodes}
        fixed = []
        for (e, a, b, m, s, v), (_, *_r, v_rot) in zip(base.elements, elements):
            if v is None:
                d = xyz[b] - xyz[a]
                v0 = np.array([1.0, 0, 0]) if np.linalg.norm(np.cross(d / np.linalg.norm(d), [0, 0, 1])) < 1e-6 else np.array([0, 0, 1.0])
                v_rot = tuple(Q @ v0)
            fixed.append((e, a, b, m, s, v_rot))
        rot = validate3d(base.replace(nodes=nodes, elements=tuple(fixed)))
        np.testing.assert_allclose(freqs(rot, 15), f0, rtol=1e-9)


# ---------------------------------------------------------------------------
# an independent assembly (textbook 12 x 12 matrices, written out here)
# ---------------------------------------------------------------------------


def textbook_beam(L, EA, GJ, EIy, EIz, rhoA, rhoIp):
    """Przemieniecki (1968) eqs. 5.127 and 11.42 (no rotary inertia), local order u v w tx ty tz per end."""
    k = np.zeros((12, 12))
    m = np.zeros((12, 12))
    for a, b, val in ((0, 6, EA / L), (3, 9, GJ / L)):
        k[a, a] = k[b, b] = val
        k[a, b] = k[b, a] = -val
    for a, b, val in ((0, 6, rhoA * L), (3, 9, rhoIp * L)):
        m[a, a] = m[b, b] = val / 3
        m[a, b] = m[b, a] = val / 6
    for (v1, t1, v2, t2), EI, sgn in (((1, 5, 7, 11), EIz, 1.0), ((2, 4, 8, 10), EIy, -1.0)):
        c = EI / L**3
        kk = {(v1, v1): 12 * c, (v2, v2): 12 * c, (v1, v2): -12 * c, (t1, t1): 4 * c * L**2, (t2, t2): 4 * c * L**2,
              (t1, t2): 2 * c * L**2, (v1, t1): sgn * 6 * c * L, (v1, t2): sgn * 6 * c * L,
              (v2, t1): -sgn * 6 * c * L, (v2, t2): -sgn * 6 * c * L}
        mm = {(v1, v1): 156, (v2, v2): 156, (v1, v2): 54, (t1, t1): 4 * L**2, (t2, t2): 4 * L**2,
              (t1, t2): -3 * L**2, (v1, t1): sgn * 22 * L, (v2, t2): -sgn * 22 * L, (v1, t2): -sgn * 13 * L,
              (v2, t1): sgn * 13 * L}
        for (i, j), val in kk.items():
            k[i, j] = k[j, i] = val
        for (i, j), val in mm.items():
            m[i, j] = m[j, i] = val * rhoA * L / 420
    return k, m


def direction_cosines(d, v):
    ex = d / np.linalg.norm(d)
    ey = v - (v @ ex) * ex  # Gram-Schmidt of v against x: the same plane as z = x cross v
    ey /= np.linalg.norm(ey)
    return np.array([ex, ey, np.cross(ex, ey)])


def independent_assembly(spec):
    dof = {}
    fixed = spec.fixed
    for nid, *_ in spec.nodes:
        for d in ALL6:
            if d not in fixed.get(nid, ()):
                dof[(nid, d)] = len(dof)
    n = len(dof)
    K, M = np.zeros((n, n)), np.zeros((n, n))
    xyz = {nid: np.array(c) for nid, *c in spec.nodes}
    for e, a, b, mat, secn, v in spec.elements:
        s, mt = spec.sections[secn], spec.materials[mat]
        Gm = mt["E"] / (2 * (1 + mt["nu"]))
        d = xyz[b] - xyz[a]
        L = np.linalg.norm(d)
        k, m = textbook_beam(L, mt["E"] * s["A"], Gm * s["J"], mt["E"] * s["Iy"], mt["E"] * s["Iz"],
                             mt["rho"] * s["A"], mt["rho"] * (s["Iy"] + s["Iz"]))
        lam = direction_cosines(d, np.asarray(v))
        T = scipy.linalg.block_diag(lam, lam, lam, lam)
        kg, mg = T.T @ k @ T, T.T @ m @ T
        ids = [dof.get((nd, x), -1) for nd in (a, b) for x in ALL6]
        for i, gi in enumerate(ids):
            for j, gj in enumerate(ids):
                if gi >= 0 and gj >= 0:
                    K[gi, gj] += kg[i, j]
                    M[gi, gj] += mg[i, j]
    return K, M


def test_against_an_independent_assembly():
    rng = np.random.default_rng(3)
    nodes = [(1, 0.0, 0.0, 0.0), (2, 0.0, 0.0, 3.0), (3, 4.0, 0.5, 3.2), (4, 4.0, 0.0, 0.0), (5, 2.0, 3.0, 3.1)]
    els = [(1, 1, 2), (2, 2, 3), (3, 4, 3), (4, 2, 5), (5, 5, 3)]
    elements = tuple((e, a, b, "s", "x", tuple(rng.standard_normal(3))) for e, a, b in els)
    spec = validate3d(Frame3DSpec(
        name="t", mass="consistent", materials=STEEL,
        sections={"x": {"A": 2e-3, "Iy": 3e-6, "Iz": 1e-6, "J": 5e-7, "Iy_rot": 0.0, "Iz_rot": 0.0}},
        nodes=tuple(nodes), elements=elements, supports=((1, ALL6), (4, ALL6))))
    K, M = independent_assembly(spec)
    ref = scipy.linalg.eigh(K, M, eigvals_only=True)
    m = frame_affine_model(spec, params=[])
    Km, Mm = (np.asarray(a) for a in m.matrices())
    np.testing.assert_allclose(Km, K, rtol=0, atol=1e-9 * np.abs(K).max())
    np.testing.assert_allclose(Mm, M, rtol=0, atol=1e-12 * np.abs(M).max())
    np.testing.assert_allclose(scipy.linalg.eigh(Km, Mm, eigvals_only=True), ref, rtol=1e-10)


def test_lumped_mass_is_translational():
    spec = line_beam(4, 1.0, SEC, mass="lumped", supports=[(1, ALL6)])
    m = frame_affine_model(spec, params=[])
    M = np.asarray(m.M0)
    rot = [k for k, lab in enumerate(m.dof_labels) if lab.split(":")[1][0] == "r"]
    assert np.all(M[np.ix_(rot, rot)] == 0.0)
    assert np.isclose(np.trace(M) / 3, RHO * SEC["A"] * 1.0 * (1 - 1 / 8))  # half an element at the fixed node


def test_a_skewed_bar_without_torsional_inertia_has_the_frequencies_of_the_aligned_one():
    # Nastran's CBAR mass (PARAM,COUPMASS) has no torsional inertia: along a skewed cantilever the
    # rotation about its axis carries no mass but is no DOF, so LAPACK refuses M ("not positive
    # definite"); the massless direction is condensed (`_host._eigh_semidefinite`). Reference: the same
    # bar along x, whose massless rx is a DOF, condensed as such.
    from jaxupdate.modal._analysis import modal_analysis

    sec = {"A": 1.0e-3, "Iy": 2.0e-7, "Iz": 8.0e-7, "J": 1.0e-7, "Ip": 0.0}
    aligned = frame_affine_model(line_beam(4, 1.2, sec, supports=[(1, ALL6)]), params=[])
    d = np.array([1.0, 2.0, -0.7])
    skewed = frame_affine_model(line_beam(4, 1.2, sec, direction=d, v=np.cross(d, [0.0, 0.0, 1.0]),
                                          supports=[(1, ALL6)]), params=[])
    assert len(aligned.massless) == 4 and not skewed.massless  # rx of nodes 2-5, and no DOF in the skewed bar
    with pytest.raises(np.linalg.LinAlgError):
        K, M = (np.asarray(a) for a in skewed.matrices())
        scipy.linalg.eigh(K, M, eigvals_only=True, subset_by_index=(0, 5))
    f_al = modal_analysis(aligned, count=12).elastic_frequencies_hz
    f_sk = modal_analysis(skewed, count=12).elastic_frequencies_hz
    np.testing.assert_allclose(f_sk, f_al, rtol=1e-9)
