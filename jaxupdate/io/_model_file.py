"""Model files `jaxupdate.model/1` (TOML or JSON, same keys): read, validate, write.

The reader works in plain Python/numpy and returns a validated `FrameSpec`;
every problem is an `InputError` naming the file and the field. Unknown keys
are warned about, not ignored silently.
"""

from __future__ import annotations

import json
import math
import tomllib
import warnings
from pathlib import Path

import tomli_w

from ..model._dofs import FRAME2D_DOFS
from ..base._errors import InputError, excerpt
from ..model._frame import FrameSpec, validate
from ..base._units import unit_system
from ._atomic import atomic_write_text

FORMAT = "jaxupdate.model/1"
_KNOWN = {
    "format", "name", "kind", "mass", "materials", "sections", "nodes", "elements", "supports",
    "springs", "point_masses", "subdomains", "candidates", "description", "units", "releases",
}


def _load(path: Path) -> dict:
    src = str(path)
    if not path.is_file():
        raise InputError("no such file", source=src)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read: {exc}", source=src) from None
    suffix = path.suffix.lower()
    try:
        if suffix == ".toml":
            return tomllib.loads(text)
        if suffix == ".json":
            data = json.loads(text, object_pairs_hook=lambda pairs: _no_duplicates(pairs, src))
            if not isinstance(data, dict):
                raise InputError("top level must be an object", source=src)
            return data
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"TOML syntax error: {exc}", source=src) from None
    except json.JSONDecodeError as exc:
        raise InputError(f"JSON syntax error at line {exc.lineno}, column {exc.colno}: {exc.msg}", source=src) from None
    except RecursionError:
        raise InputError("nested too deeply", source=src) from None
    raise InputError(f"unknown model file type {suffix!r} (expected .toml, .json, .npz or .mat)", source=src)


def _no_duplicates(pairs, src) -> dict:
    # JSON lets a key appear twice and keeps the last: the first would be lost
    # without a word (TOML refuses it itself).
    out = {}
    for key, value in pairs:
        if key in out:
            raise InputError(f"key {key!r} appears twice in one object", source=src, field=key)
        out[key] = value
    return out


def _int_id(value, src, field) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise InputError(f"expected a positive integer id, got {excerpt(value)}", source=src, field=field)
    return int(value)


def _number(value, src, field) -> float:
    try:
        ok = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(float(value))
    except OverflowError:  # an integer literal beyond the float range
        ok = False
    if not ok:
        text = repr(value) if len(repr(value)) <= 40 else repr(value)[:37] + "..."
        raise InputError(f"expected a finite number, got {text}", source=src, field=field)
    return float(value)


def _str(value, src, field) -> str:
    if not isinstance(value, str) or not value:
        raise InputError(f"expected a non-empty string, got {excerpt(value)}", source=src, field=field)
    return value


def _rows(data, key, widths, src) -> list:
    """The list `data[key]` of rows of `widths` entries (an int, or a tuple of the allowed ones)."""
    widths = (widths,) if isinstance(widths, int) else tuple(widths)
    rows = data.get(key, [])
    if not isinstance(rows, list):
        raise InputError("expected a list", source=src, field=key)
    for k, row in enumerate(rows):
        if not isinstance(row, list) or len(row) not in widths:
            want = " or ".join(str(w) for w in widths)
            raise InputError(f"expected a list of {want} entries, got {excerpt(row)}", source=src, field=f"{key}[{k}]")
    return rows


def _table(data, key, src) -> dict:
    table = data.get(key, {})
    if not isinstance(table, dict):
        raise InputError("expected a table", source=src, field=key)
    return table


def _property_tables(data, key, fields, src) -> dict:
    """`materials` or `sections`: name -> {field: number}; unknown fields warned about."""
    out = {}
    for name, entry in _table(data, key, src).items():
        if not isinstance(entry, dict):
            raise InputError(f"expected a table with {' and '.join(fields)}", source=src, field=f"{key}.{name}")
        extra = sorted(set(entry) - set(fields))
        if extra:
            warnings.warn(f"{src}: {key}.{name}: unknown keys ignored: {', '.join(extra)}", stacklevel=4)
        out[name] = {k: _number(entry[k], src, f"{key}.{name}.{k}") for k in fields if k in entry}
    return out


def supports_of(data, src) -> tuple:
    """`supports`: `(node, (dof, ...))` rows (both kinds)."""
    return tuple((_int_id(node, src, f"supports[{k}]"), tuple(_str(dofs, src, f"supports[{k}]").split()))
                 for k, (node, dofs) in enumerate(_rows(data, "supports", 2, src)))


def releases_of(data, src) -> tuple:
    """`releases`: `(element, end, (dof, ...), stiffness or None)` rows (both kinds)."""
    out = []
    for k, row in enumerate(_rows(data, "releases", (3, 4), src)):
        f = f"releases[{k}]"
        stiff = _number(row[3], src, f) if len(row) == 4 else None
        out.append((_int_id(row[0], src, f), _str(row[1], src, f), tuple(_str(row[2], src, f).split()), stiff))
    return tuple(out)


