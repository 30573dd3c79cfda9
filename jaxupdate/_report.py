"""The HTML report of an update run: one page, PNG figures beside it, readable without the terminal.

`write_report` takes plain data (tables as lists of dicts, arrays) so that it
can be fed by any workflow; the page and its figures are built in a temporary
folder and moved into place at the end, so a failed run leaves no half report.
"""

from __future__ import annotations

import dataclasses
import html
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from . import _plots
from ._errors import InputError


@dataclasses.dataclass
class ReportData:
    """What the report shows. Optional parts are left out of the page when `None`."""

    title: str
    summary: list[str]
    selected: list[dict]
    before_pairs: list[dict]
    after_pairs: list[dict]
    mac_before: np.ndarray
    mac_after: np.ndarray
    held_out: list[int] = dataclasses.field(default_factory=list)
    not_in_fit: list[int] = dataclasses.field(default_factory=list)
    path_names: list[str] | None = None
    path_values: np.ndarray | None = None
    path_label: str = "criterion"
    true_names: set[str] = dataclasses.field(default_factory=set)
    fuzzy_cuts: dict[str, np.ndarray] | None = None
    alphas: np.ndarray | None = None
    frf_hz: np.ndarray | None = None
    frf_curves: dict[str, np.ndarray] | None = None
    frf_title: str = ""
    spec: object | None = None
    highlight: dict[str, str] = dataclasses.field(default_factory=dict)
    highlight_nodes: dict[int, str] = dataclasses.field(default_factory=dict)
    #: Figures only some runs have (FRF input: `_frf_workflow`): `(file, heading, caption, draw(path))`.
    extra_figures: list = dataclasses.field(default_factory=list)


