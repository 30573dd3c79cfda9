"""The updated model file reproduces the affine model; FRFs by modal superposition."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxupdate import frame_affine_model, modal_analysis
from jaxupdate.correlation._frf import receptance, scaled_test_shapes
from jaxupdate.model._updated import updated_spec
from jaxupdate.io import read_model_file, write_model_file

from _frames import portal


@pytest.mark.parametrize(
    "names, values",
    [
        (["C1.EI", "B1.A"], [-0.3, 0.2]),
        (["C1.EA", "C1.rhoA", "C2.EI", "B1.A"], [0.4, -0.1, 0.25, -0.2]),
        (["B1.EI", "mass.6", "spring.1.rz"], [-0.2, 7.5, 4.0e5]),
    ],
)
def test_updated_model_file_reproduces_the_updated_modes(tmp_path, names, values):
    spec = portal(3, pinned=True)
    model = frame_affine_model(spec, params=names)
    ref = modal_analysis(model, jnp.asarray(values), count=8)
    path = tmp_path / "updated.toml"
    write_model_file(updated_spec(spec, names, values), path)
    again = modal_analysis(frame_affine_model(read_model_file(path), params=[]), count=8)
    np.testing.assert_allclose(again.eigenvalues, ref.eigenvalues, rtol=1e-10)
    M = np.asarray(model.mass(jnp.asarray(values)))
    np.testing.assert_allclose(np.abs(again.shapes.T @ M @ ref.shapes), np.eye(ref.shapes.shape[1]), atol=1e-8)


def test_updated_spec_refuses_negative_stiffness():
    spec = portal(2)
    with pytest.raises(ValueError, match="not positive"):
        updated_spec(spec, ["C1.EI"], [-1.5])


def test_undamped_receptance_equals_dynamic_flexibility():
    spec = portal(2)
    model = frame_affine_model(spec, params=[])
    modes = modal_analysis(model)
    K, M = (np.asarray(a) for a in model.matrices())
    f = np.array([3.0, 17.0, 55.5])
    H = np.asarray(receptance(modes.frequencies_hz, modes.shapes, modes.shapes, f, damping=0.0))
    for k, fk in enumerate(f):
        w = 2 * np.pi * fk
        np.testing.assert_allclose(H[k].real, np.linalg.inv(K - w**2 * M), rtol=1e-7, atol=1e-12 * np.abs(H[k]).max())


def test_damped_peak_height():
    # At resonance a single mode gives |H| = phi_j phi_k / (2 zeta w_r^2).
    H = receptance(np.array([10.0]), np.array([[0.5]]), np.array([[2.0]]), np.array([10.0]), damping=0.02)
    w = 2 * np.pi * 10.0
    assert abs(complex(H[0, 0, 0])) == pytest.approx(1.0 / (2 * 0.02 * w**2), rel=1e-12)


def test_scaled_test_shapes():
    phi = np.array([[1.0, 0.2], [0.5, -1.0], [-0.3, 0.4]])
    np.testing.assert_allclose(scaled_test_shapes(phi * np.array([-4.0, 0.1]), phi), phi, rtol=1e-12)
