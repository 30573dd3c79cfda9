"""Plain description of a `frame3d` model, as it stands in a model file.

`Frame3DSpec` is the 3-D counterpart of `FrameSpec` (numpy/Python only);
`validate3d` checks every reference and range and names the field of the
first problem. The keys are the contract's (`formats.md`, "v1.1: units and
3-D frames"): `beam`, `G` or `nu`, `Iy`, `Iz`, `J`, `Ip`, `Ay`, `Az`, the
orientation vector `v`, `releases`, `rigid_links` and point masses with
rotary inertia.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np

from ._dofs import FRAME3D_DOFS
from ..base._errors import InputError
from ._spec import MAX_COORDINATE, MIN_RELATIVE_LENGTH, SpecTopology, check_release_rows, density, positive
from ._joints import joint_of
from ..base._units import check_modulus, unit_system

BEAMS = ("euler-bernoulli", "timoshenko")
#: Subdomain parameter kinds of a `frame3d` model, in the contract's order.
FRAME3D_KINDS = ("EA", "EIy", "EIz", "EI", "GJ", "rhoA", "A")


@dataclasses.dataclass(frozen=True)
class Frame3DSpec(SpecTopology):
    """A space frame.

    `nodes` are `(id, x, y, z)`, `elements` `(id, node_i, node_j, material,
    section, v)` with `v` a 3-tuple or `None` (the default orientation);
    `releases` are `(element, end, dofs, stiffness)` with `end` `"i"` or `"j"`,
    `dofs` local DOF names and `stiffness` `None` for a free release or a
    number for a joint spring in series; `rigid_links` are `(master, slaves,
    dofs)`; `point_masses` are `(node, mass, (Ixx, Iyy, Izz))`. Other fields
    (`units` included) as in `FrameSpec`.
    """

    name: str
    mass: str
    materials: Mapping[str, Mapping[str, float]]
    sections: Mapping[str, Mapping[str, float]]
    nodes: tuple[tuple[int, float, float, float], ...]
    elements: tuple[tuple, ...]
    supports: tuple[tuple[int, tuple[str, ...]], ...] = ()
    springs: tuple[tuple[int, str, float], ...] = ()
    point_masses: tuple[tuple[int, float, tuple[float, float, float]], ...] = ()
    subdomains: Mapping[str, tuple[int, ...]] = dataclasses.field(default_factory=dict)
    candidates: tuple[str, ...] = ()
    beam: str = "euler-bernoulli"
    releases: tuple[tuple[int, str, tuple[str, ...], float | None], ...] = ()
    rigid_links: tuple[tuple[int, tuple[int, ...], tuple[str, ...]], ...] = ()
    units: str = "SI"
    #: two-node springs `(node_a, node_b, dof, k)`: `k (u_a - u_b)^2 / 2` on one DOF of both nodes (global axes)
    spring_pairs: tuple[tuple[int, int, str, float], ...] = ()

    kind = "frame3d"
    dofs = FRAME3D_DOFS

    def dependent_dofs(self) -> set[tuple[int, str]]:
        """The DOFs that rigid links make follow their master node."""
        return {(s, d) for _, slaves, dofs in self.rigid_links for s in slaves for d in dofs}

    def independent_dofs(self) -> list[tuple[int, str]]:
        """The independent DOFs: free and not dependent (the assembled model has these, its joint DOFs,
        then the dependent ones as massless observers: `_structure3d`)."""
        dep = self.dependent_dofs()
        return [nd for nd in self.free_dofs() if nd not in dep]

    def shear_modulus(self, material: str) -> float:
        mat = self.materials[material]
        if "G" in mat:
            return float(mat["G"])
        return float(mat["E"]) / (2.0 * (1.0 + float(mat.get("nu", 0.3))))

    def replace(self, **changes) -> Frame3DSpec:
        return dataclasses.replace(self, **changes)


def _nonnegative(value, source, field) -> float:
    x = float(value)
    if not math.isfinite(x) or x < 0.0:
        raise InputError(f"must be zero or positive, got {x:g}", source=source, field=field)
    return x


def _check_properties(spec: Frame3DSpec, source):
    system = unit_system(spec.units, source)
    for name, mat in spec.materials.items():
        for key in ("E", "rho"):
            if key not in mat:
                raise InputError(f"missing {key!r}", source=source, field=f"materials.{name}")
        positive(mat["E"], source, f"materials.{name}.E")
        density(mat, name, source)
        # the lower bound only (scaled to the units): stiff penalty members of a space frame may go far above
        # any real material's E, which the plane frames' upper bound would refuse
        bounds = system.e_bounds()
        if bounds is not None and float(mat["E"]) < bounds[0]:
            check_modulus(float(mat["E"]), system, source, f"materials.{name}.E")
        if "G" in mat:
            positive(mat["G"], source, f"materials.{name}.G")
        if "nu" in mat and not -1.0 < float(mat["nu"]) < 0.5:
            raise InputError(f"nu must lie in (-1, 0.5), got {float(mat['nu']):g}", source=source, field=f"materials.{name}.nu")
        if "G" in mat and "nu" in mat:
            raise InputError("give G or nu, not both", source=source, field=f"materials.{name}")
    for name, sec in spec.sections.items():
        for key in ("A", "Iy", "Iz", "J"):
            if key not in sec:
                raise InputError(f"missing {key!r}", source=source, field=f"sections.{name}")
        positive(sec["A"], source, f"sections.{name}.A")
        for key in ("Iy", "Iz", "J", "Ip", "Iy_rot", "Iz_rot"):
            if key in sec:
                _nonnegative(sec[key], source, f"sections.{name}.{key}")
        if spec.beam == "timoshenko":
            for key in ("Ay", "Az"):
                if key not in sec:
                    raise InputError(f"missing {key!r} (shear area, needed by beam = 'timoshenko')",
                                     source=source, field=f"sections.{name}")
                positive(sec[key], source, f"sections.{name}.{key}")


def _check_geometry(spec: Frame3DSpec, source):
    if not spec.nodes:
        raise InputError("no nodes", source=source, field="nodes")
    if not spec.elements:
        raise InputError("no elements", source=source, field="elements")
    seen: dict[int, int] = {}
    coords: dict[tuple, int] = {}
    # coincident nodes are refused unless two-node springs or rigid links join them (a joint's grids)
    group = {nid: nid for nid, *_ in spec.nodes}

    def find(a):
        while group.get(a, a) != a:
            a = group[a]
        return a

    for a, b in [(a, b) for a, b, *_ in spec.spring_pairs] + [(m, s) for m, ss, _ in spec.rigid_links for s in ss]:
        group[find(a)] = find(b)
    for k, (nid, *xyz) in enumerate(spec.nodes):
        for c in xyz:
            if abs(c) > MAX_COORDINATE:
                raise InputError(f"coordinate {c:g} m is implausibly large", source=source, field=f"nodes[{k}]")
        if nid in seen:
            raise InputError(f"duplicate node id {nid}", source=source, field=f"nodes[{k}]")
        seen[nid] = k
        if tuple(xyz) in coords and find(nid) != find(coords[tuple(xyz)]):
            raise InputError(f"node {nid} lies on node {coords[tuple(xyz)]} (same coordinates)", source=source,
                             field=f"nodes[{k}]")
        coords[tuple(xyz)] = nid
    xyz = np.array([n[1:] for n in spec.nodes], dtype=np.float64)
    size = float(np.ptp(xyz, axis=0).max())
    pos = {nid: xyz[k] for k, (nid, *_r) in enumerate(spec.nodes)}
    eseen: set[int] = set()
    for k, (eid, ni, nj, mat, sec, v) in enumerate(spec.elements):
        field = f"elements[{k}]"
        if eid in eseen:
            raise InputError(f"duplicate element id {eid}", source=source, field=field)
        eseen.add(eid)
        for n in (ni, nj):
            if n not in seen:
                raise InputError(f"element {eid} refers to unknown node {n}", source=source, field=field)
        if ni == nj:
            raise InputError(f"element {eid} has zero length (both ends at node {ni})", source=source, field=field)
        if mat not in spec.materials:
            raise InputError(f"element {eid} refers to unknown material {mat!r}", source=source, field=field)
        if sec not in spec.sections:
            raise InputError(f"element {eid} refers to unknown section {sec!r}", source=source, field=field)
        d = pos[nj] - pos[ni]
        L = float(np.linalg.norm(d))
        if L < MIN_RELATIVE_LENGTH * size:
            raise InputError(f"element {eid} is {L:.3g} m long (nodes {ni} and {nj} nearly coincide)",
                             source=source, field=field)
        if v is not None:
            vv = np.asarray(v, dtype=np.float64)
            if np.linalg.norm(np.cross(d / L, vv)) < 1e-6 * max(np.linalg.norm(vv), 1e-300):
                raise InputError(f"element {eid}: the orientation vector v {list(v)} is parallel to the element "
                                 "(or zero)", source=source, field=field)
    used = {n for e in spec.elements for n in e[1:3]} | {n for m, s, _ in spec.rigid_links for n in (m, *s)}
    for k, (nid, *_r) in enumerate(spec.nodes):
        if nid not in used:
            raise InputError(f"node {nid} is connected to no element", source=source, field=f"nodes[{k}]")
    return seen, eseen


def _check_dof_names(dofs, source, field):
    if not dofs:
        raise InputError("no DOF named", source=source, field=field)
    for d in dofs:
        if d not in FRAME3D_DOFS:
            raise InputError(f"unknown DOF {d!r} (expected {', '.join(FRAME3D_DOFS)})", source=source, field=field)


def validate3d(spec: Frame3DSpec, source: str | None = None) -> Frame3DSpec:
    """Check ranges and references of a `Frame3DSpec`; raise `InputError` naming the first bad field."""
    if spec.mass not in ("consistent", "lumped"):
        raise InputError(f"must be 'consistent' or 'lumped', got {spec.mass!r}", source=source, field="mass")
    if spec.beam not in BEAMS:
        raise InputError(f"must be one of {', '.join(BEAMS)}, got {spec.beam!r}", source=source, field="beam")
    _check_properties(spec, source)
    nodes, elems = _check_geometry(spec, source)
    for k, (node, dofs) in enumerate(spec.supports):
        if node not in nodes:
            raise InputError(f"unknown node {node}", source=source, field=f"supports[{k}]")
        _check_dof_names(dofs, source, f"supports[{k}]")
    fixed = spec.fixed
    for k, (node, dof, stiff) in enumerate(spec.springs):
        field = f"springs[{k}]"
        if node not in nodes:
            raise InputError(f"unknown node {node}", source=source, field=field)
        _check_dof_names((dof,), source, field)
        if dof in fixed.get(node, ()):
            raise InputError(f"spring on DOF {node}:{dof}, which is fixed by a support", source=source, field=field)
        positive(stiff, source, field)
    for k, (a, b, dof, stiff) in enumerate(spec.spring_pairs):
        field = f"springs[{len(spec.springs) + k}]"
        for node in (a, b):
            if node not in nodes:
                raise InputError(f"unknown node {node}", source=source, field=field)
        if a == b:
            raise InputError(f"a two-node spring joins node {a} to itself", source=source, field=field)
        _check_dof_names((dof,), source, field)
        if dof in fixed.get(a, ()) and dof in fixed.get(b, ()):
            raise InputError(f"spring between DOFs {a}:{dof} and {b}:{dof}, both fixed by supports", source=source,
                             field=field)
        positive(stiff, source, field)
    for k, (node, m, inertia) in enumerate(spec.point_masses):
        field = f"point_masses[{k}]"
        if node not in nodes:
            raise InputError(f"unknown node {node}", source=source, field=field)
        positive(m, source, field)
        for x in inertia:
            _nonnegative(x, source, field)
    check_release_rows(spec.releases, elems, source, lambda dofs, field: _check_dof_names(dofs, source, field))
    _check_links(spec, nodes, fixed, source)
    if not spec.independent_dofs():
        raise InputError("every DOF is fixed: nothing can move", source=source, field="supports")
    _check_subdomains(spec, elems, source)
    _check_candidates3d(spec, nodes, elems, source)
    _check_connected3d(spec, source)
    return spec


def _check_links(spec, nodes, fixed, source):
    owner: dict[tuple[int, str], int] = {}
    for k, (master, slaves, dofs) in enumerate(spec.rigid_links):
        field = f"rigid_links[{k}]"
        if master not in nodes:
            raise InputError(f"unknown master node {master}", source=source, field=field)
        if not slaves:
            raise InputError("no dependent node", source=source, field=field)
        _check_dof_names(dofs, source, field)
        for s in slaves:
            if s not in nodes:
                raise InputError(f"unknown dependent node {s}", source=source, field=field)
            if s == master:
                raise InputError(f"node {s} cannot depend on itself", source=source, field=field)
            for d in dofs:
                if (s, d) in owner:
                    raise InputError(f"DOF {s}:{d} already depends on node {owner[(s, d)]}", source=source, field=field)
                if d in fixed.get(s, ()):
                    raise InputError(f"DOF {s}:{d} is fixed by a support and cannot follow a master",
                                     source=source, field=field)
                owner[(s, d)] = master
    # A node may be a master and a dependent at once only where no link reads a dependent DOF: a DOF follows
    # master DOFs that are independent themselves (a joint's grid tied to a floor corner's free rotations),
    # never a chain (`_links.link_transform` reads independent master DOFs only)
    from ._links import rigid_body_row

    pos = {nid: np.array(xyz, dtype=np.float64) for nid, *xyz in spec.nodes}
    for k, (master, slaves, dofs) in enumerate(spec.rigid_links):
        if not any((master, d) in owner for d in FRAME3D_DOFS):
            continue
        for s in slaves:
            for d in dofs:
                row = rigid_body_row(d, pos[s] - pos[master])
                bad = [FRAME3D_DOFS[a] for a in np.nonzero(row)[0] if (master, FRAME3D_DOFS[a]) in owner]
                if bad:
                    raise InputError(f"DOF {s}:{d} follows {master}:{bad[0]}, which itself depends on node "
                                     f"{owner[(master, bad[0])]} (chained links)", source=source,
                                     field=f"rigid_links[{k}]")


def _check_subdomains(spec, elems, source):
    owner: dict[int, str] = {}
    for name, els in spec.subdomains.items():
        field = f"subdomains.{name}"
        if not name or "." in name:
            raise InputError("subdomain names must be non-empty and contain no '.'", source=source, field=field)
        if not els:
            raise InputError("empty subdomain", source=source, field=field)
        for e in els:
            if e not in elems:
                raise InputError(f"unknown element {e}", source=source, field=field)
            if e in owner:
                raise InputError(f"element {e} is already in subdomain {owner[e]!r}", source=source, field=field)
            owner[e] = name


def _check_candidates3d(spec, nodes, elems, source):
    for k, name in enumerate(spec.candidates):
        field = f"candidates[{k}]"
        parts = str(name).split(".")
        if parts[0] == "mass" and len(parts) == 2 and parts[1].isdigit() and int(parts[1]) in nodes:
            continue
        if (parts[0] == "spring" and len(parts) == 3 and parts[1].isdigit() and int(parts[1]) in nodes
                and parts[2] in FRAME3D_DOFS):
            continue
        if parts[0] == "joint":  # a rotation the element carries stiffness in, not released
            joint_of(spec, name, source, field)
            continue
        if len(parts) == 2 and parts[0] in spec.subdomains and parts[1] in FRAME3D_KINDS:
            continue
        raise InputError(
            f"{name!r} is not a correction parameter of this frame (expected mass.<node>, spring.<node>.<dof>, "
            f"joint.<element>.<i|j>.<dof> or <subdomain>.{'|'.join(FRAME3D_KINDS)})",
            source=source,
            field=field,
        )


def _check_connected3d(spec, source):
    parent = {nid: nid for nid, *_ in spec.nodes}

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    pairs = [(e[1], e[2]) for e in spec.elements] + [(m, s) for m, ss, _ in spec.rigid_links for s in ss]
    pairs += [(a, b) for a, b, *_ in spec.spring_pairs]
    for a, b in pairs:
        parent[find(a)] = find(b)
    roots = {find(n) for n in parent}
    if len(roots) > 1:
        raise InputError(f"the frame falls apart into {len(roots)} unconnected parts", source=source, field="elements")
