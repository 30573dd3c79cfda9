"""A planar deck read as `frame2d`: the plane frame a deck describes when nothing leaves the plane.

A deck is planar when every grid lies in the basic `x`-`y` plane with its
`uz`, `rx`, `ry` constrained (the usual `PS = 345` of a 2-D Nastran model),
every member bends in that plane about one of its principal axes (its local
`z` or `y` axis along basic `z`: `I = I1` or `I2`; a subdomain mixing both
has its `EI` written back as both), and there are no rods,
releases, rigid links, shear flexibility, out-of-plane springs nor rotary
inertia of point masses. Its modes are then those of the plane frame with
`I` the in-plane second moment (`frame2d`'s consistent mass, like a deck's,
has no rotary inertia). Anything else stays `frame3d`.
"""

from __future__ import annotations

import numpy as np

from ..base._errors import InputError
from ..model._frame import FrameSpec, validate
from ..model.elements.frame3d import frame3d_rotation

_OUT = {"uz", "rx", "ry"}


def planar_spec(spec3d) -> tuple[FrameSpec, dict[str, str], dict[int, str]] | None:
    """The `FrameSpec` of a planar deck's `Frame3DSpec`, the bending axis (`"z"`/`"y"`) of each subdomain and
    of each element, or `None` when the deck is not planar."""
    s = spec3d
    if s.rigid_links or s.releases or s.spring_pairs or s.beam != "euler-bernoulli" or not s.elements:
        return None
    if any(z != 0.0 for *_, z in s.nodes) or any(any(i) for _, _, i in s.point_masses):
        return None
    fixed = s.fixed
    if any(not _OUT <= fixed.get(n, set()) for n, *_ in s.nodes) or any(d in _OUT for _, d, _ in s.springs):
        return None
    xyz = {n[0]: np.array(n[1:]) for n in s.nodes}
    els = s.elements
    v = np.array([e[5] if e[5] is not None else (np.nan,) * 3 for e in els], dtype=np.float64)
    R, _ = frame3d_rotation(np.array([xyz[e[1]] for e in els]), np.array([xyz[e[2]] for e in els]), v)
    sections, elements, axis_of = {}, [], {}
    for k, (eid, a, b, mat, sec, _) in enumerate(els):
        if abs(abs(R[k, 2, 2]) - 1.0) < 1e-12:
            axis = "z"
        elif abs(abs(R[k, 1, 2]) - 1.0) < 1e-12:
            axis = "y"
        else:
            return None
        I = float(s.sections[sec]["I" + axis])
        if I <= 0.0:
            return None
        name = f"{sec}:{axis}"
        sections[name] = {"A": float(s.sections[sec]["A"]), "I": I}
        elements.append((eid, a, b, mat, name))
        axis_of[eid] = axis
    axes = {}
    for sd, members in s.subdomains.items():
        found = {axis_of[e] for e in members}
        # mixed orientations: the plane model's EI is the space frame's EI (both planes; the
        # out-of-plane one does nothing in a planar deck)
        axes[sd] = found.pop() if len(found) == 1 else ""
    plane = FrameSpec(
        name=s.name, mass=s.mass, materials={m: {"E": d["E"], "rho": d["rho"]} for m, d in s.materials.items()},
        sections=sections, nodes=tuple((n, x, y) for n, x, y, _ in s.nodes), elements=tuple(elements),
        supports=tuple((n, tuple(d for d in dofs if d not in _OUT)) for n, dofs in s.supports
                       if set(dofs) - _OUT),
        springs=s.springs, point_masses=tuple((n, m) for n, m, _ in s.point_masses),
        subdomains=dict(s.subdomains), units=s.units,
    )
    try:
        return validate(plane, "planar deck"), axes, axis_of
    except InputError:
        return None


def names_in_3d(names, axes: dict[str, str], axis_of: dict[int, str]) -> list[str]:
    """Parameter names of the plane model as the space frame's: `<subdomain>.EI` is `EIz` or `EIy` (`EI`
    where the subdomain's members bend in the plane about different axes); a joint's in-plane rotation
    `joint.<e>.<end>.rz` (global z) is the element's local `rz` or `ry`, whichever axis is global z (a
    bar whose orientation vector is global z bends in the plane about its local y)."""
    out = []
    for name in names:
        sd, _, kind = name.partition(".")
        parts = name.split(".")
        if parts[0] == "joint" and len(parts) == 4 and parts[3] == "rz" and parts[1].isdigit():
            out.append(f"joint.{parts[1]}.{parts[2]}.r{axis_of[int(parts[1])]}")
        else:
            out.append(f"{sd}.EI{axes[sd]}" if kind == "EI" and sd in axes else name)
    return out