def common_keys(data, src) -> dict:
    """The keys both kinds read alike: `name`, `mass`, `subdomains`, `candidates`, `units` (checked in this order)."""
    subdomains = {}
    for name, elems in _table(data, "subdomains", src).items():
        if not isinstance(elems, list):
            raise InputError("expected a list of element ids", source=src, field=f"subdomains.{name}")
        subdomains[name] = tuple(_int_id(e, src, f"subdomains.{name}") for e in elems)
    candidates = data.get("candidates", [])
    if not isinstance(candidates, list):
        raise InputError("expected a list of parameter names", source=src, field="candidates")
    name = data.get("name", "")
    if not isinstance(name, str):
        raise InputError(f"expected a string, got {type(name).__name__}", source=src, field="name")
    return {
        "name": name,
        "mass": data.get("mass", "consistent"),
        "subdomains": subdomains,
        "candidates": tuple(_str(c, src, f"candidates[{k}]") for k, c in enumerate(candidates)),
        "units": unit_system(data.get("units", "SI"), src).name,
    }


def _plane_rows(data, src) -> dict:
    """`nodes`, `elements`, `supports`, `springs`, `point_masses` of a plane frame."""
    nodes = tuple(
        (_int_id(i, src, f"nodes[{k}]"), _number(x, src, f"nodes[{k}]"), _number(y, src, f"nodes[{k}]"))
        for k, (i, x, y) in enumerate(_rows(data, "nodes", 3, src))
    )
    elements = tuple(
        (_int_id(e, src, f"elements[{k}]"), _int_id(a, src, f"elements[{k}]"), _int_id(b, src, f"elements[{k}]"),
         _str(m, src, f"elements[{k}]"), _str(s, src, f"elements[{k}]"))
        for k, (e, a, b, m, s) in enumerate(_rows(data, "elements", 5, src))
    )
    supports = supports_of(data, src)
    springs = tuple(
        (_int_id(n, src, f"springs[{k}]"), _str(d, src, f"springs[{k}]"), _number(s, src, f"springs[{k}]"))
        for k, (n, d, s) in enumerate(_rows(data, "springs", 3, src))
    )
    point_masses = tuple(
        (_int_id(n, src, f"point_masses[{k}]"), _number(m, src, f"point_masses[{k}]"))
        for k, (n, m) in enumerate(_rows(data, "point_masses", 2, src))
    )
    return {"nodes": nodes, "elements": elements, "supports": supports, "springs": springs,
            "point_masses": point_masses}


def spec_from_dict(data: dict, source: str | None = None) -> FrameSpec:
    """Parse and validate the keys of a model file."""
    src = source
    fmt = data.get("format")
    if fmt != FORMAT:
        raise InputError(f"expected {FORMAT!r}, got {excerpt(fmt)}", source=src, field="format")
    if data.get("kind") == "frame3d":
        from ._model_file3d import spec3d_from_dict

        return spec3d_from_dict(data, src)
    unknown = sorted(set(data) - _KNOWN)
    if unknown:
        warnings.warn(f"{src}: unknown keys ignored: {', '.join(unknown)}", stacklevel=3)
    kind = data.get("kind", "frame2d")
    if kind != "frame2d":
        raise InputError(f"unsupported kind {kind!r} (expected 'frame2d' or 'frame3d')", source=src, field="kind")
    # keyword arguments are evaluated in order: a file with several faults is refused for the first as before
    spec = FrameSpec(
        materials=_property_tables(data, "materials", ("E", "rho"), src),
        sections=_property_tables(data, "sections", ("A", "I"), src),
        **_plane_rows(data, src),
        releases=releases_of(data, src),
        **common_keys(data, src),
    )
    return validate(spec, src)


def read_model_file(path) -> FrameSpec:
    """Read a `jaxupdate.model/1` TOML or JSON file into a validated `FrameSpec`."""
    path = Path(path)
    return spec_from_dict(_load(path), str(path))


def spec_to_dict(spec: FrameSpec) -> dict:
    """The keys of a model file for `spec` (TOML- and JSON-ready)."""
    if getattr(spec, "kind", "frame2d") == "frame3d":
        from ._model_file3d import spec3d_to_dict

        return spec3d_to_dict(spec)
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


def write_model_file(spec: FrameSpec, path, inputs=()) -> None:
    """Write `spec` as TOML or JSON (by extension), atomically, never over an input."""
    path = Path(path)
    data = spec_to_dict(spec)
    suffix = path.suffix.lower()
    if suffix == ".toml":
        text = tomli_w.dumps(data)
    elif suffix == ".json":
        text = json.dumps(data, indent=1) + "\n"
    else:
        raise InputError(f"unknown model file type {suffix!r} (expected .toml or .json)", source=str(path), field="output")
    atomic_write_text(path, text, inputs)
