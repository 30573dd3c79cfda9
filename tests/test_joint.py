"""Joint flexibility `joint.<element>.<end>.<dof>` (`_joints`): assembly, derivatives, closed form, hidden joints.

The hidden-joint frame is a one-storey, one-bay steel frame on an irregular
plan (no two beams of one length, so that no two joints are mirror images),
a floor slab rigid in its plane (`rigid_links`, master at corner 11), four
floor masses of different size, beams in two elements (vertical bending on
their strong axis, local `rz`), columns in one. Measured: the six lowest
modes at six translational channels (the master's `ux`, `uy`, the beams'
mid-span `uz`), noise +-0.2 % on frequencies and +-2 % on shapes, stated as
0.3 % and 3 %.
"""

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np
import pytest
import scipy.optimize
from _frames3d import ALL6, RHO, E, line_beam
from test_sensitivity import blockwise_rel

from jaxupdate.updating._correction import correct
from jaxupdate.base._errors import InputError
from jaxupdate.model._frame3d import Frame3DSpec, validate3d
from jaxupdate.model._joints import RIGID_JOINT, compliance_start, frame_joint_candidates
from jaxupdate.updating._localization import localize
from jaxupdate.data._measured import MeasuredModes
from jaxupdate.modal._analysis import modal_analysis
from jaxupdate.model._loaded import LoadedModel
from jaxupdate.modal._sensitivity import _scipy_eigh, sensitivity_matrix, sensor_indices
from jaxupdate.model._sparse import sparse_eigenpairs
from jaxupdate.model._frames import sparse_frame_affine_model
from jaxupdate.model._frames import frame_affine_model
from jaxupdate.model._updated3d import updated_spec3d
from jaxupdate.examples.garteur import add_noise

BEAM = {"A": 2.85e-3, "Iy": 1.42e-6, "Iz": 1.94e-5, "J": 7.0e-8}  # v = global z: Iz bends the beam vertically
COL = {"A": 5.43e-3, "Iy": 3.69e-5, "Iz": 1.32e-5, "J": 4.0e-7}
CORNERS = ((0.0, 0.0), (4.0, 0.0), (4.4, 3.2), (0.0, 3.0))
H = 3.0
SENSORS = ((11, "ux"), (11, "uy"), (101, "uz"), (102, "uz"), (103, "uz"), (104, "uz"))


def frame(releases=(), candidates=()):
    """The hidden-joint frame (module notes): columns 1-4 (corner c to 10 + c), beam B1 = elements 5, 6 (11 -> 12)."""
    nodes = [n for c, (x, y) in enumerate(CORNERS, 1) for n in ((c, x, y, 0.0), (10 + c, x, y, H))]
    els = [(c, c, 10 + c, "s", "col", (1.0, 0.0, 0.0)) for c in range(1, 5)]
    subs = {f"C{c}": (c,) for c in range(1, 5)}
    for c in range(1, 5):
        a, b = 10 + c, 10 + c % 4 + 1
        mid = (100 + c, *(0.5 * (np.array(CORNERS[c - 1] + (H,)) + np.array(CORNERS[c % 4] + (H,)))))
        nodes.append(mid)
        els += [(3 + 2 * c, a, 100 + c, "s", "beam", (0.0, 0.0, 1.0)), (4 + 2 * c, 100 + c, b, "s", "beam", (0.0, 0.0, 1.0))]
        subs[f"B{c}"] = (3 + 2 * c, 4 + 2 * c)
    nodes.append((19, 2.1, 1.6, H))
    slab = ((11, (12, 13, 14, 19, 101, 102, 103, 104), ("ux", "uy", "rz")),)
    masses = ((19, 4000.0, (0.0, 0.0, 4000.0 * (4.2**2 + 3.1**2) / 12)),) + tuple(
        (10 + c, m, (0.0, 0.0, 0.0)) for c, m in enumerate((900.0, 1100.0, 1000.0, 1250.0), 1))
    return validate3d(Frame3DSpec(
        name="hidden-joint frame", mass="consistent", materials={"s": {"E": E, "nu": 0.3, "rho": RHO}},
        sections={"col": COL, "beam": BEAM}, nodes=tuple(nodes), elements=tuple(els),
        supports=tuple((c, ALL6) for c in range(1, 5)) + ((19, ("uz", "rx", "ry")),), rigid_links=slab,
        releases=tuple(releases), candidates=tuple(candidates), point_masses=masses, subdomains=subs))


