"""Plain description of a `frame2d` model, as it stands in a model file.

`FrameSpec` is numpy/Python only (IO builds it, the JAX structure is made from
it at the end); `validate` checks every reference and range and names the
field of the first problem.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping

from ._dofs import FRAME2D_DOFS
from ..base._errors import InputError, excerpt
from ..base._units import check_coordinate, check_density, check_modulus, unit_system
from ._spec import MIN_RELATIVE_LENGTH, SpecTopology, check_release_rows, density, positive


@dataclasses.dataclass(frozen=True)
class FrameSpec(SpecTopology):
    """A plane frame: nodes, elements, supports, springs, point masses, subdomains.

    Ids are positive integers chosen by the user; materials and sections are
    named. `supports` maps a node id to the fixed DOF names, `springs` are
    `(node, dof, stiffness)`, `point_masses` are `(node, kg)` (translational,
    both directions) and `subdomains` map a name to element ids. `units` is
    the model file's system of units (`base._units.UNIT_SYSTEMS`).
    `releases` are `(element, end, dofs, stiffness)` with `end` `"i"` or
    `"j"` and `dofs` `("rz",)`: a pinned end (`stiffness` `None`, condensed
    statically) or a rotational spring in series there (`_joints`).
    """

    name: str
    mass: str
    materials: Mapping[str, Mapping[str, float]]
    sections: Mapping[str, Mapping[str, float]]
    nodes: tuple[tuple[int, float, float], ...]
    elements: tuple[tuple[int, int, int, str, str], ...]
    supports: tuple[tuple[int, tuple[str, ...]], ...] = ()
    springs: tuple[tuple[int, str, float], ...] = ()
    point_masses: tuple[tuple[int, float], ...] = ()
    subdomains: Mapping[str, tuple[int, ...]] = dataclasses.field(default_factory=dict)
    candidates: tuple[str, ...] = ()
    units: str = "SI"
    releases: tuple[tuple[int, str, tuple[str, ...], float | None], ...] = ()

    # ---- derived views -------------------------------------------------
    dofs = FRAME2D_DOFS

    def replace(self, **changes) -> "FrameSpec":
        return dataclasses.replace(self, **changes)


def validate(spec: FrameSpec, source: str | None = None) -> FrameSpec:
    """Check ranges and references; raise `InputError` naming the first bad field."""
    if spec.mass not in ("consistent", "lumped"):
        raise InputError(f"must be 'consistent' or 'lumped', got {excerpt(spec.mass)}", source=source, field="mass")
    system = unit_system(spec.units, source)
    _check_properties(spec, system, source)
    if not spec.nodes:
        raise InputError("no nodes", source=source, field="nodes")
    if not spec.elements:
        raise InputError("no elements", source=source, field="elements")
    seen = _check_nodes(spec, system, source)
    eseen = _check_elements(spec, seen, source)
    _check_lengths(spec, source)
    nodes_used = {n for _, ni, nj, _, _ in spec.elements for n in (ni, nj)}
    for k, (nid, _, _) in enumerate(spec.nodes):
        if nid not in nodes_used:
            raise InputError(f"node {nid} is connected to no element", source=source, field=f"nodes[{k}]")
    _check_supports_springs_masses(spec, seen, source)
    _check_subdomains(spec, set(eseen), source)
    _check_releases(spec, set(eseen), source)
    _check_candidates(spec, seen, source)
    _check_connected(spec, source)
    return spec


def _check_properties(spec: FrameSpec, system, source: str | None) -> None:
    """Materials (`E`, `rho`) and sections (`A`, `I`): present, positive (`rho` may be zero: a massless
    member), plausible in the unit system."""
    for name, mat in spec.materials.items():
        for key in ("E", "rho"):
            if key not in mat:
                raise InputError(f"missing {key!r}", source=source, field=f"materials.{name}")
        positive(mat["E"], source, f"materials.{name}.E")
        density(mat, name, source)
        check_modulus(float(mat["E"]), system, source, f"materials.{name}.E")
        check_density(float(mat["rho"]), system, source, f"materials.{name}.rho")
    for name, sec in spec.sections.items():
        for key in ("A", "I"):
            if key not in sec:
                raise InputError(f"missing {key!r}", source=source, field=f"sections.{name}")
            positive(sec[key], source, f"sections.{name}.{key}")


def _check_nodes(spec: FrameSpec, system, source: str | None) -> dict[int, int]:
    """Finite coordinates, distinct ids and positions. **Returns:** node id -> its index in `nodes`."""
    seen: dict[int, int] = {}
    coords: dict[tuple[float, float], int] = {}
    for k, (nid, x, y) in enumerate(spec.nodes):
        for c in (x, y):
            if isinstance(c, bool) or not isinstance(c, numbers.Real) or not math.isfinite(c):
                raise InputError(f"coordinate {excerpt(c)} is not a finite number", source=source, field=f"nodes[{k}]")
            check_coordinate(c, system, source, f"nodes[{k}]")
        if nid in seen:
            raise InputError(f"duplicate node id {nid}", source=source, field=f"nodes[{k}]")
        seen[nid] = k
        if (x, y) in coords:
            raise InputError(
                f"node {nid} lies on node {coords[(x, y)]} (same coordinates)", source=source, field=f"nodes[{k}]"
            )
        coords[(x, y)] = nid
    return seen


def _check_elements(spec: FrameSpec, seen: dict[int, int], source: str | None) -> set[int]:
    """Distinct ids, known end nodes (two different), material and section. **Returns:** the element ids."""
    eseen: set[int] = set()
    for k, (eid, ni, nj, mat, sec) in enumerate(spec.elements):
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
    return eseen


def _check_supports_springs_masses(spec: FrameSpec, seen: dict[int, int], source: str | None) -> None:
    """Supports, springs and point masses at known nodes and DOFs; something left free to move."""
    for k, (node, dofs) in enumerate(spec.supports):
        field = f"supports[{k}]"
        if node not in seen:
            raise InputError(f"unknown node {node}", source=source, field=field)
        if not dofs:
            raise InputError("no DOF named", source=source, field=field)
        for d in dofs:
            if d not in FRAME2D_DOFS:
                raise InputError(f"unknown DOF {d!r} (expected ux, uy, rz)", source=source, field=field)
    fixed = spec.fixed
    if not spec.free_dofs():
        raise InputError("every DOF is fixed: nothing can move", source=source, field="supports")
    for k, (node, dof, stiff) in enumerate(spec.springs):
        field = f"springs[{k}]"
        if node not in seen:
            raise InputError(f"unknown node {node}", source=source, field=field)
        if dof not in FRAME2D_DOFS:
            raise InputError(f"unknown DOF {dof!r} (expected ux, uy, rz)", source=source, field=field)
        if dof in fixed.get(node, ()):
            raise InputError(f"spring on DOF {node}:{dof}, which is fixed by a support", source=source, field=field)
        positive(stiff, source, field)
    for k, (node, m) in enumerate(spec.point_masses):
        field = f"point_masses[{k}]"
        if node not in seen:
            raise InputError(f"unknown node {node}", source=source, field=field)
        positive(m, source, field)


def _check_subdomains(spec: FrameSpec, elem_ids: set[int], source: str | None) -> None:
    """Named, non-empty subdomains of known elements, each element in one subdomain at most."""
    owner: dict[int, str] = {}
    for name, elems in spec.subdomains.items():
        field = f"subdomains.{name}"
        if not name or "." in name:
            raise InputError("subdomain names must be non-empty and contain no '.'", source=source, field=field)
        if not elems:
            raise InputError("empty subdomain", source=source, field=field)
        for e in elems:
            if e not in elem_ids:
                raise InputError(f"unknown element {e}", source=source, field=field)
            if e in owner:
                raise InputError(f"element {e} is already in subdomain {owner[e]!r}", source=source, field=field)
            owner[e] = name


def _check_candidates(spec: FrameSpec, nodes, source: str | None) -> None:
    # A misspelt candidate would otherwise be dropped without a word when its
    # kind is not among those asked for.
    for k, name in enumerate(spec.candidates):
        field = f"candidates[{k}]"
        parts = str(name).split(".")
        if parts[0] == "mass" and len(parts) == 2:
            node_text = parts[1]
        elif parts[0] == "spring" and len(parts) == 3:
            node_text = parts[1]
            if parts[2] not in FRAME2D_DOFS:
                raise InputError(f"{name!r}: unknown DOF {parts[2]!r} (expected ux, uy, rz)", source=source, field=field)
        elif len(parts) == 2 and parts[0] in spec.subdomains and parts[1] in ("EA", "EI", "rhoA", "A"):
            continue
        elif parts[0] == "joint":
            from ._joints import joint_of

            joint_of(spec, name, source, field)
            continue
        else:
            raise InputError(
                f"{name!r} is not a correction parameter (expected mass.<node>, spring.<node>.<dof>, "
                "joint.<element>.<i|j>.rz or <subdomain>.EA|EI|rhoA|A)",
                source=source,
                field=field,
            )
        if not node_text.isdigit() or int(node_text) not in nodes:
            raise InputError(f"{name!r}: unknown node {node_text!r}", source=source, field=field)


def _check_releases(spec: FrameSpec, elem_ids: set[int], source: str | None) -> None:
    """Moment releases (`rz`) at known element ends, each once, with a positive stiffness if any."""

    def plane(dofs, field):
        if tuple(dofs) != ("rz",):
            raise InputError(f"a plane frame releases the moment only: expected 'rz', got {excerpt(' '.join(dofs))}",
                             source=source, field=field)

    check_release_rows(spec.releases, elem_ids, source, plane)


def _check_lengths(spec: FrameSpec, source: str | None) -> None:
    # Nodes that nearly coincide give an element whose stiffness (~ EI / L^3)
    # swamps the rest by many orders: the eigensolution is then round-off. The
    # bound is relative to the frame's size, so any unit of length passes.
    xy = {nid: (x, y) for nid, x, y in spec.nodes}
    xs = [x for _, x, _ in spec.nodes]
    ys = [y for _, _, y in spec.nodes]
    size = max(max(xs) - min(xs), max(ys) - min(ys))
    unit = unit_system(spec.units).length
    for k, (eid, ni, nj, _, _) in enumerate(spec.elements):
        (xi, yi), (xj, yj) = xy[ni], xy[nj]
        length = math.hypot(xj - xi, yj - yi)
        if length < MIN_RELATIVE_LENGTH * size:
            raise InputError(
                f"element {eid} is {length:.3g} {unit} long, less than {MIN_RELATIVE_LENGTH:g} of the frame's size "
                f"{size:.3g} {unit} (nodes {ni} and {nj} nearly coincide)",
                source=source,
                field=f"elements[{k}]",
            )


def _check_connected(spec: FrameSpec, source: str | None) -> None:
    parent = {nid: nid for nid, _, _ in spec.nodes}

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for _, ni, nj, _, _ in spec.elements:
        parent[find(ni)] = find(nj)
    roots = {find(n) for n in parent}
    if len(roots) > 1:
        raise InputError(
            f"the frame falls apart into {len(roots)} unconnected parts", source=source, field="elements"
        )
