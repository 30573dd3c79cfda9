"""The model extended when its candidates fail (issue 31, item 3; `updating/_extension.py`).

The two-bay frame of `test_joint2d.py` with a semi-rigid beam-to-column
connection (a rotational spring of half the beam end's 4EI/L at node 2) and
the default candidates, which hold no joint: the selection among them leaves
the data unexplained (two point masses of 40 and 45 kg, chi-square 119 on 28
degrees of freedom, a residual 5.7 standard deviations off), so `update`
tries the joint family, finds that it explains the data, and goes on with it.
"""

import json

import pytest

from jaxupdate import frame_affine_model
from jaxupdate.model._loaded import LoadedModel
from jaxupdate.updating._extension import MATRIX_NOTE, Extension, Verdict, missing_families
from jaxupdate.updating._update import update

from test_joint2d import A_BEAM, SAME_JOINT, TWO_BAY_SENSORS, measured_of, two_bay

DEFAULT = ("EA", "EI", "rhoA", "mass", "spring")
K_TRUE = 0.5 * A_BEAM


@pytest.fixture(scope="module")
def model():
    spec = two_bay()
    return LoadedModel(frame_affine_model(spec, kinds=DEFAULT), spec, "two-bay frame")


def test_the_tests_on_a_fit():
    ok = Verdict(20.0, 28, 48.3, 2.0, 3.6, ())
    spread = Verdict(80.0, 28, 48.3, 3.0, 3.6, ())
    local = Verdict(80.0, 28, 48.3, 5.0, 3.6, ())
    bound = Verdict(20.0, 28, 48.3, 2.0, 3.6, ("C1.EI",))
    assert ok.explained and not ok.local
    assert not spread.explained and not spread.local
    assert not local.explained and local.local
    assert not bound.explained and bound.local
    assert "none sought" in Extension(spread).summary()
    assert "no extension needed" in Extension(ok).summary()


def test_families_a_model_lacks(model):
    # the frame has no springs: the spring family is missing by name and offers nothing (never tried)
    assert missing_families(model) == ["spring", "joint"]
    bare = LoadedModel(model.affine, None, "matrices")
    assert missing_families(bare) == []
    assert "cannot be added" in MATRIX_NOTE


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_a_semi_rigid_connection_outside_the_candidates_is_found_by_extension(model, seed):
    measured = measured_of(two_bay(releases=[(5, "i", ("rz",), K_TRUE)]), seed, count=6, sensors=TWO_BAY_SENSORS)
    res = update(model, measured, hold_out=[], cross_validate=False)
    ext = res.extension
    assert ext.tried == ("joint",) and ext.explains == "joint"
    assert not ext.before.explained and ext.before.max_z > ext.before.z_bound
    doc = json.loads(json.dumps(res.to_json()))["extension"]
    assert doc["explains"] == "joint" and doc["chi2_after"] < doc["before"]["chi2_quantile"] < doc["chi2_before"]
    assert "the model lacked joint flexibility at a frame connection" in doc["summary"]
    first = res.selected()[0]
    assert first["name"] in SAME_JOINT
    assert abs(first["value"] / K_TRUE - 1) < 0.1, first["value"] / K_TRUE
    worst = res.gain()["after_used"]["max_abs_frequency_error_pct"]
    assert worst < 0.4, worst
    if seed == 0:
        # without the extension the same run ends with the default candidates, unexplained
        plain = update(model, measured, hold_out=[], cross_validate=False, extend=False)
        assert plain.extension is None
        assert not any(r["name"].startswith("joint.") for r in plain.selected())
        assert plain.correction.chi2 > ext.before.gof  # unexplained, as the extension's verdict said
        assert plain.gain()["after_used"]["max_abs_frequency_error_pct"] > 2 * worst