def elastic_hz(model, p=None, count=8):
    return modal_analysis(model, p, count=count).elastic_frequencies_hz


def p_of(model, name, k):
    """The parameter vector with joint `name` at stiffness `k` (`k = k_0 (1 + p)`)."""
    j = model.param_names.index(name)
    p = np.zeros(model.n_params)
    p[j] = k / float(np.max(np.abs(np.asarray(model.k_vals[j])))) - 1.0
    return p


# ---------------------------------------------------------------------------
# assembly: candidates, the nominal, a joint at k = the releases spring k
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def nominal():
    return frame()


def test_candidates_stand_at_frame_joints(nominal):
    cands = frame_joint_candidates(nominal)
    # corners only (mid-span nodes are in line; bases hold one member), every
    # member end there, each rotation the section carries
    assert len(cands) == 4 * 3 * 3
    assert {(e, end) for e, end, _ in cands} == {(c, "j") for c in range(1, 5)} | {
        (e, end) for c in range(1, 5) for e, end in ((3 + 2 * c, "i"), (4 + 2 * c, "j"))}
    # a released rotation is no candidate; a brace (axial only) has none
    spec = frame(releases=[(5, "i", ("rz",), None)])
    assert (5, "i", "rz") not in frame_joint_candidates(spec) and (5, "i", "ry") in frame_joint_candidates(spec)
    # a model file's candidates add joints where members meet in line (a splice)
    assert "joint.5.j.rz" in frame_affine_model(frame(candidates=["joint.5.j.rz"]), kinds=("joint",)).param_names
    names = frame_affine_model(nominal, kinds=("EI", "joint")).param_names
    assert "joint.5.i.rz" in names and not any(n.startswith("joint") for n in
                                               frame_affine_model(nominal).param_names)  # not a default kind


def test_nominal_joint_is_rigid_and_a_joint_at_k_is_the_releases_spring(nominal):
    rigid = elastic_hz(frame_affine_model(nominal, params=[]))
    cand = frame_affine_model(nominal, params=["joint.5.i.rz"])
    # rigid to a / k0 of a pinned joint's effect
    assert np.max(np.abs(elastic_hz(cand) / rigid - 1)) < 10.0 / RIGID_JOINT
    a = 4 * E * BEAM["Iz"] / 2.0  # the element's end stiffness 4 EI / L (element length 2 m)
    k0 = float(np.max(np.asarray(cand.k_vals)))
    np.testing.assert_allclose(k0, RIGID_JOINT * a, rtol=1e-12)
    for k in (0.3 * a, 3.0 * a):
        spring = elastic_hz(frame_affine_model(frame(releases=[(5, "i", ("rz",), k)]), params=[]))
        np.testing.assert_allclose(elastic_hz(cand, p_of(cand, "joint.5.i.rz", k)), spring, rtol=1e-10)
    # the sparse assembly holds the same joint (shift-invert Lanczos: no condensation needed)
    sparse = sparse_frame_affine_model(nominal, params=["joint.5.i.rz"])
    lam, _ = sparse_eigenpairs(sparse, p_of(cand, "joint.5.i.rz", 0.3 * a), count=8)
    np.testing.assert_allclose(np.sqrt(lam) / (2 * np.pi), elastic_hz(cand, p_of(cand, "joint.5.i.rz", 0.3 * a)),
                               rtol=1e-9)


