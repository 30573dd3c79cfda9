"""Measured modes as a `jaxupdate.modes/1` JSON file: reader and writer.

Every problem with a file is an `InputError` naming the file and the field,
e.g. `modes[2].shape`; the exceptions of `json` never leave this module.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Sequence

import numpy as np

from ..base._errors import InputError, excerpt
from ..data._measured import DEFAULT_FREQUENCY_PCT, DEFAULT_SHAPE_PCT, MeasuredModes, _is_number
from ._atomic import atomic_write_text, check_readable

FORMAT = "jaxupdate.modes/1"

# `identification` (written by `jaxupdate identify`: damping, complexity, the
# stabilization rule) is information for the reader of the file; of it only
# each mode's MPC is read back (`identification.modes[j].mpc`: `update` keeps a
# mode far from real out of its fit).
_TOP_KEYS = ("format", "sensors", "modes", "uncertainty", "identification")
_MODE_KEYS = ("frequency_hz", "shape")
_UNCERTAINTY_KEYS = ("frequency_pct", "shape_pct", "per_mode")
_PER_MODE_KEYS = ("frequency_pct", "shape_pct")


def _warn_unknown(obj: dict, known: Sequence[str], source: str, where: str, stacklevel: int = 3) -> None:
    # stacklevel: the warning points at the caller of `read_modes_json` (3 from it, 4 from its helpers).
    unknown = [k for k in obj if k not in known]
    if unknown:
        warnings.warn(
            f"{source}: {where}: unknown key(s) {', '.join(map(repr, unknown))} ignored "
            f"(known: {', '.join(known)})",
            UserWarning,
            stacklevel=stacklevel,
        )


def _no_duplicate_keys(pairs, src: str) -> dict:
    # JSON keeps the last of a repeated key; the first would be lost without a word.
    out = {}
    for key, value in pairs:
        if key in out:
            raise InputError(f"key {key!r} appears twice in one object", source=src, field=key)
        out[key] = value
    return out


def read_modes_json(path, sensors: Sequence[tuple[int, str]] | None = None) -> MeasuredModes:
    """Read a `jaxupdate.modes/1` JSON file.

    The mode order of the file is kept. Unknown keys give a warning naming them.

    **Arguments:**

    - `path`: the file.
    - `sensors`: optional `(node, dof)` pairs to keep, in this order; default all.

    **Returns:**

    A `MeasuredModes` with `source = str(path)`.

    **Raises:**

    `InputError` naming the file and the field for every problem: syntax (with
    its line), a wrong or missing `format`, missing keys, non-numbers, a shape
    whose length is not the number of sensors, a frequency that is NaN, inf or not
    positive, bad or duplicate sensors, a negative uncertainty, no modes.
    """
    src = str(path)
    doc = _load_json(check_readable(path), src)

    def fail(message, field=None):
        raise InputError(message, source=src, field=field)

    if not isinstance(doc, dict):
        fail(f"the top level must be a JSON object with \"format\": \"{FORMAT}\", got {type(doc).__name__}")
    if "format" not in doc:
        fail(f"missing key; expected \"format\": \"{FORMAT}\"", "format")
    if doc["format"] != FORMAT:
        fail(f"expected {FORMAT!r}, got {excerpt(doc['format'])}", "format")
    _warn_unknown(doc, _TOP_KEYS, src, "top level")

    # Sensors.
    if "sensors" not in doc:
        fail("missing key; expected a list of [node, dof] pairs", "sensors")
    raw_sensors = doc["sensors"]
    if not isinstance(raw_sensors, list):
        fail(f"must be a list of [node, dof] pairs, got {type(raw_sensors).__name__}", "sensors")
    for k, entry in enumerate(raw_sensors):
        if not isinstance(entry, list) or len(entry) != 2:
            fail(f"a sensor is a [node, dof] pair, got {json.dumps(entry)}", f"sensors[{k}]")

    freqs, shapes = _read_modes(doc, len(raw_sensors), src, fail)
    data = MeasuredModes(
        sensors=tuple(tuple(s) for s in raw_sensors),
        frequencies_hz=freqs,
        shapes=shapes,
        source=src,
        **_read_uncertainty(doc, freqs.size, src, fail),
        mpc_per_mode=_read_mpc(doc, freqs.size, fail),
    )
    return data if sensors is None else data.select_sensors(sensors)


def _load_json(p, src: str):
    """The parsed document; unreadable text, syntax errors and repeated keys are `InputError`s."""
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"not a UTF-8 text file ({exc.reason} at byte {exc.start})", source=src) from None
    except OSError as exc:
        raise InputError(f"cannot read the file: {exc.strerror or exc}", source=src) from None
    try:
        return json.loads(text, object_pairs_hook=lambda pairs: _no_duplicate_keys(pairs, src))
    except json.JSONDecodeError as exc:
        raise InputError(
            f"JSON syntax error: {exc.msg} (line {exc.lineno}, column {exc.colno})",
            source=src,
            field=f"line {exc.lineno}",
        ) from None
    except RecursionError:
        raise InputError("JSON nested too deeply", source=src) from None


def _read_modes(doc: dict, n_sensors: int, src: str, fail) -> tuple[np.ndarray, np.ndarray]:
    """`modes`: the frequencies `(mode,)` and shapes `(sensor, mode)`, in file order."""
    if "modes" not in doc:
        fail("missing key; expected a list of {\"frequency_hz\": .., \"shape\": [..]}", "modes")
    raw_modes = doc["modes"]
    if not isinstance(raw_modes, list):
        fail(f"must be a list of modes, got {type(raw_modes).__name__}", "modes")
    if not raw_modes:
        fail("no modes given", "modes")
    freqs = np.empty(len(raw_modes))
    shapes = np.empty((n_sensors, len(raw_modes)))
    for j, mode in enumerate(raw_modes):
        here = f"modes[{j}]"
        if not isinstance(mode, dict):
            fail(f"a mode is an object {{\"frequency_hz\": .., \"shape\": [..]}}, got {json.dumps(mode)}", here)
        _warn_unknown(mode, _MODE_KEYS, src, here, stacklevel=4)
        for key in _MODE_KEYS:
            if key not in mode:
                fail("missing key", f"{here}.{key}")
        f = mode["frequency_hz"]
        if not _is_number(f):
            fail(f"must be a number, got {json.dumps(f)}", f"{here}.frequency_hz")
        freqs[j] = f
        shape = mode["shape"]
        if not isinstance(shape, list):
            fail(f"must be a list of numbers, got {json.dumps(shape)}", f"{here}.shape")
        if len(shape) != n_sensors:
            fail(f"has {len(shape)} components but there are {n_sensors} sensors", f"{here}.shape")
        for i, v in enumerate(shape):
            if not _is_number(v):
                fail(f"component {i} is {json.dumps(v)}, not a number", f"{here}.shape")
        shapes[:, j] = shape
    return freqs, shapes


def _read_mpc(doc: dict, n_modes: int, fail):
    """Each mode's MPC from the `identification` block, or `None` where the file has none."""
    ident = doc.get("identification")
    if not isinstance(ident, dict) or "modes" not in ident:
        return None
    rows = ident["modes"]
    if not isinstance(rows, list) or len(rows) != n_modes:
        fail(f"must be a list of one object per mode ({n_modes})", "identification.modes")
    out = []
    for j, row in enumerate(rows):
        value = row.get("mpc") if isinstance(row, dict) else None
        if not _is_number(value):
            fail(f"must be a number, got {json.dumps(value)}", f"identification.modes[{j}].mpc")
        out.append(float(value))
    return np.array(out)


