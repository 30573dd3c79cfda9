"""Real models as users write them: free-free test structures on soft springs, massless connectors.

References are independent of the engine's eigensolvers: `scipy.linalg.eigh` on
the assembled matrices (statically condensed by hand where DOFs are massless),
and the same frame with the connector's density made negligible.
"""

import numpy as np
import pytest
import scipy.linalg

from jaxupdate import NumericalError, correlate, frame_affine_model, modal_analysis
from jaxupdate.base._errors import InputError
from jaxupdate.data._measured import MeasuredModes
from jaxupdate.model._frame import FrameSpec, validate
from jaxupdate.model._frame3d import validate3d
from jaxupdate.model._loaded import LoadedModel, sensor_rows
from jaxupdate.model._structure import frame2d_sparse_model
from jaxupdate.model._structure3d import frame3d_affine_model

from _frames import A, E, I, RHO, beam
from _frames3d import line_beam

#: Per spring, N/m: the 4-element, 1 m steel beam (47.1 kg) bounces at 1.5 Hz on two of them.
K_BUNGEE = 2092.0


def reference_hz(K, M):
    """All frequencies of `K, M` by `scipy.linalg.eigh`, the massless DOFs condensed statically first."""
    K, M = np.asarray(K), np.asarray(M)
    m = np.nonzero(np.abs(M).sum(axis=1) == 0.0)[0]
    t = np.setdiff1d(np.arange(K.shape[0]), m)
    Kc = K[np.ix_(t, t)] - K[np.ix_(t, m)] @ np.linalg.solve(K[np.ix_(m, m)], K[np.ix_(m, t)]) if m.size else K
    lam = scipy.linalg.eigh(Kc, M[np.ix_(t, t)], eigvals_only=True)
    return np.sqrt(np.maximum(lam, 0.0)) / (2 * np.pi)


@pytest.fixture(scope="module")
def plane():
    spec = beam(4, springs=[(1, "uy", K_BUNGEE), (5, "uy", K_BUNGEE)])
    model = frame_affine_model(spec, params=[])
    return spec, model, modal_analysis(model)


def test_plane_frame_on_two_springs_has_one_rigid_and_two_suspension_modes(plane):
    _, model, modes = plane
    assert (model.expected_rigid, model.suspension) == (1, 2)
    assert modes.n_rigid == 1 and modes.n_suspension == 2  # ux; bounce and pitch
    f_ref = reference_hz(*model.matrices())
    np.testing.assert_allclose(modes.suspension_frequencies_hz, [1.5, 1.5 * np.sqrt(3)], rtol=1e-3)  # rigid beam
    # a low eigenvalue is known to the round-off of either solver, eps lambda_max (2e-6 here against 89)
    np.testing.assert_allclose(modes.suspension_frequencies_hz, f_ref[1:3], rtol=1e-7)
    np.testing.assert_allclose(modes.elastic_frequencies_hz, f_ref[3:], rtol=1e-9)
    assert modes.suspension_frequencies_hz[-1] < 0.2 * modes.elastic_frequencies_hz[0]
    # the sparse path counts the same modes and finds the same frequencies
    sparse = frame2d_sparse_model(beam(4, springs=[(1, "uy", K_BUNGEE), (5, "uy", K_BUNGEE)]), params=[])
    s = modal_analysis(sparse, count=4)
    assert (sparse.expected_rigid, sparse.suspension, s.n_rigid, s.n_suspension) == (1, 2, 1, 2)
    np.testing.assert_allclose(s.elastic_frequencies_hz, f_ref[3:7], rtol=1e-9)


def test_space_frame_on_two_springs_has_four_rigid_and_two_suspension_modes():
    base = line_beam(4, 1.0, {"A": A, "Iy": I, "Iz": 0.5 * I, "J": 1e-6})
    spec = validate3d(base.replace(springs=((1, "uz", K_BUNGEE), (5, "uz", K_BUNGEE))))
    model = frame3d_affine_model(spec, params=[])
    assert (model.expected_rigid, model.suspension) == (4, 2)  # ux uy rx rz free; uz and ry on the springs
    modes = modal_analysis(model)
    assert modes.n_rigid == 4 and modes.n_suspension == 2
    f_ref = reference_hz(*model.matrices())
    np.testing.assert_allclose(modes.suspension_frequencies_hz, f_ref[4:6], rtol=1e-7)
    np.testing.assert_allclose(modes.elastic_frequencies_hz, f_ref[6:], rtol=1e-9)
    free = frame3d_affine_model(base, params=[])
    assert free.expected_rigid == 6 and free.suspension == 0 and modal_analysis(free, count=2).n_rigid == 6


def test_free_free_frame_without_springs_has_three_rigid_modes():
    model = frame_affine_model(beam(4), params=[])
    modes = modal_analysis(model, count=2)
    assert (model.expected_rigid, model.suspension, modes.n_rigid, modes.n_suspension) == (3, 0, 3, 0)
    np.testing.assert_allclose(modes.elastic_frequencies_hz, reference_hz(*model.matrices())[3:5], rtol=1e-9)


def test_stiff_springs_give_elastic_modes_not_suspension_ones():
    # springs as stiff as the beam: the modes they hold mix with the elastic ones and stay elastic
    model = frame_affine_model(beam(4, springs=[(1, "uy", 1e8), (5, "uy", 1e8)]), params=[])
    modes = modal_analysis(model, count=3)
    assert modes.n_rigid == 1 and modes.n_suspension == 0