def test_rigid_candidates_cost_the_eigensolve_no_digits(nominal, monkeypatch):
    # A rigid candidate is a spring k0 on a DOF with mass (the element end's inertia): its effect on the
    # frequencies is ~ a / k0, exactly linear in 1 / k0. The inverted pencil (the candidates are the
    # model's stiff DOFs) resolves it at k0 = 1e6 and 1e7 alike, the dense JAX solve as the host's; the
    # Cholesky reduction by M does not (eps k0 / m of every eigenvalue: 7e-8 of the fundamental here).
    import jaxupdate.model._joints as joints
    from jaxupdate.linalg._host import host_eigh

    rigid = elastic_hz(frame_affine_model(nominal, params=[]))
    scaled = []
    for k0 in (1e6, 1e7):
        monkeypatch.setattr(joints, "RIGID_JOINT", k0)
        cand = frame_affine_model(nominal, kinds=("joint",))
        assert len(cand.stiff) == 36
        K, M = (np.asarray(x) for x in cand.matrices(np.zeros(cand.n_params)))
        f = np.sqrt(host_eigh(K, M, cand.massless, (0, 7), stiff=cand.stiff)[0]) / (2 * np.pi)
        np.testing.assert_allclose(elastic_hz(cand), f, rtol=1e-12)
        scaled.append((f / rigid - 1) * k0)
    np.testing.assert_allclose(scaled[0], scaled[1], rtol=1e-3)
    plain = np.sqrt(host_eigh(K, M, cand.massless, (0, 7))[0]) / (2 * np.pi)
    assert np.max(np.abs((plain / rigid - 1) * 1e7 / scaled[1] - 1)) > 0.05


def test_bad_joint_names_are_refused(nominal):
    for name, words in (("joint.5.i.uz", "rotation"), ("joint.99.i.rz", "known element"), ("joint.5.k.rz", "'i' or 'j'")):
        with pytest.raises(InputError, match=words):
            frame_affine_model(nominal, params=[name])
    with pytest.raises(InputError, match="already released"):
        frame_affine_model(frame(releases=[(5, "i", ("rz",), 1e6)]), params=["joint.5.i.rz"])
    with pytest.raises(InputError, match="rotation") as err:  # a model file's candidates: refused at reading
        frame(candidates=["joint.5.i.uz"])
    assert err.value.field == "candidates[0]"
    brace = line_beam(2, 1.0, {"A": 1e-3, "Iy": 0.0, "Iz": 0.0, "J": 0.0})
    with pytest.raises(InputError, match="carries no moment"):
        frame_affine_model(brace, params=["joint.1.j.rz"])


def test_compliance_start_is_the_linear_step_in_compliance():
    # from p: c / c0 = 1 / (1 + p); a step dp moves it by -dp / (1 + p)^2
    p, dp = -0.5, -0.5
    c = 1 / (1 + p) - dp / (1 + p) ** 2
    np.testing.assert_allclose(compliance_start(p, dp), 1 / c - 1, rtol=1e-14)
    assert compliance_start(0.0, 3.0) == 0.0  # never stiffer than rigid
    np.testing.assert_allclose(compliance_start(0.0, -1e8), 1 / (1 + 1e8) - 1, rtol=1e-12)


# ---------------------------------------------------------------------------
# derivatives: Nelson (the engine's path) vs jacfwd through eigh vs differences
# ---------------------------------------------------------------------------

L_SENSORS = ["3:ux", "5:uz", "5:ux", "7:uy", "7:uz"]
L_MODES = tuple(range(4))


@pytest.fixture(scope="module")
def l_frame():
    return make_l_frame()


def make_l_frame():
    """A column (nodes 1-5, along z) and a beam (5-9, along x) meeting at node 5, with joint and EI candidates."""
    nodes = tuple((k + 1, 0.0, 0.0, 0.75 * k) for k in range(5)) + tuple((6 + k, 0.8 * (k + 1), 0.3 * (k + 1), 3.0) for k in range(4))
    els = tuple((k + 1, k + 1, k + 2, "s", "col", (1.0, 0.0, 0.0)) for k in range(4)) + tuple(
        (5 + k, 5 + k, 6 + k, "s", "beam", (0.0, 0.0, 1.0)) for k in range(4))
    spec = validate3d(Frame3DSpec(
        name="L frame", mass="consistent", materials={"s": {"E": E, "nu": 0.3, "rho": RHO}},
        sections={"col": COL, "beam": BEAM}, nodes=nodes, elements=els,
        supports=((1, ALL6), (9, ("uz",))), point_masses=((5, 50.0, (0.0, 0.0, 0.0)),),
        subdomains={"col": (1, 2, 3, 4), "beam": (5, 6, 7, 8)}))
    names = ["joint.5.i.rz", "joint.4.j.rz", "beam.EI", "col.EIz"]
    return frame_affine_model(spec, params=names), names


