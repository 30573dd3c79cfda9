"""Joints and end releases in plane frames (`releases`, `joint.<element>.<end>.rz`; `_joints`, `_structure`).

The portal is deliberately unkind: columns of different heights (3.0 m and
3.6 m, the right one standing lower), the beam in three elements of different
lengths with a point mass off mid-span, so that no joint is the mirror of
another. The hidden joints are sought in it with a second bay added (a third
column of 3.3 m, a second mass), five translational sensors, +-0.2 % noise
on the frequencies and +-2 % on the shapes, stated as 0.3 % and 3 %.
"""

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np
import pytest
from test_joint import _fd_in_stiffness, p_of, spring_cantilever_roots
from test_sensitivity import blockwise_rel

from jaxupdate.updating._correction import correct
from jaxupdate.base._errors import InputError
from jaxupdate.model._frame import FrameSpec, validate
from jaxupdate.model._joints import RIGID_JOINT, frame_joint_candidates
from jaxupdate.updating._localization import localize
from jaxupdate.data._measured import MeasuredModes
from jaxupdate.modal._analysis import modal_analysis
from jaxupdate.model._loaded import LoadedModel
from jaxupdate.modal._sensitivity import _scipy_eigh, sensitivity_matrix
from jaxupdate.model._sparse import sparse_eigenpairs
from jaxupdate.model._frames import sparse_frame_affine_model
from jaxupdate.model._structure import frame_from_spec
from jaxupdate.model._frames import frame_affine_model
from jaxupdate.model._updated import updated_spec
from jaxupdate.examples.garteur import add_noise

E, RHO = 2.1e11, 7850.0
COL = {"A": 5.38e-3, "I": 3.69e-5}
BEAM = {"A": 3.91e-3, "I": 2.77e-5}
CLAMP = ("ux", "uy", "rz")


def line_beam(n, length, releases=(), supports=((1, CLAMP),), candidates=()):
    """A beam along x, elements 1..n, nodes 1..n+1."""
    return validate(FrameSpec(
        name="beam", mass="consistent", materials={"s": {"E": E, "rho": RHO}}, sections={"b": BEAM},
        nodes=tuple((k + 1, length * k / n, 0.0) for k in range(n + 1)),
        elements=tuple((k + 1, k + 1, k + 2, "s", "b") for k in range(n)), supports=tuple(supports),
        releases=tuple(releases), candidates=tuple(candidates)))


def elastic_hz(model, p=None, count=6):
    return modal_analysis(model, p, count=count).elastic_frequencies_hz


# ---------------------------------------------------------------------------
# closed forms: the pinned beam, the cantilever on a rotational spring
# ---------------------------------------------------------------------------


def test_released_beam_is_the_pinned_beam():
    # Clamped supports, both end moments released: a simply supported beam,
    # f_n = (n pi)^2 / (2 pi L^2) sqrt(EI / rhoA). The released elements'
    # mass is their own static shape functions' (Przemieniecki sec. 11.9): the
    # error falls with the mesh as h^4, as the plain consistent mass's does.
    L = 3.0
    ref = (np.arange(1, 4) * np.pi) ** 2 / (2 * np.pi * L**2) * np.sqrt(E * BEAM["I"] / (RHO * BEAM["A"]))
    errs = []
    for n in (10, 20):
        spec = line_beam(n, L, releases=[(1, "i", ("rz",), None), (n, "j", ("rz",), None)],
                         supports=[(1, CLAMP), (n + 1, CLAMP)])
        f = elastic_hz(frame_affine_model(spec, params=[]), count=8)
        bending = np.array([f[np.argmin(np.abs(f - r))] for r in ref])  # the axial modes lie among them
        errs.append(np.abs(bending / ref - 1))
    assert np.all(errs[1] < 5e-5), errs[1]
    assert np.all(errs[0] / errs[1] > 14.0), errs  # h^4
    # one end released only: the propped cantilever, beta L = 3.92660231, 7.06858275
    spec = line_beam(20, L, releases=[(20, "j", ("rz",), None)], supports=[(1, CLAMP), (21, CLAMP)])
    f = elastic_hz(frame_affine_model(spec, params=[]), count=8)
    ref = np.array([3.92660231, 7.06858275]) ** 2 / (2 * np.pi * L**2) * np.sqrt(E * BEAM["I"] / (RHO * BEAM["A"]))
    np.testing.assert_allclose([f[np.argmin(np.abs(f - r))] for r in ref], ref, rtol=2e-5)


