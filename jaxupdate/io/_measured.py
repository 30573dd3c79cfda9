"""Measured modes: the `jaxupdate.modes/1` JSON file and Universal File dataset 55.

Everything here is numpy; the correlation and updating code turns the arrays
into JAX arrays where it needs them. Every problem with a file is an
`InputError` naming the file and the field, e.g. `modes[2].shape`; the
exceptions of `json` and `pyuff` never leave this module.

Sensors are `(node, dof)` pairs. For a `frame2d` model the DOF is one of
`FRAME2D_DOFS` (`ux`, `uy`, `rz`); for a matrix model it is the part after the
colon of a `dof_labels` entry (`"3:ux"` -> `(3, "ux")`), any identifier. The
file readers accept any identifier of letters, digits and underscores; the
model decides which exist (`MeasuredModes.check_dofs`).

Universal File dataset 55 ("data at nodes", normal modes, analysis type 2) holds
per node up to six components `r1..r6`, read here as `ux, uy, uz, rx, ry, rz`
(formats.md: `r1`, `r2` are ux, uy and `r6` is rz). It stores values with six
significant digits (Fortran `E13.5`), so a write and read back loses digits
beyond that; a second write of what was read is exact. The uncertainty block,
which dataset 55 has no field for, is kept in ID line 2.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import tempfile
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from .._dofs import FRAME2D_DOFS, dof_label
from .._errors import InputError

__all__ = [
    "MeasuredModes",
    "read_modes",
    "write_modes",
    "read_modes_json",
    "write_modes_json",
    "read_modes_uff",
    "write_modes_uff",
]

FORMAT = "jaxupdate.modes/1"
DEFAULT_FREQUENCY_PCT = 0.5
DEFAULT_SHAPE_PCT = 10.0

#: Dataset 55 components r1..r6 and the DOF names they carry.
UFF_DOFS: tuple[str, ...] = ("ux", "uy", "uz", "rx", "ry", "rz")

_DOF_NAME = re.compile(r"[A-Za-z0-9_]+\Z")
_JSON_SUFFIXES = (".json",)
_UFF_SUFFIXES = (".uff", ".unv")


def _is_int(x) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


def _is_number(x) -> bool:
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, float, np.integer, np.floating)):
        return False
    try:
        float(x)
    except OverflowError:  # an integer literal beyond the float range
        return False
    return True


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64, copy=True)
    a.flags.writeable = False
    return a


@dataclasses.dataclass(frozen=True, eq=False)
class MeasuredModes:
    """Measured natural frequencies and mode shapes at a set of sensors.

    Invariants are checked on construction; a violation is an `InputError` whose
    field is named as in the JSON file (`sensors[k]`, `modes[j].frequency_hz`,
    `modes[j].shape`, `uncertainty.frequency_pct`) and whose source is `source`.

    **Fields:**

    - `sensors`: `((node, dof), ...)`, one per shape row; node a positive int,
      dof a name of letters, digits and underscores (`ux`, `uy`, `rz` for a frame).
    - `frequencies_hz`: `(mode,)` natural frequencies, finite and positive, in the
      file's order (no sorting: pairing handles order).
    - `shapes`: `(sensor, mode)` shapes, columns are modes, any scale and sign;
      no column is all zero.
    - `frequency_pct`: imprecision of each frequency, percent (default 0.5, i.e.
      1 % on eigenvalues as in the reference paper).
    - `shape_pct`: imprecision of each shape component, percent of the mode's
      largest component (default 10).
    - `source`: the file the data were read from, if any.
    """

    sensors: tuple[tuple[int, str], ...]
    frequencies_hz: np.ndarray
    shapes: np.ndarray
    frequency_pct: float = DEFAULT_FREQUENCY_PCT
    shape_pct: float = DEFAULT_SHAPE_PCT
    source: str | None = None

    def __post_init__(self):
        src = None if self.source is None else str(self.source)
        object.__setattr__(self, "source", src)

        def fail(message, field):
            raise InputError(message, source=src, field=field)

        # Sensors.
        try:
            sensors = list(self.sensors)
        except TypeError:
            fail("sensors must be a sequence of (node, dof) pairs", "sensors")
        if not sensors:
            fail("no sensors given", "sensors")
        clean: list[tuple[int, str]] = []
        seen: dict[tuple[int, str], int] = {}
        for k, entry in enumerate(sensors):
            field = f"sensors[{k}]"
            if isinstance(entry, (str, bytes)) or not hasattr(entry, "__len__") or len(entry) != 2:
                fail(f"a sensor is a [node, dof] pair, got {entry!r}", field)
            node, dof = entry[0], entry[1]
            if not _is_int(node) or int(node) <= 0:
                fail(f"node must be a positive integer, got {node!r}", field)
            if not isinstance(dof, str) or not _DOF_NAME.match(dof):
                fail(
                    f"dof must be a name of letters, digits and underscores "
                    f"(e.g. {', '.join(FRAME2D_DOFS)}), got {dof!r}",
                    field,
                )
            key = (int(node), dof)
            if key in seen:
                fail(f"duplicate sensor {list(key)!r} (also sensors[{seen[key]}])", field)
            seen[key] = k
            clean.append(key)
        object.__setattr__(self, "sensors", tuple(clean))

        # Frequencies.
        freqs = self._numeric(self.frequencies_hz, "frequencies_hz", fail)
        if freqs.ndim != 1:
            fail(f"frequencies must be a vector, got shape {freqs.shape}", "modes")
        if freqs.size == 0:
            fail("no modes given", "modes")
        for j, f in enumerate(freqs):
            if not math.isfinite(f):
                fail(f"frequency is {f}, not a finite number", f"modes[{j}].frequency_hz")
            if f <= 0.0:
                fail(f"frequency must be positive, got {f}", f"modes[{j}].frequency_hz")
        object.__setattr__(self, "frequencies_hz", _frozen(freqs))

        # Shapes.
        shapes = self._numeric(self.shapes, "shapes", fail)
        c, m = len(clean), freqs.size
        if shapes.ndim == 1 and m == 1:
            shapes = shapes[:, None]
        if shapes.ndim != 2 or shapes.shape[1] != m:
            fail(f"shapes must be a (sensor, mode) = ({c}, {m}) array, got shape {shapes.shape}", "modes")
        for j in range(m):
            col = shapes[:, j]
            field = f"modes[{j}].shape"
            if col.size != c:
                fail(f"shape has {col.size} components but there are {c} sensors", field)
            bad = np.flatnonzero(~np.isfinite(col))
            if bad.size:
                fail(f"component {bad[0]} is {col[bad[0]]}, not a finite number", field)
            if not np.any(col):
                fail("shape is zero at every sensor", field)
        object.__setattr__(self, "shapes", _frozen(shapes))

        # Uncertainty.
        for name in ("frequency_pct", "shape_pct"):
            value = getattr(self, name)
            if not _is_number(value) or not math.isfinite(float(value)) or float(value) < 0.0:
                fail(f"must be a finite number >= 0, got {value!r}", f"uncertainty.{name}")
            object.__setattr__(self, name, float(value))

    @staticmethod
    def _numeric(x, name: str, fail: Callable) -> np.ndarray:
        try:
            arr = np.asarray(x)
        except (TypeError, ValueError):
            fail(f"{name} is not a rectangular array of numbers", "modes")
        if np.iscomplexobj(arr):
            fail(f"{name}: complex values are not accepted (real normal modes only)", "modes")
        if arr.dtype == bool or not (np.issubdtype(arr.dtype, np.number) or arr.size == 0):
            fail(f"{name} must contain numbers, got {arr.dtype} values", "modes")
        return arr.astype(np.float64)

    @property
    def n_modes(self) -> int:
        return int(self.frequencies_hz.shape[0])

    @property
    def n_sensors(self) -> int:
        return len(self.sensors)

    @property
    def sensor_labels(self) -> tuple[str, ...]:
        """The sensors as matrix-model DOF labels, `"<node>:<dof>"`."""
        return tuple(dof_label(node, dof) for node, dof in self.sensors)

    def select(self, modes: Sequence[int]) -> "MeasuredModes":
        """The data restricted to some modes, in the order given.

        **Arguments:**

        - `modes`: 0-based mode indices, each at most once.

        **Returns:**

        A new `MeasuredModes` with the same sensors, uncertainty and source.
        """
        idx = list(modes)
        for k, j in enumerate(idx):
            if not _is_int(j) or not 0 <= int(j) < self.n_modes:
                raise InputError(
                    f"mode index {j!r} is not in 0..{self.n_modes - 1}", source="argument", field=f"modes[{k}]"
                )
        if len(set(int(j) for j in idx)) != len(idx):
            raise InputError("a mode is selected twice", source="argument", field="modes")
        idx = [int(j) for j in idx]
        return dataclasses.replace(
            self, frequencies_hz=self.frequencies_hz[idx], shapes=self.shapes[:, idx]
        )

    def select_sensors(self, sensors: Sequence[tuple[int, str]]) -> "MeasuredModes":
        """The data at some of the sensors, in the order given.

        **Arguments:**

        - `sensors`: `(node, dof)` pairs, each one of `self.sensors`.

        **Returns:**

        A new `MeasuredModes`; an `InputError` naming `sensors[k]` for a sensor not in the data.
        """
        rows = []
        where = {s: k for k, s in enumerate(self.sensors)}
        for k, entry in enumerate(sensors):
            try:
                key = (int(entry[0]), str(entry[1]))
            except (TypeError, ValueError, IndexError):
                raise InputError(f"a sensor is a (node, dof) pair, got {entry!r}", source="argument",
                                 field=f"sensors[{k}]") from None
            if key not in where:
                raise InputError(f"sensor {list(key)!r} is not in the measured data", source=self.source,
                                 field=f"sensors[{k}]")
            rows.append(where[key])
        return dataclasses.replace(self, sensors=tuple(self.sensors[r] for r in rows), shapes=self.shapes[rows, :])

    def check_dofs(self, allowed: Sequence[str] = FRAME2D_DOFS, *, model: str | None = None) -> None:
        """Refuse sensors whose DOF name is not one a model has.

        **Arguments:**

        - `allowed`: the model's DOF names (default those of a `frame2d` model).
        - `model`: the model's name or file, for the message.

        **Raises:**

        `InputError` naming the measured file and `sensors[k]`.
        """
        allowed = tuple(allowed)
        for k, (node, dof) in enumerate(self.sensors):
            if dof not in allowed:
                where = f" of {model}" if model else ""
                raise InputError(
                    f"sensor [{node}, {dof!r}]: {dof!r} is not a DOF{where}; expected one of {', '.join(allowed)}",
                    source=self.source,
                    field=f"sensors[{k}]",
                )


# --------------------------------------------------------------------------- files


def _check_readable(path) -> Path:
    p = Path(path)
    if not p.exists():
        raise InputError("file not found", source=str(path))
    if not p.is_file():
        raise InputError("not a regular file", source=str(path))
    return p


def _same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    try:
        if os.path.exists(a) and os.path.exists(b):
            return os.path.samefile(a, b)
    except OSError:
        pass
    return os.path.realpath(a) == os.path.realpath(b)


def _atomic_write(path, data: MeasuredModes, write: Callable[[str], None]) -> None:
    """Write through `write(tmp_name)` to a temporary file beside `path`, then rename it over `path`.

    The rename is atomic on POSIX and Windows (`os.replace`): a reader sees the old
    file or the new one, never half of one; on any failure the temporary file is
    removed and `path` is left as it was.
    """
    target = str(path)
    if data.source is not None and _same_file(target, data.source):
        raise InputError(
            "refusing to overwrite the file the measured data were read from; write to another file",
            source=target,
        )
    directory = os.path.dirname(os.path.abspath(target))
    if not os.path.isdir(directory):
        raise InputError(f"directory {directory} does not exist", source=target)
    if os.path.isdir(target):
        raise InputError("is a directory", source=target)
    fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(target)}.", suffix=".tmp", dir=directory)
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, target)
    except InputError:
        _remove_quietly(tmp)
        raise
    except Exception as exc:  # pyuff raises bare Exception; an OSError is a bad destination.
        _remove_quietly(tmp)
        raise InputError(f"could not write the file: {exc}", source=target) from exc


def _remove_quietly(name: str) -> None:
    try:
        os.remove(name)
    except OSError:
        pass


# --------------------------------------------------------------------------- JSON

_TOP_KEYS = ("format", "sensors", "modes", "uncertainty")
_MODE_KEYS = ("frequency_hz", "shape")
_UNCERTAINTY_KEYS = ("frequency_pct", "shape_pct")


def _warn_unknown(obj: dict, known: Sequence[str], source: str, where: str) -> None:
    unknown = [k for k in obj if k not in known]
    if unknown:
        warnings.warn(
            f"{source}: {where}: unknown key(s) {', '.join(map(repr, unknown))} ignored "
            f"(known: {', '.join(known)})",
            UserWarning,
            stacklevel=3,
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
    p = _check_readable(path)
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"not a UTF-8 text file ({exc.reason} at byte {exc.start})", source=src) from None
    except OSError as exc:
        raise InputError(f"cannot read the file: {exc.strerror or exc}", source=src) from None
    try:
        doc = json.loads(text, object_pairs_hook=lambda pairs: _no_duplicate_keys(pairs, src))
    except json.JSONDecodeError as exc:
        raise InputError(
            f"JSON syntax error: {exc.msg} (line {exc.lineno}, column {exc.colno})",
            source=src,
            field=f"line {exc.lineno}",
        ) from None
    except RecursionError:
        raise InputError("JSON nested too deeply", source=src) from None

    def fail(message, field=None):
        raise InputError(message, source=src, field=field)

    if not isinstance(doc, dict):
        fail(f"the top level must be a JSON object with \"format\": \"{FORMAT}\", got {type(doc).__name__}")
    if "format" not in doc:
        fail(f"missing key; expected \"format\": \"{FORMAT}\"", "format")
    if doc["format"] != FORMAT:
        fail(f"expected {FORMAT!r}, got {doc['format']!r}", "format")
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
    n_sensors = len(raw_sensors)

    # Modes.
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
        _warn_unknown(mode, _MODE_KEYS, src, here)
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

    # Uncertainty.
    unc = doc.get("uncertainty", {})
    if not isinstance(unc, dict):
        fail(f"must be an object {{\"frequency_pct\": .., \"shape_pct\": ..}}, got {json.dumps(unc)}", "uncertainty")
    _warn_unknown(unc, _UNCERTAINTY_KEYS, src, "uncertainty")
    pct = {}
    for key, default in (("frequency_pct", DEFAULT_FREQUENCY_PCT), ("shape_pct", DEFAULT_SHAPE_PCT)):
        value = unc.get(key, default)
        if not _is_number(value):
            fail(f"must be a number, got {json.dumps(value)}", f"uncertainty.{key}")
        pct[key] = value

    data = MeasuredModes(
        sensors=tuple(tuple(s) for s in raw_sensors),
        frequencies_hz=freqs,
        shapes=shapes,
        source=src,
        **pct,
    )
    return data if sensors is None else data.select_sensors(sensors)


def _to_json(data: MeasuredModes) -> str:
    doc = {
        "format": FORMAT,
        "sensors": [[node, dof] for node, dof in data.sensors],
        "modes": [
            {"frequency_hz": float(data.frequencies_hz[j]), "shape": [float(v) for v in data.shapes[:, j]]}
            for j in range(data.n_modes)
        ],
        "uncertainty": {"frequency_pct": data.frequency_pct, "shape_pct": data.shape_pct},
    }
    # Compact rows (one mode per line) keep files of many sensors readable; Python
    # writes floats by their shortest repr, so reading back is exact.
    lines = [
        "{",
        f'  "format": {json.dumps(doc["format"])},',
        f'  "sensors": {json.dumps(doc["sensors"])},',
        '  "modes": [',
        ",\n".join(f"    {json.dumps(m, allow_nan=False)}" for m in doc["modes"]),
        "  ],",
        f'  "uncertainty": {json.dumps(doc["uncertainty"], allow_nan=False)}',
        "}",
    ]
    return "\n".join(lines) + "\n"


def write_modes_json(data: MeasuredModes, path) -> None:
    """Write measured modes as a `jaxupdate.modes/1` JSON file, atomically.

    The file is written beside `path` under a temporary name and renamed over it,
    so `path` is never left half-written. Values are written exactly (shortest
    round-trip float representation); the uncertainty block is always written.

    **Arguments:**

    - `data`: the measured modes.
    - `path`: the destination.

    **Raises:**

    `InputError` when `path` is the file `data` was read from (`data.source`), or
    when it cannot be written.
    """
    text = _to_json(data)

    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())

    _atomic_write(path, data, write)


# --------------------------------------------------------------------------- UFF

_UNC_LINE = re.compile(r"uncertainty\s+frequency_pct=(\S+)\s+shape_pct=(\S+)")


def _pyuff():
    import pyuff  # imported lazily: only the UFF readers need it

    return pyuff


def _uff_tags(data: bytes) -> list[int]:
    """Offsets of the `    -1` lines that open and close datasets, found as `pyuff` finds them."""
    tags, ind = [], -1
    while True:
        ind = data.find(b"    -1", ind + 1)
        if ind == -1:
            return tags
        end = ind + 6
        if end == len(data) or data[end] in (10, 13) or data[end : ind + 80] == b" " * 74:
            tags.append(ind)


def _check_uff_blocks(src: str, fail: Callable) -> None:
    """Refuse a file `pyuff` would read in part: a dataset left open, data outside the datasets.

    `pyuff` pairs the `-1` lines and silently drops whatever is not between a
    pair, so a truncated file would lose its last modes without a word.
    """
    try:
        data = Path(src).read_bytes()
    except OSError as exc:
        fail(f"cannot read the file: {exc.strerror or exc}")
    tags = _uff_tags(data)
    if len(tags) < 2:
        return  # no dataset at all: pyuff's reading says so
    line = lambda offset: data.count(b"\n", 0, offset) + 1
    if len(tags) % 2:
        fail(f"truncated: the dataset that opens at line {line(tags[-1])} is never closed by a -1 line")
    edges = [0] + [t + 6 for t in tags[1::2]]
    starts = tags[0::2] + [len(data)]
    for a, b in zip(edges, starts):
        if data[a:b].strip():
            fail(f"data outside any dataset at line {line(a + len(data[a:b]) - len(data[a:b].lstrip()))} "
                 "(a -1 line missing? the file may be damaged)")


def read_modes_uff(path, sensors: Sequence[tuple[int, str]] | None = None) -> MeasuredModes:
    """Read normal modes from a Universal File, dataset 55 (as written by `pyuff`).

    Each dataset 55 with analysis type 2 (normal mode) is one mode, in file order;
    its frequency is record 8 field 1. Node numbers are model node ids and the
    components `r1..r6` are the DOFs `ux, uy, uz, rx, ry, rz`. Without `sensors`,
    the sensors are the components that are non-zero in at least one mode,
    ordered by node (in the order of the first dataset) then component. Other
    dataset types (nodes, trace lines, ...) are ignored.

    **Arguments:**

    - `path`: the file (`.uff` or `.unv`).
    - `sensors`: optional `(node, dof)` pairs to read, in this order.

    **Returns:**

    A `MeasuredModes` with `source = str(path)`; the uncertainty is the one that
    `write_modes_uff` keeps in ID line 2, the defaults otherwise.

    **Raises:**

    `InputError` naming the file: not a Universal File, no normal-mode dataset 55,
    complex data, node lists that differ between modes, a bad frequency, a
    requested sensor absent from the file.
    """
    src = str(path)
    _check_readable(path)

    def fail(message, field=None):
        raise InputError(message, source=src, field=field)

    _check_uff_blocks(src, fail)
    pyuff = _pyuff()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            uff = pyuff.UFF(src)
            types = [int(t) for t in np.atleast_1d(uff.get_set_types())]
            where = [i for i, t in enumerate(types) if t == 55]
            dsets = uff.read_sets(where) if where else []
    except Exception as exc:  # pyuff raises bare Exception on anything it cannot parse
        fail(f"not a readable Universal File ({exc})")
    if isinstance(dsets, dict):
        dsets = [dsets]
    if not types:
        fail("not a Universal File: no dataset found (expected datasets 55 with mode shapes)")
    if not where:
        fail(f"no dataset 55 (data at nodes) with mode shapes; found datasets {sorted(set(types))}")

    nodes: list[int] | None = None
    freqs: list[float] = []
    columns: list[np.ndarray] = []
    unc = {}
    for i, d in zip(where, dsets):
        here = f"dataset[{i}]"
        try:
            analysis = int(d["analysis_type"])
            data_type = int(d.get("data_type", 2))
            node_nums = [int(n) for n in np.atleast_1d(d["node_nums"])]
            freq = float(d["freq"]) if analysis == 2 else None
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            fail(f"incomplete dataset 55 ({exc})", here)
        if analysis != 2:
            fail(f"dataset 55 of analysis type {analysis}; only normal modes (analysis type 2) are read", here)
        if data_type != 2:
            fail("complex mode shapes (data type 5); only real normal modes are read", here)
        if len(set(node_nums)) != len(node_nums):
            fail("a node appears twice", f"{here}.node_nums")
        if any(n <= 0 for n in node_nums):
            fail("node numbers must be positive", f"{here}.node_nums")
        if nodes is None:
            nodes = node_nums
        elif set(node_nums) != set(nodes):
            fail(
                f"node list differs from the first mode's (nodes {sorted(set(node_nums) ^ set(nodes))[:5]} "
                "in one but not the other); every mode must be given at the same nodes",
                f"{here}.node_nums",
            )
        if not math.isfinite(freq) or freq <= 0.0:
            fail(f"frequency must be a positive finite number, got {freq}", f"{here}.freq")
        order = {n: k for k, n in enumerate(node_nums)}
        rows = [order[n] for n in nodes]
        comp = np.zeros((len(nodes), len(UFF_DOFS)))
        for c in range(len(UFF_DOFS)):
            values = d.get(f"r{c + 1}")
            if values is None:
                continue
            try:
                values = np.atleast_1d(np.asarray(values, dtype=np.float64))
            except (TypeError, ValueError, OverflowError):
                fail(f"r{c + 1} is not a list of real numbers", f"{here}.r{c + 1}")
            if values.size != len(node_nums):
                fail(f"r{c + 1} has {values.size} values for {len(node_nums)} nodes", f"{here}.r{c + 1}")
            comp[:, c] = values[rows]
        if not np.all(np.isfinite(comp)):
            fail("shape contains NaN or inf", here)
        freqs.append(freq)
        columns.append(comp.reshape(-1))
        if not unc:
            match = _UNC_LINE.search(str(d.get("id2", "")))
            if match:
                try:
                    unc = {"frequency_pct": float(match.group(1)), "shape_pct": float(match.group(2))}
                except ValueError:
                    fail(f"cannot read the uncertainty in ID line 2: {match.group(0)!r}", f"{here}.id2")

    if nodes is None or not columns:
        fail("no mode shape could be read from the datasets 55")
    all_sensors = [(n, dof) for n in nodes for dof in UFF_DOFS]
    shapes = np.stack(columns, axis=1)
    if sensors is None:
        keep = np.flatnonzero(np.any(shapes != 0.0, axis=1))
        if keep.size == 0:
            fail("every mode shape is zero at every node")
    else:
        index = {s: k for k, s in enumerate(all_sensors)}
        keep = []
        for k, entry in enumerate(sensors):
            try:
                key = (int(entry[0]), str(entry[1]))
            except (TypeError, ValueError, IndexError):
                raise InputError(f"a sensor is a (node, dof) pair, got {entry!r}", source="argument",
                                 field=f"sensors[{k}]") from None
            if key[1] not in UFF_DOFS:
                raise InputError(f"{key[1]!r} is not a Universal File component; expected one of "
                                 f"{', '.join(UFF_DOFS)}", source="argument", field=f"sensors[{k}]")
            if key not in index:
                fail(f"sensor [{key[0]}, {key[1]!r}]: node {key[0]} is not in the file", f"sensors[{k}]")
            keep.append(index[key])
    return MeasuredModes(
        sensors=tuple(all_sensors[k] for k in keep),
        frequencies_hz=np.asarray(freqs),
        shapes=shapes[np.asarray(keep, dtype=int), :],
        source=src,
        **unc,
    )


def write_modes_uff(data: MeasuredModes, path) -> None:
    """Write measured modes as a Universal File, one dataset 55 per mode, atomically.

    Normal modes (analysis type 2), displacement (specific data type 8), real
    data; 3 values per node (`ux, uy, uz`) when no sensor is a rotation, 6 (`ux,
    uy, uz, rx, ry, rz`) otherwise, zeros where a node has no sensor. The
    uncertainty is kept in ID line 2 (`read_modes_uff` reads it back). Values keep
    six significant digits, the format's `E13.5`.

    **Arguments:**

    - `data`: the measured modes; every sensor DOF must be one of `ux, uy, uz, rx, ry, rz`.
    - `path`: the destination (`.uff` or `.unv`).

    **Raises:**

    `InputError` for a sensor DOF that a Universal File cannot hold, when `path`
    is the file `data` was read from, or when it cannot be written.
    """
    target = str(path)
    for k, (node, dof) in enumerate(data.sensors):
        if dof not in UFF_DOFS:
            raise InputError(
                f"sensor [{node}, {dof!r}]: a Universal File holds only {', '.join(UFF_DOFS)}",
                source=target,
                field=f"sensors[{k}]",
            )
    nodes = list(dict.fromkeys(node for node, _ in data.sensors))
    rotations = any(UFF_DOFS.index(dof) >= 3 for _, dof in data.sensors)
    n_comp = 6 if rotations else 3
    node_row = {n: k for k, n in enumerate(nodes)}
    unc_line = f"uncertainty frequency_pct={data.frequency_pct!r} shape_pct={data.shape_pct!r}"
    if len(unc_line) > 80:
        unc_line = f"uncertainty frequency_pct={data.frequency_pct:.10g} shape_pct={data.shape_pct:.10g}"
    dsets = []
    for j in range(data.n_modes):
        comp = np.zeros((len(nodes), 6))
        for (node, dof), value in zip(data.sensors, data.shapes[:, j]):
            comp[node_row[node], UFF_DOFS.index(dof)] = value
        fields = {f"r{c + 1}": comp[:, c].copy() for c in range(n_comp)}
        dsets.append(
            dict(
                type=55,
                id1=FORMAT,
                id2=unc_line,
                id3="NONE",
                id4="NONE",
                id5=f"mode {j + 1} frequency {float(data.frequencies_hz[j]):.6g} Hz",
                model_type=1,
                analysis_type=2,
                data_ch=3 if rotations else 2,
                spec_data_type=8,
                data_type=2,
                n_data_per_node=n_comp,
                load_case=1,
                mode_n=j + 1,
                freq=float(data.frequencies_hz[j]),
                modal_m=0.0,
                modal_damp_vis=0.0,
                modal_damp_his=0.0,
                node_nums=np.asarray(nodes, dtype=int),
                **fields,
            )
        )
    pyuff = _pyuff()

    def write(tmp):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pyuff.UFF(tmp).write_sets(dsets, mode="overwrite")

    _atomic_write(target, data, write)


# --------------------------------------------------------------------------- dispatch


def _kind(path) -> str:
    suffix = Path(path).suffix.lower()
    if suffix in _JSON_SUFFIXES:
        return "json"
    if suffix in _UFF_SUFFIXES:
        return "uff"
    raise InputError(
        f"unknown extension {suffix or '(none)'!r} for measured modes; expected .json "
        "(jaxupdate.modes/1) or .uff/.unv (Universal File dataset 55)",
        source=str(path),
    )


def read_modes(path, sensors: Sequence[tuple[int, str]] | None = None) -> MeasuredModes:
    """Read measured modes from a `.json` (`jaxupdate.modes/1`) or `.uff`/`.unv` (dataset 55) file.

    **Arguments:**

    - `path`: the file; the extension decides the format.
    - `sensors`: optional `(node, dof)` pairs to keep, in this order.

    **Returns:**

    A `MeasuredModes`.

    **Raises:**

    `InputError` for a missing file, an unknown extension, or any problem of the file.
    """
    _check_readable(path)
    kind = _kind(path)
    if kind == "json":
        return read_modes_json(path, sensors)
    return read_modes_uff(path, sensors)


def write_modes(data: MeasuredModes, path) -> None:
    """Write measured modes as `.json` or `.uff`/`.unv`, by the extension of `path`."""
    kind = _kind(path)
    if kind == "json":
        write_modes_json(data, path)
    else:
        write_modes_uff(data, path)