def _read_uncertainty(doc: dict, n_modes: int, src: str, fail) -> dict:
    """`uncertainty`: the scalar percentages (defaults where left out) and the optional per-mode ones."""
    unc = doc.get("uncertainty", {})
    if not isinstance(unc, dict):
        fail(f"must be an object {{\"frequency_pct\": .., \"shape_pct\": ..}}, got {json.dumps(unc)}", "uncertainty")
    _warn_unknown(unc, _UNCERTAINTY_KEYS, src, "uncertainty", stacklevel=4)
    pct = {}
    for key, default in (("frequency_pct", DEFAULT_FREQUENCY_PCT), ("shape_pct", DEFAULT_SHAPE_PCT)):
        value = unc.get(key, default)
        if not _is_number(value):
            fail(f"must be a number, got {json.dumps(value)}", f"uncertainty.{key}")
        pct[key] = value
    if "per_mode" in unc:
        pct.update(_per_mode(unc["per_mode"], n_modes, src, fail))
    # a file without the block states none: the defaults stand in, and the engine estimates it (issue 29)
    pct["uncertainty_stated"] = any(key in unc for key in ("frequency_pct", "shape_pct", "per_mode"))
    return pct


def _per_mode(rows, n_modes: int, src: str, fail) -> dict:
    """`uncertainty.per_mode`: one object per mode, each key optional (the scalar where left out)."""
    here = "uncertainty.per_mode"
    if not isinstance(rows, list) or len(rows) != n_modes:
        fail(f"must be a list of {n_modes} objects (one per mode), got {json.dumps(rows)[:80]}", here)
    out = {}
    for key in _PER_MODE_KEYS:
        if not any(isinstance(r, dict) and key in r for r in rows):
            continue
        values = []
        for j, r in enumerate(rows):
            if not isinstance(r, dict) or key not in r:
                fail(f"{key} is given for some modes, not for this one", f"{here}[{j}].{key}")
            if not _is_number(r[key]):
                fail(f"must be a number, got {json.dumps(r[key])}", f"{here}[{j}].{key}")
            values.append(float(r[key]))
        out[f"{key}_per_mode"] = np.array(values)
    for j, r in enumerate(rows):
        if isinstance(r, dict):
            _warn_unknown(r, _PER_MODE_KEYS, src, f"{here}[{j}]")
    return out


