"""A `frame3d` model as a Nastran deck (`jaxupdate convert model.toml model.bdf`).

The inverse of `_nastran.read_deck` for what both can say: one property
(`PBAR`, or `PROD` for an axial-only member) and one `MAT1` per subdomain and
section, so that the deck's subdomains `PID<n>` are the model's (a `$`
comment names each); `CBAR` with its orientation vector written out, pin
flags for free releases, `SPC1` (set 1, selected by the case control),
`CELAS2` (grounded and two-node springs), `CONM2`, `RBE2`,
`PARAM,COUPMASS,1` for consistent mass; a joint spring (`releases` with a
stiffness) as the updated deck writes one (a grid at the node carrying the
bar's end, an `RBE2`, a `CELAS2`: `_nastran_joints`), the same model with
either mass (the bar's inertia turns with its end in both codes). A deck
carries no rotary or torsional inertia of a section (Nastran's CBAR has
none); the comment at the top says when a model's mass had some.
"""

from __future__ import annotations

import numpy as np

from ..base._errors import InputError
from ..model.elements.frame3d import frame3d_rotation
from ._atomic import atomic_write_bytes
from ._nastran_joints import ties
from ._bulk import large_card

_COMPONENT = {"ux": "1", "uy": "2", "uz": "3", "rx": "4", "ry": "5", "rz": "6"}
_DOF_OF = {c: d for d, c in _COMPONENT.items()}


def _joints(spec, joints, R, lines):
    """Joint springs as a grid at the node carrying the end, an RBE2 and CELAS2s (`_nastran_joints`): the GRID
    cards go into `lines`; returns `[(node, new grid, tied components, [(component, k)])]` and the moved ends."""
    out, moved = [], {}
    gid = max(n[0] for n in spec.nodes)
    xyz = {n[0]: n[1:] for n in spec.nodes}
    for (eid, end), springs in joints.items():
        k_el = spec.element_index[eid]
        node = spec.elements[k_el][1 if end == "i" else 2]
        comps = []
        for d, k in springs:
            axis = R[k_el, "xyz".index(d[1])]
            c = int(np.argmax(np.abs(axis)))
            if d[0] != "r" or abs(abs(axis[c]) - 1.0) > 1e-9:
                raise InputError(f"element {eid} end {end}: the joint spring's local {d} is not along a basic axis, "
                                 "so no CELAS2 component is", source="argument", field="OUT")
            comps.append((4 + c, k))
        gid += 1
        lines += large_card("GRID", [gid, None, *map(float, xyz[node])])
        moved[(eid, end)] = gid
        out.append((node, gid, ties(spec, node, {c for c, _ in comps}), comps))
    return out, moved


def _components(dofs) -> str:
    return "".join(sorted(_COMPONENT[d] for d in dofs))


