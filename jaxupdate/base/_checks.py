"""Plausibility checks on data that are valid but probably wrong: unit slips.

A frequency list in rad/s (or kHz) where Hz are expected is valid numbers, so
no reader can refuse it; set against the model's frequencies it stands out as
a ratio of about $2\\pi$ (or 1/1000) throughout. The check is a warning, not a refusal: a model may
really be that far off.
"""

from __future__ import annotations

import math

import numpy as np

#: Tolerance on the ratio test/model against 2 pi: a model error of up to 20 %.
RAD_PER_S_RTOL = 0.2
#: Rank shifts tried between the sorted lists (missed or extra test modes).
MAX_SHIFT = 2


def looks_like_factor(f_test, f_model, factor: float, *, rtol: float = RAD_PER_S_RTOL) -> bool:
    """Whether measured frequencies look like the model's in Hz times `factor` (a unit slip).

    Both lists are sorted and compared rank by rank, also with the ranks
    shifted by up to `MAX_SHIFT` (a test that missed the lowest modes, or has
    spurious extra ones). The slip is suspected when, for some shift, the
    measured frequencies divided by `factor` agree with the model's to within
    `rtol` (median of the ratios), and better than the frequencies as given
    agree for any shift. Empty, non-finite or non-positive inputs give `False`
    (other checks refuse them).
    """
    ft = np.sort(np.asarray(f_test, dtype=np.float64).ravel())
    fm = np.sort(np.asarray(f_model, dtype=np.float64).ravel())
    ft = ft[np.isfinite(ft) & (ft > 0.0)]
    fm = fm[np.isfinite(fm) & (fm > 0.0)]
    n = min(ft.size, fm.size)
    if n == 0:
        return False
    given, divided = math.inf, math.inf
    for shift in range(-MAX_SHIFT, MAX_SHIFT + 1):
        a, b = ft[max(0, -shift) :], fm[max(0, shift) :]
        m = min(a.size, b.size)
        if m == 0 or m < n - MAX_SHIFT:
            continue
        r = np.log(a[:m] / b[:m])
        given = min(given, float(np.median(np.abs(r))))
        divided = min(divided, float(np.median(np.abs(r - math.log(factor)))))
    return divided <= math.log1p(rtol) and divided < given


def looks_like_rad_per_s(f_test, f_model, *, rtol: float = RAD_PER_S_RTOL) -> bool:
    """Whether measured frequencies look like rad/s when set against the model's in Hz.

    `looks_like_factor` with the factor $2\\pi$: a correct model and test
    agree to tens of percent, and $2\\pi = 6.28$ is far beyond that.

    **Arguments:**

    - `f_test`: measured frequencies, as the file gives them (Hz expected).
    - `f_model`: the model's elastic frequencies in Hz.
    - `rtol`: accepted relative deviation of the ratio from $2\\pi$.

    **Returns:**

    `True` when the measured frequencies are probably in rad/s. Empty,
    non-finite or non-positive inputs give `False` (other checks refuse them).
    """
    return looks_like_factor(f_test, f_model, 2.0 * math.pi, rtol=rtol)


def looks_like_khz(f_test, f_model, *, rtol: float = RAD_PER_S_RTOL) -> bool:
    """Whether measured frequencies look like kHz (the model's in Hz over 1000); see `looks_like_factor`."""
    return looks_like_factor(f_test, f_model, 1e-3, rtol=rtol)


def rad_per_s_message(source: str | None) -> str:
    """The warning to give when `looks_like_rad_per_s` is true (one line, naming the file)."""
    where = f"{source}: " if source else ""
    return (
        f"{where}modes: the measured frequencies are about 2 pi times the model's: "
        "given in rad/s? frequency_hz must be in Hz"
    )


def unit_slip_message(f_test, f_model, source: str | None) -> str | None:
    """The warning for measured frequencies that look like rad/s or kHz, or `None`."""
    if looks_like_rad_per_s(f_test, f_model):
        return rad_per_s_message(source)
    if looks_like_khz(f_test, f_model):
        where = f"{source}: " if source else ""
        return (
            f"{where}modes: the measured frequencies are about 1/1000 of the model's: "
            "given in kHz? frequency_hz must be in Hz (read as Hz)"
        )
    return None