def _fd_in_stiffness(model, j, p, modes, sensors, rel=0.1):
    """d/dp of the sensor rows by sixth-order central differences in the joint's stiffness `k`.

    `K(k) = K(p = -1) + k E_delta` (formed once, so that the nominal `k_0` does
    not round every trial), `dk/dp = k_0`; steps `rel k`, `rel k / 2`, `rel k / 4`.
    """
    base = p.copy()
    base[j] = -1.0
    K, M = (np.asarray(a) for a in model.matrices(base))
    Kj, _ = model.influence_dense(j)
    k0 = float(np.max(Kj))
    E_d = Kj / k0
    k = k0 * (1.0 + p[j])
    w, s = list(modes), list(sensor_indices(model, sensors))
    d = []
    for q in range(3):
        h = rel * k / 2**q
        lp, fp = _scipy_eigh(K + (k + h) * E_d, M, model.massless, (0, max(w)), model.stiff)
        lm, fm = _scipy_eigh(K + (k - h) * E_d, M, model.massless, (0, max(w)), model.stiff)
        d.append(np.concatenate([(fp[np.ix_(s, w)] - fm[np.ix_(s, w)]).T.ravel(), lp[w] - lm[w]]) / (2 * h))
    r1, r2 = (4 * d[1] - d[0]) / 3, (4 * d[2] - d[1]) / 3
    return k0 * (16 * r2 - r1) / 15


@pytest.mark.parametrize("state", ["nominal", "flexible", "nearly pinned"])
def test_joint_sensitivities_nelson_jacfwd_differences(l_frame, state):
    model, names = l_frame
    a = 4 * E * BEAM["Iz"] / np.hypot(0.8, 0.3)
    p = np.zeros(len(names))
    if state != "nominal":
        factor = {"flexible": 1.0, "nearly pinned": 0.01}[state]
        p = p_of(model, "joint.5.i.rz", factor * a) + p_of(model, "joint.4.j.rz", 2.0 * a)
        p[2], p[3] = -0.2, 0.1
    S_nel = np.asarray(sensitivity_matrix(model, p, L_MODES, L_SENSORS, "nelson").S)
    S_jac = np.asarray(sensitivity_matrix(model, p, L_MODES, L_SENSORS, "jacfwd").S)
    assert blockwise_rel(S_nel, S_jac, len(L_MODES), len(L_SENSORS)) < 1e-7
    if state == "nominal":
        # at the rigid nominal the first-order effect is a / k0 of a flexible
        # joint's: small, but there and exact (differences cannot resolve it,
        # eps lambda_max drowns a 1e-9 change; jacfwd through eigh is the check)
        assert 0 < np.max(np.abs(S_nel[:, 0])) < 1e-6 * np.max(np.abs(S_nel[:, 2]))
        return
    n_s = len(L_SENSORS)
    # (in series with a nearly pinned beam the column's joint hardly acts:
    # its derivatives are then at the differences' noise)
    for j in (0, 1) if state == "flexible" else (0,):
        # the modes the joint moves (a mode it hardly touches has derivatives
        # at the differences' noise: eps over a step of 10 % of k, times k0)
        dlam = np.abs(S_nel[len(L_MODES) * n_s:, j])
        moved = [r for r in range(len(L_MODES)) if dlam[r] > 1e-4 * dlam.max()]
        assert len(moved) >= 2
        rows = [r * n_s + s for r in moved for s in range(n_s)] + [len(L_MODES) * n_s + r for r in moved]
        fd = _fd_in_stiffness(model, j, p, L_MODES, L_SENSORS)
        err = blockwise_rel(S_nel[rows, j][:, None], fd[rows][:, None], len(moved), n_s)
        assert err < 1e-7, (names[j], state, err)


# ---------------------------------------------------------------------------
# closed form: a cantilever on a rotational spring
# ---------------------------------------------------------------------------


