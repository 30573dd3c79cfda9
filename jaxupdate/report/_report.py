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
from ..base._errors import InputError
from ..base._output import fmt as _fmt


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
    #: Figures only some runs have (FRF input: `_frf_report`): `(file, heading, caption, draw(path))`.
    extra_figures: list = dataclasses.field(default_factory=list)
    #: The opening block: `(heading, sentence)`; `None` shows `summary` there instead.
    story: list[tuple[str, str]] | None = None
    #: Identified values flagged as implausible: `{"name", "value", "why"}` (`_story.implausible`).
    flags: list[dict] = dataclasses.field(default_factory=list)
    #: Warnings by kind (`_story.group_warnings`); "collinear candidates" holds name lists.
    warning_groups: list[tuple[str, list[str]]] = dataclasses.field(default_factory=list)
    #: Frame drawing of the changes: subdomain -> (relative change, label); node -> [(kind, label)].
    changes: dict[str, tuple[float, str]] | None = None
    extensions: dict[int, list[tuple[str, str]]] = dataclasses.field(default_factory=dict)
    alternatives: set[str] = dataclasses.field(default_factory=set)
    #: Paired mode shapes at the sensors: `(title, test, model before, model after)`.
    mode_panels: list[tuple] | None = None
    sensor_labels: list[str] = dataclasses.field(default_factory=list)
    #: The receptance's unit (length per force of the model's units).
    frf_unit: str = "m/N"
    #: HTML blocks after the identified parameters (the posterior's tables: `_posterior_report`).
    sections: list[str] = dataclasses.field(default_factory=list)


