"""Measured modes, the core type: natural frequencies and mode shapes at sensors.

Everything here is numpy; the correlation and updating code turns the arrays
into JAX arrays where it needs them. Every violated invariant is an
`InputError` naming the source and the field as in the `jaxupdate.modes/1` file,
e.g. `modes[2].shape`. The readers and writers live in `jaxupdate.io`
(`_modes_json.py`, `_modes_uff.py`) and build this type; it knows no file format.

Sensors are `(node, dof)` pairs. For a `frame2d` model the DOF is one of
`FRAME2D_DOFS` (`ux`, `uy`, `rz`); for a matrix model it is the part after the
colon of a `dof_labels` entry (`"3:ux"` -> `(3, "ux")`), any identifier. The
readers accept any identifier of letters, digits and underscores; the model
decides which exist (`MeasuredModes.check_dofs`).
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Callable, Sequence

import numpy as np

from ..model._dofs import FRAME2D_DOFS, dof_label
from ..base._errors import InputError, excerpt

__all__ = ["MeasuredModes", "DEFAULT_FREQUENCY_PCT", "DEFAULT_SHAPE_PCT"]

DEFAULT_FREQUENCY_PCT = 0.5
DEFAULT_SHAPE_PCT = 10.0

_DOF_NAME = re.compile(r"[A-Za-z0-9_]+\Z")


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
    - `frequency_pct_per_mode`, `shape_pct_per_mode`: optional `(mode,)`
      imprecisions of each mode, same meaning as the scalars, where the modes
      differ (identified from FRFs: `jaxupdate identify`). `None` (the default)
      means every mode has the scalar value; the scalars stay what the engine's
      stopping rules read, so a file without per-mode values keeps its meaning.
    - `mpc_per_mode`: optional `(mode,)` modal phase collinearity of each
      mode in `[0, 1]` (identified from FRFs: `jaxupdate identify`; read back
      from a modes file's `identification.modes[j].mpc`). `update` keeps a
      mode far from real (`MPC_HOLD_OUT`) out of its fit by default. `None`:
      real normal modes as given.
    - `uncertainty_stated`: whether the source stated the uncertainty
      (default `True`). The readers set `False` for a modes file without an
      `uncertainty` block and a Universal File without the line
      `write_modes_uff` keeps in ID line 2: the scalars are then the defaults,
      and `localize` and `update` estimate the uncertainty from the residual
      of a first fit instead of assuming them (`updating/_estimated.py`).
      Modes identified from FRFs state their own (`jaxupdate identify`).
    """

    sensors: tuple[tuple[int, str], ...]
    frequencies_hz: np.ndarray
    shapes: np.ndarray
    frequency_pct: float = DEFAULT_FREQUENCY_PCT
    shape_pct: float = DEFAULT_SHAPE_PCT
    source: str | None = None
    frequency_pct_per_mode: np.ndarray | None = None
    shape_pct_per_mode: np.ndarray | None = None
    mpc_per_mode: np.ndarray | None = None
    uncertainty_stated: bool = True

    def __post_init__(self):
        src = None if self.source is None else str(self.source)
        object.__setattr__(self, "source", src)

        def fail(message, field):
            raise InputError(message, source=src, field=field)

        sensors = self._check_sensors(self.sensors, fail)
        object.__setattr__(self, "sensors", sensors)
        freqs = self._check_frequencies(self.frequencies_hz, fail)
        object.__setattr__(self, "frequencies_hz", freqs)
        object.__setattr__(self, "shapes", self._check_shapes(self.shapes, len(sensors), freqs.size, fail))
        self._check_uncertainty(freqs.size, fail)
        if not isinstance(self.uncertainty_stated, (bool, np.bool_)):
            fail(f"uncertainty_stated must be True or False, got {excerpt(self.uncertainty_stated)}", "uncertainty")
        object.__setattr__(self, "uncertainty_stated", bool(self.uncertainty_stated))

    @staticmethod
    def _check_sensors(value, fail: Callable) -> tuple[tuple[int, str], ...]:
        """`(node, dof)` pairs: positive node ids, DOF names, no sensor twice."""
        try:
            sensors = list(value)
        except TypeError:
            fail("sensors must be a sequence of (node, dof) pairs", "sensors")
        if not sensors:
            fail("no sensors given", "sensors")
        clean: list[tuple[int, str]] = []
        seen: dict[tuple[int, str], int] = {}
        for k, entry in enumerate(sensors):
            field = f"sensors[{k}]"
            if isinstance(entry, (str, bytes)) or not hasattr(entry, "__len__") or len(entry) != 2:
                fail(f"a sensor is a [node, dof] pair, got {excerpt(entry)}", field)
            node, dof = entry[0], entry[1]
            if not _is_int(node) or int(node) <= 0:
                fail(f"node must be a positive integer, got {excerpt(node)}", field)
            if not isinstance(dof, str) or not _DOF_NAME.match(dof):
                fail(
                    f"dof must be a name of letters, digits and underscores "
                    f"(e.g. {', '.join(FRAME2D_DOFS)}), got {excerpt(dof)}",
                    field,
                )
            key = (int(node), dof)
            if key in seen:
                fail(f"duplicate sensor {list(key)!r} (also sensors[{seen[key]}])", field)
            seen[key] = k
            clean.append(key)
        return tuple(clean)

    @classmethod
    def _check_frequencies(cls, value, fail: Callable) -> np.ndarray:
        """A non-empty vector of finite positive frequencies."""
        freqs = cls._numeric(value, "frequencies_hz", fail)
        if freqs.ndim != 1:
            fail(f"frequencies must be a vector, got shape {freqs.shape}", "modes")
        if freqs.size == 0:
            fail("no modes given", "modes")
        for j, f in enumerate(freqs):
            if not math.isfinite(f):
                fail(f"frequency is {f}, not a finite number", f"modes[{j}].frequency_hz")
            if f <= 0.0:
                fail(f"frequency must be positive, got {f}", f"modes[{j}].frequency_hz")
        return _frozen(freqs)

    @classmethod
    def _check_shapes(cls, value, c: int, m: int, fail: Callable) -> np.ndarray:
        """`(sensor, mode) = (c, m)` finite shapes, none zero at every sensor (a vector when `m == 1`)."""
        shapes = cls._numeric(value, "shapes", fail)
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
        return _frozen(shapes)

    def _check_uncertainty(self, m: int, fail: Callable) -> None:
        """The scalar imprecisions (finite, >= 0) and the optional per-mode ones (one per mode), set in place."""
        for name in ("frequency_pct", "shape_pct"):
            value = getattr(self, name)
            if not _is_number(value) or not math.isfinite(float(value)) or float(value) < 0.0:
                fail(f"must be a finite number >= 0, got {excerpt(value)}", f"uncertainty.{name}")
            object.__setattr__(self, name, float(value))
        for name in ("frequency_pct_per_mode", "shape_pct_per_mode"):
            value = getattr(self, name)
            if value is None:
                continue
            field = f"uncertainty.per_mode.{name.removesuffix('_per_mode')}"
            arr = self._numeric(value, name, fail)
            if arr.shape != (m,):
                fail(f"needs one value per mode ({m}), got shape {arr.shape}", field)
            bad = np.flatnonzero(~np.isfinite(arr) | (arr < 0.0))
            if bad.size:
                fail(f"mode {bad[0]}: must be a finite number >= 0, got {arr[bad[0]]}", field)
            object.__setattr__(self, name, _frozen(arr))
        if self.mpc_per_mode is not None:
            arr = self._numeric(self.mpc_per_mode, "mpc_per_mode", fail)
            if arr.shape != (m,):
                fail(f"needs one MPC per mode ({m}), got shape {arr.shape}", "identification.modes")
            bad = np.flatnonzero(~np.isfinite(arr) | (arr < 0.0) | (arr > 1.0))
            if bad.size:
                fail(f"must be a number in [0, 1], got {arr[bad[0]]}", f"identification.modes[{bad[0]}].mpc")
            object.__setattr__(self, "mpc_per_mode", _frozen(arr))

    def frequency_pct_of_modes(self) -> np.ndarray:
        """`(mode,)` frequency imprecision of each mode, percent (the scalar where no per-mode values are given)."""
        if self.frequency_pct_per_mode is not None:
            return self.frequency_pct_per_mode
        return np.full(self.n_modes, self.frequency_pct)

    def shape_pct_of_modes(self) -> np.ndarray:
        """`(mode,)` shape imprecision of each mode, percent (the scalar where no per-mode values are given)."""
        if self.shape_pct_per_mode is not None:
            return self.shape_pct_per_mode
        return np.full(self.n_modes, self.shape_pct)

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
        per_mode = {
            name: getattr(self, name)[idx]
            for name in ("frequency_pct_per_mode", "shape_pct_per_mode", "mpc_per_mode")
            if getattr(self, name) is not None
        }
        return dataclasses.replace(
            self, frequencies_hz=self.frequencies_hz[idx], shapes=self.shapes[:, idx], **per_mode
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
                raise InputError(f"a sensor is a (node, dof) pair, got {excerpt(entry)}", source="argument",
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
