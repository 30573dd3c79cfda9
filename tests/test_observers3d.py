"""Sensors on the dependent DOFs of rigid links (a diaphragm floor's corners): the links' observers.

A rigid floor eliminates its corners' in-plane DOFs (`u_s = T u_ind`), but a
test puts its accelerometers there. `_links.observer_entries` brings each
dependent DOF back as a massless DOF that reads `C u_ind` exactly; here:
the readings are the rigid-body motion of the master (by hand), the modes are
those without observers, and the default method names a hidden cause from
corner sensors only.
"""

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse
from test_sensitivity import blockwise_rel, fd_columns

from jaxupdate import sensor_indices
from jaxupdate.model._links import reduce_entries
from jaxupdate.updating._localization import localize
from jaxupdate.data._measured import MeasuredModes
from jaxupdate.modal._analysis import modal_analysis
from jaxupdate.model._loaded import LoadedModel
from jaxupdate.modal._sensitivity import sensitivity_matrix
from jaxupdate.model._frames import frame_affine_model
from jaxupdate.model._structure3d import Frame3DIndex, element_blocks, nominal_coo
from jaxupdate.examples.garteur import add_noise
from jaxupdate.examples.tower import AX, AY, EIG_PCT, SHAPE_PCT, tower_nominal

# two biaxial accelerometers at opposite corners (2 and 4, both dependent on
# corner 1, the master) and vertical ones at corners 1 and 3, per floor
SENSORS = [(100 * s + c, d) for s in (1, 2) for c, d in ((2, "ux"), (2, "uy"), (4, "ux"), (4, "uy"), (1, "uz"), (3, "uz"))]


@pytest.fixture(scope="module")
def spec():
    return tower_nominal(n_storeys=2)


def test_observers_read_the_rigid_body_motion_of_the_master(spec):
    model = frame_affine_model(spec, params=[])
    modes = modal_analysis(model, count=8)
    phi = modes.elastic_shapes

    def at(node, dof):
        return phi[model.dof_labels.index(f"{node}:{dof}")]

    for s in (1, 2):
        m = 100 * s + 1  # corner 1 at (0, 0), the master; u_s = u_m + r_m x (x_s - x_m)
        ux, uy, rz = at(m, "ux"), at(m, "uy"), at(m, "rz")
        np.testing.assert_allclose(at(m + 1, "ux"), ux, atol=1e-12)  # corner 2 at (AX, 0)
        np.testing.assert_allclose(at(m + 1, "uy"), uy + AX * rz, atol=1e-12)
        np.testing.assert_allclose(at(m + 2, "ux"), ux - AY * rz, atol=1e-12)  # corner 3 at (AX, AY)
        np.testing.assert_allclose(at(m + 2, "uy"), uy + AX * rz, atol=1e-12)
        np.testing.assert_allclose(at(m + 8, "uy"), uy + AX / 2 * rz, atol=1e-12)  # the centre
    # the observers carry no mass, and the modes are those of T^T K T, T^T M T without them
    obs = np.asarray(model.massless)
    assert len(obs) == 2 * 4 * 3  # corners 2-4 and the centre, ux uy rz, 2 floors
    assert not np.any(np.asarray(model.M0)[obs])
    idx = Frame3DIndex(spec)
    (kr, kc, kv), (mr, mc, mv), _ = nominal_coo(spec, idx, *element_blocks(spec, idx))
    n = len(idx.independent)
    r, c, k, m = reduce_entries(idx.links, np.concatenate([kr, mr]), np.concatenate([kc, mc]),
                                np.concatenate([kv, 0 * mv]), np.concatenate([0 * kv, mv]))
    K = scipy.sparse.coo_matrix((k, (r, c)), shape=(n, n)).toarray()
    M = scipy.sparse.coo_matrix((m, (r, c)), shape=(n, n)).toarray()
    lam = scipy.linalg.eigh(K, M, eigvals_only=True, subset_by_index=(0, 7))
    np.testing.assert_allclose(modes.elastic_frequencies_hz, np.sqrt(lam) / (2 * np.pi), rtol=1e-11)


def test_shape_derivatives_at_corner_sensors_agree_with_jacfwd_and_differences(spec):
    # The floor's torsion moves the corners most. With a pin on an observer (`_host.pin_dofs` keeps
    # them off) and its spring of 1, Nelson's corner rows were 1.6e-6 off jacfwd through eigh.
    names = ["C11.EA", "C12.EI", "C23.EI", "X12.EA", "C14.EI", "X21.EA"]
    model = frame_affine_model(spec, params=names)
    sensors = [f"{n}:{d}" for n, d in SENSORS]
    modes = tuple(range(5))
    S = np.asarray(sensitivity_matrix(model, None, modes, sensors, "nelson").S)
    S_jac = np.asarray(sensitivity_matrix(model, None, modes, sensors, "jacfwd").S)
    assert blockwise_rel(S, S_jac, len(modes), len(sensors)) < 1e-9
    # sixth-order differences; the brace of storey 2 from a smaller step (strong: a larger one meets the next mode)
    steps = {"X21.EA": 3e-3}
    for j, name in enumerate(names):
        fd = fd_columns(model, modes, sensors, [j], h=steps.get(name, 1e-2))
        assert blockwise_rel(S[:, [j]], fd, len(modes), len(sensors)) < 1e-7, name


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_a_hidden_brace_is_named_from_corner_sensors(spec, seed):
    name, value = "X12.EA", -0.5
    truth = frame_affine_model(spec, params=[name])
    modes = modal_analysis(truth, np.array([value]), count=8)
    rows = list(sensor_indices(truth, SENSORS))
    f, z = add_noise(modes.elastic_frequencies_hz, modes.elastic_shapes[rows], EIG_PCT, SHAPE_PCT,
                     np.random.default_rng(seed))
    measured = MeasuredModes(sensors=tuple(SENSORS), frequencies_hz=f, shapes=z, frequency_pct=EIG_PCT / 2,
                             shape_pct=SHAPE_PCT, source="corner sensors (simulated)")
    model = LoadedModel(frame_affine_model(spec), spec, "tower (2 storeys)")
    result = localize(model, measured)
    assert result.selected and result.selected[0] == name, (seed, result.selected)
