"""Test modes the nominal model cannot pair join the fit once the fitted model pairs them (issue 31, item 8).

A mast with an instrument arm, as the issue's: an 8 m steel mast clamped at
its foot, an arm of 1.2 m (three elements) at three quarters of its height,
and a 17 kg instrument at the arm's tip that the model lacks (the arm itself
weighs 4.7 kg). Six sensors (four on the mast, two on the arm), 8 modes,
+-0.2 % noise on the frequencies and +-2 % on the shapes, stated as 0.3 % and
3 %. At the nominal model only 3 of the 8 test modes pair (MAC >= 0.5 within
the frequency window): the arm's modes are far lower with the instrument on.

Without the modes joining, the engine fitted those 3 modes alone: the tip
mass at 16.94 +- 0.28 kg on seed 0, but on seed 2 a 17.6 kg mass on the node
next to the tip (its linear score through three modes ranked it above the
tip; chi-square 1690 on 15 shape degrees of freedom). With them, the first fit
pairs a fourth mode, which joins; on those rows the mass moves to the tip (an
exchange), after which the other four join and the tip mass is fitted on all
8 modes (17.02 +- 0.066 kg on each seed).
"""

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np
import pytest

from jaxupdate.correlation._correlate import correlate
from jaxupdate.correlation._distance import ModalProblem
from jaxupdate.data._measured import MeasuredModes
from jaxupdate.examples.garteur import add_noise
from jaxupdate.modal._analysis import modal_analysis
from jaxupdate.model._frame import FrameSpec, validate
from jaxupdate.model._frames import frame_affine_model
from jaxupdate.model._loaded import LoadedModel
from jaxupdate.updating._correction import correct
from jaxupdate.updating._update import update

E, RHO = 2.1e11, 7850.0
N_MAST, N_ARM = 8, 3
TIP = N_MAST + 1 + N_ARM  # the arm's tip node
SENSORS = [(3, "ux"), (5, "ux"), (7, "ux"), (9, "ux"), (11, "uy"), (12, "uy")]
INSTRUMENT = 17.0


def mast(tip_mass: float = 0.0) -> FrameSpec:
    """The mast (nodes 1-9 up the mast, 10-12 along the arm from node 7), with `tip_mass` kg at the tip."""
    height, arm = 8.0, 1.2
    nodes = [(k + 1, 0.0, height * k / N_MAST) for k in range(N_MAST + 1)]
    root = N_MAST * 3 // 4 + 1
    nodes += [(N_MAST + 1 + k, arm * k / N_ARM, nodes[root - 1][2]) for k in range(1, N_ARM + 1)]
    elements = [(k + 1, k + 1, k + 2, "steel", "mast") for k in range(N_MAST)]
    elements += [(N_MAST + k + 1, root if k == 0 else N_MAST + 1 + k, N_MAST + 2 + k, "steel", "arm") for k in range(N_ARM)]
    return validate(FrameSpec(
        name="mast", mass="consistent", materials={"steel": {"E": E, "rho": RHO}},
        sections={"mast": {"A": 2.0e-3, "I": 4.0e-6}, "arm": {"A": 5.0e-4, "I": 1.5e-7}},
        nodes=tuple(nodes), elements=tuple(elements), supports=((1, ("ux", "uy", "rz")),), springs=(),
        point_masses=((TIP, tip_mass),) if tip_mass else (),
        subdomains={"low": (1, 2, 3, 4), "high": (5, 6, 7, 8), "arm": tuple(range(N_MAST + 1, N_MAST + N_ARM + 1))},
    ))


def measured_of(seed: int, count: int = 8) -> MeasuredModes:
    truth = frame_affine_model(mast(INSTRUMENT), params=[])
    modes = modal_analysis(truth, count=count)
    rows = [truth.dof_index(f"{n}:{d}") for n, d in SENSORS]
    f, z = add_noise(modes.elastic_frequencies_hz, modes.elastic_shapes[rows], 0.2, 2.0, np.random.default_rng(seed))
    return MeasuredModes(sensors=SENSORS, frequencies_hz=f, shapes=z, frequency_pct=0.3, shape_pct=3.0,
                         source="mast with an instrument (simulated)")


@pytest.fixture(scope="module")
def model():
    spec = mast()
    return LoadedModel(frame_affine_model(spec), spec, "mast")


