"""The stepwise method on data as real tests deliver them (issue 12): hidden effects must be named first.

Every structure is built here and small (tens of DOF); every case runs over
three noise seeds, with the paper's noise model (uniform errors of a stated
half-width on eigenvalues and on shape components, `add_noise`):

- (a) a mast with cross-arms, 10 translational sensors for 38 DOF, local arm
  modes and an unmodelled instrument mass at an arm tip;
- (b) the uncertainty stated twice the actual noise, a single stiffness loss
  that moves one eigenvalue by 5 of its stated standard deviations;
- (c) the uncertainty stated half the actual noise: at most one spurious
  cause, and a warning about the statement;
- (d) a plane cross of four identical clamped arms (repeated eigenvalues in
  the nominal model) with one arm's bending stiffness low;
- (e) model-form error: the hidden change on half of a subdomain's elements.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from jaxupdate import LoadedModel, MeasuredModes
from jaxupdate.modal._pairing import model_clusters
from jaxupdate.correlation._distance import UNIFORM_STD
from jaxupdate.model._frame import FrameSpec, validate
from jaxupdate.updating._localization import localize
from jaxupdate.modal._analysis import modal_analysis
from jaxupdate.model._sparse import sparse_from_dense
from jaxupdate.updating._stepwise import largest_residual, variance_factors
from jaxupdate.model._frames import frame_affine_model
from jaxupdate.correlation._correlate import correlate
from jaxupdate.examples.garteur import add_noise

SEEDS = (0, 1, 2)
STEEL = {"steel": {"E": 2.1e11, "rho": 7850.0}}


def _spec(name, nodes, elements, supports, subdomains, sections) -> FrameSpec:
    return validate(FrameSpec(name=name, mass="consistent", materials=STEEL, sections=sections, nodes=tuple(nodes),
                              elements=tuple(elements), supports=tuple(supports), subdomains=subdomains))


def _chain(nodes, elements, a, b, n, sec):
    """`n` elements from node `a` to node `b` (new nodes in between); returns their ids."""
    xy = {k: (x, y) for k, x, y in nodes}
    ids = [a]
    for k in range(1, n):
        t = k / n
        nid = max(xy) + 1
        nodes.append((nid, xy[a][0] + t * (xy[b][0] - xy[a][0]), xy[a][1] + t * (xy[b][1] - xy[a][1])))
        xy[nid] = nodes[-1][1:]
        ids.append(nid)
    ids.append(b)
    out = []
    for i, j in zip(ids[:-1], ids[1:]):
        elements.append((len(elements) + 1, i, j, "steel", sec))
        out.append(len(elements))
    return tuple(out)


def mast() -> FrameSpec:
    """A clamped 4 m mast with light cross-arms (0.8 m left, 1 m right) at 2 m and 4 m (nodes 7, 9, 11, 13 the tips)."""
    nodes = [(k + 1, 0.0, float(k)) for k in range(5)]
    # left arms 0.8 m, right arms 1 m: with equal arms their local modes are a repeated pair (case (d)'s subject)
    nodes += [(6, -0.4, 2.0), (7, -0.8, 2.0), (8, 0.5, 2.0), (9, 1.0, 2.0),
              (10, -0.4, 4.0), (11, -0.8, 4.0), (12, 0.5, 4.0), (13, 1.0, 4.0)]
    el = [(1, 1, 2), (2, 2, 3), (3, 3, 4), (4, 4, 5), (5, 3, 6), (6, 6, 7), (7, 3, 8), (8, 8, 9),
          (9, 5, 10), (10, 10, 11), (11, 5, 12), (12, 12, 13)]
    elements = [(e, i, j, "steel", "mast" if e <= 4 else "arm") for e, i, j in el]
    sub = {"M1": (1, 2), "M2": (3, 4), "A2L": (5, 6), "A2R": (7, 8), "A4L": (9, 10), "A4R": (11, 12)}
    sections = {"mast": {"A": 4.0e-3, "I": 6.0e-6}, "arm": {"A": 6.0e-4, "I": 1.2e-7}}
    return _spec("mast with cross-arms", nodes, elements, [(1, ("ux", "uy", "rz"))], sub, sections)


def two_storey(n_per: int = 2, split: bool = False) -> FrameSpec:
    """A one-bay, two-storey clamped frame; subdomains the four column segments and two beams.

    `split=True` makes the lower half of `C0L`'s elements a subdomain `H` of its own (the truth of case (e)).
    """
    nodes = [(1, 0.0, 0.0), (2, 4.0, 0.0), (3, 0.0, 3.0), (4, 4.0, 3.0), (5, 0.0, 6.0), (6, 4.0, 6.0)]
    elements: list = []
    sub = {
        "C0L": _chain(nodes, elements, 1, 3, n_per, "col"), "C0R": _chain(nodes, elements, 2, 4, n_per, "col"),
        "C1L": _chain(nodes, elements, 3, 5, n_per, "col"), "C1R": _chain(nodes, elements, 4, 6, n_per, "col"),
        "B1": _chain(nodes, elements, 3, 4, n_per, "beam"), "B2": _chain(nodes, elements, 5, 6, n_per, "beam"),
    }
    if split:  # (subdomains do not overlap: C0L keeps its upper half)
        sub["H"], sub["C0L"] = sub["C0L"][: n_per // 2], sub["C0L"][n_per // 2 :]
    sections = {"col": {"A": 6.0e-3, "I": 7.56e-6}, "beam": {"A": 4.0e-3, "I": 5.0e-6}}
    return _spec("two-storey frame", nodes, elements, [(1, ("ux", "uy", "rz")), (2, ("ux", "uy", "rz"))], sub, sections)


def cross(n_per: int = 3) -> FrameSpec:
    """A plane cross of four identical 1.5 m arms clamped at their outer ends (fourfold symmetric)."""
    nodes = [(1, 0.0, 0.0), (2, 1.5, 0.0), (3, 0.0, 1.5), (4, -1.5, 0.0), (5, 0.0, -1.5)]
    elements: list = []
    sub = {f"arm{k}": _chain(nodes, elements, 1, k + 1, n_per, "arm") for k in range(1, 5)}
    sections = {"arm": {"A": 2.0e-3, "I": 1.0e-6}}
    return _spec("cross", nodes, elements, [(k, ("ux", "uy", "rz")) for k in (2, 3, 4, 5)], sub, sections)


def cross8(n_per: int = 3) -> FrameSpec:
    """A plane cross of eight identical 1.5 m arms at 45 degrees, clamped at their outer ends.

    Repeated eigenvalues beyond those of a symmetry pair: 8 - 3 modes in which
    the centre stays still (a fivefold cluster at 183.8 Hz), and with one arm
    changed the other seven still hold a fourfold one.
    """
    nodes = [(1, 0.0, 0.0)] + [(k + 2, 1.5 * np.cos(k * np.pi / 4), 1.5 * np.sin(k * np.pi / 4)) for k in range(8)]
    elements: list = []
    sub = {f"arm{k}": _chain(nodes, elements, 1, k + 1, n_per, "arm") for k in range(1, 9)}
    sections = {"arm": {"A": 2.0e-3, "I": 1.0e-6}}
    return _spec("cross8", nodes, elements, [(k, ("ux", "uy", "rz")) for k in range(2, 10)], sub, sections)


def measure(spec, truth: dict, seed: int, sensors, *, n_modes: int, noise=(1.0, 10.0), stated=None) -> MeasuredModes:
    """Modes of `spec` with the hidden `truth` at `sensors`, noise half-widths `noise` (eigenvalue %, shape %),
    and an uncertainty block `stated` (`(frequency_pct, shape_pct)`; default: the noise as it is)."""
    names = list(truth)
    model = frame_affine_model(spec, params=names)
    modes = modal_analysis(model, np.array([truth[n] for n in names]), count=n_modes)
    rows = [model.dof_index(f"{n}:{d}") for n, d in sensors]
    f, z = add_noise(modes.elastic_frequencies_hz, modes.elastic_shapes[rows], noise[0], noise[1],
                     np.random.default_rng(seed))
    fp, sp = (noise[0] / 2.0, noise[1]) if stated is None else stated
    return MeasuredModes(sensors=tuple(sensors), frequencies_hz=f, shapes=z, frequency_pct=fp, shape_pct=sp)


def _all_sensors(spec, model):
    return [(n, d) for n, _, _ in spec.nodes for d in ("ux", "uy") if f"{n}:{d}" in model.dof_labels]


def _assert_json(res):
    doc = json.loads(json.dumps(res.to_json(), allow_nan=False))
    for row in doc["selected"]:
        assert "alternatives" in row and np.isfinite(row["value"]) and np.isfinite(row["std"])
    return doc


# ---------------------------------------------------------------------------
# (a) few sensors, local modes, an unmodelled point mass
# ---------------------------------------------------------------------------


@pytest.mark.slow
def test_a_few_sensors_local_modes_unmodelled_mass():
    spec = mast()
    model = LoadedModel(frame_affine_model(spec, kinds=("EI", "mass")), spec, None)
    # 10 translational sensors for 38 DOF: the mast's sway at two levels, the arms' vertical motion
    sensors = [(3, "ux"), (5, "ux")] + [(n, "uy") for n in range(6, 14)]
    for seed in SEEDS:
        # 1.5 kg at the tip of a 1 m arm of 4.7 kg: the arm's local mode drops by a third (paired by its MAC >= 0.9
        # across the 30 % window); at 3 kg it drops further, pairs by neither and is left out
        meas = measure(spec, {"mass.13": 1.5}, seed, sensors, n_modes=8)
        corr = correlate(model, meas)
        for r in corr.pairs:  # no absurd pairs: within the window or an overwhelming MAC
            assert abs(r["frequency_error_pct"]) <= 30.0 or r["mac"] >= 0.9, r
        res = localize(model, meas)
        assert res.selected and res.selected[0] == "mass.13", (seed, res.selected, res.stop_reason)
        assert res.values[0] == pytest.approx(1.5, abs=5 * res.std[0] + 0.15)
        _assert_json(res)


# ---------------------------------------------------------------------------
# (b), (c): uncertainty stated too large, too small
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def frame():
    spec = two_storey()
    model = LoadedModel(frame_affine_model(spec, kinds=("EI", "rhoA")), spec, None)
    return spec, model, _all_sensors(spec, model.affine)


@pytest.mark.slow
def test_b_conservative_statement_does_not_blind_the_engine(frame):
    spec, model, sensors = frame
    truth = {"C1L.EI": -0.12}
    # The eigenvalue shift the loss gives, and a statement putting the largest at 5 stated standard
    # deviations; the actual noise is half the statement on eigenvalues and on shapes.
    lam0 = modal_analysis(model.affine, count=6).elastic_eigenvalues
    one = frame_affine_model(spec, params=["C1L.EI"])
    lam1 = modal_analysis(one, np.array([truth["C1L.EI"]]), count=6).elastic_eigenvalues
    shift = float(np.max(np.abs(lam1 / lam0 - 1.0)))
    sigma = shift / 5.0  # the stated std of a relative eigenvalue
    half_width_pct = 100.0 * sigma / UNIFORM_STD
    stated = (half_width_pct / 2.0, 4.0)
    for seed in SEEDS:
        meas = measure(spec, truth, seed, sensors, n_modes=6, noise=(half_width_pct / 2.0, 2.0), stated=stated)
        res = localize(model, meas)
        assert res.selected and res.selected[0] == "C1L.EI", (seed, res.selected, res.stop_reason)
        assert res.variance["shape"]["verdict"] == "uncertainty stated too large", res.variance
        assert any("conservative" in w for w in res.warnings), res.warnings
        _assert_json(res)


@pytest.mark.slow
def test_c_understated_uncertainty_does_not_flood_the_selection(frame):
    spec, model, sensors = frame
    truth = {"C0L.EI": -0.3}
    for seed in SEEDS:
        meas = measure(spec, truth, seed, sensors, n_modes=6, noise=(1.0, 10.0), stated=(0.25, 5.0))
        res = localize(model, meas)
        assert res.selected and res.selected[0] == "C0L.EI", (seed, res.selected)
        assert len(res.selected) <= 2, (seed, res.selected, [s.to_json()["statistic"] for s in res.steps])
        assert res.variance["shape"]["verdict"] == "uncertainty stated too small", res.variance
        assert any("statement looks too small" in w for w in res.warnings), res.warnings


# ---------------------------------------------------------------------------
# (d) a symmetric structure, (e) model-form error
# ---------------------------------------------------------------------------


@pytest.mark.slow
def test_d_symmetric_cross_with_one_damaged_arm():
    spec = cross()
    model = LoadedModel(frame_affine_model(spec, kinds=("EA", "EI")), spec, None)
    f0 = modal_analysis(model.affine, count=8).elastic_frequencies_hz
    assert model_clusters(f0), f0  # the nominal model has repeated eigenvalues
    sensors = _all_sensors(spec, model.affine)
    for seed in SEEDS:
        meas = measure(spec, {"arm2.EI": -0.3}, seed, sensors, n_modes=6)
        res = localize(model, meas)
        assert res.selected and res.selected[0] == "arm2.EI", (seed, res.selected, res.stop_reason, res.warnings)
        assert np.all(np.isfinite(res.std)), res.std
        assert res.values[0] == pytest.approx(-0.3, abs=0.08)
        _assert_json(res)


@pytest.mark.slow
def test_d_eightfold_cross_with_clusters_that_stay_in_the_damaged_structure():
    # the damaged test structure keeps a fourfold cluster (seven healthy arms) and so does the model
    # along the fit: the shape residual compares the test shapes with the model's eigenspace
    spec = cross8()
    model = LoadedModel(frame_affine_model(spec, kinds=("EA", "EI")), spec, None)
    assert [len(c) for c in model_clusters(modal_analysis(model.affine, count=8).elastic_frequencies_hz)] == [2, 5]
    inner = [n for n, x, y in spec.nodes if n > 9 and abs(np.hypot(x, y) - 0.5) < 1e-6]
    sensors = [(n, d) for n in inner for d in ("ux", "uy")]  # one pair per arm, next to the centre
    for seed in SEEDS:
        meas = measure(spec, {"arm2.EI": -0.29}, seed, sensors, n_modes=8)
        res = localize(model, meas)
        assert res.selected and res.selected[0] == "arm2.EI", (seed, res.selected, res.stop_reason)
        assert np.all(np.isfinite(res.std)), res.std
        assert res.values[0] == pytest.approx(-0.29, abs=0.08)
        if seed == SEEDS[0]:
            # the sparse model's cluster rows (bordered solve) give the dense result; with NaN rows left
            # out it named nothing (112 of 136 rows lost)
            sparse = localize(LoadedModel(sparse_from_dense(model.affine), spec, None), meas)
            assert sparse.selected == res.selected, (sparse.selected, sparse.stop_reason)
            np.testing.assert_allclose(sparse.values, res.values, rtol=0, atol=1e-6)
            np.testing.assert_allclose(sparse.std, res.std, rtol=1e-4)
            assert not [w for w in sparse.warnings if "not finite" in w or "no derivative" in w], sparse.warnings


@pytest.mark.slow
def test_e_model_form_error_on_half_a_subdomain():
    spec = two_storey(n_per=4)
    truth_spec = two_storey(n_per=4, split=True)
    model = LoadedModel(frame_affine_model(spec, kinds=("EI", "rhoA")), spec, None)
    sensors = _all_sensors(spec, model.affine)[::2]
    for seed in SEEDS:
        meas = measure(truth_spec, {"H.EI": -0.5}, seed, sensors, n_modes=6)
        res = localize(model, meas)
        assert res.selected and res.selected[0] == "C0L.EI", (seed, res.selected, res.stop_reason)


# ---------------------------------------------------------------------------
# Statistics, against independent references
# ---------------------------------------------------------------------------


def test_variance_factors_and_largest_residual_by_hand(frame):
    from jaxupdate.correlation._distance import ModalProblem

    spec, model, sensors = frame
    meas = measure(spec, {}, 0, sensors, n_modes=4)
    problem = ModalProblem(model.affine, meas)
    assert problem.n_pairs == problem.n_slots
    rng = np.random.default_rng(3)
    b = np.zeros(problem.n_slots * (problem.n_sensors + 1))
    n_z = problem.n_slots * problem.n_sensors
    b[:n_z] = rng.normal(size=n_z) * 0.5   # shape rows: variance 0.25
    b[n_z:] = rng.normal(size=problem.n_slots) * 3.0
    v = variance_factors(problem, b)
    # no fitted parameters: dof = rows (minus one MSF per mode on the shape rows)
    assert v["shape"]["dof"] == n_z - problem.n_pairs
    assert v["shape"]["factor"] == pytest.approx(np.sum(b[:n_z] ** 2) / (n_z - problem.n_pairs))
    assert v["eigenvalue"]["factor"] == pytest.approx(np.sum(b[n_z:] ** 2) / problem.n_slots)
    assert v["shape"]["verdict"] == "uncertainty stated too large"
    # a one-parameter fit takes its leverage off: trace of the hat matrix = 1
    S = rng.normal(size=(b.size, 1))
    v1 = variance_factors(problem, b, S)
    assert v1["shape"]["dof"] + v1["eigenvalue"]["dof"] == pytest.approx(v["shape"]["dof"] + v["eigenvalue"]["dof"] - 1)
    z, bound, i = largest_residual(problem, b)
    assert z == pytest.approx(np.max(np.abs(b))) and i == int(np.argmax(np.abs(b)))
    from scipy.stats import norm

    assert bound == pytest.approx(norm.ppf(1 - 0.01 / (2 * problem.n_rows)))


def test_correlation_table_of_a_rotated_cluster_is_the_pairing_s():
    # On the symmetric cross the nominal model's repeated modes are rotated to the
    # test shapes by the pairing; the table must report the MAC of that basis (the
    # MAC matrix's entry), not of a basis rotated twice (which gave a used pair of
    # MAC 0.0006 after an update on the GARTEUR benchmark's seed 3).
    spec = cross()
    model = LoadedModel(frame_affine_model(spec, kinds=("EA", "EI")), spec, None)
    meas = measure(spec, {"arm2.EI": -0.3}, 0, _all_sensors(spec, model.affine), n_modes=6, noise=(0.0, 0.0))
    corr = correlate(model, meas)
    assert len(corr.pairs) == 6
    for r in corr.pairs:
        assert r["mac"] == pytest.approx(corr.mac_matrix[r["test"] - 1, r["model"] - 1], abs=1e-12)
        assert r["mac"] >= 0.5  # the pairing threshold