def spring_cantilever_roots(K, count=3):
    """`beta_n L` of a uniform Euler-Bernoulli cantilever whose root is a rotational spring, `K = k L / EI`.

    The characteristic determinant of `w = A cosh bx + B sinh bx + C cos bx +
    D sin bx` with `w(0) = 0`, `EI w''(0) = k w'(0)`, `w''(L) = w'''(L) = 0`
    (Blevins, *Formulas for Natural Frequency and Mode Shape*, 1979, ch. 8;
    Karnovsky & Lebed, *Formulas for Structural Dynamics*, 2001, ch. 5): it
    tends to the clamped-free `1 + cos b cosh b = 0` as `K -> infinity`.
    """

    def det(b):
        ch, sh, c, s = np.cosh(b), np.sinh(b), np.cos(b), np.sin(b)
        A = np.array([[1, 0, 1, 0], [b, -K, -b, -K], [ch, sh, -c, -s], [sh, ch, s, -c]])
        return np.linalg.det(A) / ch

    grid = np.linspace(0.05, 3 * np.pi * count, 4000)
    vals = [det(b) for b in grid]
    roots = [scipy.optimize.brentq(det, grid[i], grid[i + 1]) for i in range(len(grid) - 1) if vals[i] * vals[i + 1] < 0]
    return np.array(roots[:count])


def test_spring_cantilever_closed_form():
    # The element's inertia turns with its end, through the joint (`_joints`):
    # the consistent-mass beam's h^4 convergence, which the errors over two
    # meshes show (the fundamental is at the closed form's own precision).
    np.testing.assert_allclose(spring_cantilever_roots(1e9, 2), [1.8751040687, 4.6940911330], rtol=1e-7)
    L = 2.0
    sec = {"A": 1.0e-3, "Iy": 2.0e-7, "Iz": 8.0e-7, "J": 1.0e-7, "Iy_rot": 0.0, "Iz_rot": 0.0}
    EI = E * sec["Iz"]
    for K in (0.5, 2.0, 10.0):
        ref = spring_cantilever_roots(K) ** 2 / (2 * np.pi * L**2) * np.sqrt(EI / (RHO * sec["A"]))
        errs = []
        for n in (20, 40):
            model = frame_affine_model(line_beam(n, L, sec, supports=[(1, ALL6)]), params=["joint.1.i.rz"])
            K_, M_ = (np.asarray(x) for x in model.matrices(p_of(model, "joint.1.i.rz", K * EI / L)))
            f = np.sqrt(_scipy_eigh(K_, M_, model.massless, stiff=model.stiff)[0]) / (2 * np.pi)
            # the x-y plane (EIz) modes among those of both planes and of torsion
            got = np.array([f[np.argmin(np.abs(f - r))] for r in ref])
            errs.append(np.abs(got / ref - 1))
        assert np.all(errs[1] < 2e-6), (K, errs[1])
        resolved = errs[1] > 1e-8
        assert np.sum(resolved) >= 2 and np.all(errs[0][resolved] / errs[1][resolved] > 12.0), (K, errs)


# ---------------------------------------------------------------------------
# correction: the fit converges to the true stiffness; the updated model file
# ---------------------------------------------------------------------------


def measured_of(truth_spec, seed, count=6, eig_pct=0.4, shape_pct=2.0):
    truth = frame_affine_model(truth_spec, params=[])
    modes = modal_analysis(truth, count=count)
    rows = [truth.dof_index(f"{n}:{d}") for n, d in SENSORS]
    f, z = add_noise(modes.elastic_frequencies_hz, modes.elastic_shapes[rows], eig_pct, shape_pct,
                     np.random.default_rng(seed))
    return MeasuredModes(sensors=SENSORS, frequencies_hz=f, shapes=z, frequency_pct=0.3, shape_pct=3.0,
                         source="hidden joint (simulated)")


def test_fit_finds_the_stiffness_and_the_updated_model_reproduces_it(nominal):
    a = 4 * E * BEAM["Iz"] / 2.0
    k_true = 0.5 * a
    truth = frame(releases=[(5, "i", ("rz",), k_true)])
    measured = measured_of(truth, seed=0, eig_pct=0.0, shape_pct=0.0)  # noise-free: the fit must land on k
    model = LoadedModel(frame_affine_model(nominal, params=["joint.5.i.rz", "B1.EI"]), nominal, "frame")
    fit = correct(model, measured, ["joint.5.i.rz"])  # the default start: the compliance step
    assert fit.converged
    np.testing.assert_allclose(fit.values[0], k_true, rtol=1e-6)
    assert fit.std[0] > 0 and np.isfinite(fit.std[0])
    updated = updated_spec3d(nominal, fit.names, fit.values)
    assert (5, "i", ("rz",), float(fit.values[0])) in updated.releases
    np.testing.assert_allclose(elastic_hz(frame_affine_model(updated, params=[])),
                               elastic_hz(model.affine, fit.p), rtol=1e-9)


