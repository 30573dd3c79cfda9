"""Numbers as the user sees them: finite and meant, or marked as not determined.

A NaN or an infinity is no answer a reader can use, and JSON cannot hold one
(`allow_nan=False`). In JSON a non-finite value is written as `null` with the
reason beside it (`"<key>_note"`); in tables and the report it reads
"not determined".
"""

from __future__ import annotations

import math

import numpy as np

#: What a table cell shows for a value that is not a finite number.
NOT_DETERMINED = "not determined"


def is_finite_number(x) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool) and math.isfinite(float(x))


def finite_or_note(key: str, value, why: str | None = None) -> dict:
    """`{key: value}` for a finite number; `{key: None, key_note: why}` otherwise (`why` defaults to the kind of value)."""
    if value is None:
        return {key: None, f"{key}_note": why or NOT_DETERMINED}
    x = float(value)
    if math.isfinite(x):
        return {key: x}
    default = "infinite" if math.isinf(x) else NOT_DETERMINED + " (NaN)"
    return {key: None, f"{key}_note": why or default}


def fmt(value, spec: str) -> str:
    """`format(value, spec)` for a finite number, `NOT_DETERMINED` otherwise (`None`, NaN, inf)."""
    return format(float(value), spec) if is_finite_number(value) else NOT_DETERMINED


def json_safe(obj):
    """`obj` with every non-finite float replaced by `None`; in a dict, the reason beside it as `<key>_note`.

    The last line of defence of the JSON writer: the result objects already
    write `null` with their own reasons, and whatever still reaches the writer
    non-finite is marked here instead of ending the run.
    """
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            if isinstance(v, (float, np.floating)) and not math.isfinite(float(v)):
                out[k] = None
                out.setdefault(f"{k}_note", "infinite" if math.isinf(float(v)) else NOT_DETERMINED + " (NaN)")
            else:
                out[k] = json_safe(v)
        return out
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(float(obj)) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj
