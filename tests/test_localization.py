"""Localization: hidden effects in simulated data must be named, on frames built here.

The frame: two bays, two storeys, pinned bases (`ux uy` fixed, so a
`spring.<node>.rz` candidate stands at every base), 3 elements per member;
subdomains: the six column segments and the beams of each floor (8 subdomains,
24 subdomain parameters, 26 point masses and 3 springs as candidates). Test
data: 8 modes at `ux`, `uy` of every free node with the paper's noise model
(1 % on eigenvalues, 10 % on shape components) and an uncertainty block that
states it. The default method must name the hidden parameter first (single
effects) or both within the first four (two effects); the paper's methods are
run on the same data and their results reported (`-s` prints them; they are
also recorded as test properties), not required to pass.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg

from jaxupdate.correlation._distance import ModalProblem
from jaxupdate.model._frame import FrameSpec, validate
from jaxupdate.updating._fuzzy import fuzzy_distance, fuzzy_selection
from jaxupdate.updating._localization import (
    LocalizationResult,
    best_subspace,
    collinear_groups,
    localize,
)
from jaxupdate.modal._analysis import modal_analysis
from jaxupdate.model._frames import frame_affine_model
from jaxupdate.examples.garteur import add_noise
from jaxupdate import LoadedModel, MeasuredModes

SEEDS = (0, 1, 2)


def multibay_frame(bays: int = 2, storeys: int = 2, n_per: int = 3, *, pinned: bool = True) -> FrameSpec:
    """A plane frame of `bays` x `storeys` with columns `C<c><l>` and floor beams `F<l>` as subdomains."""
    w, h = 4.0, 3.0
    nodes, joints = [], {}
    for lev in range(storeys + 1):
        for c in range(bays + 1):
            joints[(c, lev)] = len(nodes) + 1
            nodes.append((len(nodes) + 1, c * w, lev * h))
    xy = {n: (x, y) for n, x, y in nodes}
    elements, sub = [], {}

    def member(a, b, sec):
        (xa, ya), (xb, yb) = xy[a], xy[b]
        chain = [a]
        for k in range(1, n_per):
            nid = len(nodes) + 1
            t = k / n_per
            nodes.append((nid, xa + t * (xb - xa), ya + t * (yb - ya)))
            xy[nid] = nodes[-1][1:]
            chain.append(nid)
        chain.append(b)
        els = []
        for i, j in zip(chain[:-1], chain[1:]):
            elements.append((len(elements) + 1, i, j, "steel", sec))
            els.append(len(elements))
        return els

    for lev in range(storeys):
        for c in range(bays + 1):
            sub[f"C{c}{lev}"] = tuple(member(joints[(c, lev)], joints[(c, lev + 1)], "col"))
    for lev in range(1, storeys + 1):
        sub[f"F{lev}"] = tuple(e for c in range(bays) for e in member(joints[(c, lev)], joints[(c + 1, lev)], "beam"))
    fixed = ("ux", "uy") if pinned else ("ux", "uy", "rz")
    return validate(
        FrameSpec(
            name=f"{bays}-bay {storeys}-storey frame",
            mass="consistent",
            materials={"steel": {"E": 2.1e11, "rho": 7850.0}},
            sections={"col": {"A": 6.0e-3, "I": 7.56e-6}, "beam": {"A": 4.0e-3, "I": 5.0e-6}},
            nodes=tuple(nodes),
            elements=tuple(elements),
            supports=tuple((joints[(c, 0)], fixed) for c in range(bays + 1)),
            subdomains=sub,
        )
    )


def simulate(spec, truth: dict, seed: int, *, n_modes: int = 8, eig_pct: float = 1.0, shape_pct: float = 10.0,
             stated: tuple[float, float] | None = None):
    """Measured modes of the frame with the hidden `truth` parameters, the paper's noise, a matching uncertainty block.

    `stated` overrides the uncertainty block `(frequency_pct, shape_pct)` (e.g. for noise-free data).
    """
    names = list(truth)
    model = frame_affine_model(spec, params=names)
    modes = modal_analysis(model, np.array([truth[n] for n in names]), count=n_modes)
    sensors = [(n, d) for n, _, _ in spec.nodes for d in ("ux", "uy") if f"{n}:{d}" in model.dof_labels]
    rows = [model.dof_index(f"{n}:{d}") for n, d in sensors]
    rng = np.random.default_rng(seed)
    f, z = add_noise(modes.elastic_frequencies_hz, modes.elastic_shapes[rows], eig_pct, shape_pct, rng)
    fp, sp = (eig_pct / 2.0, shape_pct) if stated is None else stated
    return MeasuredModes(sensors=tuple(sensors), frequencies_hz=f, shapes=z, frequency_pct=fp, shape_pct=sp)


@pytest.fixture(scope="module")
def spec():
    return multibay_frame()


@pytest.fixture(scope="module")
def model(spec):
    return LoadedModel(frame_affine_model(spec), spec, None)


def test_frame_has_the_candidates_the_cases_need(model):
    names = model.affine.param_names
    assert model.affine.n_dof <= 100
    assert len([n for n in names if n.endswith(".EI")]) == 8
    assert {"spring.1.rz", "spring.2.rz", "spring.3.rz"} <= set(names)
    assert "mass.20" in names and "F1.rhoA" in names


# ---------------------------------------------------------------------------
# Hidden effects
# ---------------------------------------------------------------------------

#: Node 20 is inside floor 1's first beam, 25 inside floor 2's first beam; node 1 a pinned base.
CASES = {
    "stiffness loss (EI)": {"C10.EI": -0.3},
    "mass change in a subdomain": {"F1.rhoA": 0.4},
    "added point mass": {"mass.20": 30.0},
    "flexible support": {"spring.1.rz": 2.0e6},
    "two effects": {"C00.EI": -0.3, "mass.25": 30.0},
}

REPORT: dict[str, dict] = {}


def _hit(selected, truth, within):
    return all(t in selected[:within] for t in truth)


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_hidden_effect_is_named(case, spec, model, record_property):
    truth = CASES[case]
    within = 1 if len(truth) == 1 else 4
    hits = {"stepwise": 0, "subspace": 0, "fuzzy": 0}
    rows = []
    for seed in SEEDS:
        measured = simulate(spec, truth, seed)
        default = localize(model, measured)
        assert default.method == "stepwise"
        for name, res in (("stepwise", default), ("subspace", localize(model, measured, "subspace")),
                          ("fuzzy", localize(model, measured, "fuzzy"))):
            hit = _hit(list(res.selected), truth, within)
            hits[name] += hit
            rows.append((seed, name, hit, list(res.selected[:5])))
        assert _hit(list(default.selected), truth, within), (
            f"{case}, seed {seed}: the default method selected {default.selected} ({default.stop_reason})"
        )
        for t in truth:
            k = default.selected.index(t)
            v, s = default.values[k], default.std[k]
            assert abs(v - truth[t]) <= 5.0 * s + 0.1 * abs(truth[t]), (t, v, s, truth[t])
    REPORT[case] = {m: f"{h}/{len(SEEDS)}" for m, h in hits.items()}
    record_property("hits", json.dumps(REPORT[case]))
    print(f"\n{case}: hits over seeds {REPORT[case]}")
    for r in rows:
        print("   ", *r)


@pytest.mark.slow
def test_undetectable_axial_loss_is_not_invented(spec, model):
    # Halving a column's EA barely moves the 8 lowest (bending) modes: the data
    # are within their stated uncertainty, and the default method says so
    # rather than naming a parameter the data do not support.
    # The premise is checked independently: the nominal model's chi-square
    # against the 99 % quantile of chi2(dof). Where it holds, nothing may be
    # selected; where the data do see the loss, C00.EA alone (the truth
    # followed by invented parameters fails).
    import scipy.stats

    truth = {"C00.EA": -0.5}
    for seed in SEEDS[:2]:
        measured = simulate(spec, truth, seed)
        prob = ModalProblem(model.affine, measured)
        unseen = prob.chi2(np.zeros(len(prob.names)), prob.nominal_pairs) <= scipy.stats.chi2.ppf(0.99, prob.dof(0))
        res = localize(model, measured)
        if unseen:
            assert res.selected == (), res.selected
            assert "within the stated measurement uncertainty" in res.stop_reason
        else:
            assert res.selected == ("C00.EA",), res.selected
        print(f"\naxial loss, seed {seed}: default {res.selected}, subspace",
              localize(model, measured, "subspace").selected[:3])


@pytest.mark.slow
def test_large_error_with_mode_swap_is_named(spec, model):
    # A 60 % stiffness loss moves modes by tens of percent and reorders them; the
    # linearization at the nominal model misleads, re-linearization does not.
    truth = {"C10.EI": -0.6}
    measured = simulate(spec, truth, 0)
    res = localize(model, measured)
    assert res.selected[0] == "C10.EI"
    assert res.values[0] == pytest.approx(-0.6, abs=0.05)
    print("\nlarge error, subspace:", localize(model, measured, "subspace").selected[:4])


# ---------------------------------------------------------------------------
# The paper's methods, piece by piece
# ---------------------------------------------------------------------------


def test_best_subspace_is_column_scale_invariant_and_finds_planted_columns():
    rng = np.random.default_rng(3)
    S = rng.normal(size=(60, 12))
    b = 2.0 * S[:, 4] - 1.0 * S[:, 9] + 0.01 * rng.normal(size=60)
    order, eps, dp, stop_index = best_subspace(S, b, tol=0.01)
    assert sorted(order[:2]) == [4, 9] and len(order) == 2
    np.testing.assert_allclose(dp, [2.0, -1.0] if order[0] == 4 else [-1.0, 2.0], atol=0.01)
    assert eps[0] == 1.0 and np.all(np.diff(eps) < 0)
    scales = 10.0 ** rng.uniform(-6, 6, 12)
    order2, eps2, _, _ = best_subspace(S * scales, b, tol=0.01)
    assert order2 == order
    np.testing.assert_allclose(eps2, eps, rtol=1e-8)
    # Without the stopping rule it ranks max_params columns and says where it would stop.
    order3, _, _, stop3 = best_subspace(S, b, tol=0.01, max_params=5, stop=False)
    assert len(order3) == 5 and stop3 == 2 and order3[:2] == order


def _fd_localizer(affine, measured, max_params=4):
    """An independent best-subspace localizer: scipy eigh, central differences, numpy OLS.

    Steps: 1e-4 for relative changes, 1e-2 kg for a point mass (a step far
    below the node's mass drowns the difference in the eigensolver's round-off).
    """
    sens = [affine.dof_index(f"{n}:{d}") for n, d in measured.sensors]
    K0, M0 = (np.asarray(a) for a in affine.matrices())
    infl = [affine.influence_dense(j) for j in range(affine.n_params)]

    def modes(K, M):
        lam, phi = scipy.linalg.eigh(K, M)
        return lam, phi

    lam0, phi0 = modes(K0, M0)
    z0 = phi0[sens]
    zt = measured.shapes
    lt = (2 * np.pi * measured.frequencies_hz) ** 2
    macs = (zt.T @ z0) ** 2 / np.outer((zt**2).sum(0), (z0**2).sum(0))
    pairs = [int(np.argmax(macs[t])) for t in range(zt.shape[1])]
    keep = [t for t in range(zt.shape[1]) if macs[t, pairs[t]] >= 0.5]
    cols = []
    for name, (Kj, Mj) in zip(affine.param_names, infl):
        h = 1e-2 if name.startswith("mass.") else 1e-4
        lp, pp = modes(K0 + h * Kj, M0 + h * Mj)
        lm, pm = modes(K0 - h * Kj, M0 - h * Mj)
        dz, dl = [], []
        for t in keep:
            m = pairs[t]
            sp = np.sign(pp[:, m] @ M0 @ phi0[:, m])
            sm = np.sign(pm[:, m] @ M0 @ phi0[:, m])
            dz.append((sp * pp[sens, m] - sm * pm[sens, m]) / (2 * h) / np.abs(z0[:, m]).max())
            dl.append((lp[m] - lm[m]) / (2 * h) / lt[t])
        cols.append(np.concatenate(dz + [np.array(dl)]))
    S = np.array(cols).T
    bz, bl = [], []
    for t in keep:
        m = pairs[t]
        msf = (zt[:, t] @ z0[:, m]) / (zt[:, t] @ zt[:, t])
        bz.append((msf * zt[:, t] - z0[:, m]) / np.abs(z0[:, m]).max())
        bl.append((lt[t] - lam0[m]) / lt[t])
    b = np.concatenate(bz + [np.array(bl)])
    chosen, r, Q = [], b.copy(), np.zeros((b.size, 0))
    for _ in range(max_params):
        Sp = S - Q @ (Q.T @ S)
        n = np.linalg.norm(Sp, axis=0)
        score = np.where(n > 1e-9 * np.linalg.norm(S, axis=0), (Sp.T @ r) ** 2 / np.maximum(n, 1e-300) ** 2, -1.0)
        score[chosen] = -1.0
        j = int(np.argmax(score))
        q = Sp[:, j] / n[j]
        r = r - q * (q @ r)
        Q = np.column_stack([Q, q])
        chosen.append(j)
    return [affine.param_names[j] for j in chosen]


@pytest.mark.parametrize("truth", [{"C10.EI": -0.2}, {"mass.20": 20.0, "C01.EA": -0.4}])
def test_subspace_ranking_matches_an_independent_finite_difference_localizer(spec, truth):
    affine = frame_affine_model(spec, kinds=("EA", "EI", "rhoA", "mass"))
    measured = simulate(spec, truth, 5, shape_pct=2.0)
    res = localize(affine, measured, "subspace", max_params=4, stop=False)
    assert list(res.selected) == _fd_localizer(affine, measured, 4)


def test_fuzzy_surface_criterion_ignores_the_discrepancy():
    rng = np.random.default_rng(7)
    S = rng.normal(size=(40, 9)) * rng.uniform(0.1, 3.0, 9)
    h = np.full(40, 0.1)
    names = [f"p{k}" for k in range(9)]
    refs = np.ones(9)
    a = fuzzy_selection(S, rng.normal(size=40), h, names, refs, max_params=4, stop=False)
    b = fuzzy_selection(S, np.zeros(40), h, names, refs, max_params=4, stop=False)
    c = fuzzy_selection(S, rng.normal(size=40), h, names, refs, max_params=4, stop=False, variant="paper")
    assert a["selected"] == b["selected"] == c["selected"]
    # It picks the column the data determine least: the smallest one first.
    assert a["selected"][0] == names[int(np.argmin(np.linalg.norm(S, axis=0)))]
    assert set(a["fuzzy"]["cuts"]) == set(a["selected"])
    cut = a["fuzzy"]["cuts"][a["selected"][0]]
    assert len(cut["lower"]) == 11 and cut["lower"][0] <= cut["lower"][-1] <= cut["upper"][-1] <= cut["upper"][0]
    f = fuzzy_selection(S, rng.normal(size=40), h, names, refs, max_params=3, stop=False, solver="fmk")
    assert len(f["selected"]) == 3


def test_fuzzy_distance_variants():
    lo, pk, hi = fuzzy_distance(np.array([-0.2, 0.3]), 0.1, "symmetric")
    np.testing.assert_allclose(lo, [-0.3, 0.2])
    np.testing.assert_allclose(hi, [-0.1, 0.4])
    lo, pk, hi = fuzzy_distance(np.array([-0.2, 0.3]), 0.1, "paper")
    np.testing.assert_allclose(lo, [-0.2, 0.2])
    np.testing.assert_allclose(hi, [-0.1, 0.3])
    np.testing.assert_allclose(pk, [-0.2, 0.3])


def test_collinear_candidates_are_grouped_and_named():
    rng = np.random.default_rng(0)
    S = rng.normal(size=(30, 4))
    S = np.column_stack([S, 3.0 * S[:, 1] + 1e-4 * rng.normal(size=30), np.zeros(30)])
    groups, dead = collinear_groups(S, ["a", "b", "c", "d", "b2", "z"])
    assert groups == (("b", "b2"),)
    assert dead == ("z",)


# ---------------------------------------------------------------------------
# The entry point and the result object
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ei_case(spec, model):
    measured = simulate(spec, {"C10.EI": -0.3}, 11)
    return measured, localize(model, measured)


def test_default_result_object_json_and_table(ei_case):
    measured, res = ei_case
    assert isinstance(res, LocalizationResult)
    assert res.selected[0] == "C10.EI"
    assert res.criterion == "chi2" and res.path[0] > res.path[-1]
    assert "chi-square" in res.stop_reason or "not significant" in res.stop_reason
    doc = res.to_json()
    json.dumps(doc, allow_nan=False)
    assert doc["selected"][0]["name"] == "C10.EI"
    assert set(doc["selected"][0]) >= {"name", "value"}
    text = res.format_table()
    assert "C10.EI" in text and "stopped:" in text
    assert res.correction is not None and res.correction.converged
    # The identifiability check names groups that the low modes cannot separate.
    assert any("collinear" in w for w in res.warnings)


@pytest.mark.slow
def test_ranking_on_past_the_rule_keeps_the_rules_selection_and_fit(ei_case, model):
    # `stop=False` ranks further candidates (as the paper's methods rank 13) but
    # says where the rule stopped and what it had fitted there: the same as the
    # stopped run.
    measured, res = ei_case
    ranked = localize(model, measured, stop=False, max_params=len(res.selected) + 2)
    assert ranked.selected[: len(res.selected)] == res.selected
    assert len(ranked.selected) == len(res.selected) + 2
    assert ranked.details["stop_index"] == len(res.selected)
    assert ranked.details["rule_selected"] == list(res.selected)
    # past the rule the picks are only ranked: no backward elimination there (it made the GARTEUR
    # ranking cycle, one pair added and removed in turn, and dropped perturbed subdomains it had named)
    past = [k for k, s in enumerate(ranked.steps) if s.action == "add past rule"]
    assert past and not any(s.action == "remove" for s in ranked.steps[past[0]:])
    p_rule = np.asarray(ranked.details["rule_p"])
    for name, value, std in zip(res.selected, res.values, res.std):
        assert p_rule[model.affine.param_index(name)] == pytest.approx(value, abs=0.1 * std)


def test_fuzzy_result_gives_alpha_cuts(ei_case, model):
    measured, _ = ei_case
    res = localize(model, measured, "fuzzy", n_alpha=6)
    doc = res.to_json()
    json.dumps(doc, allow_nan=False)
    assert doc["fuzzy"]["alphas"] == pytest.approx(np.linspace(0, 1, 6).tolist())
    for name in res.selected:
        assert len(doc["fuzzy"]["cuts"][name]["lower"]) == 6
    assert res.criterion == "average_surface"
    res_fmk = localize(model, measured, "fuzzy", fuzzy_solver="fmk", max_params=2, stop=False)
    assert len(res_fmk.selected) == 2


def test_kinds_restrict_candidates(ei_case, spec, model):
    measured, _ = ei_case
    res = localize(model, measured, "subspace", kinds="EI,mass", max_params=3, stop=False)
    assert all(n.endswith(".EI") or n.startswith("mass.") for n in res.selected)
    affine_only = localize(model.affine, measured, "subspace", kinds=["EI"], max_params=2, stop=False)
    assert all(n.endswith(".EI") for n in affine_only.selected)


def test_bad_arguments_are_refused(ei_case, model):
    measured, _ = ei_case
    with pytest.raises(ValueError, match="method"):
        localize(model, measured, "magic")
    with pytest.raises(ValueError, match="kind"):
        localize(model, measured, "subspace", kinds="EI,wings")
    with pytest.raises(ValueError, match="uncertainty"):
        localize(model, measured, "stepwise", weighting="unit")


def test_problem_rows_and_dof(ei_case, model):
    measured, _ = ei_case
    prob = ModalProblem(model.affine, measured)
    assert prob.n_rows == prob.n_pairs * (measured.n_sensors + 1)
    S, b, _, _ = prob.paper_system(np.zeros(model.affine.n_params), prob.nominal_pairs)
    assert S.shape == (prob.n_rows, model.affine.n_params) and b.shape == (prob.n_rows,)


@pytest.mark.slow
def test_chi_square_at_the_truth_has_its_degrees_of_freedom(model, spec):
    # The degrees of freedom, measured rather than restated: at the true model,
    # with noise of the stated standard deviation, the mean chi-square over
    # seeds is one per row, less one per mode for the modal scale factor the
    # residual fits, each shape row shrunk by |z|^2 / (|z|^2 + E|n|^2) (the
    # noisy test shape is the one scaled, and its norm carries the noise: 3 %
    # here). A count off by the MSF (8 modes) is about 4 standard errors away.
    # 40 seeds, about 20 s of CPU.
    truth = {"C10.EI": -0.3}
    m0 = simulate(spec, truth, 0)
    prob = ModalProblem(model.affine, m0)
    p_true = np.zeros(len(prob.names))
    p_true[prob.names.index("C10.EI")] = -0.3
    z = modal_analysis(model.affine, p_true, count=m0.n_modes).elastic_shapes[prob.rows][:, prob.test]
    zz = np.sum(z**2, axis=0)
    nn = prob.n_sensors * (m0.shape_pct / 100.0 * np.max(np.abs(z), axis=0)) ** 2 / 3.0
    expected = float(np.sum((prob.n_sensors - 1) * zz / (zz + nn)) + prob.n_pairs)
    chi2 = []
    for seed in range(40):
        pr = ModalProblem(model.affine, simulate(spec, truth, 100 + seed))
        chi2.append(pr.chi2(p_true, pr.pair(p_true)[0]))
    se = np.std(chi2, ddof=1) / np.sqrt(len(chi2))
    assert abs(np.mean(chi2) - expected) < 3.0 * se, (np.mean(chi2), expected, se)
    assert abs(expected - prob.dof(0)) < 0.05 * prob.dof(0)  # dof(0) is the count this corrects
    assert prob.dof(2) == prob.dof(0) - 2