def test_a_mode_joins_with_its_rows_and_leaves_the_nominal_problem_as_it_was(model):
    measured = measured_of(0)
    problem = ModalProblem(model.affine, measured, limits=model.limits)
    unpaired = sorted(set(range(8)) - set(problem.test.tolist()))
    assert len(unpaired) >= 4  # the arm's modes: the premise of the case
    p_true = np.zeros(model.affine.n_params)
    p_true[model.affine.param_index(f"mass.{TIP}")] = INSTRUMENT
    pairs = problem.pair(p_true)[0]
    new = problem.joinable(p_true, pairs)
    # the true model pairs every test mode (as `correlate` does), so every unpaired one may join
    paired_true = {r["test"] - 1 for r in correlate(model, measured, p_true).pairs}
    assert sorted(new) == unpaired and paired_true == set(range(8))
    joined = problem.joined(new)
    assert joined.n_pairs == 8 and joined.n_rows == 8 * (len(SENSORS) + 1)
    assert sorted(joined.joined_modes.tolist()) == unpaired
    assert problem.n_pairs == 8 - len(unpaired) and problem.joinable(p_true, pairs)  # the original is unchanged
    # the rows with the joined modes are those of a problem built with them (`join`), at the same pairs
    built = ModalProblem(model.affine, measured, limits=model.limits, join=unpaired)
    np.testing.assert_array_equal(built.test, joined.test)
    pairs_j = joined.pair(p_true)[0]
    np.testing.assert_array_equal(built.pair(p_true)[0], pairs_j)
    np.testing.assert_allclose(built.distance(p_true, pairs_j), joined.distance(p_true, pairs_j), rtol=0, atol=1e-12)
    # the joined rows are whitened residuals of the modes' own (noisy) data: chi-square about its dof
    chi2 = joined.chi2(p_true, pairs_j)
    assert chi2 < 2.0 * joined.n_rows
    # a mode left out (leave-one-mode-out) never comes back by joining
    left = joined.without(unpaired[0])
    assert unpaired[0] not in left.test and unpaired[0] not in left.joinable(p_true, pairs_j)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_unmodelled_instrument_is_named_at_the_tip_once_the_arm_modes_join(model, seed):
    measured = measured_of(seed)
    res = update(model, measured, hold_out=[], cross_validate=False)
    fit = res.correction
    # the instrument, at the tip, alone, within its standard deviation's reach of the truth
    assert fit.names == (f"mass.{TIP}",)
    assert abs(fit.values[0] - INSTRUMENT) < 4.0 * fit.std[0] and fit.std[0] < 0.01 * INSTRUMENT
    # every test mode in the fit: the nominal pairing's few, then the ones that joined
    nominal = {r["test"] for r in res.before.pairs}
    assert len(nominal) <= 4
    assert res.used == list(range(1, 9)) and res.not_in_fit == []
    assert res.joined == sorted(set(range(1, 9)) - nominal)
    steps = res.localization.steps
    joins = [s for s in steps if s.action == "join"]
    assert joins and sorted(m for s in joins for m in s.modes) == res.joined
    # the fit is consistent with the stated scatter on all 8 modes
    assert fit.chi2 < 2.0 * fit.dof
    out = res.to_json()
    assert out["joined_test_modes"] == res.joined and out["correction"]["joined"] == res.joined
    assert sorted(out["localization"]["details"]["joined_test_modes"]) == res.joined  # in the order they joined
    # an exchange, when one happened, names the pick that gave way and what replaced it
    for s in steps:
        if s.action == "exchange":
            assert s.name == f"mass.{TIP}" and s.replaces.startswith("mass.") and s.change > 0


def test_correct_joins_the_modes_its_fit_pairs(model):
    measured = measured_of(1)
    fixed = correct(model, measured, [f"mass.{TIP}"], join=False)
    joining = correct(model, measured, [f"mass.{TIP}"])
    assert fixed.joined == () and len(fixed.pairs.test) <= 4
    assert set(joining.pairs.test) == set(range(1, 9))
    assert set(joining.joined) == set(range(1, 9)) - set(fixed.pairs.test)
    # more modes, a sharper estimate of the same mass
    assert joining.std[0] < fixed.std[0]
    assert abs(joining.values[0] - INSTRUMENT) < 4.0 * joining.std[0]
