"""Model files of `kind = "frame3d"`: the keys of `Frame3DSpec`, read and written.

Called by `_model_file.spec_from_dict` / `spec_to_dict` for that kind; the
contract is `formats.md`, "v1.1: units and 3-D frames". Every problem is an
`InputError` naming the file and the field.
"""

from __future__ import annotations

import re
import warnings

from ..model._dofs import FRAME3D_DOFS
from ..base._errors import InputError
from ..model._frame3d import Frame3DSpec, validate3d
from ._model_fields import common_keys, int_id, number, property_tables, releases_of, fixed_rows, supports_of, text_field

KNOWN_3D = {
    "format", "name", "kind", "mass", "beam", "materials", "sections", "nodes", "elements", "supports",
    "springs", "point_masses", "subdomains", "candidates", "description", "releases", "rigid_links", "units", "bounds", "priors",
}
MATERIAL_KEYS = ("E", "G", "nu", "rho")
SECTION_KEYS = ("A", "Iy", "Iz", "J", "Ip", "Ay", "Az", "Iy_rot", "Iz_rot")


def _vector(value, src, field, number):
    if not isinstance(value, list) or len(value) != 3:
        raise InputError(f"expected a vector of 3 numbers, got {value!r}", source=src, field=field)
    return tuple(number(c, src, field) for c in value)


def _geometry(data, src) -> dict:
    """`nodes` and `elements` (with their orientation vector when given)."""

    nodes = []
    for k, row in enumerate(fixed_rows(data, "nodes", 4, src)):
        f = f"nodes[{k}]"
        nodes.append((int_id(row[0], src, f), *(number(c, src, f) for c in row[1:])))
    elements = []
    for k, row in enumerate(fixed_rows(data, "elements", (5, 6), src)):
        f = f"elements[{k}]"
        v = _vector(row[5], src, f, number) if len(row) == 6 else None
        elements.append((int_id(row[0], src, f), int_id(row[1], src, f), int_id(row[2], src, f),
                         text_field(row[3], src, f), text_field(row[4], src, f), v))
    return {"nodes": tuple(nodes), "elements": tuple(elements)}


def _springs(data, src) -> tuple[tuple, tuple, list[int]]:
    """Grounded springs `[node, dof, k]`, spring pairs `[node_a, node_b, dof, k]` (our addition), and the file's
    row of each, grounded first, then pairs (to name a spring that `validate3d` refuses by its row)."""

    springs, pairs = [], []
    rows = fixed_rows(data, "springs", (3, 4), src)
    for k, row in enumerate(rows):
        f = f"springs[{k}]"
        if len(row) == 3:
            springs.append((int_id(row[0], src, f), text_field(row[1], src, f), number(row[2], src, f)))
        else:
            pairs.append((int_id(row[0], src, f), int_id(row[1], src, f), text_field(row[2], src, f),
                          number(row[3], src, f)))
    rows_of = [k for k, row in enumerate(rows) if len(row) == 3] + [k for k, row in enumerate(rows) if len(row) == 4]
    return tuple(springs), tuple(pairs), rows_of


def _masses_and_links(data, src) -> dict:
    """`point_masses` (with their rotary inertia when given), then `releases` and `rigid_links`."""

    point_masses = []
    for k, row in enumerate(fixed_rows(data, "point_masses", (2, 3), src)):
        f = f"point_masses[{k}]"
        inertia = _vector(row[2], src, f, number) if len(row) == 3 else (0.0, 0.0, 0.0)
        point_masses.append((int_id(row[0], src, f), number(row[1], src, f), inertia))
    releases = releases_of(data, src)
    links = []
    for k, row in enumerate(fixed_rows(data, "rigid_links", 3, src)):
        f = f"rigid_links[{k}]"
        if not isinstance(row[1], list):
            raise InputError(f"expected a list of dependent node ids, got {row[1]!r}", source=src, field=f)
        links.append((int_id(row[0], src, f), tuple(int_id(s, src, f) for s in row[1]),
                      tuple(text_field(row[2], src, f).split())))
    return {"point_masses": tuple(point_masses), "releases": releases, "rigid_links": tuple(links)}


def spec3d_from_dict(data: dict, source: str | None = None) -> Frame3DSpec:
    """Parse and validate the keys of a `frame3d` model file."""

    src = source
    unknown = sorted(set(data) - KNOWN_3D)
    if unknown:
        warnings.warn(f"{src}: unknown keys ignored: {', '.join(unknown)}", stacklevel=4)
    # the keys are checked in the file format's order (keyword arguments are evaluated in order)
    materials = property_tables(data, "materials", MATERIAL_KEYS, src)
    sections = property_tables(data, "sections", SECTION_KEYS, src)
    geometry = _geometry(data, src)
    supports = supports_of(data, src)
    springs, pairs, rows_of = _springs(data, src)
    spec = Frame3DSpec(beam=data.get("beam", "euler-bernoulli"), materials=materials, sections=sections, **geometry,
                       supports=supports, springs=springs, spring_pairs=pairs, **_masses_and_links(data, src),
                       **common_keys(data, src))
    try:
        return validate3d(spec, src)
    except InputError as err:
        m = re.match(r"^springs\[(\d+)\]$", err.field or "")
        if m is None or int(m.group(1)) >= len(rows_of):
            raise
        raise InputError(err.message, source=src, field=f"springs[{rows_of[int(m.group(1))]}]") from None


def spec3d_to_dict(spec: Frame3DSpec) -> dict:
    """The keys of a model file for a `Frame3DSpec` (TOML- and JSON-ready)."""
    out: dict = {"format": "jaxupdate.model/1", "name": spec.name, "kind": "frame3d", "mass": spec.mass,
                 "beam": spec.beam}
    if spec.units != "SI":
        out["units"] = spec.units
    out["materials"] = {k: {f: v[f] for f in MATERIAL_KEYS if f in v} for k, v in spec.materials.items()}
    out["sections"] = {k: {f: v[f] for f in SECTION_KEYS if f in v} for k, v in spec.sections.items()}
    out["nodes"] = [list(n) for n in spec.nodes]
    out["elements"] = [[e, a, b, m, s] + ([list(v)] if v is not None else []) for e, a, b, m, s, v in spec.elements]
    order = {d: k for k, d in enumerate(FRAME3D_DOFS)}
    if spec.supports:
        out["supports"] = [[n, " ".join(sorted(d, key=order.get))] for n, d in spec.supports]
    if spec.springs or spec.spring_pairs:
        out["springs"] = [[n, d, k] for n, d, k in spec.springs] + [[a, b, d, k] for a, b, d, k in spec.spring_pairs]
    if spec.point_masses:
        out["point_masses"] = [[n, m] + ([list(i)] if any(i) else []) for n, m, i in spec.point_masses]
    if spec.releases:
        out["releases"] = [[e, end, " ".join(d)] + ([k] if k is not None else []) for e, end, d, k in spec.releases]
    if spec.rigid_links:
        out["rigid_links"] = [[m, list(s), " ".join(d)] for m, s, d in spec.rigid_links]
    if spec.subdomains:
        out["subdomains"] = {k: list(v) for k, v in spec.subdomains.items()}
    if spec.candidates:
        out["candidates"] = list(spec.candidates)
    return out
