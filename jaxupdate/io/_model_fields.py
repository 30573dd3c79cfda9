"""The fields of a model file (`jaxupdate.model/1`, TOML or JSON) that both frame kinds read the same way.

The document's loading (duplicate JSON keys refused), ids, numbers, strings,
rows of fixed width, property tables, supports, releases and the keys every
kind has; each problem is an `InputError` naming the file and the field.
"""

from __future__ import annotations

import json
import math
import tomllib
import warnings
from pathlib import Path

from ..base._errors import InputError, excerpt
from ..base._units import unit_system

FORMAT = "jaxupdate.model/1"


def load_document(path: Path) -> dict:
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


def int_id(value, src, field) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise InputError(f"expected a positive integer id, got {excerpt(value)}", source=src, field=field)
    return int(value)


def number(value, src, field) -> float:
    try:
        ok = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(float(value))
    except OverflowError:  # an integer literal beyond the float range
        ok = False
    if not ok:
        text = repr(value) if len(repr(value)) <= 40 else repr(value)[:37] + "..."
        raise InputError(f"expected a finite number, got {text}", source=src, field=field)
    return float(value)


def text_field(value, src, field) -> str:
    if not isinstance(value, str) or not value:
        raise InputError(f"expected a non-empty string, got {excerpt(value)}", source=src, field=field)
    return value


def fixed_rows(data, key, widths, src) -> list:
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


def table(data, key, src) -> dict:
    table = data.get(key, {})
    if not isinstance(table, dict):
        raise InputError("expected a table", source=src, field=key)
    return table


def property_tables(data, key, fields, src) -> dict:
    """`materials` or `sections`: name -> {field: number}; unknown fields warned about."""
    out = {}
    for name, entry in table(data, key, src).items():
        if not isinstance(entry, dict):
            raise InputError(f"expected a table with {' and '.join(fields)}", source=src, field=f"{key}.{name}")
        extra = sorted(set(entry) - set(fields))
        if extra:
            warnings.warn(f"{src}: {key}.{name}: unknown keys ignored: {', '.join(extra)}", stacklevel=4)
        out[name] = {k: number(entry[k], src, f"{key}.{name}.{k}") for k in fields if k in entry}
    return out


def supports_of(data, src) -> tuple:
    """`supports`: `(node, (dof, ...))` rows (both kinds)."""
    return tuple((int_id(node, src, f"supports[{k}]"), tuple(text_field(dofs, src, f"supports[{k}]").split()))
                 for k, (node, dofs) in enumerate(fixed_rows(data, "supports", 2, src)))


def releases_of(data, src) -> tuple:
    """`releases`: `(element, end, (dof, ...), stiffness or None)` rows (both kinds)."""
    out = []
    for k, row in enumerate(fixed_rows(data, "releases", (3, 4), src)):
        f = f"releases[{k}]"
        stiff = number(row[3], src, f) if len(row) == 4 else None
        out.append((int_id(row[0], src, f), text_field(row[1], src, f), tuple(text_field(row[2], src, f).split()), stiff))
    return tuple(out)


def common_keys(data, src) -> dict:
    """The keys both kinds read alike: `name`, `mass`, `subdomains`, `candidates`, `units` (checked in this order)."""
    subdomains = {}
    for name, elems in table(data, "subdomains", src).items():
        if not isinstance(elems, list):
            raise InputError("expected a list of element ids", source=src, field=f"subdomains.{name}")
        subdomains[name] = tuple(int_id(e, src, f"subdomains.{name}") for e in elems)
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
        "candidates": tuple(text_field(c, src, f"candidates[{k}]") for k, c in enumerate(candidates)),
        "units": unit_system(data.get("units", "SI"), src).name,
    }


def bound_rules(data: dict, src) -> tuple[tuple[str, float, float], ...]:
    """The `[bounds]` table of a model file (contract v1.2): `KEY = [LO, HI]`, a kind or a parameter name per key."""
    from ..model._limits import check_bound

    table = data.get("bounds", {})
    if not isinstance(table, dict):
        raise InputError("expected a table of KEY = [LO, HI]", source=src, field="bounds")
    rules = []
    for key, value in table.items():
        field = f"bounds.{key}"
        if not isinstance(value, (list, tuple)) or len(value) != 2:
            raise InputError(f"expected [LO, HI], got {excerpt(value)}", source=src, field=field)
        lo, hi = (_bound_number(v, open_end, src, field) for v, open_end in zip(value, (-math.inf, math.inf)))

        def fail(message, field=field):
            raise InputError(message, source=src, field=field)

        rules.append(check_bound(str(key), lo, hi, fail))
    return tuple(rules)


def _bound_number(value, open_end: float, src, field) -> float:
    # a bound may be open: TOML's -inf / inf, or null in JSON (which has no infinity)
    if value is None:
        return open_end
    if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value):
        raise InputError(f"expected a number, got {excerpt(value)}", source=src, field=field)
    return float(value)


def prior_rules(data: dict, src) -> tuple[tuple[str, float], ...]:
    """The `[priors]` table of a model file (contract v1.2): `KEY = STD`, a kind or a parameter name per key."""
    from ..model._limits import check_prior

    table = data.get("priors", {})
    if not isinstance(table, dict):
        raise InputError("expected a table of KEY = STD", source=src, field="priors")
    rules = []
    for key, value in table.items():
        field = f"priors.{key}"

        def fail(message, field=field):
            raise InputError(message, source=src, field=field)

        if isinstance(value, bool) or not isinstance(value, (int, float)):
            fail(f"expected a number, got {excerpt(value)}")
        rules.append(check_prior(str(key), float(value), fail))
    return tuple(rules)