def test_spring_cantilever_closed_form():
    # As in 3-D (tests/test_joint.py): exact in stiffness, and the element's
    # inertia turns with its end, so the mass converges as h^4.
    L = 2.0
    EI = E * BEAM["I"]
    for K in (0.5, 2.0, 10.0):
        ref = spring_cantilever_roots(K) ** 2 / (2 * np.pi * L**2) * np.sqrt(EI / (RHO * BEAM["A"]))
        errs = []
        for n in (20, 40):
            model = frame_affine_model(line_beam(n, L), params=["joint.1.i.rz"])
            K_, M_ = (np.asarray(x) for x in model.matrices(p_of(model, "joint.1.i.rz", K * EI / L)))
            f = np.sqrt(_scipy_eigh(K_, M_, model.massless, stiff=model.stiff)[0]) / (2 * np.pi)
            got = np.array([f[np.argmin(np.abs(f - r))] for r in ref])
            errs.append(np.abs(got / ref - 1))
        assert np.all(errs[1] < 2e-6), (K, errs[1])
        resolved = errs[1] > 1e-8
        assert np.sum(resolved) >= 2 and np.all(errs[0][resolved] / errs[1][resolved] > 12.0), (K, errs)
        # the same spring as nominal physics in `releases`
        spring = frame_affine_model(line_beam(40, L, releases=[(1, "i", ("rz",), K * EI / L)]), params=[])
        got = elastic_hz(spring, count=8)
        np.testing.assert_allclose([got[np.argmin(np.abs(got - r))] for r in ref], ref, rtol=5e-5)


# ---------------------------------------------------------------------------
# the portal: candidates, the nominal, a candidate at k = the releases spring k
# ---------------------------------------------------------------------------


def portal(releases=(), candidates=(), mass="consistent"):
    """Columns 1 (1-7-2) and 2 (4-8-3, 3.6 m), beam 2-5-6-3 (elements 5, 6, 7), a mass at node 6."""
    nodes = ((1, 0.0, 0.0), (7, 0.0, 1.5), (2, 0.0, 3.0), (5, 1.5, 3.0), (6, 2.8, 3.0), (3, 4.2, 3.0),
             (8, 4.2, 1.2), (4, 4.2, -0.6))
    els = ((1, 1, 7, "s", "col"), (2, 7, 2, "s", "col"), (3, 4, 8, "s", "col"), (4, 8, 3, "s", "col"),
           (5, 2, 5, "s", "beam"), (6, 5, 6, "s", "beam"), (7, 6, 3, "s", "beam"))
    return validate(FrameSpec(
        name="hidden-joint portal", mass=mass, materials={"s": {"E": E, "rho": RHO}},
        sections={"col": COL, "beam": BEAM}, nodes=nodes, elements=els, supports=((1, CLAMP), (4, CLAMP)),
        point_masses=((6, 350.0),), subdomains={"C1": (1, 2), "C2": (3, 4), "B": (5, 6, 7)},
        releases=tuple(releases), candidates=tuple(candidates)))


A_BEAM = 4 * E * BEAM["I"] / 1.5  # the end stiffness 4 EI / L of beam element 5 at node 2


@pytest.fixture(scope="module")
def nominal():
    return portal()