def test_a_hinge_chain_on_springs_is_still_a_mechanism():
    # two members joined by a hinge, hung at their far ends: the hinge drops with no energy
    spec = beam(2, springs=[(1, "uy", K_BUNGEE), (3, "uy", K_BUNGEE)])
    spec = validate(FrameSpec(**{**spec.__dict__, "releases": ((1, "j", ("rz",), None),)}))
    with pytest.raises(NumericalError, match="mechanism: 2 zero-energy modes where its supports and springs "
                                             "allow 1") as info:
        modal_analysis(frame_affine_model(spec, params=[]))
    assert "\n" not in str(info.value)


def test_correlate_leaves_suspension_modes_out_unless_a_test_mode_is_one(plane):
    spec, model, modes = plane
    sensors = tuple((n, "uy") for n in range(1, 6))
    rows = sensor_rows(model, sensors)
    meas = MeasuredModes(sensors=sensors, frequencies_hz=modes.elastic_frequencies_hz[:2],
                         shapes=modes.elastic_shapes[rows, :2])
    corr = correlate(LoadedModel(model, spec, None), meas)
    assert [(p["test"], p["model"]) for p in corr.pairs] == [(1, 1), (2, 2)]
    assert corr.model_frequencies_hz[0] == pytest.approx(modes.elastic_frequencies_hz[0])
    # a test that measured the bounce: the suspension modes pair, numbered first
    bounce = MeasuredModes(sensors=sensors, frequencies_hz=np.r_[modes.suspension_frequencies_hz[0],
                                                                  modes.elastic_frequencies_hz[0]],
                           shapes=np.c_[modes.suspension_shapes[rows, 0], modes.elastic_shapes[rows, 0]])
    with pytest.warns(UserWarning, match="suspension band"):
        corr = correlate(LoadedModel(model, spec, None), bounce)
    assert [(p["test"], p["model"]) for p in corr.pairs] == [(1, 1), (2, 3)]


def connector(rho_link: float, interior: bool = True) -> FrameSpec:
    """Two steel members (nodes 1-2, 4-5) joined by a short link (2-4) of density `rho_link`, of two
    elements (2-3-4) with `interior`, so that node 3 of a massless link is massless; clamped at node 1."""
    nodes = ((1, 0.0, 0.0), (2, 1.0, 0.0), (3, 1.025, 0.0), (4, 1.05, 0.0), (5, 2.05, 0.0))
    link = ((2, 2, 3, "link", "bar"), (3, 3, 4, "link", "bar")) if interior else ((2, 2, 4, "link", "bar"),)
    elements = ((1, 1, 2, "steel", "bar"), *link, (4, 4, 5, "steel", "bar"))
    return validate(FrameSpec(
        name="connector", mass="consistent",
        materials={"steel": {"E": E, "rho": RHO}, "link": {"E": E, "rho": rho_link}},
        sections={"bar": {"A": A, "I": I}}, nodes=nodes if interior else nodes[:2] + nodes[3:], elements=elements,
        supports=((1, ("ux", "uy", "rz")),), subdomains={"links": (2, 3) if interior else (2,), "members": (1, 4)},
    ))


def test_massless_connector_matches_the_condensed_reference_and_a_one_element_link():
    model = frame_affine_model(connector(0.0), params=[])
    assert [model.dof_labels[i] for i in model.massless] == ["3:ux", "3:uy", "3:rz"]
    f = modal_analysis(model, count=6).elastic_frequencies_hz
    np.testing.assert_allclose(f, reference_hz(*model.matrices())[:6], rtol=1e-9)
    # condensing the massless node of a straight two-element link gives the one-element link exactly
    # (cubic shape functions are the static solution); that model has no massless DOF
    one = frame_affine_model(connector(0.0, interior=False), params=[])
    assert one.massless == ()
    np.testing.assert_allclose(f, modal_analysis(one, count=6).elastic_frequencies_hz, rtol=1e-9)
    # a "negligible" density instead is no way round: the link's own modes, 1e8 times above the
    # frame's, bury them under the rigid-body threshold
    with pytest.raises(NumericalError, match="mechanism"):
        modal_analysis(frame_affine_model(connector(1e-9), params=[]))


def test_density_zero_is_accepted_and_negative_refused():
    with pytest.raises(InputError, match="must be zero or positive") as info:
        connector(-1.0)
    assert info.value.field == "materials.link.rho"
    with pytest.raises(InputError, match="must be positive"):
        validate(FrameSpec(**{**connector(0.0).__dict__, "materials": {"steel": {"E": E, "rho": RHO},
                                                                       "link": {"E": 0.0, "rho": 0.0}}}))


def test_massless_dof_without_stiffness_is_refused_by_name():
    # both link elements pinned at node 3: its rotation has neither mass nor stiffness
    spec = connector(0.0)
    spec = FrameSpec(**{**spec.__dict__, "releases": ((2, "j", ("rz",), None), (3, "i", ("rz",), None))})
    with pytest.raises((InputError, NumericalError), match="3:rz"):
        modal_analysis(frame_affine_model(validate(spec), params=[]))


def test_units_checks_pass_a_zero_density():
    from jaxupdate.base._units import N_MM_T, SI, check_density

    for system in (SI, N_MM_T):
        check_density(0.0, system, None, "materials.link.rho")  # no upper-bound refusal, no lower bound
