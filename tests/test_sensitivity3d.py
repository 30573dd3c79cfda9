"""Sensitivities of a space frame with rigid floors: Nelson vs `jacfwd` through `eigh` vs differences.

Every parameter kind of `frame3d` (`EA`, `EIy`, `EIz`, `EI`, `rhoA`, `A`,
`mass`, `spring`) on a two-storey braced frame whose floors are rigid links
(master-slave), so the influence matrices are `T^T K_i T`; `GJ` on a
grillage, where torsion carries the other arm's bending (the storey's column
torsion is too weak an effect for differences to resolve its derivatives).
"""

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np
import pytest
from _frames3d import STEEL, storey_frame
from test_sensitivity import blockwise_rel, fd_columns

from jaxupdate.model._frame3d import Frame3DSpec, validate3d
from jaxupdate.modal._sensitivity import sensitivity_matrix
from jaxupdate.model._frames import frame_affine_model

NAMES = ["C11.EA", "C11.EIy", "C12.EIz", "C23.EI", "B1.EIz", "X12.A", "B2.rhoA", "C14.rhoA",
         "mass.209", "spring.102.uz"]
SENSORS = ["109:ux", "109:uy", "209:ux", "209:uy", "102:uz", "203:uz"]
# the first five modes; the sixth and seventh are 0.3 % apart, and a difference
# step of 1e-2 mixes them (Nelson and jacfwd still agree there)
MODES = tuple(range(5))
STEP = {"A": 3e-3, "209": 1.0, "uz": 1e6}  # the brace's A: strong, a larger step meets the next mode


def grillage():
    """Two cantilevers joined at right angles and a link: here torsion (GJ) carries bending of the other arm."""
    nodes = ((1, 0.0, 0.0, 0.0), (2, 1.0, 0.0, 0.0), (3, 2.0, 0.0, 0.0), (4, 2.0, 1.0, 0.0), (5, 2.0, 2.0, 0.0),
             (6, 2.2, 2.0, 0.3))
    els = tuple((k, a, b, "s", "x", None) for k, (a, b) in enumerate(((1, 2), (2, 3), (3, 4), (4, 5)), 1))
    return validate3d(Frame3DSpec(
        name="grillage", mass="consistent", materials=STEEL,
        sections={"x": {"A": 2e-3, "Iy": 3e-6, "Iz": 1e-6, "J": 2e-6}}, nodes=nodes, elements=els,
        supports=((1, ("ux", "uy", "uz", "rx", "ry", "rz")),), rigid_links=((5, (6,), ("ux", "uy", "uz", "rx", "ry", "rz")),),
        point_masses=((6, 8.0, (0.0, 0.0, 0.0)),), subdomains={"a": (1, 2), "b": (3, 4)}))


GRILLAGE = ["a.GJ", "b.GJ", "a.EIy", "b.EIz", "b.A", "mass.6"]


def test_torsion_and_a_link_on_a_grillage():
    model = frame_affine_model(grillage(), params=GRILLAGE)
    sensors = ["3:uz", "5:uz", "4:uy", "3:rx"]
    modes = tuple(range(5))
    S_nel = np.asarray(sensitivity_matrix(model, None, modes, sensors, "nelson").S)
    S_jac = np.asarray(sensitivity_matrix(model, None, modes, sensors, "jacfwd").S)
    assert blockwise_rel(S_nel, S_jac, len(modes), len(sensors)) < 1e-7
    for j, name in enumerate(GRILLAGE):
        # The differences' own error is measured, not assumed: sixth-order Richardson from steps h and h / 2
        # (truncation ~ h^6 f^(7), 64 times smaller at h / 2; round-off ~ eps lambda_max / h, twice as large),
        # so their spread bounds the step-h value's error whichever dominates, and Nelson must agree with
        # that value to within three times the spread. Round-off depends
        # on the BLAS kernel (1.1e-7 on one CPU, under 1e-7 on another for b.GJ): the bound follows it. The
        # spread itself must stay small, so that a loose reference cannot pass a wrong derivative.
        h = 1.0 if name.startswith("mass") else 1e-2
        fd, fd2 = (fd_columns(model, modes, sensors, [j], h=step) for step in (h, h / 2))
        spread = blockwise_rel(fd, fd2, len(modes), len(sensors))
        err = blockwise_rel(S_nel[:, [j]], fd, len(modes), len(sensors))
        assert spread < 1e-6 and err < max(1e-7, 3 * spread), (name, err, spread)


@pytest.fixture(scope="module")
def model():
    spec = storey_frame(n_storeys=2)
    return frame_affine_model(spec, params=NAMES)


@pytest.fixture(scope="module")
def p(model):
    return np.where([n.split(".")[0] in ("mass", "spring") for n in NAMES], 50.0, 0.1) * np.linspace(
        -1, 1, len(NAMES))**2


def test_the_influence_matrices_are_reduced_by_the_links(model):
    # a dependent DOF is a massless observer (`_links.observer_entries`): no parameter acts on it
    obs = model.dof_labels.index("101:ux")
    assert obs in model.massless and "109:rz" in model.dof_labels
    for j, name in enumerate(NAMES):
        Kj, Mj = model.influence_dense(j)
        assert not np.any(Kj[obs]) and not np.any(Mj[obs])
        assert np.allclose(Kj, Kj.T, atol=1e-9 * np.abs(Kj).max()) and np.allclose(Mj, Mj.T, atol=1e-12)
        assert np.abs(Kj).max() + np.abs(Mj).max() > 0, name


def test_nelson_jacfwd_and_differences_agree(model, p):
    S_nel = np.asarray(sensitivity_matrix(model, p, MODES, SENSORS, "nelson").S)
    S_jac = np.asarray(sensitivity_matrix(model, p, MODES, SENSORS, "jacfwd").S)
    n = len(SENSORS)
    assert blockwise_rel(S_nel, S_jac, len(MODES), n) < 1e-7
    # sixth-order differences (Richardson) by parameter: relative changes from a
    # step of 1e-2, the brace's A from 3e-3 (strong: a larger step meets the
    # next mode), masses from 1 kg, the spring (on a column of axial
    # stiffness 4e8 N/m) from 1e6 N/m (a smaller one drowns its effect in the
    # eigenvalues' round-off, eps lambda_max / h)
    S_fd = np.concatenate(
        [fd_columns(model, MODES, SENSORS, [j], h=STEP.get(NAMES[j].split(".")[-1], 1e-2)) for j in range(len(NAMES))], axis=1
    )
    # `fd_columns` differentiates at p = 0; compare the analytic ones there too
    S0 = np.asarray(sensitivity_matrix(model, None, MODES, SENSORS, "nelson").S)
    for j, name in enumerate(NAMES):
        err = blockwise_rel(S0[:, [j]], S_fd[:, [j]], len(MODES), n)
        assert err < 1e-7, (name, err)