def test_candidates_stand_at_frame_joints(nominal):
    # the two beam-column corners, both members' ends; in-line nodes (7, 8, 5, 6) and bases hold none
    assert frame_joint_candidates(nominal) == [(2, "j", "rz"), (4, "j", "rz"), (5, "i", "rz"), (7, "j", "rz")]
    assert (5, "i", "rz") not in frame_joint_candidates(portal(releases=[(5, "i", ("rz",), None)]))
    names = frame_affine_model(nominal, kinds=("EI", "joint")).param_names
    assert "joint.5.i.rz" in names and not any(n.startswith("joint") for n in frame_affine_model(nominal).param_names)
    # a model file's candidates add a joint where members meet in line (a splice)
    assert "joint.5.j.rz" in frame_affine_model(portal(candidates=["joint.5.j.rz"]), kinds=("joint",)).param_names


def test_nominal_joint_is_rigid_and_a_joint_at_k_is_the_releases_spring(nominal):
    rigid = elastic_hz(frame_affine_model(nominal, params=[]))
    cand = frame_affine_model(nominal, params=["joint.5.i.rz"])
    assert np.max(np.abs(elastic_hz(cand) / rigid - 1)) < 10.0 / RIGID_JOINT
    np.testing.assert_allclose(float(np.max(np.asarray(cand.k_vals))), RIGID_JOINT * A_BEAM, rtol=1e-12)
    for k in (0.3 * A_BEAM, 3.0 * A_BEAM):
        spring = elastic_hz(frame_affine_model(portal(releases=[(5, "i", ("rz",), k)]), params=[]))
        # two solvers: the candidate's stiff DOF takes the inverted pencil, the spring the plain one
        # (`_eigen.inverted_eigh`), each within about eps lambda_max / lambda
        np.testing.assert_allclose(elastic_hz(cand, p_of(cand, "joint.5.i.rz", k)), spring, rtol=5e-10)
    # a pinned end is the limit k -> 0 of the spring in stiffness (with a
    # lumped mass; the consistent masses differ, the joint's element inertia
    # following the node: 9 % in the fifth mode on this coarse mesh, the
    # model-form error of the hidden pinned joint below)
    lumped = frame_affine_model(portal(mass="lumped"), params=["joint.5.i.rz"])
    pinned = elastic_hz(frame_affine_model(portal(releases=[(5, "i", ("rz",), None)], mass="lumped"), params=[]))
    np.testing.assert_allclose(elastic_hz(lumped, p_of(lumped, "joint.5.i.rz", 1e-9 * A_BEAM)), pinned, rtol=1e-8)
    assert np.all(pinned < elastic_hz(lumped))
    sparse = sparse_frame_affine_model(nominal, params=["joint.5.i.rz"])
    lam, _ = sparse_eigenpairs(sparse, p_of(cand, "joint.5.i.rz", 0.3 * A_BEAM), count=6)
    np.testing.assert_allclose(np.sqrt(lam) / (2 * np.pi), elastic_hz(cand, p_of(cand, "joint.5.i.rz", 0.3 * A_BEAM)),
                               rtol=1e-9)


def test_plane_frame_is_the_planar_space_frame():
    # The same portal as a frame3d model held in its plane (out-of-plane DOFs
    # supported, no rotary inertia, v = global z: in-plane bending is local
    # ry): rigid, pinned, with a releases spring and with a joint candidate
    # at k, both assemblies give the same frequencies.
    from jaxupdate.model._frame3d import Frame3DSpec, validate3d

    p = portal()
    sec = lambda s: {"A": s["A"], "Iy": s["I"], "Iz": s["I"], "J": s["I"], "Ip": 0.0, "Iy_rot": 0.0, "Iz_rot": 0.0}
    out_of_plane = ("uz", "rx", "ry")

    def space(releases):
        return validate3d(Frame3DSpec(
            name="planar", mass="consistent", materials={"s": {"E": E, "nu": 0.3, "rho": RHO}},
            sections={"col": sec(COL), "beam": sec(BEAM)}, nodes=tuple((n, x, y, 0.0) for n, x, y in p.nodes),
            elements=tuple((*e, (0.0, 0.0, 1.0)) for e in p.elements),
            supports=tuple((n, CLAMP + out_of_plane) for n in (1, 4)) + tuple(
                (n, out_of_plane) for n, *_ in p.nodes if n not in (1, 4)),
            point_masses=((6, 350.0, (0.0, 0.0, 0.0)),), releases=tuple(releases), subdomains={"B": (5, 6, 7)}))

    for k in (None, 0.5 * A_BEAM):
        plane = elastic_hz(frame_affine_model(portal(releases=[(5, "i", ("rz",), k)]), params=[]))
        np.testing.assert_allclose(elastic_hz(frame_affine_model(space([(5, "i", ("ry",), k)]), params=[])), plane,
                                   rtol=1e-10)
    c2 = frame_affine_model(portal(), params=["joint.5.i.rz", "B.EI"])
    c3 = frame_affine_model(space([]), params=["joint.5.i.ry", "B.EIy"])
    q2, q3 = p_of(c2, "joint.5.i.rz", 0.3 * A_BEAM), p_of(c3, "joint.5.i.ry", 0.3 * A_BEAM)
    q2[1] = q3[1] = -0.2
    np.testing.assert_allclose(elastic_hz(c3, q3), elastic_hz(c2, q2), rtol=1e-10)


