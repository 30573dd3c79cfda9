"""Plane frames (`kind = "frame2d"`) in model files: the keys of a `FrameSpec`, read and written."""

from __future__ import annotations

import warnings

from ..base._errors import InputError
from ..model._dofs import FRAME2D_DOFS
from ..model._frame import FrameSpec, validate
from ._model_fields import FORMAT, common_keys, int_id, number, property_tables, releases_of, fixed_rows, supports_of, text_field

_KNOWN = {
    "format", "name", "kind", "mass", "materials", "sections", "nodes", "elements", "supports",
    "springs", "point_masses", "subdomains", "candidates", "description", "units", "releases", "bounds", "priors",
}


def _plane_rows(data, src) -> dict:
    """`nodes`, `elements`, `supports`, `springs`, `point_masses` of a plane frame."""
    nodes = tuple(
        (int_id(i, src, f"nodes[{k}]"), number(x, src, f"nodes[{k}]"), number(y, src, f"nodes[{k}]"))
        for k, (i, x, y) in enumerate(fixed_rows(data, "nodes", 3, src))
    )
    elements = tuple(
        (int_id(e, src, f"elements[{k}]"), int_id(a, src, f"elements[{k}]"), int_id(b, src, f"elements[{k}]"),
         text_field(m, src, f"elements[{k}]"), text_field(s, src, f"elements[{k}]"))
        for k, (e, a, b, m, s) in enumerate(fixed_rows(data, "elements", 5, src))
    )
    supports = supports_of(data, src)
    springs = tuple(
        (int_id(n, src, f"springs[{k}]"), text_field(d, src, f"springs[{k}]"), number(s, src, f"springs[{k}]"))
        for k, (n, d, s) in enumerate(fixed_rows(data, "springs", 3, src))
    )
    point_masses = tuple(
        (int_id(n, src, f"point_masses[{k}]"), number(m, src, f"point_masses[{k}]"))
        for k, (n, m) in enumerate(fixed_rows(data, "point_masses", 2, src))
    )
    return {"nodes": nodes, "elements": elements, "supports": supports, "springs": springs,
            "point_masses": point_masses}


def spec2d_from_dict(data: dict, src: str | None = None) -> FrameSpec:
    """Parse and validate the keys of a plane frame's model file (its format already checked)."""
    unknown = sorted(set(data) - _KNOWN)
    if unknown:
        warnings.warn(f"{src}: unknown keys ignored: {', '.join(unknown)}", stacklevel=3)
    kind = data.get("kind", "frame2d")
    if kind != "frame2d":
        raise InputError(f"unsupported kind {kind!r} (expected 'frame2d' or 'frame3d')", source=src, field="kind")
    # keyword arguments are evaluated in order: a file with several faults is refused for the first as before
    spec = FrameSpec(
        materials=property_tables(data, "materials", ("E", "rho"), src),
        sections=property_tables(data, "sections", ("A", "I"), src),
        **_plane_rows(data, src),
        releases=releases_of(data, src),
        **common_keys(data, src),
    )
    return validate(spec, src)


def spec2d_to_dict(spec: FrameSpec) -> dict:
    """The keys of a model file for a plane frame `spec` (TOML- and JSON-ready)."""
    out: dict = {"format": FORMAT, "name": spec.name, "kind": "frame2d", "mass": spec.mass}
    if spec.units != "SI":
        out["units"] = spec.units
    out["materials"] = {k: {"E": v["E"], "rho": v["rho"]} for k, v in spec.materials.items()}
    out["sections"] = {k: {"A": v["A"], "I": v["I"]} for k, v in spec.sections.items()}
    out["nodes"] = [[i, x, y] for i, x, y in spec.nodes]
    out["elements"] = [[e, a, b, m, s] for e, a, b, m, s in spec.elements]
    order = {d: k for k, d in enumerate(FRAME2D_DOFS)}
    if spec.supports:
        out["supports"] = [[n, " ".join(sorted(d, key=order.get))] for n, d in spec.supports]
    if spec.springs:
        out["springs"] = [[n, d, k] for n, d, k in spec.springs]
    if spec.point_masses:
        out["point_masses"] = [[n, m] for n, m in spec.point_masses]
    if spec.releases:
        out["releases"] = [[e, end, " ".join(d)] + ([k] if k is not None else []) for e, end, d, k in spec.releases]
    if spec.subdomains:
        out["subdomains"] = {k: list(v) for k, v in spec.subdomains.items()}
    if spec.candidates:
        out["candidates"] = list(spec.candidates)
    return out
