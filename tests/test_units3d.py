"""`units` in `frame3d` model files: an N-mm-t space frame is the SI one, in other numbers."""

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np
import pytest
from test_joint import BEAM, elastic_hz, frame, p_of

from jaxupdate.base._errors import InputError
from jaxupdate.model._frame3d import validate3d
from jaxupdate.model._frames import frame_affine_model
from jaxupdate.base._units import unit_of
from jaxupdate.io import read_model_file, write_model_file

SCALE = {"A": 1e6, "Iy": 1e12, "Iz": 1e12, "J": 1e12, "Ip": 1e12, "Ay": 1e6, "Az": 1e6}


def in_n_mm_t(spec):
    """The same frame in N, mm, tonne: lengths x 1e3, E in MPa, rho in t/mm^3, masses in t, inertia in t mm^2."""
    return validate3d(spec.replace(
        units="N-mm-t",
        materials={k: {"E": v["E"] * 1e-6, "nu": v["nu"], "rho": v["rho"] * 1e-12} for k, v in spec.materials.items()},
        sections={k: {f: x * SCALE[f] for f, x in v.items()} for k, v in spec.sections.items()},
        nodes=tuple((n, *(1e3 * c for c in xyz)) for n, *xyz in spec.nodes),
        point_masses=tuple((n, m * 1e-3, tuple(i * 1e3 for i in inertia)) for n, m, inertia in spec.point_masses),
        releases=tuple((e, end, d, None if k is None else k * 1e3) for e, end, d, k in spec.releases),
    ))


def test_n_mm_t_frame_has_the_si_frequencies(tmp_path):
    a = 4 * 2.0e11 * BEAM["Iz"] / 2.0
    si = frame(releases=[(5, "i", ("rz",), 0.5 * a)])
    mm = in_n_mm_t(si)
    np.testing.assert_allclose(elastic_hz(frame_affine_model(mm, params=[])),
                               elastic_hz(frame_affine_model(si, params=[])), rtol=1e-10)
    # a joint candidate in N mm/rad: the same stiffness, 1e3 times the number
    m_si = frame_affine_model(frame(), params=["joint.5.i.rz"])
    m_mm = frame_affine_model(in_n_mm_t(frame()), params=["joint.5.i.rz"])
    np.testing.assert_allclose(elastic_hz(m_mm, p_of(m_mm, "joint.5.i.rz", 0.5 * a * 1e3)),
                               elastic_hz(m_si, p_of(m_si, "joint.5.i.rz", 0.5 * a)), rtol=1e-9)
    assert unit_of("joint.5.i.rz", mm.units) == "N mm/rad"
    # the file keeps the key
    write_model_file(mm, tmp_path / "mm.toml")
    assert 'units = "N-mm-t"' in (tmp_path / "mm.toml").read_text()
    back = read_model_file(tmp_path / "mm.toml")
    assert back.units == "N-mm-t" and back.releases == mm.releases


def test_plausibility_follows_the_units():
    si = frame()
    mpa = si.replace(materials={"s": {"E": 2.1e5, "nu": 0.3, "rho": 7850.0}})
    with pytest.raises(InputError, match="implausibly small.*N-mm-t"):
        validate3d(mpa, "m.toml")
    # (no upper bound in 3-D: stiff penalty members go far above any material)
    validate3d(mpa.replace(units="consistent"), "m.toml")  # off for magnitudes
