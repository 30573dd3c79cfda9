"""Rigid-body modes, mechanisms, bad mass matrices, float64 checks."""

import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

from jaxupdate import NumericalError, frame_affine_model, make_affine, modal_analysis
from jaxupdate.base._config import check_x64

from _frames import beam, portal


def test_single_pin_leaves_one_rigid_body_mode():
    # the rigid-body modes are counted from the physics (`model/_rigid.py`): a beam on one pin turns
    # about it freely, a rigid-body mode and no mechanism (tests/test_free_free.py has the mechanisms)
    spec = beam(4, supports=[(1, ("ux", "uy"))])
    model = frame_affine_model(spec, params=[])
    modes = modal_analysis(model, count=3)
    assert model.expected_rigid == 1 and modes.n_rigid == 1
    K, M = (np.asarray(a) for a in model.matrices())
    lam = scipy.linalg.eigh(K, M, eigvals_only=True)[1:4]
    np.testing.assert_allclose(modes.elastic_frequencies_hz, np.sqrt(lam) / (2 * np.pi), rtol=1e-9)


def test_lumped_pin_with_massless_rotation_works():
    # A pinned-pinned lumped beam: the end rotations carry no mass and are condensed.
    spec = beam(8, supports=[(1, ("ux", "uy")), (9, ("uy",))], mass="lumped")
    model = frame_affine_model(spec, params=[])
    assert len(model.massless) == 9
    modes = modal_analysis(model, count=3)
    assert modes.n_rigid == 0 and np.all(np.diff(modes.elastic_frequencies_hz) > 0)


def test_massless_dof_without_stiffness_is_a_mechanism():
    K = np.diag([2.0, 1.0, 0.0])
    M = np.diag([1.0, 1.0, 0.0])
    model = make_affine(K, M, [], [], ["1:ux", "2:ux", "3:ux"], expected_rigid=0)
    with pytest.raises(NumericalError, match="massless DOFs without stiffness.*3:ux"):
        modal_analysis(model)


def test_indefinite_mass_is_refused():
    K = np.diag([2.0, 1.0])
    M = np.array([[1.0, 2.0], [2.0, 1.0]])
    model = make_affine(K, M, [], [], ["1:ux", "2:ux"])
    with pytest.raises(NumericalError, match="not positive semi-definite"):
        modal_analysis(model)


def test_count_and_rigid_modes_of_free_free_frame(garteur):
    modes = modal_analysis(garteur, count=4)
    assert modes.n_rigid == 3
    assert modes.eigenvalues.shape == (7,) and modes.elastic_shapes.shape == (222, 4)


def test_parameters_change_the_modes():
    spec = portal(3)
    model = frame_affine_model(spec, params=["C1.EI"])
    f0 = modal_analysis(model, count=1).elastic_frequencies_hz[0]
    f1 = modal_analysis(model, jnp.array([-0.5]), count=1).elastic_frequencies_hz[0]
    assert f1 < f0


def test_float32_is_refused(monkeypatch):
    import jax

    monkeypatch.setattr(jax.config, "read", lambda name: False if name == "jax_enable_x64" else None)
    with pytest.raises(TypeError, match="float64 is required"):
        check_x64("here")
