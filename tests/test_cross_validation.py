"""Leave-one-mode-out: the gain judged on modes the fit never saw, and an over-fitted selection flagged.

The structure is the four-storey shear building (a matrix model, quick to
fit), all four modes measured at the four floors. Over-fitting: every storey
fitted to data whose only error is noise (1 % on frequencies, 5 % on shapes,
stated as such): each mode left out is predicted from the other three by
four parameters that chased their noise. A sound selection: one storey 30 %
softer, found by the default command, predicts each left-out mode far better
than the nominal model.
"""

import json

import numpy as np
import pytest
import scipy.linalg

from jaxupdate import MeasuredModes, update
from jaxupdate.io import load_model, write_matrix_model

from test_model_file import shear_building


@pytest.fixture(scope="module")
def building(tmp_path_factory):
    K0, M0, Kj, names, labels = shear_building()
    path = tmp_path_factory.mktemp("sb") / "sb.npz"
    write_matrix_model(path, K0, M0, Kj, np.zeros_like(Kj), names, labels)
    return load_model(path), (K0, M0, Kj)


def _measured(K, M, seed, f_noise, z_noise):
    w, v = scipy.linalg.eigh(K, M)
    rng = np.random.default_rng(seed)
    return MeasuredModes(
        sensors=tuple((j + 1, "ux") for j in range(4)),
        frequencies_hz=np.sqrt(w) / (2 * np.pi) * (1.0 + f_noise * rng.standard_normal(4)),
        shapes=v + z_noise * np.abs(v).max(axis=0) * rng.standard_normal((4, 4)),
        frequency_pct=100 * f_noise, shape_pct=100 * z_noise,
    )


def test_an_over_fitted_selection_predicts_unseen_modes_no_better_and_is_flagged(building):
    model, (K0, M0, _) = building
    flagged = 0
    for seed in range(4):
        result = update(model, _measured(K0, M0, seed, 0.01, 0.05), select="all", hold_out=[])
        cv = result.cross_validation
        assert len(cv.rows) == 4 and all(r["predicted_error_pct"] is not None for r in cv.rows)
        assert cv.better() is False, cv.summary()
        assert "no better than the nominal model" in cv.summary()
        flagged += bool(cv.worse())
    assert flagged >= 3  # measured: modes flagged on seeds 0, 2 and 3; seed 1 no better but within 2 std


def test_a_sound_selection_predicts_each_left_out_mode_better(building):
    model, (K0, M0, Kj) = building
    measured = _measured(K0 - 0.3 * Kj[:, :, 1], M0, 0, 0.001, 0.01)
    result = update(model, measured, hold_out=[])
    assert result.correction.names == ("storey2.k",)
    cv = result.cross_validation
    assert cv.better() is True and not cv.worse()
    assert cv.choice is None  # nothing flagged: no shorter selection is tried
    # each left-out mode within a few of its standard deviations (the noise drawn is 0.1 %, 1.7 of the stated
    # uniform half-width's standard deviations); the nominal model is far off on the modes storey 2 moves
    for r in cv.rows:
        assert abs(r["predicted_error_pct"]) < 4 * r["std_pct"]
    assert max(abs(r["nominal_error_pct"]) for r in cv.rows) > 20 * max(abs(r["predicted_error_pct"]) for r in cv.rows)
    doc = json.loads(json.dumps(result.to_json(measured.sensors)))
    assert [r["test"] for r in doc["cross_validation"]] == [1, 2, 3, 4]
    assert "better than the nominal model" in doc["cross_validation_summary"]


def test_modes_the_fit_did_not_use_are_masked_not_fitted(building):
    """The refits hold the fit's data (every mode not held out) and mask what the fit did not use: a mode
    in the data but not in the fit (paired only after the fit, as the demo's mode 7) changes no figure."""
    from jaxupdate import correct, correlate
    from jaxupdate.base._constants import MAC_THRESHOLD
    from jaxupdate.modal._pairing import FREQ_WINDOW
    from jaxupdate.updating._cross_validation import leave_one_mode_out

    model, (K0, M0, Kj) = building
    measured = _measured(K0 - 0.3 * Kj[:, :, 1], M0, 1, 0.001, 0.01)
    fit = correct(model, measured.select([0, 1, 2]), ["storey2.k"])
    before = correlate(model, measured, np.zeros(model.affine.n_params))
    opts = dict(mac_threshold=MAC_THRESHOLD, freq_window=FREQ_WINDOW)
    alone = leave_one_mode_out(model, measured, [1, 2, 3], fit, before, **opts)
    masked = leave_one_mode_out(model, measured, [1, 2, 3], fit, before, fit_modes=[1, 2, 3, 4], **opts)
    assert [r["test"] for r in masked.rows] == [1, 2, 3]
    # the same refits to round-off: the masked mode's rows are zero, the solver's iterates the same
    np.testing.assert_allclose([r["predicted_error_pct"] for r in masked.rows],
                               [r["predicted_error_pct"] for r in alone.rows], rtol=1e-9, atol=1e-12)
    # and not those of a fit that used mode 4
    used4 = leave_one_mode_out(model, measured, [1, 2, 3, 4], fit, before, **opts)
    assert max(abs(a["predicted_error_pct"] - b["predicted_error_pct"])
               for a, b in zip(masked.rows, used4.rows[:3])) > 1e-6


def test_a_flagged_stepwise_selection_gives_way_to_the_shorter_one_that_predicts_better(building):
    """Physics outside the candidates: floor 2 40 % heavier, stiffness candidates only. The stepwise picks
    two storeys; left out, mode 3 is predicted worse than nominal, so the first pick alone is fitted and
    left out in turn too, and kept where it predicts the left-out modes better (measured: RMS 23.0 against
    23.8 standard deviations)."""
    from jaxupdate import correct

    model, (K0, M0, _) = building
    M = M0.copy()
    M[1, 1] *= 1.4
    rng = np.random.default_rng(1)
    w, v = scipy.linalg.eigh(K0, M)
    measured = MeasuredModes(
        sensors=tuple((j + 1, "ux") for j in range(4)),
        frequencies_hz=np.sqrt(w) / (2 * np.pi) * (1.0 + 0.002 * rng.standard_normal(4)),
        shapes=v + 0.02 * np.abs(v).max(axis=0) * rng.standard_normal((4, 4)), frequency_pct=0.2, shape_pct=2.0,
    )
    result = update(model, measured, hold_out=[])
    assert result.localization.selected == ("storey3.k", "storey2.k")
    cv = result.cross_validation
    tried = cv.choice["tried"]
    assert [t["parameters"] for t in tried] == [["storey3.k", "storey2.k"], ["storey3.k"]]
    assert tried[0]["worse"] == [3]
    # the kept selection is the one of the smallest RMS, and it is what was corrected and reported
    assert cv.choice["chosen"] == ["storey3.k"] == list(result.correction.names)
    assert cv.rms_z() == min(t["rms_z"] for t in tried) < tried[0]["rms_z"]
    ref = correct(model, measured, ["storey3.k"])
    # the same fit (a converged one: compared in its standard deviations, what the data determine)
    assert abs(result.correction.values[0] - ref.values[0]) < 1e-3 * ref.std[0]
    assert "the stepwise stop prefers the first 1 of 2 picks (storey3.k)" in cv.summary()
    doc = json.loads(json.dumps(result.to_json(measured.sensors)))
    assert doc["cross_validation_choice"]["chosen"] == ["storey3.k"]
    assert [r["name"] for r in doc["selected"]] == ["storey3.k"]
