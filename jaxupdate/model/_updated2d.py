"""The updated plane frame as a file: subdomain changes as new materials/sections, extensions as springs and masses.

For a plane frame, the affine parameters of a subdomain scale its elements' axial
stiffness by `f_a = 1 + p_EA + p_A`, bending stiffness by `f_b = 1 + p_EI` and
mass by `f_m = 1 + p_rhoA + p_A`. Each element of a changed subdomain gets a
material and a section named after the subdomain (`steel@C1`, `column@C1`)
with `E' = E f_a`, `A' = A`, `I' = I f_b / f_a`, `rho' = rho f_m`, which
reproduces `EA f_a`, `EI f_b`, `rhoA f_m` exactly; when only the area changed
(`f_a = f_m`), the section area itself is scaled instead (`A' = A f_a`,
`I' = I f_b`). `mass.<node>` becomes a point mass (kg), `spring.<node>.<dof>` a
grounded spring, `joint.<element>.<end>.rz` a `releases` spring (the same
internal DOF the candidate had, `_joints`).
"""

from __future__ import annotations

import numpy as np

from ..base._errors import InputError
from ._assembly import FRAME2D_KINDS, MASS_KINDS
from ._frame import FrameSpec, validate


def updated_spec2d(spec: FrameSpec, names, values, *, name_suffix: str = " (updated)") -> FrameSpec:
    """A `FrameSpec` whose nominal model equals the plane frame's affine model at `p = values`."""
    factors: dict[str, dict[str, float]] = {}
    springs = list(spec.springs)
    masses = list(spec.point_masses)
    releases = list(spec.releases)
    for name, value in zip(names, values, strict=True):
        value = float(value)
        parts = name.split(".")
        if parts[0] == "mass" and len(parts) == 2:
            masses.append((int(parts[1]), value))
        elif parts[0] == "spring" and len(parts) == 3:
            springs.append((int(parts[1]), parts[2], value))
        elif parts[0] == "joint" and len(parts) == 4:
            releases.append((int(parts[1]), parts[2], (parts[3],), value))
        elif len(parts) == 2 and parts[0] in spec.subdomains:
            f = factors.setdefault(parts[0], {"a": 1.0, "b": 1.0, "m": 1.0})
            kind = parts[1]
            if kind in ("EA", "A"):
                f["a"] += value
            if kind in MASS_KINDS:
                f["m"] += value
            if kind == "EI":
                f["b"] += value
            if kind not in FRAME2D_KINDS:
                raise InputError(f"unknown parameter kind {kind!r}", source="argument", field=name)
        else:
            raise InputError(f"unknown parameter {name!r}", source="argument", field=name)
    for sd, f in factors.items():
        if min(f.values()) <= 0.0:
            raise InputError(f"subdomain {sd}: a stiffness or mass factor is not positive ({f})", source="argument", field=sd)
    owner = {e: sd for sd, els in spec.subdomains.items() for e in els}
    materials = {k: dict(v) for k, v in spec.materials.items()}
    sections = {k: dict(v) for k, v in spec.sections.items()}
    elements = []
    for eid, a, b, mat, sec in spec.elements:
        sd = owner.get(eid)
        if sd not in factors:
            elements.append((eid, a, b, mat, sec))
            continue
        f = factors[sd]
        E, rho = spec.materials[mat]["E"], spec.materials[mat]["rho"]
        A, I = spec.sections[sec]["A"], spec.sections[sec]["I"]
        if np.isclose(f["a"], f["m"], rtol=1e-14, atol=0.0):
            new_mat, new_sec = {"E": E, "rho": rho}, {"A": A * f["a"], "I": I * f["b"]}
        else:
            new_mat = {"E": E * f["a"], "rho": rho * f["m"]}
            new_sec = {"A": A, "I": I * f["b"] / f["a"]}
        mname, sname = f"{mat}@{sd}", f"{sec}@{sd}"
        for table, key, new in ((materials, mname, new_mat), (sections, sname, new_sec)):
            if key in table and table[key] != new:
                raise InputError(f"name clash: {key!r} already exists", source="argument", field=key)
            table[key] = new
        elements.append((eid, a, b, mname, sname))
    out = spec.replace(
        name=spec.name + name_suffix,
        materials=materials,
        sections=sections,
        elements=tuple(elements),
        springs=tuple(springs),
        point_masses=tuple(masses),
        releases=tuple(releases),
        # a joint identified is physics now (a `releases` spring), no longer a candidate
        candidates=tuple(c for c in spec.candidates if not (c.startswith("joint.") and c in set(names))),
    )
    return validate(out, "updated model")