def test_bad_releases_and_joints_are_refused(nominal, tmp_path):
    from jaxupdate.io import read_model_file, write_model_file

    for rel, words in (([(5, "i", ("ux",), None)], "moment only"), ([(9, "i", ("rz",), None)], "unknown element"),
                       ([(5, "k", ("rz",), None)], "'i' or 'j'"), ([(5, "i", ("rz",), -1.0)], "positive"),
                       ([(5, "i", ("rz",), None), (5, "i", ("rz",), 2.0)], "released twice")):
        with pytest.raises(InputError, match=words) as err:
            portal(releases=rel)
        assert err.value.field.startswith("releases[")
    for name, words in (("joint.5.i.ux", "rotation"), ("joint.99.i.rz", "known element"), ("joint.5.k.rz", "'i' or 'j'")):
        with pytest.raises(InputError, match=words):
            frame_affine_model(nominal, params=[name])
    with pytest.raises(InputError, match="already released"):
        frame_affine_model(portal(releases=[(5, "i", ("rz",), 1e6)]), params=["joint.5.i.rz"])
    with pytest.raises(InputError, match="rotation") as err:
        portal(candidates=["joint.5.i.ux"])
    assert err.value.field == "candidates[0]"
    with pytest.raises(InputError, match="no end releases"):
        frame_from_spec(portal(releases=[(5, "i", ("rz",), None)]))
    # a node whose every member is released has no rotational stiffness: refused by name
    with pytest.raises(InputError, match="no stiffness"):
        frame_affine_model(portal(releases=[(5, "j", ("rz",), None), (6, "i", ("rz",), None)]), params=[])
    # the model file holds both kinds of release
    spec = portal(releases=[(5, "i", ("rz",), None), (7, "j", ("rz",), 2.0e6)])
    write_model_file(spec, tmp_path / "p.toml")
    assert read_model_file(tmp_path / "p.toml").releases == spec.releases


# ---------------------------------------------------------------------------
# derivatives: Nelson vs jacfwd through eigh vs differences
# ---------------------------------------------------------------------------

SENSORS = ((2, "ux"), (5, "uy"), (6, "uy"), (8, "ux"))
S_LABELS = [f"{n}:{d}" for n, d in SENSORS]
MODES = tuple(range(4))


