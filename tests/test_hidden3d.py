"""Hidden effects on small 3-D structures: the default method names each first, over noise seeds.

A two-storey version of the bundled tower (`examples/tower.py`: rigid floors
with the master at a corner, the floor mass at a dependent centre node, 8
translational channels, the 8 lowest modes, noise +-0.1 % on frequencies and
+-2 % on shapes, stated as such). The candidates are those of the
contract's default kinds for `frame3d`, with `EIy`, `EIz` in place of `EI`
for the column-axis case: 76 to 92 of them.
"""

import jax

jax.config.update("jax_enable_x64", True)

import pytest

from jaxupdate.updating._localization import localize
from jaxupdate.model._loaded import LoadedModel
from jaxupdate.model._frames import frame_affine_model
from jaxupdate.examples.tower import tower_measured, tower_nominal

DEFAULT = ("EA", "EI", "GJ", "rhoA", "mass", "spring")
AXES = ("EA", "EIy", "EIz", "GJ", "rhoA", "mass", "spring")
CASES = {
    "brace weakened": (("X12.EA", -0.5), DEFAULT),
    "one column axis": (("C13.EIy", -0.4), AXES),
    "unmodelled floor mass": (("mass.209", 1500.0), DEFAULT),
}


@pytest.fixture(scope="module")
def spec():
    return tower_nominal(n_storeys=2)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("case", list(CASES))
def test_hidden_effect_is_named_first(spec, case, seed):
    (name, value), kinds = CASES[case]
    measured = tower_measured(seed, n_modes=8, hidden=(name, value), n_storeys=2)
    model = LoadedModel(frame_affine_model(spec, kinds=kinds), spec, "tower (2 storeys)")
    result = localize(model, measured)
    assert result.selected and result.selected[0] == name, (case, seed, result.selected)


@pytest.mark.slow
def test_joint_candidates_do_not_steal_the_cause(spec):
    # With `joint` added to the kinds (84 joint candidates more: every member
    # end at every frame joint, each rotation), every case and seed above was
    # measured to name its cause first with the same chi-square path as
    # without (README, "Joint flexibility"); one of them is kept here, the
    # others take 35 s to 70 s each on a loaded 2-core box.
    (name, value), kinds = CASES["brace weakened"]
    measured = tower_measured(1, n_modes=8, hidden=(name, value), n_storeys=2)
    model = LoadedModel(frame_affine_model(spec, kinds=kinds + ("joint",)), spec, "tower (2 storeys)")
    result = localize(model, measured)
    assert result.selected == (name,), result.selected
