"""The uniform frequency grid behind printed abscissae (Universal File dataset 58, "uneven" spacing).

A dataset 58 whose abscissa spacing is flagged uneven (record 7, field 3 = 0)
prints every abscissa beside its ordinate, as `E13.5` in each ASCII form of
the dataset (record 12's table of formats): 6 significant digits from a C
writer such as pyuff (`1.66667e+01`), 5 from Fortran (`0.16667E+02`). A grid
that was uniform before printing then steps with a jitter of up to one unit
in the last digit over the step (0.2 % for 3001 lines to 100 Hz written by
pyuff), far above `MeasuredFRF`'s 1e-4 of a step, while the LSCF model needs
the uniform grid. `uniform_grid` finds it, in this order:

1. the printed precision: the most significant digits any line needs
   (shortest round-trip form of the parsed value; 17 for binary doubles), so
   each line stands for the interval of half a unit in its last digit;
2. the start: the simplest number (fraction of smallest denominator) that
   rounds to the first line; the step: the simplest number in the interval of
   steps for which every line of `start + k step` rounds to its printed value.
   Analyzer grids are `f0 + k fs/N`, simple fractions, so this gives them
   back exactly (1/3, 1/320, 75/64 Hz: to the last bit), and whatever it
   gives rounds to every line of the file;
3. when no such step exists (lines scattered by more than their rounding),
   the least-squares step from that start, when every line is within
   `min(2 units of the last digit of the largest line, step / 4)` of the
   grid: the rounding (half a unit) plus the fitted step's own error (at
   most 3/2 of a half unit at the last line) is below 2 units, and step / 4
   keeps a missing line (half a step off) from passing on a long grid. The
   start stays the first line's (an intercept fitted freely could fall below
   a line printed as 0 Hz).

A grid that is not uniform (a `geomspace`, a gap, a glued band) is refused,
naming the largest deviation from that least-squares grid in Hz; it is not
resampled: the ordinates were measured at the printed lines, and
interpolating them onto a uniform grid would make up values between them.
"""

from __future__ import annotations

import dataclasses
import math
from fractions import Fraction

import numpy as np

# Below any printed digit and above the rounding of start + k * step in doubles.
_FLOOR_RTOL = 1e-12


@dataclasses.dataclass(frozen=True)
class UniformGrid:
    """The uniform grid found behind printed lines.

    - `lines`: `(line,)` Hz, `start + k step`.
    - `start`, `step`: Hz.
    - `digits`: significant digits the lines were printed with.
    - `jitter`: largest `|printed step / step - 1|`.
    - `exact`: whether every line rounds to its printed value (rule 2), else the least-squares step (rule 3).
    - `deviation_hz`: largest `|printed - line|`.
    - `step_fraction`: `(p, q)` with `step = p / q` when rule 2 found it.
    """

    lines: np.ndarray
    start: float
    step: float
    digits: int
    jitter: float
    exact: bool
    deviation_hz: float
    step_fraction: tuple[int, int] | None = None

    def describe(self) -> str:
        """One phrase: what was done, for the reader's note."""
        how = ("the simplest uniform grid that rounds to every printed line" if self.exact
               else f"the least-squares step, largest deviation {self.deviation_hz:.3g} Hz")
        step = f"{self.step:.10g}"
        if self.step_fraction is not None and self.step_fraction[1] != 1 and len(step) > 8:
            step += f" (= {self.step_fraction[0]}/{self.step_fraction[1]})"
        return (f"{self.lines.size} lines printed to {self.digits} significant digits (steps jitter by up to "
                f"{100 * self.jitter:.2g} %) re-snapped to {self.start:.10g} + k * {step} Hz, {how}")


def _simplest_between(lo: Fraction, hi: Fraction) -> Fraction:
    """The fraction of smallest denominator in `[lo, hi]` (continued fractions, Stern-Brocot)."""
    if lo <= 0 <= hi:
        return Fraction(0)
    if hi < 0:
        return -_simplest_between(-hi, -lo)
    whole = math.ceil(lo)
    if whole <= hi:
        return Fraction(whole)
    whole -= 1  # lo and hi lie in (whole, whole + 1)
    return whole + 1 / _simplest_between(1 / (hi - whole), 1 / (lo - whole))


def _digits(x: np.ndarray) -> int:
    """Significant digits of the longest shortest-round-trip form among the nonzero values."""
    out = 1
    for v in x[x != 0.0]:
        mantissa = np.format_float_scientific(abs(float(v)), unique=True).split("e")[0]
        out = max(out, len(mantissa.replace(".", "")))
    return min(out, 17)


def _half_units(x: np.ndarray, digits: int) -> np.ndarray:
    ax = np.abs(x)
    exponent = np.floor(np.log10(np.where(ax > 0.0, ax, 1.0)))
    return np.where(ax > 0.0, 0.5 * 10.0 ** (exponent - (digits - 1)), 0.0)


def uniform_grid(x, fail, field: str) -> UniformGrid | None:
    """The uniform grid that printed, increasing lines `x` (Hz) were rounded from (see the module).

    **Arguments:**

    - `x`: `(line,)` Hz as parsed from the file.
    - `fail`: `fail(message, field)` raises the reader's `InputError`.
    - `field`: the field named in a refusal, e.g. `dataset[3].x`.

    **Returns:**

    A `UniformGrid`; `None` when `x` is too short or not increasing (left for `MeasuredFRF` to refuse with its own
    words). A grid that is not uniform to its printed precision is refused through `fail`.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.size < 3 or not np.all(np.isfinite(x)) or np.any(np.diff(x) <= 0.0):
        return None
    n, top = x.size, float(np.max(np.abs(x)))
    k = np.arange(n)
    digits = _digits(x)
    half = _half_units(x, digits) + _FLOOR_RTOL * top

    a = _simplest_between(Fraction(x[0] - half[0]), Fraction(x[0] + half[0]))
    lo = float(np.max((x[1:] - half[1:] - float(a)) / k[1:]))
    hi = float(np.min((x[1:] + half[1:] - float(a)) / k[1:]))
    if lo <= hi:
        b = _simplest_between(Fraction(lo), Fraction(hi))
        lines = float(a) + k * b.numerator / b.denominator
        if np.all(np.abs(x - lines) <= half):
            return UniformGrid(lines, float(a), float(b), digits, _jitter(x, float(b)), True,
                               float(np.max(np.abs(x - lines))), (b.numerator, b.denominator))

    start = float(a)
    step = float(np.sum(k * (x - start)) / np.sum(k * k))
    dev = x - (start + step * k)
    unit = 2.0 * float(_half_units(np.array([top]), digits)[0])
    tol = min(2.0 * unit, 0.25 * step) + _FLOOR_RTOL * top
    worst = int(np.argmax(np.abs(dev)))
    if abs(dev[worst]) > tol:
        fail(f"lines are not evenly spaced to their printed precision ({digits} significant digits): line {worst} "
             f"({x[worst]:.6g} Hz) is {abs(dev[worst]):.3g} Hz off the least-squares uniform grid from line 0 "
             f"(step {step:.6g} Hz, allowed {tol:.3g} Hz); not resampled, the identification needs a uniform grid",
             field)
    lines = start + step * k
    return UniformGrid(lines, start, step, digits, _jitter(x, step), False, float(abs(dev[worst])))


def _jitter(x: np.ndarray, step: float) -> float:
    return float(np.max(np.abs(np.diff(x) / step - 1.0)))