@pytest.mark.parametrize("state", ["nominal", "flexible"])
def test_joint_sensitivities_nelson_jacfwd_differences(nominal, state):
    names = ["joint.5.i.rz", "joint.4.j.rz", "B.EI", "C1.EI"]
    model = frame_affine_model(portal(releases=[(6, "i", ("rz",), None)]), params=names)  # and a hinge in the beam
    p = np.zeros(len(names))
    if state == "flexible":
        p = p_of(model, "joint.5.i.rz", 0.5 * A_BEAM) + p_of(model, "joint.4.j.rz", 2.0 * 4 * E * COL["I"] / 1.8)
        p[2], p[3] = -0.2, 0.1
    S_nel = np.asarray(sensitivity_matrix(model, p, MODES, S_LABELS, "nelson").S)
    S_jac = np.asarray(sensitivity_matrix(model, p, MODES, S_LABELS, "jacfwd").S)
    assert blockwise_rel(S_nel, S_jac, len(MODES), len(S_LABELS)) < 1e-7
    if state == "nominal":  # small but there: a / k0 of a flexible joint's effect
        assert 0 < np.max(np.abs(S_nel[:, 0])) < 1e-6 * np.max(np.abs(S_nel[:, 2]))
        return
    n_s = len(S_LABELS)
    for j in (0, 1):
        dlam = np.abs(S_nel[len(MODES) * n_s:, j])
        moved = [r for r in MODES if dlam[r] > 1e-4 * dlam.max()]
        assert len(moved) >= 2
        rows = [r * n_s + s for r in moved for s in range(n_s)] + [len(MODES) * n_s + r for r in moved]
        fd = _fd_in_stiffness(model, j, p, MODES, S_LABELS)
        assert blockwise_rel(S_nel[rows, j][:, None], fd[rows][:, None], len(moved), n_s) < 1e-7, names[j]


# ---------------------------------------------------------------------------
# correction and the updated model file; hidden joints named first
# ---------------------------------------------------------------------------


def measured_of(truth_spec, seed, count=5, eig_pct=0.2, shape_pct=2.0, sensors=SENSORS):
    truth = frame_affine_model(truth_spec, params=[])
    modes = modal_analysis(truth, count=count)
    rows = [truth.dof_index(f"{n}:{d}") for n, d in sensors]
    f, z = add_noise(modes.elastic_frequencies_hz, modes.elastic_shapes[rows], eig_pct, shape_pct,
                     np.random.default_rng(seed))
    return MeasuredModes(sensors=sensors, frequencies_hz=f, shapes=z, frequency_pct=0.3, shape_pct=3.0,
                         source="hidden joint (simulated)")


def test_fit_finds_the_stiffness_and_the_updated_model_reproduces_it(nominal, tmp_path):
    from jaxupdate.io import read_model_file, write_model_file

    k_true = 0.5 * A_BEAM
    measured = measured_of(portal(releases=[(5, "i", ("rz",), k_true)]), 0, eig_pct=0.0, shape_pct=0.0)
    nominal = portal(candidates=["joint.5.i.rz"])
    model = LoadedModel(frame_affine_model(nominal, params=["joint.5.i.rz", "B.EI"]), nominal, "portal")
    fit = correct(model, measured, ["joint.5.i.rz"])
    assert fit.converged
    np.testing.assert_allclose(fit.values[0], k_true, rtol=1e-6)
    # its std in N m/rad: 1 / |d r / d k| of the whitened residual, here by central differences in k
    from jaxupdate.correlation._distance import ModalProblem

    problem = ModalProblem(model.affine, measured)
    pairs = fit.pairs_index
    r_of = lambda k: problem.distance_and_sensitivity(p_of(model.affine, "joint.5.i.rz", k), pairs)[0]
    h = 1e-4 * k_true
    drdk = (r_of(k_true + h) - r_of(k_true - h)) / (2 * h)
    np.testing.assert_allclose(fit.std[0], 1.0 / np.linalg.norm(drdk), rtol=1e-4)
    updated = updated_spec(nominal, fit.names, fit.values)
    assert (5, "i", ("rz",), float(fit.values[0])) in updated.releases and "joint.5.i.rz" not in updated.candidates
    write_model_file(updated, tmp_path / "updated.toml")
    written = read_model_file(tmp_path / "updated.toml")
    np.testing.assert_allclose(elastic_hz(frame_affine_model(written, params=[])), elastic_hz(model.affine, fit.p),
                               rtol=1e-9)


