"""Measured frequency response functions, the core type.

numpy only, as `MeasuredModes`; the readers in `jaxupdate.io` (`_frf_npz.py`,
`_frf_uff.py`) build it and it knows no file format. Every violated invariant
is an `InputError` naming the source and the field as in a `jaxupdate.frf/1`
file (`frf`, `frequencies_hz`, `sensors[k]`, ...).

FRFs are kept as measured (receptance m/N, mobility m/s/N or accelerance
m/s^2/N); `receptance()` converts, dividing by $i\\omega$ or $-\\omega^2$
(Ewins, *Modal Testing*, 2000, sec. 2.4).
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np

from ..base._errors import InputError

__all__ = ["MeasuredFRF", "FRF_KINDS"]

FRF_KINDS = ("receptance", "mobility", "accelerance")
_DOF_NAME = re.compile(r"[A-Za-z0-9_]+\Z")
# A grid is uniform when every step is within this fraction of the mean step
# (LSCF's discrete-time model assumes it; files round their abscissae).
_UNIFORM_RTOL = 1e-4


def least_squares_grid(f) -> tuple[float, float, np.ndarray]:
    """`(start, step, deviation)`: the uniform grid `start + k step` nearest `f` in least squares, and `f` minus it."""
    k = np.arange(f.size, dtype=np.float64)
    step, start = np.polyfit(k, f, 1)
    return float(start), float(step), f - (start + step * k)


def _frozen(a, dtype) -> np.ndarray:
    a = np.array(a, dtype=dtype, copy=True)
    a.flags.writeable = False
    return a


def _points(entries, name: str, fail) -> tuple[tuple[int, str], ...]:
    out, seen = [], {}
    try:
        entries = list(entries)
    except TypeError:
        fail("must be a list of (node, dof) pairs", name)
    if not entries:
        fail("none given", name)
    for k, e in enumerate(entries):
        field = f"{name}[{k}]"
        if isinstance(e, (str, bytes)) or not hasattr(e, "__len__") or len(e) != 2:
            fail(f"a point is a (node, dof) pair, got {e!r}", field)
        node, dof = e
        if isinstance(node, (bool, np.bool_)) or not isinstance(node, (int, np.integer)) or int(node) <= 0:
            fail(f"node must be a positive integer, got {node!r}", field)
        if not isinstance(dof, str) or not _DOF_NAME.match(dof):
            fail(f"dof must be a name of letters, digits and underscores, got {dof!r}", field)
        key = (int(node), dof)
        if key in seen:
            fail(f"duplicate point {list(key)!r} (also {name}[{seen[key]}])", field)
        seen[key] = k
        out.append(key)
    return tuple(out)


@dataclasses.dataclass(frozen=True, eq=False)
class MeasuredFRF:
    """Frequency response functions between excitation points and sensors.

    **Fields:**

    - `frequencies_hz`: `(line,)` spectral lines, Hz: finite, >= 0, increasing,
      evenly spaced, at least 16.
    - `frf`: `(out, in, line)` complex FRFs, finite.
    - `sensors`: `((node, dof), ...)`, one per output.
    - `excitations`: `((node, dof), ...)`, one per input.
    - `kind`: `"receptance"`, `"mobility"` or `"accelerance"`.
    - `coherence`: optional `(out, in, line)` ordinary coherence in [0, 1].
    - `source`: the file it was read from, if any.
    """

    frequencies_hz: np.ndarray
    frf: np.ndarray
    sensors: tuple[tuple[int, str], ...]
    excitations: tuple[tuple[int, str], ...]
    kind: str = "receptance"
    coherence: np.ndarray | None = None
    source: str | None = None

    def __post_init__(self):
        src = None if self.source is None else str(self.source)
        object.__setattr__(self, "source", src)

        def fail(message, field=None):
            raise InputError(message, source=src, field=field)

        sensors = _points(self.sensors, "sensors", fail)
        excitations = _points(self.excitations, "excitations", fail)
        object.__setattr__(self, "sensors", sensors)
        object.__setattr__(self, "excitations", excitations)
        if self.kind not in FRF_KINDS:
            fail(f"must be one of {', '.join(FRF_KINDS)}, got {self.kind!r}", "kind")

        f = np.asarray(self.frequencies_hz)
        if f.ndim != 1 or not np.issubdtype(f.dtype, np.number) or np.iscomplexobj(f):
            fail(f"must be a real vector, got {f.dtype} of shape {f.shape}", "frequencies_hz")
        f = f.astype(np.float64)
        if f.size < 16:
            fail(f"{f.size} spectral lines; at least 16 are needed", "frequencies_hz")
        bad = np.flatnonzero(~np.isfinite(f))
        if bad.size:
            fail(f"line {bad[0]} is {f[bad[0]]}, not a finite number", "frequencies_hz")
        if f[0] < 0.0:
            fail(f"frequencies must be >= 0, got {f[0]}", "frequencies_hz")
        step = np.diff(f)
        if np.any(step <= 0.0):
            k = int(np.flatnonzero(step <= 0.0)[0])
            fail(f"not increasing at line {k + 1} ({f[k]} then {f[k + 1]})", "frequencies_hz")
        if np.max(np.abs(step - step.mean())) > _UNIFORM_RTOL * step.mean():
            _, lsq_step, dev = least_squares_grid(f)
            k = int(np.argmax(np.abs(dev)))
            fail(f"lines are not evenly spaced: line {k} ({f[k]:g} Hz) is {abs(dev[k]):.3g} Hz off the least-squares "
                 f"uniform grid (step {lsq_step:.6g} Hz; the identification needs a uniform grid)", "frequencies_hz")
        object.__setattr__(self, "frequencies_hz", _frozen(f, np.float64))

        h = np.asarray(self.frf)
        shape = (len(sensors), len(excitations), f.size)
        if not np.issubdtype(h.dtype, np.number):
            fail(f"must be complex numbers, got {h.dtype}", "frf")
        if h.shape != shape:
            fail(f"shape {h.shape} does not match (sensors, excitations, lines) = {shape}", "frf")
        bad = np.argwhere(~np.isfinite(h))
        if bad.size:
            o, i, n = bad[0]
            fail(f"value at sensor {o}, excitation {i}, line {n} ({f[n]:g} Hz) is not finite", "frf")
        if not np.any(h):
            fail("every FRF is zero", "frf")
        object.__setattr__(self, "frf", _frozen(h, np.complex128))

        if self.coherence is not None:
            c = np.asarray(self.coherence)
            if c.shape != shape or np.iscomplexobj(c) or not np.issubdtype(c.dtype, np.number):
                fail(f"must be real with shape {shape}, got {c.dtype} {c.shape}", "coherence")
            c = c.astype(np.float64)
            if not np.all(np.isfinite(c)) or np.any(c < 0.0) or np.any(c > 1.0 + 1e-9):
                fail("values must be finite numbers in [0, 1]", "coherence")
            object.__setattr__(self, "coherence", _frozen(np.clip(c, 0.0, 1.0), np.float64))

    @property
    def n_lines(self) -> int:
        return int(self.frequencies_hz.size)

    def receptance(self) -> np.ndarray:
        """`(out, in, line)` receptance, m/N; a line at 0 Hz of a mobility or accelerance is set to 0."""
        w = 2.0 * np.pi * self.frequencies_hz
        if self.kind == "receptance":
            return np.array(self.frf)
        with np.errstate(divide="ignore", invalid="ignore"):
            factor = 1.0 / (1j * w) if self.kind == "mobility" else -1.0 / w**2
        factor = np.where(w > 0.0, factor, 0.0)
        return self.frf * factor[None, None, :]

    def driving_points(self) -> list[tuple[int, int]]:
        """`(sensor, excitation)` index pairs measured at the same point and direction."""
        where = {s: k for k, s in enumerate(self.sensors)}
        return [(where[e], i) for i, e in enumerate(self.excitations) if e in where]

    def check_band(self, f_min: float, f_max: float, field: str = "--band") -> np.ndarray:
        """Indices of the lines in `[f_min, f_max]`; an `InputError` when the band is not inside the data."""
        f = self.frequencies_hz
        if not (np.isfinite(f_min) and np.isfinite(f_max)) or f_min < 0 or f_max <= f_min:
            raise InputError(f"needs 0 <= FMIN < FMAX, got {f_min:g} {f_max:g}", source="argument", field=field)
        if f_min < f[0] - 1e-9 * f[-1] or f_max > f[-1] * (1 + 1e-9):
            raise InputError(
                f"band {f_min:g}-{f_max:g} Hz is outside the data ({f[0]:g}-{f[-1]:g} Hz)",
                source=self.source, field=field,
            )
        idx = np.flatnonzero((f >= f_min) & (f <= f_max))
        if idx.size < 16:
            raise InputError(f"band {f_min:g}-{f_max:g} Hz holds {idx.size} lines; at least 16 are needed",
                             source=self.source, field=field)
        return idx
