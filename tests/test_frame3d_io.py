"""`frame3d` model files (read, write, refuse) and the updated model file."""

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np
import pytest
from _frames3d import storey_frame

from jaxupdate.base._errors import InputError
from jaxupdate.model._frames import frame_affine_model
from jaxupdate.model._updated import updated_spec
from jaxupdate.io._model_file import read_model_file, write_model_file

GOOD = """
format = "jaxupdate.model/1"
name = "one bay"
kind = "frame3d"
mass = "consistent"
beam = "timoshenko"
nodes = [[1, 0.0, 0.0, 0.0], [2, 0.0, 0.0, 0.9], [3, 1.2, 0.0, 0.9], [4, 1.2, 0.0, 0.0], [100, 0.6, 0.0, 0.9]]
elements = [
  [1, 1, 2, "steel", "column", [1.0, 0.0, 0.0]],
  [2, 2, 3, "steel", "beam"],
  [3, 4, 3, "steel", "column", [1.0, 0.0, 0.0]],
  [4, 1, 3, "steel", "brace"],
]
supports = [[1, "ux uy uz rx ry rz"], [4, "ux uy uz rx ry rz"], [100, "uz rx ry"]]
springs = [[2, "ry", 2.0e6]]
releases = [[2, "j", "ry rz"], [2, "i", "rz", 2.0e5]]
rigid_links = [[100, [2, 3], "ux uy rz"]]
point_masses = [[100, 320.0, [0.0, 0.0, 16.7]], [2, 5.0]]

[materials.steel]
E = 2.0e11
G = 7.69e10
rho = 7800.0

[sections.column]
A = 1.133e-3
Iy = 1.97e-6
Iz = 0.664e-6
J = 8.01e-9
Ay = 0.5e-3
Az = 0.6e-3

[sections.beam]
A = 1.0e-3
Iy = 1.5e-6
Iz = 0.5e-6
J = 6.0e-9
Ip = 2.5e-6
Ay = 0.5e-3
Az = 0.5e-3

[sections.brace]
A = 2.0e-4
Iy = 0.0
Iz = 0.0
J = 0.0
Ay = 1.0e-4
Az = 1.0e-4

[subdomains]
C = [1, 3]
B = [2]
X = [4]
"""


def write(tmp_path, text, name="m.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_read_and_write_back(tmp_path):
    spec = read_model_file(write(tmp_path, GOOD))
    assert spec.kind == "frame3d" and spec.beam == "timoshenko"
    assert spec.releases[1] == (2, "i", ("rz",), 2.0e5)
    assert spec.point_masses[1] == (2, 5.0, (0.0, 0.0, 0.0))
    ref = frame_affine_model(spec)
    for suffix in ("toml", "json"):
        out = tmp_path / f"back.{suffix}"
        write_model_file(spec, out)
        again = read_model_file(out)
        assert again == spec
        m = frame_affine_model(again)
        np.testing.assert_array_equal(m.K0, ref.K0)
        np.testing.assert_array_equal(m.M0, ref.M0)
        assert m.param_names == ref.param_names
    assert "B.GJ" in ref.param_names and "C.EIy" not in ref.param_names  # default kinds: EA, EI, GJ, rhoA
    assert "2:rz@2i" in ref.dof_labels  # the joint's own DOF


@pytest.mark.parametrize(
    "old, new, field, words",
    [
        ("Az = 0.6e-3\n", "", "sections.column", "Az"),
        ('[1, 1, 2, "steel", "column", [1.0, 0.0, 0.0]]', '[1, 1, 2, "steel", "column", [0.0, 0.0, 2.0]]',
         "elements[0]", "parallel"),
        ('[2, "j", "ry rz"]', '[2, "j", "ry qz"]', "releases[0]", "unknown DOF"),
        ('[2, "j", "ry rz"]', '[2, "k", "ry rz"]', "releases[0]", "'i' or 'j'"),
        ('[[100, [2, 3], "ux uy rz"]]', '[[100, [2, 7], "ux uy rz"]]', "rigid_links[0]", "unknown dependent node 7"),
        # 2:ux follows 100:ux, which follows 2 (a master may depend elsewhere where no link reads it)
        ('[[100, [2, 3], "ux uy rz"]]', '[[100, [2, 3], "ux uy rz"], [2, [100], "ux"]]', "rigid_links[0]", "chained"),
        ('[[100, [2, 3], "ux uy rz"]]', '[[100, [2, 1], "ux uy rz"]]', "rigid_links[0]", "fixed by a support"),
        ("[100, 320.0, [0.0, 0.0, 16.7]]", "[100, 320.0, [0.0, -1.0, 16.7]]", "point_masses[0]", "positive"),
        ("G = 7.69e10\n", "G = 7.69e10\nnu = 0.3\n", "materials.steel", "G or nu"),
        ('[3, 1.2, 0.0, 0.9]', '[3, 1.2, 0.0]', "nodes[2]", "4 entries"),
    ],
)
def test_bad_input_names_the_field(tmp_path, old, new, field, words):
    assert old in GOOD
    with pytest.raises(InputError) as err:
        read_model_file(write(tmp_path, GOOD.replace(old, new, 1)))
    assert err.value.field == field and words in err.value.message
    assert str(tmp_path) in str(err.value)


@pytest.mark.parametrize("beam", ["euler-bernoulli", "timoshenko"])
def test_updated_model_is_the_affine_model_at_p(tmp_path, beam):
    spec = storey_frame(n_storeys=1)
    if beam == "timoshenko":
        secs = {k: dict(v, Ay=0.4 * v["A"], Az=0.5 * v["A"]) for k, v in spec.sections.items()}
        spec = spec.replace(beam=beam, sections=secs)
    kinds = ("EA", "EIy", "EIz", "EI", "GJ", "rhoA", "A")
    names = [f"C11.{k}" for k in kinds] + ["C12.EIy", "B1.GJ", "B1.rhoA", "X11.A", "mass.109", "spring.1.rz"]
    names = [n for n in names if n != "spring.1.rz"] + ["spring.101.uz"]
    model = frame_affine_model(spec, params=names)
    rng = np.random.default_rng(0)
    p = np.where([n.split(".")[0] in ("mass", "spring") for n in names], 1e3, 1.0) * rng.uniform(0.05, 0.2, len(names))
    K, M = (np.asarray(a) for a in model.matrices(p))
    new = updated_spec(spec, names, p)
    ref = frame_affine_model(new, params=[])
    np.testing.assert_allclose(ref.K0, K, rtol=1e-12, atol=1e-9 * np.abs(K).max())
    np.testing.assert_allclose(ref.M0, M, rtol=1e-12, atol=1e-12 * np.abs(M).max())
    assert "s@C11" in new.materials and "col@C11" in new.sections
    out = tmp_path / "u.toml"
    write_model_file(new, out)
    assert read_model_file(out) == new