def two_bay(releases=()):
    """The portal with a second bay: beam 3-10-9 (elements 8, 9), column 3 (12-11-9, 3.3 m), a mass at node 10."""
    p = portal()
    nodes = p.nodes + ((10, 6.1, 3.0), (9, 8.0, 3.0), (11, 8.0, 1.4), (12, 8.0, -0.3))
    els = p.elements + ((8, 3, 10, "s", "beam"), (9, 10, 9, "s", "beam"), (10, 12, 11, "s", "col"),
                        (11, 11, 9, "s", "col"))
    return validate(p.replace(
        nodes=nodes, elements=els, supports=p.supports + ((12, CLAMP),), point_masses=((6, 350.0), (10, 500.0)),
        subdomains={"C1": (1, 2), "C2": (3, 4), "C3": (10, 11), "B1": (5, 6, 7), "B2": (8, 9)},
        releases=tuple(releases)))


TWO_BAY_SENSORS = ((2, "ux"), (5, "uy"), (6, "uy"), (10, "uy"), (11, "ux"))
KINDS = ("EA", "EI", "rhoA", "mass", "spring", "joint")
# At node 2 only the column top (element 2, end j) and the beam's end (element
# 5, end i) meet: a spring on either side of the node is one physics (each
# member's inertia turns with its own end, `_joints`: the two differ only in
# which rotation is called the node's); the data may name either. Any other
# joint, subdomain or extension is wrong.
SAME_JOINT = {"joint.5.i.rz", "joint.2.j.rz"}


@pytest.fixture(scope="module")
def candidates():
    spec = two_bay()
    return LoadedModel(frame_affine_model(spec, kinds=KINDS), spec, "hidden-joint frame, two bays")


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("case", ["flexible", "pinned"])
def test_hidden_joint_is_named_first(candidates, case, seed):
    # Pinned: a free release in truth, condensed; the nearest candidate, a
    # joint at k -> 0, differs from it by 0.05 % at most in the six modes (the
    # element's inertia turns with the joint's end, `_joints`; when it followed
    # the node they differed by 0.2 % to 1.5 % in modes 3 to 6, and this case
    # was measured on four modes only). The one-bay portal is no test of a
    # pin: its first mode drops by 25 % and pairs with no model mode.
    k = 0.5 * A_BEAM if case == "flexible" else None
    measured = measured_of(two_bay(releases=[(5, "i", ("rz",), k)]), seed, count=6, sensors=TWO_BAY_SENSORS)
    result = localize(candidates, measured)
    assert result.selected and result.selected[0] in SAME_JOINT, (case, seed, result.selected)
    if case == "flexible":
        # either side of the node, the spring between column and beam is k itself
        assert abs(result.values[0] / k - 1) < 0.1, result.values[0] / k
    else:
        assert result.values[0] < 0.05 * A_BEAM
    fit = result.correction
    f_model = elastic_hz(candidates.affine, fit.p, count=8)
    f_test = measured.frequencies_hz[np.array(fit.pairs.test) - 1]
    err = f_model[np.array(fit.pairs.model) - 1] / f_test - 1
    assert np.max(np.abs(err)) < 0.004, err


# ---------------------------------------------------------------------------
# the fuzzy method and joints (`_fuzzy.fuzzy_units`)
# ---------------------------------------------------------------------------


def test_fuzzy_joint_column_is_the_compliance_in_the_members_units():
    # The fuzzy method scales a joint's column to its compliance in units of
    # the member's end compliance, q = a / k - a / k_0: the eigenvalue rows
    # times fuzzy_units are d lambda / dq, which differences in q confirm.
    from jaxupdate.updating._fuzzy import fuzzy_units

    spec = two_bay()
    model = frame_affine_model(spec, params=["joint.5.i.rz"])
    unit = fuzzy_units([RIGID_JOINT * A_BEAM], ["joint"])[0]
    S = np.asarray(sensitivity_matrix(model, np.zeros(1), MODES, S_LABELS, "nelson").S)[-len(MODES):, 0] * unit
    lam = lambda q: modal_analysis(model, p_of(model, "joint.5.i.rz", A_BEAM / (q + 1 / RIGID_JOINT)),
                                   count=len(MODES)).eigenvalues[: len(MODES)]
    q = 1e-5
    np.testing.assert_allclose(S, (lam(q) - lam(0.0)) / q, rtol=1e-3)
    assert np.all(S < 0)  # a softer joint lowers every frequency


