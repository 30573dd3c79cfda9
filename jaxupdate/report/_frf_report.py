"""FRFs through the engine: the identification's table, and the FRF part of an update report.

Glue between `_identify` (FRFs -> modes), `_frac` (measured against model FRFs)
and the report (`_report.ReportData.extra_figures`, the hook for figures that
only some runs have).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..correlation._frac import frac, model_receptance
from ..data._frf_data import MeasuredFRF
from ..data._identify import INTERVAL_COVERAGE, IdentifiedModes
from ..base._tables import table


def identification_table(ident: IdentifiedModes) -> str:
    """The identified modes as a table for the terminal."""
    rows = []
    for j, f in enumerate(ident.frequencies_hz):
        c = ident.stabilization.modes[j]
        rows.append([
            j + 1, f"{f:.4f}", f"{ident.frequency_std_hz[j]:.2g}", f"{ident.frequency_pct[j]:.2g}",
            f"{100 * ident.damping[j]:.3f}", f"{100 * ident.damping_std[j]:.2g}", f"{ident.mpc[j]:.3f}",
            f"{ident.mpd_deg[j]:.1f}", f"{ident.shape_pct[j]:.2g}", len(ident.stabilization.columns[c]),
        ])
    title = (f"{len(rows)} modes identified in {ident.band_hz[0]:g}-{ident.band_hz[1]:g} Hz from {ident.source}; "
             f"+-frequency_pct is a {100 * INTERVAL_COVERAGE:.0f} % interval")
    return table(["mode", "f Hz", "std Hz", "freq %", "zeta %", "std %", "MPC", "MPD deg", "shape %", "orders"], rows, title=title)


def draw_stabilization(path, ident: IdentifiedModes, frf: MeasuredFRF) -> None:
    from ._frf_plots import stabilization_diagram

    idx = frf.check_band(*ident.band_hz)
    rows = frf.receptance()[:, :, idx].reshape(-1, idx.size)
    stabilization_diagram(path, ident.stabilization, frf.frequencies_hz[idx], rows, ident.frequencies_hz,
                          f"stabilization diagram, {ident.source}")


def frf_report(result, frf: MeasuredFRF, ident: IdentifiedModes) -> tuple[list, list[str], dict]:
    """Extra figures, summary lines and JSON of the FRF comparison before and after updating.

    **Returns:** `(extra_figures, summary, frac_json)`; `extra_figures` are
    `(file, heading, caption, draw)` for `ReportData.extra_figures`.
    """
    idx = frf.check_band(*ident.band_hz)
    idx = idx[frf.frequencies_hz[idx] > 0]
    f = frf.frequencies_hz[idx]
    h_x = frf.receptance()[:, :, idx]
    damping = {r["test"]: float(ident.damping[r["test"] - 1]) for r in result.after.pairs}
    mean_zeta = float(np.mean(ident.damping))
    curves, fracs = {"measured": h_x.reshape(-1, f.size)}, {}
    for name, corr in (("initial model", result.before), ("updated model", result.after)):
        h_a = model_receptance(result.model, corr, frf, f, damping, mean_zeta).reshape(-1, f.size)
        curves[name] = h_a
        fracs[name] = frac(curves["measured"], h_a)
    labels = [f"{s[0]}:{s[1]} / {e[0]}:{e[1]}" for s in frf.sensors for e in frf.excitations]
    shown = list(range(min(len(labels), 6)))
    sub = {k: v[shown] for k, v in curves.items()}

    def draw_frf(path):
        from ._frf_plots import frf_comparison

        frf_comparison(path, f, sub, [labels[r] for r in shown], {k: v[shown] for k, v in fracs.items()})

    figures = [
        ("stabilization.png", "Stabilization diagram", ident.stabilization.rule + ".", lambda p: draw_stabilization(p, ident, frf)),
        ("frf_measured.png", "Measured and model FRFs",
         f"Receptance (response / excitation), measured and by modal superposition of the initial and updated models; "
         f"FRAC per FRF in the legends{' (first 6 of ' + str(len(labels)) + ')' if len(labels) > 6 else ''}.", draw_frf),
    ]
    b, a = fracs["initial model"], fracs["updated model"]
    summary = [f"Measured FRFs {frf.source} ({len(labels)} FRFs, {ident.band_hz[0]:g}-{ident.band_hz[1]:g} Hz): "
               f"FRAC mean {b.mean():.3f} -> {a.mean():.3f}, smallest {b.min():.3f} -> {a.min():.3f} (initial -> updated)."]
    frac_json = [{"frf": lab, "frac_before": float(x), "frac_after": float(y)} for lab, x, y in zip(labels, b, a)]
    return figures, summary, frac_json


def with_frf_report(data, result, frf: MeasuredFRF, ident: IdentifiedModes):
    """`data` (a `ReportData`) with the FRF figures and summary added."""
    figures, summary, _ = frf_report(result, frf, ident)
    return dataclasses.replace(data, summary=list(data.summary) + summary,
                               extra_figures=list(data.extra_figures) + figures)