def _table(rows: list[dict], columns: list[tuple[str, str, str]]) -> str:
    head = "".join(f"<th>{html.escape(title)}</th>" for _, title, _ in columns)
    body = []
    for r in rows:
        cells = []
        for key, _, fmt in columns:
            v = r.get(key, "")
            cells.append(f"<td>{html.escape(format(v, fmt) if isinstance(v, (int, float)) and fmt else str(v))}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><tr>{head}</tr>{''.join(body)}</table>"


_PAIR_COLUMNS = [
    ("pair", "test-model", ""),
    ("f_test_hz", "f test Hz", ".2f"),
    ("f_model_hz", "f model Hz", ".2f"),
    ("frequency_error_pct", "freq. error %", "+.2f"),
    ("mac", "MAC", ".4f"),
    ("shape_error_pct", "Err_ev %", ".2f"),
    ("use", "used in fit", ""),
]


def _pairs(rows, held_out, not_in_fit=()):
    def use(t):
        return "held out" if t in held_out else ("not in fit" if t in not_in_fit else "yes")

    return [{**r, "pair": f"{r['test']}-{r['model']}", "use": use(r["test"])} for r in rows]


def _alternative_lines(selected: list[dict]) -> list[str]:
    """One sentence per parameter with equally good alternatives: the data point to a region, not one place."""
    out = []
    for r in selected:
        alts = [a["name"] for a in r.get("alternatives", [])]
        if alts:
            out.append(f"{r['name']}, or {' or '.join(alts)}: the data cannot tell (refitted in its place, "
                       "each explains the data within the chi2(1) quantile of the pick).")
    return out


def _figures(folder: Path, data: ReportData) -> list[tuple[str, str, str]]:
    """Draw every figure the data allow; returns `(file, heading, caption)`."""
    figs = []
    _plots.mac_matrices(folder / "mac.png", {"MAC before": data.mac_before, "MAC after": data.mac_after})
    figs.append(("mac.png", "MAC matrices", "Test modes (rows) against model modes (columns), before and after updating."))
    keys = sorted({r["test"] for r in data.before_pairs} | {r["test"] for r in data.after_pairs})
    before = {r["test"]: r["frequency_error_pct"] for r in data.before_pairs}
    after = {r["test"]: r["frequency_error_pct"] for r in data.after_pairs}
    labels = [str(k) for k in keys]
    _plots.frequency_errors(
        folder / "frequency_errors.png",
        labels,
        {"before": np.array([before.get(k, np.nan) for k in keys]), "after": np.array([after.get(k, np.nan) for k in keys])},
        held_out={str(k) for k in data.held_out},
    )
    figs.append(("frequency_errors.png", "Frequency errors", "Absolute frequency error per test mode; * marks modes held out of the fit."))
    if data.after_pairs:
        _plots.per_mode_comparison(
            folder / "per_mode.png",
            [f"{r['test']}-{r['model']}" for r in data.after_pairs],
            [1 - r["mac"] for r in data.after_pairs],
            [r["frequency_error_pct"] for r in data.after_pairs],
            [r["shape_error_pct"] for r in data.after_pairs],
            "after updating: per mode",
        )
        figs.append(("per_mode.png", "Per-mode comparison", "1 - MAC, frequency error and shape error per pair after updating (the paper's Figs. 11-12)."))
    if data.frf_curves:
        _plots.frf_overlay(folder / "frf.png", data.frf_hz, data.frf_curves, data.frf_title)
        figs.append(("frf.png", "Frequency response", f"{data.frf_title}, modal superposition with 1 % damping."))
    if data.path_values is not None and len(data.path_values):
        _plots.selection_path(folder / "selection.png", data.path_names, np.asarray(data.path_values), data.path_label, data.true_names)
        figs.append(("selection.png", "Selection path", f"{data.path_label} after each selected parameter."))
    if data.fuzzy_cuts:
        _plots.membership_triangles(folder / "fuzzy.png", data.fuzzy_cuts, np.asarray(data.alphas))
        figs.append(("fuzzy.png", "Fuzzy corrections", "Membership functions of the selected corrections (alpha-cuts)."))
    if data.spec is not None:
        _plots.frame_drawing(folder / "frame.png", data.spec, data.highlight, data.highlight_nodes, "localized subdomains (red) and extensions (orange)")
        figs.append(("frame.png", "Where the model was changed", "Subdomains and model extensions selected by the localization."))
    for file, heading, caption, draw in data.extra_figures:
        draw(folder / file)
        figs.append((file, heading, caption))
    return figs


_CSS = """body{font-family:sans-serif;max-width:960px;margin:2em auto;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.5em}td,th{border:1px solid #ccc;padding:2px 8px;text-align:right}
th{background:#eee}img{max-width:100%;border:1px solid #ddd}h2{margin-top:1.6em}"""


def write_report(folder, data: ReportData, inputs=()) -> Path:
    """Write `index.html` and its PNG figures into `folder` (created; files in it replaced).

    **Returns:** the path of `index.html`.
    """
    folder = Path(folder)
    for src in inputs:
        if src is not None and Path(src).resolve().parent == folder.resolve() and Path(src).name == "index.html":
            raise InputError("refusing to overwrite an input file", source=str(folder), field="--report")
    if folder.exists() and not folder.is_dir():
        raise InputError("exists and is not a folder", source=str(folder), field="--report")
    parent = folder.resolve().parent
    if not parent.is_dir():
        raise InputError("parent folder does not exist", source=str(folder), field="--report")
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=parent))
    try:
        figs = _figures(tmp, data)
        parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(data.title)}</title>",
                 f"<style>{_CSS}</style></head><body><h1>{html.escape(data.title)}</h1>"]
        parts += [f"<p>{html.escape(line)}</p>" for line in data.summary]
        if data.selected:
            parts.append("<h2>Identified parameters</h2>")
            rows = [{**r, "equally_good": ", ".join(a["name"] for a in r.get("alternatives", [])) or "-"} for r in data.selected]
            parts.append(_table(rows, [("name", "parameter", ""), ("value", "value", ".6g"), ("std", "standard deviation", ".3g"),
                                       ("unit", "unit", ""), ("equally_good", "equally good alternatives", "")]))
            parts += [f"<p>{html.escape(line)}</p>" for line in _alternative_lines(data.selected)]
        parts.append("<h2>Correlation before updating</h2>" + _table(_pairs(data.before_pairs, data.held_out, data.not_in_fit), _PAIR_COLUMNS))
        parts.append("<h2>Correlation after updating</h2>" + _table(_pairs(data.after_pairs, data.held_out, data.not_in_fit), _PAIR_COLUMNS))
        for file, heading, caption in figs:
            parts.append(f"<h2>{html.escape(heading)}</h2><p>{html.escape(caption)}</p><img src='{file}' alt='{html.escape(heading)}'>")
        parts.append("</body></html>")
        (tmp / "index.html").write_text("\n".join(parts), encoding="utf-8")
        folder.mkdir(exist_ok=True)
        for f in tmp.iterdir():
            os.replace(f, folder / f.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return folder / "index.html"