@pytest.mark.slow
def test_fuzzy_method_ranks_joints_but_does_not_localize_them(monkeypatch):
    # Measured (two-bay frame, EI and joint candidates, 6 modes, seed 0): with
    # the compliance units the fuzzy method ranks joints among the subdomains
    # (before, scaled by k_0, no joint came among the first four); but its
    # criterion, the spread of the fuzzy corrections |S^+| b_r, does not
    # depend on the discrepancy (`_fuzzy` notes): it names a joint for data
    # with no error, and the same one for a hidden beam-end joint at node 2
    # (a column-top joint at node 3 it names), where the default method names each.
    import jaxupdate.updating._fuzzy as fz

    spec = two_bay()
    model = LoadedModel(frame_affine_model(spec, kinds=("EI", "joint")), spec, "two bays")
    data = {
        "none": measured_of(two_bay(), 0, count=6, sensors=TWO_BAY_SENSORS),
        "joint.5.i.rz": measured_of(two_bay(releases=[(5, "i", ("rz",), 0.5 * A_BEAM)]), 0, count=6,
                                    sensors=TWO_BAY_SENSORS),
        "joint.4.j.rz": measured_of(two_bay(releases=[(4, "j", ("rz",), 0.5 * 4 * E * COL["I"] / 1.8)]), 0, count=6,
                                    sensors=TWO_BAY_SENSORS),
    }
    firsts = {case: localize(model, m, method="fuzzy").selected[0] for case, m in data.items()}
    assert firsts["none"].startswith("joint.") and firsts["joint.5.i.rz"] == firsts["none"], firsts
    for case in ("joint.5.i.rz", "joint.4.j.rz"):
        assert localize(model, data[case]).selected[0] in {case} | (SAME_JOINT if case in SAME_JOINT else set())
    monkeypatch.setattr(fz, "fuzzy_units", lambda refs, kinds: np.asarray(refs, dtype=np.float64))  # the old units
    old = localize(model, data["joint.5.i.rz"], method="fuzzy", stop=False, max_params=4).selected
    assert not any(n.startswith("joint.") for n in old), old


@pytest.mark.slow
def test_cli_update_writes_a_plane_frames_joint_as_a_releases_spring(tmp_path):
    import json

    from jaxupdate.cli._main import main
    from jaxupdate.io import read_model_file, write_model_file, write_modes_json

    k = 0.5 * A_BEAM
    write_model_file(two_bay(), tmp_path / "frame.toml")
    write_modes_json(measured_of(two_bay(releases=[(5, "i", ("rz",), k)]), 1, count=6, sensors=TWO_BAY_SENSORS),
                     tmp_path / "test.json")
    out = tmp_path / "updated.toml"
    argv = ["update", tmp_path / "frame.toml", tmp_path / "test.json", "--params", "EI,joint", "--out", out,
            "--json", tmp_path / "update.json"]
    assert main([str(x) for x in argv]) == 0
    res = json.loads((tmp_path / "update.json").read_text())
    first = res["selected"][0]
    assert first["name"] in SAME_JOINT and first["unit"] == "N m/rad", first
    assert abs(first["value"] / k - 1) < 3 * first["std"] / k + 0.01  # within its std (a few % of k)
    assert 0.001 < first["std"] / k < 0.2
    e, end = int(first["name"].split(".")[1]), first["name"].split(".")[2]
    updated = read_model_file(out)
    assert (e, end, ("rz",), first["value"]) in updated.releases
    # the written model's frequencies are those reported after the correction (to the other
    # candidates' nominal rigidity, ~1e-7)
    f = elastic_hz(frame_affine_model(updated, params=[]), count=8)
    for pair in res["after"]["pairs"]:
        np.testing.assert_allclose(f[pair["model"] - 1], pair["f_model_hz"], rtol=1e-7)