# ---------------------------------------------------------------------------
# hidden effect: a flexible or pinned beam-column connection, named first
# ---------------------------------------------------------------------------

KINDS = ("EA", "EI", "GJ", "rhoA", "mass", "spring", "joint")
# At corner 11 about global y the column's top (element 1, end j, local rz)
# and beam B1's end (element 5, end i, local rz) are the only members that
# bend: a spring on either side of the node is one physics (up to the
# torsion of beam B4 and the node's share of inertia), and the data may name
# either; any other joint, subdomain or extension is wrong.
SAME_JOINT = {"joint.5.i.rz", "joint.1.j.rz"}


@pytest.fixture(scope="module")
def candidates(nominal):
    return LoadedModel(frame_affine_model(nominal, kinds=KINDS), nominal, "hidden-joint frame")


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("case", ["flexible", "pinned"])
def test_hidden_joint_is_named_first(candidates, case, seed):
    a = 4 * E * BEAM["Iz"] / 2.0
    k = 0.5 * a if case == "flexible" else None  # pinned: a free release in truth (model-form error too)
    measured = measured_of(frame(releases=[(5, "i", ("rz",), k)]), seed)
    result = localize(candidates, measured)
    assert result.selected and result.selected[0] in SAME_JOINT, (case, seed, result.selected)
    if case == "flexible" and result.selected[0] == "joint.5.i.rz":
        assert abs(result.values[0] / k - 1) < 0.1
    if case == "pinned":
        assert result.values[0] < 0.05 * a
    # the corrected frequencies land within the noise (+-0.2 %)
    fit = result.correction
    f_model = elastic_hz(candidates.affine, fit.p, count=10)
    f_test = measured.frequencies_hz[np.array(fit.pairs.test) - 1]
    err = f_model[np.array(fit.pairs.model) - 1] / f_test - 1
    assert np.max(np.abs(err)) < 0.004, err


@pytest.mark.slow
def test_cli_update_with_joints_writes_the_joint_as_a_releases_spring(tmp_path, nominal):
    import json

    from jaxupdate.cli._main import main
    from jaxupdate.io import read_model_file, write_model_file, write_modes_json

    a = 4 * E * BEAM["Iz"] / 2.0
    write_model_file(frame(candidates=["joint.5.i.rz", "joint.1.j.rz"]), tmp_path / "frame.toml")
    write_modes_json(measured_of(frame(releases=[(5, "i", ("rz",), 0.5 * a)]), seed=1), tmp_path / "test.json")
    out = tmp_path / "updated.toml"
    argv = ["update", tmp_path / "frame.toml", tmp_path / "test.json", "--params", "EI,joint", "--out", out,
            "--json", tmp_path / "update.json"]
    assert main([str(x) for x in argv]) == 0
    res = json.loads((tmp_path / "update.json").read_text())
    first = res["selected"][0]
    assert first["name"] in SAME_JOINT and first["unit"] == "N m/rad", first
    e, end = int(first["name"].split(".")[1]), first["name"].split(".")[2]
    updated = read_model_file(out)
    assert (e, end, ("rz",), first["value"]) in updated.releases and first["name"] not in updated.candidates
    # the updated model's own frequencies are those the update reports after
    # the correction (to the other candidates' nominal rigidity, ~5e-8)
    f_after = elastic_hz(frame_affine_model(updated, params=[]), count=10)
    for pair in res["after"]["pairs"]:
        f_test = json.loads((tmp_path / "test.json").read_text())["modes"][pair["test"] - 1]["frequency_hz"]
        np.testing.assert_allclose(f_after[pair["model"] - 1] / f_test - 1, pair["frequency_error_pct"] / 100,
                                   atol=2e-7)