def _uncertainty(data: MeasuredModes) -> dict:
    unc = {"frequency_pct": data.frequency_pct, "shape_pct": data.shape_pct}
    columns = [(k, getattr(data, f"{k}_per_mode")) for k in _PER_MODE_KEYS if getattr(data, f"{k}_per_mode") is not None]
    if columns:
        unc["per_mode"] = [{k: float(v[j]) for k, v in columns} for j in range(data.n_modes)]
    return unc


def _to_json(data: MeasuredModes, identification: dict | None = None) -> str:
    doc = {
        "format": FORMAT,
        "sensors": [[node, dof] for node, dof in data.sensors],
        "modes": [
            {"frequency_hz": float(data.frequencies_hz[j]), "shape": [float(v) for v in data.shapes[:, j]]}
            for j in range(data.n_modes)
        ],
    }
    if data.uncertainty_stated:  # data that stated none are written without the block, so they read back so
        doc["uncertainty"] = _uncertainty(data)
    # Compact rows (one mode per line) keep files of many sensors readable; Python
    # writes floats by their shortest repr, so reading back is exact.
    lines = [
        "{",
        f'  "format": {json.dumps(doc["format"])},',
        f'  "sensors": {json.dumps(doc["sensors"])},',
        '  "modes": [',
        ",\n".join(f"    {json.dumps(m, allow_nan=False)}" for m in doc["modes"]),
        "  ]" + ("," if "uncertainty" in doc or identification else ""),
    ]
    if "uncertainty" in doc:
        lines.append(f'  "uncertainty": {json.dumps(doc["uncertainty"], allow_nan=False)}' + ("," if identification else ""))
    if identification:
        lines.append(f'  "identification": {json.dumps(identification, indent=1, allow_nan=False)}')
    lines.append("}")
    return "\n".join(lines) + "\n"


def write_modes_json(data: MeasuredModes, path, identification: dict | None = None, inputs=()) -> None:
    """Write measured modes as a `jaxupdate.modes/1` JSON file, atomically.

    The file is written beside `path` under a temporary name and renamed over it,
    so `path` is never left half-written. Values are written exactly (shortest
    round-trip float representation); the uncertainty block is written
    unless the data stated none (`MeasuredModes.uncertainty_stated`).

    **Arguments:**

    - `data`: the measured modes.
    - `path`: the destination.
    - `identification`: optional information block (`jaxupdate identify`).
    - `inputs`: further files that must not be overwritten.

    **Raises:**

    `InputError` when `path` is the file `data` was read from (`data.source`), or
    when it cannot be written.
    """
    atomic_write_text(path, _to_json(data, identification), inputs=[data.source, *inputs])
