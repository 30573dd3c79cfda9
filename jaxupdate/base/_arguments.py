"""Checks of numeric arguments, shared by the library and the command line.

A tolerance of 1 gives a NaN quantile and a selection that never stops, a
tolerance of 0 an infinite one: every numeric argument is checked where it
enters, with the one-line refusal naming it (`InputError`, source
`"argument"`).
"""

from __future__ import annotations

import math
import numbers

from ._errors import InputError, excerpt


def _number(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(float(value)):
        raise InputError(f"expected a finite number, got {excerpt(value)}", source="argument", field=name)
    return float(value)


def open_fraction(value, name: str) -> float:
    """`value` as a float in the open interval (0, 1), else a refusal naming `name`."""
    x = _number(value, name)
    if not 0.0 < x < 1.0:
        raise InputError(f"expected a number strictly between 0 and 1, got {excerpt(value)}", source="argument", field=name)
    return x


def fraction(value, name: str) -> float:
    """`value` as a float in [0, 1], else a refusal naming `name`."""
    x = _number(value, name)
    if not 0.0 <= x <= 1.0:
        raise InputError(f"expected a number in [0, 1], got {excerpt(value)}", source="argument", field=name)
    return x


def positive(value, name: str) -> float:
    """`value` as a float > 0, else a refusal naming `name`."""
    x = _number(value, name)
    if not x > 0.0:
        raise InputError(f"expected a positive number, got {excerpt(value)}", source="argument", field=name)
    return x


def count(value, name: str, *, minimum: int = 1) -> int:
    """`value` as an int >= `minimum`, else a refusal naming `name`."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or int(value) < minimum:
        raise InputError(f"expected an integer >= {minimum}, got {excerpt(value)}", source="argument", field=name)
    return int(value)