def spec_deck_text(spec) -> tuple[str, dict[str, int]]:
    """The deck's text and the property id of each subdomain-and-section group (`"<subdomain>/<section>"`)."""
    if getattr(spec, "kind", "frame2d") != "frame3d":
        raise InputError("only a frame3d model can be written as a Nastran deck", source="argument", field="OUT")
    owner = {e: sd for sd, els in spec.subdomains.items() for e in els}
    groups: dict[tuple, int] = {}
    lines = ["SOL 103", "CEND", "SPC = 1", "BEGIN BULK", f"$ written by jaxupdate convert from model {spec.name!r}"]
    if spec.units != "SI":
        lines.append(f"$ jaxupdate: units = {spec.units}")
    if spec.mass == "consistent" and any(
            s.get("Ip", s["Iy"] + s["Iz"]) or s.get("Iy_rot", s["Iy"]) or s.get("Iz_rot", s["Iz"])
            for s in spec.sections.values()):
        lines.append("$ note: the model's rotary and torsional section inertia is not carried (CBAR has none)")
    if spec.mass == "consistent":
        lines.append("PARAM,COUPMASS,1")
    for nid, x, y, z in spec.nodes:
        lines += large_card("GRID", [nid, None, x, y, z])
    xyz = {n[0]: np.array(n[1:]) for n in spec.nodes}
    els = spec.elements
    v = np.array([e[5] if e[5] is not None else (np.nan,) * 3 for e in els], dtype=np.float64)
    R, _ = frame3d_rotation(np.array([xyz[e[1]] for e in els]), np.array([xyz[e[2]] for e in els]), v)
    released, joints = {}, {}
    for e, end, dofs, k in spec.releases:
        if k is None:
            here = released.setdefault(e, {})
            here[end] = _components(tuple(dofs) + tuple(_DOF_OF[c] for c in here.get(end, "")))
        else:
            joints.setdefault((e, end), []).extend((d, float(k)) for d in dofs)
    joint_lines, moved = _joints(spec, joints, R, lines)
    props = []
    for k, (eid, a, b, mat, sec, _) in enumerate(els):
        key = (owner.get(eid), mat, sec)
        if key not in groups:
            groups[key] = len(groups) + 1
            props.append((groups[key], key))
        pid = groups[key]
        s = spec.sections[sec]
        if float(s["Iy"]) == 0.0 and float(s["Iz"]) == 0.0:
            lines += large_card("CROD", [eid, pid, a, b])
            continue
        rel = released.get(eid, {})
        a, b = moved.get((eid, "i"), a), moved.get((eid, "j"), b)
        lines += large_card("CBAR", [eid, pid, a, b, *map(float, R[k, 1]), "BGG", rel.get("i"), rel.get("j")])
    mids = {}
    for pid, (sd, mat, sec) in props:
        if mat not in mids:
            mids[mat] = len(mids) + 1
            m = spec.materials[mat]
            lines += large_card("MAT1", [mids[mat], float(m["E"]), float(spec.shear_modulus(mat)), None,
                                         float(m["rho"])])
        s = spec.sections[sec]
        lines.append(f"$ PID {pid}: subdomain {sd or '(none)'}, section {sec}, material {mat}")
        if float(s["Iy"]) == 0.0 and float(s["Iz"]) == 0.0:
            lines += large_card("PROD", [pid, mids[mat], float(s["A"]), float(s["J"])])
            continue
        K = [float(s["Ay"]) / float(s["A"]), float(s["Az"]) / float(s["A"])] if spec.beam == "timoshenko" else [None] * 2
        lines += large_card("PBAR", [pid, mids[mat], float(s["A"]), float(s["Iz"]), float(s["Iy"]), float(s["J"]),
                                     None, None] + [None] * 8 + K)
    eid = max(e[0] for e in els)
    for node, dofs in spec.supports:
        lines += large_card("SPC1", [1, _components(dofs), node])
    for node, dof, k in spec.springs:
        eid += 1
        lines += large_card("CELAS2", [eid, float(k), node, int(_COMPONENT[dof])])
    for node, m, inertia in spec.point_masses:
        eid += 1
        lines += large_card("CONM2", [eid, node, 0, float(m), None, None, None, None, float(inertia[0]), None,
                                      float(inertia[1]), None, None, float(inertia[2])])
    for master, slaves, dofs in spec.rigid_links:
        eid += 1
        lines += large_card("RBE2", [eid, master, _components(dofs), *slaves])
    for a, b, dof, k in spec.spring_pairs:
        eid += 1
        lines += large_card("CELAS2", [eid, float(k), a, int(_COMPONENT[dof]), b, int(_COMPONENT[dof])])
    for node, gid, tied, springs in joint_lines:
        lines.append(f"$ joint spring(s) at grid {node}: GRID {gid} carries the bar's end")
        for master, comps in tied:
            eid += 1
            lines += large_card("RBE2", [eid, master, comps, gid])
        for c, k in springs:
            eid += 1
            lines += large_card("CELAS2", [eid, k, node, c, gid, c])
    lines.append("ENDDATA")
    names = {f"{sd}/{sec}": pid for pid, (sd, _, sec) in props}
    return "\n".join(lines) + "\n", names


def write_spec_deck(spec, path, inputs=()) -> dict[str, int]:
    """Write `spec` as a deck, atomically; returns the property id of each subdomain/section group."""
    text, names = spec_deck_text(spec)
    atomic_write_bytes(path, text.encode("latin-1"), inputs)
    return names