def _table(rows: list[dict], columns: list[tuple[str, str, str]]) -> str:
    head = "".join(f"<th>{html.escape(title)}</th>" for _, title, _ in columns)
    body = []
    for r in rows:
        cells = []
        for key, _, fmt in columns:
            v = r.get(key, "")
            number = isinstance(v, (int, float)) and not isinstance(v, bool)
            if fmt and (v is None or number):
                text = _fmt(v, fmt)  # None, NaN, inf: "not determined"
                number = True
            else:
                text = str(v)
            # words read left to right; numbers and short codes line up on the right
            cls = " class='l'" if not number and len(text) > 24 else ""
            cells.append(f"<td{cls}>{html.escape(text)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<div class='wide'><table><tr>{head}</tr>{''.join(body)}</table></div>"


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


def _opening(data: ReportData) -> list[str]:
    """The summary block, the flags, the run's facts and the warnings grouped by kind (folded)."""
    esc = html.escape
    story = data.story if data.story is not None else [("", line) for line in data.summary]
    out = ["<div id='summary'><dl>"]
    out += [(f"<dt>{esc(h)}</dt>" if h else "") + f"<dd>{esc(s)}</dd>" for h, s in story]
    out.append("</dl></div>")
    if data.flags:
        out.append("<h2>Implausible identified values</h2>")
        out.append(_table(data.flags, [("name", "parameter", ""), ("value", "value", ".4g"), ("why", "why it is flagged", "")])
                   .replace("<tr><td>", "<tr class='flag'><td>"))
    if data.story is not None and data.summary:
        out.append("<details><summary>How the run went</summary>" + "".join(f"<p>{esc(s)}</p>" for s in data.summary) + "</details>")
    for kind, messages in data.warning_groups:
        head = f"Warnings: {kind} ({len(messages)})"
        if kind == "collinear candidates":
            body = _table([{"k": k + 1, "names": m} for k, m in enumerate(messages)],
                          [("k", "group", ""), ("names", "candidates the data cannot tell apart (a selection of one stands for its group)", "")])
        else:
            body = "<ul>" + "".join(f"<li>{esc(m)}</li>" for m in messages) + "</ul>"
        out.append(f"<details><summary>{esc(head)}</summary>{body}</details>")
    return out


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
    if data.spec is not None and data.changes is not None:
        _plots.frame_changes(folder / "changes.png", data.spec, data.changes, data.extensions, data.alternatives,
                             "identified changes")
        figs.append(("changes.png", "Where the model was changed",
                     "Subdomains coloured by the identified relative change (scale beside); model extensions as symbols; "
                     "dashed: alternatives the data cannot rule out."))
    if data.mode_panels:
        _plots.mode_shapes(folder / "shapes.png", data.mode_panels, data.sensor_labels)
        figs.append(("shapes.png", "Mode shapes of the paired modes",
                     "Test (dots) over the model before (dashed) and after (solid) updating, at the sensors, each model "
                     "shape scaled to the test's."))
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
        _plots.frf_overlay(folder / "frf.png", data.frf_hz, data.frf_curves, data.frf_title, data.frf_unit)
        figs.append(("frf.png", "Frequency response", f"{data.frf_title}, modal superposition with 1 % damping."))
    if data.path_values is not None and len(data.path_values):
        _plots.selection_path(folder / "selection.png", data.path_names, np.asarray(data.path_values), data.path_label, data.true_names)
        figs.append(("selection.png", "Selection path", f"{data.path_label} after each selected parameter."))
    if data.fuzzy_cuts:
        _plots.membership_triangles(folder / "fuzzy.png", data.fuzzy_cuts, np.asarray(data.alphas))
        figs.append(("fuzzy.png", "Fuzzy corrections", "Membership functions of the selected corrections (alpha-cuts)."))
    if data.spec is not None and data.changes is None:
        _plots.frame_drawing(folder / "frame.png", data.spec, data.highlight, data.highlight_nodes, "localized subdomains (red) and extensions (orange)")
        figs.append(("frame.png", "Where the model was changed", "Subdomains and model extensions selected by the localization."))
    for file, heading, caption, draw in data.extra_figures:
        draw(folder / file)
        figs.append((file, heading, caption))
    return figs


_CSS = """body{font-family:system-ui,sans-serif;max-width:960px;margin:1.5em auto;padding:0 12px;color:#222;line-height:1.4}
h1{font-size:1.5em;overflow-wrap:anywhere}h2{margin-top:1.6em;font-size:1.2em}
.wide{overflow-x:auto;max-width:100%}table{border-collapse:collapse;margin:0.5em 0 1.2em}
td,th{border:1px solid #ccc;padding:2px 8px;text-align:right}th{background:#eee}td.l,th.l{text-align:left}
img{max-width:100%;height:auto;border:1px solid #ddd}p,li,dd{overflow-wrap:anywhere}
#summary{background:#f4f7fb;border-left:4px solid #2b6cb0;padding:0.6em 1em;margin:1em 0}
#summary dt{font-weight:600;margin-top:0.4em}#summary dd{margin:0 0 0 1em}
.flag{background:#fff4e5}details{margin:0.4em 0}summary{cursor:pointer;font-weight:600}"""


#: The file that marks a folder as written by `write_report`: a report is
#: written only into a new or empty folder or one that holds this marker, so a
#: user's own `index.html` is never overwritten. It lists the files of the
#: report, so that a new report removes the figures of the last one.
MARKER = ".jaxupdate-report"


def _umask() -> int:
    mask = os.umask(0o022)  # read by setting it; set straight back
    os.umask(mask)
    return mask


def check_report_folder(folder) -> list[str]:
    """Refuse a report folder that is not new, empty or marked; the files of the last report there."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise InputError("exists and is not a folder", source=str(folder), field="--report")
    parent = folder.resolve().parent
    if not parent.is_dir():
        raise InputError("parent folder does not exist", source=str(folder), field="--report")
    if not folder.exists():
        return []
    marker = folder / MARKER
    if marker.is_file():
        return [line for line in marker.read_text(encoding="utf-8").splitlines() if line and "/" not in line]
    if any(folder.iterdir()):
        raise InputError(
            f"the folder holds files not written by jaxupdate (no {MARKER} marker); write the report into a new "
            "or empty folder",
            source=str(folder),
            field="--report",
        )
    return []


def write_report(folder, data: ReportData, inputs=()) -> Path:
    """Write `index.html` and its PNG figures into `folder`.

    The folder must be new, empty, or one `write_report` wrote before (it
    holds the `MARKER` file); the files of that earlier report are replaced
    and its figures that the new one lacks removed. Files and folder get the
    modes the user's umask asks for.

    **Returns:** the path of `index.html`.
    """
    folder = Path(folder)
    for src in inputs:
        if src is not None and Path(src).resolve().parent == folder.resolve() and Path(src).name == "index.html":
            raise InputError("refusing to overwrite an input file", source=str(folder), field="--report")
    previous = check_report_folder(folder)
    parent = folder.resolve().parent
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=parent))
    try:
        figs = _figures(tmp, data)
        parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(data.title)}</title>",
                 f"<style>{_CSS}</style></head><body><h1>{html.escape(data.title)}</h1>"]
        parts += _opening(data)
        if data.selected:
            flagged = {f["name"] for f in data.flags}
            rows = [{**r, "check": "flagged" if r["name"] in flagged else ""} for r in data.selected]
            parts.append("<h2>Identified parameters</h2>")
            rows = [{**r, "equally_good": ", ".join(a["name"] for a in r.get("alternatives", [])) or "-"} for r in rows]
            parts.append(_table(rows, [("name", "parameter", ""), ("value", "value", ".6g"), ("std", "standard deviation", ".3g"),
                                       ("unit", "unit", ""), ("std_note", "note", ""),
                                       ("equally_good", "equally good alternatives", ""), ("check", "check", "")]))
            parts += [f"<p>{html.escape(line)}</p>" for line in _alternative_lines(data.selected)]
        parts += data.sections
        parts.append("<h2>Correlation before updating</h2>" + _table(_pairs(data.before_pairs, data.held_out, data.not_in_fit), _PAIR_COLUMNS))
        parts.append("<h2>Correlation after updating</h2>" + _table(_pairs(data.after_pairs, data.held_out, data.not_in_fit), _PAIR_COLUMNS))
        for file, heading, caption in figs:
            parts.append(f"<h2>{html.escape(heading)}</h2><p>{html.escape(caption)}</p><img src='{file}' alt='{html.escape(heading)}'>")
        parts.append("</body></html>")
        (tmp / "index.html").write_text("\n".join(parts), encoding="utf-8")
        names = sorted(f.name for f in tmp.iterdir())
        (tmp / MARKER).write_text("\n".join(names) + "\n", encoding="utf-8")
        mode = 0o666 & ~_umask()
        folder.mkdir(exist_ok=True)
        for f in tmp.iterdir():
            os.chmod(f, mode)
            os.replace(f, folder / f.name)
        for name in set(previous) - set(names) - {MARKER}:
            (folder / name).unlink(missing_ok=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return folder / "index.html"
