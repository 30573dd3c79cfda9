"""Poles at increasing model orders (LSCF, through sdypy-EMA) and the stabilization diagram.

The least-squares complex frequency-domain estimator (LSCF; Guillaume et al.,
"A poly-reference implementation of the least-squares complex frequency-domain
estimator", IMAC XXI, 2003; Verboven, PhD thesis, VUB, 2002) fits one common
denominator to every FRF of the band for a rising polynomial order and returns
its roots. sdypy-EMA (`sdypy.EMA.Model.get_poles(method="lscf")`) implements
it; this module only calls it and reads `Model.all_poles`.

**The automatic rule** (stated to the user by `SELECTION_RULE`): a pole is
physical when its damping ratio is in (0, `max_damping`) and its frequency in
the band; it is *stable* at order n when order n - 1 has a physical pole within
`freq_tol` in frequency and `damping_tol` (relative) in damping (the classical
stabilization test, Peeters et al., "The PolyMAX frequency-domain method",
Shock Vib. 11, 2004). Stable poles are grouped into columns, from the highest
order down, each pole joining the nearest column within `freq_tol` that has no
pole of its order yet; a column with stable poles at `min_fraction` or more of
the orders is a mode, and its pole nearest the column's median frequency is
the mode's starting estimate.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from ..base._errors import InputError

SELECTION_RULE = (
    "LSCF orders 1..{max_order}; a pole is stable when the previous order has one within "
    "{freq_pct:g} % in frequency and {damp_pct:g} % in damping ratio (0 < zeta < {zmax:g}); "
    "a mode is a column of stable poles present at >= {frac_pct:g} % of the orders"
)


@dataclasses.dataclass(frozen=True)
class Stabilization:
    """Poles of every model order and the columns of stable poles.

    **Fields:**

    - `orders`: `(order,)` model orders (number of complex-conjugate pole pairs sought).
    - `poles`: per order, the physical poles (positive imaginary part), complex rad/s.
    - `stable`: per order, a boolean per pole.
    - `columns`: per column of stable poles, `(order index, pole index)` pairs.
    - `modes`: indices into `columns` of the columns taken as modes, by frequency.
    - `rule`: the selection rule in words.
    """

    orders: np.ndarray
    poles: list[np.ndarray]
    stable: list[np.ndarray]
    columns: list[list[tuple[int, int]]]
    modes: list[int]
    rule: str

    def column_poles(self, c: int) -> np.ndarray:
        return np.array([self.poles[k][j] for k, j in self.columns[c]])

    def column_frequency_hz(self, c: int) -> float:
        return float(np.median(np.abs(self.column_poles(c)))) / (2 * np.pi)

    def start_pole(self, c: int) -> complex:
        """The column's pole nearest its median frequency."""
        p = self.column_poles(c)
        f = np.abs(p)
        return complex(p[np.argmin(np.abs(f - np.median(f)))])


def lscf_poles(freq_hz: np.ndarray, rows: np.ndarray, f_min: float, max_order: int) -> list[np.ndarray]:
    """All LSCF poles for orders 1..`max_order` (sdypy-EMA), from receptance `rows` `(row, line)`.

    `freq_hz` runs from the band's bottom line (or 0) to its top line; sdypy
    zero-pads the lines below the first and fits from `f_min` up.
    """
    from sdypy import EMA

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        # `upper` just above the top line keeps it (sdypy cuts before the nearest line).
        top = freq_hz[-1] + 0.5 * (freq_hz[1] - freq_hz[0])
        model = EMA.Model(frf=rows, freq=np.concatenate([freq_hz, [top]]), lower=f_min, upper=top,
                          pol_order_high=int(max_order), frf_form="receptance")
        model.get_poles(method="lscf", show_progress=False)
    return [np.asarray(p, dtype=complex) for p in model.all_poles]


def _physical(p: np.ndarray, f_min: float, f_max: float, max_damping: float) -> np.ndarray:
    p = p[np.isfinite(p) & (p.imag > 0)]
    wn = np.abs(p)
    zeta = -p.real / np.where(wn > 0, wn, 1.0)
    f = wn / (2 * np.pi)
    keep = (zeta > 0) & (zeta < max_damping) & (f >= f_min) & (f <= f_max)
    return np.sort_complex(p[keep])


def stabilization(
    all_poles: list[np.ndarray],
    f_min: float,
    f_max: float,
    *,
    freq_tol: float = 0.005,
    damping_tol: float = 0.25,
    max_damping: float = 0.2,
    min_fraction: float = 0.3,
) -> Stabilization:
    """Stability of every pole and the columns of stable poles (the module's rule)."""
    poles = [_physical(np.asarray(p), f_min, f_max, max_damping) for p in all_poles]
    stable = []
    for k, p in enumerate(poles):
        flags = np.zeros(p.size, dtype=bool)
        if k > 0 and p.size and poles[k - 1].size:
            q = poles[k - 1]
            fp, fq = np.abs(p)[:, None], np.abs(q)[None, :]
            zp, zq = -p.real[:, None] / fp, -q.real[None, :] / fq
            close_f = np.abs(fp - fq) <= freq_tol * fq
            close_z = np.abs(zp - zq) <= damping_tol * zq
            flags = np.any(close_f & close_z, axis=1)
        stable.append(flags)

    columns: list[list[tuple[int, int]]] = []
    centre: list[float] = []
    for k in range(len(poles) - 1, -1, -1):
        taken: set[int] = set()
        for j in np.flatnonzero(stable[k]):
            f = abs(poles[k][j])
            best, gap = None, freq_tol
            for c, fc in enumerate(centre):
                d = abs(f - fc) / fc
                if d <= gap and c not in taken and all(kk != k for kk, _ in columns[c]):
                    best, gap = c, d
            if best is None:
                columns.append([(k, int(j))])
                centre.append(f)
                best = len(columns) - 1
            else:
                columns[best].append((k, int(j)))
                centre[best] = float(np.median([abs(poles[kk][jj]) for kk, jj in columns[best]]))
            taken.add(best)
    need = max(3, int(np.ceil(min_fraction * len(poles))))
    modes = [c for c in range(len(columns)) if len(columns[c]) >= need]
    modes.sort(key=lambda c: centre[c])
    rule = SELECTION_RULE.format(max_order=len(poles), freq_pct=100 * freq_tol, damp_pct=100 * damping_tol,
                                 zmax=max_damping, frac_pct=100 * min_fraction)
    return Stabilization(np.arange(1, len(poles) + 1), poles, stable, columns, modes, rule)


def pick_columns(stab: Stabilization, picks_hz, source: str | None, tol: float = 0.02) -> Stabilization:
    """The columns nearest the frequencies `picks_hz` (any column, however short), in the order given.

    An `InputError` on `--pick` when no column lies within `tol` (relative) of a frequency.
    """
    chosen = []
    for k, fp in enumerate(picks_hz):
        cand = [(abs(stab.column_frequency_hz(c) - fp) / fp, -len(stab.columns[c]), c) for c in range(len(stab.columns))]
        cand = [x for x in cand if x[0] <= tol]
        if not cand:
            raise InputError(f"no stable pole within {100 * tol:g} % of {fp:g} Hz", source=source, field=f"--pick[{k}]")
        c = min(cand)[2]
        if c in chosen:
            raise InputError(f"{fp:g} Hz picks the same pole column as another frequency", source=source, field=f"--pick[{k}]")
        chosen.append(c)
    rule = f"poles picked by the user nearest {', '.join(f'{f:g}' for f in picks_hz)} Hz; " + stab.rule.split(";")[1].strip()
    return dataclasses.replace(stab, modes=chosen, rule=rule)
