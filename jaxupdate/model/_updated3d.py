"""The updated model of a space frame: subdomain changes as their own materials and sections.

The affine parameters scale an element's parts by `f_a = 1 + p_EA + p_A`
(axial), `f_t = 1 + p_GJ` (torsion), `f_y = 1 + p_EIy + p_EI`, `f_z = 1 +
p_EIz + p_EI` (bending) and its whole mass by `f_m = 1 + p_rhoA + p_A`. The
changed subdomain's elements get a material and a section named after it
(`steel@C1`, `column@C1`) with

    E' = E f_a,  G' = G f_t,  rho' = rho f_m,
    A' = A,  Iy' = Iy f_y / f_a,  Iz' = Iz f_z / f_a,  J' = J,
    Ip' = Ip,  Iy_rot' = Iy_rot,  Iz_rot' = Iz_rot,
    Ay' = Ay f_z / f_t,  Az' = Az f_y / f_t,

which reproduces `EA f_a`, `GJ f_t`, `EIy f_y`, `EIz f_z`, every mass term
times `f_m` and, for Timoshenko beams, the shear stiffnesses `G Ay f_z`,
`G Az f_y` that the bending parameters scale with their `EI` (so `phi` is
unchanged) exactly. `Ip`, `Iy_rot`, `Iz_rot` are written explicitly because
their defaults (`Iy + Iz`, `Iy`, `Iz`) would follow the scaled inertias.

An identified joint `joint.<element>.<end>.<dof>` (its value the stiffness
`k`) becomes a `releases` entry `[element, end, dof, k]`: the same internal
DOF and spring as the candidate had at `k` (`_joints`).
"""

from __future__ import annotations

from ..base._errors import InputError
from ._frame3d import FRAME3D_KINDS, Frame3DSpec, validate3d

_FACTORS = {"EA": "a", "A": "am", "GJ": "t", "EIy": "y", "EIz": "z", "EI": "yz", "rhoA": "m"}


def updated_spec3d(spec: Frame3DSpec, names, values, *, name_suffix: str = " (updated)") -> Frame3DSpec:
    """A `Frame3DSpec` whose nominal model equals the affine model at `p = values`."""
    factors: dict[str, dict[str, float]] = {}
    springs = list(spec.springs)
    masses = list(spec.point_masses)
    releases = list(spec.releases)
    for name, value in zip(names, values, strict=True):
        value = float(value)
        parts = name.split(".")
        if parts[0] == "mass" and len(parts) == 2:
            masses.append((int(parts[1]), value, (0.0, 0.0, 0.0)))
        elif parts[0] == "spring" and len(parts) == 3:
            springs.append((int(parts[1]), parts[2], value))
        elif parts[0] == "joint" and len(parts) == 4:
            releases.append((int(parts[1]), parts[2], (parts[3],), value))
        elif len(parts) == 2 and parts[0] in spec.subdomains and parts[1] in FRAME3D_KINDS:
            f = factors.setdefault(parts[0], dict.fromkeys("atyzm", 1.0))
            for key in _FACTORS[parts[1]]:
                f[key] += value
        else:
            raise InputError(f"unknown parameter {name!r}", source="argument", field=name)
    for sd, f in factors.items():
        if min(f.values()) <= 0.0:
            raise InputError(f"subdomain {sd}: a stiffness or mass factor is not positive ({f})", source="argument",
                             field=sd)
    owner = {e: sd for sd, els in spec.subdomains.items() for e in els}
    materials = {k: dict(v) for k, v in spec.materials.items()}
    sections = {k: dict(v) for k, v in spec.sections.items()}
    elements = []
    for eid, a, b, mat, sec, v in spec.elements:
        sd = owner.get(eid)
        if sd not in factors:
            elements.append((eid, a, b, mat, sec, v))
            continue
        f = factors[sd]
        m, s = spec.materials[mat], spec.sections[sec]
        new_mat = {"E": m["E"] * f["a"], "G": spec.shear_modulus(mat) * f["t"], "rho": m["rho"] * f["m"]}
        new_sec = {"A": s["A"], "Iy": s["Iy"] * f["y"] / f["a"], "Iz": s["Iz"] * f["z"] / f["a"], "J": s["J"],
                   "Ip": s.get("Ip", s["Iy"] + s["Iz"]), "Iy_rot": s.get("Iy_rot", s["Iy"]),
                   "Iz_rot": s.get("Iz_rot", s["Iz"])}
        if "Ay" in s:
            new_sec["Ay"] = s["Ay"] * f["z"] / f["t"]
        if "Az" in s:
            new_sec["Az"] = s["Az"] * f["y"] / f["t"]
        mname, sname = f"{mat}@{sd}", f"{sec}@{sd}"
        for table, key, new in ((materials, mname, new_mat), (sections, sname, new_sec)):
            if key in table and table[key] != new:
                raise InputError(f"name clash: {key!r} already exists", source="argument", field=key)
            table[key] = new
        elements.append((eid, a, b, mname, sname, v))
    out = spec.replace(
        name=spec.name + name_suffix, materials=materials, sections=sections, elements=tuple(elements),
        springs=tuple(springs), point_masses=tuple(masses), releases=tuple(releases),
        candidates=tuple(c for c in spec.candidates if c not in set(names)),  # a joint identified is physics now
    )
    return validate3d(out, "updated model")
