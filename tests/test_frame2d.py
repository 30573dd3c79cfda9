"""Frame elements, assembly and the modal solve against closed form and scipy."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

from jaxupdate import assemble, frame_affine_model, frame_from_spec, modal_analysis
from jaxupdate.linalg._eigen import generalized_eigh

from _frames import A, E, I, RHO, beam, portal

CANTILEVER_BL = np.array([1.8751040687, 4.6940911330, 7.8547574382])
FREE_FREE_BL = np.array([4.7300407449, 7.8532046241, 10.9956078380])


def closed_form_hz(beta_l, length=1.0):
    return beta_l**2 / (2 * np.pi * length**2) * np.sqrt(E * I / (RHO * A))


def bending_frequencies(spec, count):
    """Frequencies of the modes without axial (ux) motion: bending of a beam along x."""
    model = frame_affine_model(spec, params=[])
    modes = modal_analysis(model, count=3 * count)
    ux = np.array([lab.endswith(":ux") for lab in model.dof_labels])
    phi = modes.elastic_shapes
    bending = np.sum(phi[ux] ** 2, axis=0) < 1e-8 * np.sum(phi**2, axis=0)
    return modes.elastic_frequencies_hz[bending][:count], modes


def test_cantilever_matches_euler_bernoulli():
    f, modes = bending_frequencies(beam(60, supports=[(1, ("ux", "uy", "rz"))]), 3)
    assert modes.n_rigid == 0
    np.testing.assert_allclose(f, closed_form_hz(CANTILEVER_BL), rtol=1e-5)


def test_lumped_cantilever_matches_euler_bernoulli():
    # Lumped mass converges at O(h^2) and very fine meshes lose digits to
    # round-off (lambda_max grows as h^-4), so the check is on the Richardson
    # extrapolation (4 f_2n - f_n) / 3 of two meshes, which is O(h^4).
    fixed = [(1, ("ux", "uy", "rz"))]
    f1, m1 = bending_frequencies(beam(100, supports=fixed, mass="lumped"), 3)
    f2, _ = bending_frequencies(beam(200, supports=fixed, mass="lumped"), 3)
    assert m1.n_rigid == 0
    np.testing.assert_allclose((4 * f2 - f1) / 3, closed_form_hz(CANTILEVER_BL), rtol=1e-5)
    np.testing.assert_allclose(f2, closed_form_hz(CANTILEVER_BL), rtol=2e-4)


def test_free_free_beam_matches_euler_bernoulli_and_has_three_rigid_modes():
    f, modes = bending_frequencies(beam(60), 3)
    assert modes.n_rigid == 3
    np.testing.assert_allclose(f, closed_form_hz(FREE_FREE_BL), rtol=1e-5)


def test_lumped_mass_converges_at_second_order():
    # An independent check that the lumped element is the textbook one: the error
    # of the first cantilever frequency falls by 4 when the mesh is halved.
    errs = []
    for n in (20, 40):
        f, _ = bending_frequencies(beam(n, supports=[(1, ("ux", "uy", "rz"))], mass="lumped"), 1)
        errs.append(abs(f[0] / closed_form_hz(CANTILEVER_BL[0]) - 1))
    assert 3.6 < errs[0] / errs[1] < 4.4


@pytest.mark.parametrize("mass", ["consistent", "lumped"])
@pytest.mark.parametrize("pinned", [False, True])
def test_eigenpairs_agree_with_scipy(mass, pinned):
    spec = portal(4, mass=mass, pinned=pinned)
    model = frame_affine_model(spec, params=[])
    K, M = (np.asarray(a) for a in model.matrices())
    modes = modal_analysis(model)
    if mass == "consistent":
        ref = scipy.linalg.eigh(K, M, eigvals_only=True)
    else:
        # massless rotations: the generalized problem has infinite eigenvalues there
        w = scipy.linalg.eig(K, M, right=False)
        ref = np.sort(w[np.isfinite(w)].real)
        assert model.massless, "lumped frame must have massless rotations"
    assert ref.size == modes.eigenvalues.size
    np.testing.assert_allclose(modes.eigenvalues, ref, rtol=1e-9)
    phi = modes.shapes
    np.testing.assert_allclose(phi.T @ M @ phi, np.eye(phi.shape[1]), atol=1e-9)
    np.testing.assert_allclose(K @ phi, M @ phi * modes.eigenvalues, atol=1e-7 * np.abs(K).max())
    # sign convention: the largest component positive (the first of near-equal
    # largest ones, so that symmetric structures get one answer from every solver)
    a = np.abs(phi)
    k = np.argmax(a >= (1 - 1e-6) * a.max(axis=0), axis=0)
    assert np.all(phi[k, np.arange(phi.shape[1])] > 0)


def test_assembly_is_differentiable_wrt_section_properties():
    frame, _ = frame_from_spec(portal(2))

    def first_eigenvalue(I_scale):
        K, M = assemble(frame.__class__(**{**frame.__dict__, "I": frame.I * I_scale}))
        return generalized_eigh(K, M)[0][0]

    g = jax.grad(first_eigenvalue)(1.0)
    h = 1e-6
    fd = (first_eigenvalue(1.0 + h) - first_eigenvalue(1.0 - h)) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=1e-6)


def test_affine_parameters_reproduce_scaled_properties():
    # C1.EI = -0.3 must equal a model whose column-1 elements have 0.7 I.
    spec = portal(3)
    model = frame_affine_model(spec, params=["C1.EI", "B1.rhoA", "C2.A"])
    p = jnp.array([-0.3, 0.2, 0.1])
    K, M = model.matrices(p)
    c1 = set(spec.subdomains["C1"])
    b1 = set(spec.subdomains["B1"])
    c2 = set(spec.subdomains["C2"])
    frame, _ = frame_from_spec(spec)
    ids = [e for e, *_ in spec.elements]
    fI = jnp.array([0.7 if e in c1 else 1.0 for e in ids])
    fA = jnp.array([1.1 if e in c2 else 1.0 for e in ids])
    frho = jnp.array([1.2 if e in b1 else 1.0 for e in ids])
    scaled = frame.__class__(**{**frame.__dict__, "I": frame.I * fI, "A": frame.A * fA, "rho": frame.rho * frho})
    K2, M2 = assemble(scaled)
    np.testing.assert_allclose(K, K2, rtol=1e-12, atol=1e-12 * float(jnp.abs(K).max()))
    np.testing.assert_allclose(M, M2, rtol=1e-12, atol=1e-12 * float(jnp.abs(M).max()))


def test_extension_parameters_are_a_point_mass_and_a_spring():
    spec = portal(3, pinned=True)
    node = spec.nodes[3][0]
    model = frame_affine_model(spec, params=[f"mass.{node}", "spring.1.rz"])
    K, M = model.matrices(jnp.array([12.0, 3.0e5]))
    K0, M0 = model.matrices()
    ux, uy = model.dof_index(f"{node}:ux"), model.dof_index(f"{node}:uy")
    dM = np.asarray(M - M0)
    assert dM[ux, ux] == pytest.approx(12.0) and dM[uy, uy] == pytest.approx(12.0)
    assert np.count_nonzero(dM) == 2
    dK = np.asarray(K - K0)
    rz = model.dof_index("1:rz")
    assert dK[rz, rz] == pytest.approx(3.0e5) and np.count_nonzero(dK) == 1
