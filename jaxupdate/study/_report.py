"""A study's table, summary and report: plain data in, rows, dicts and file contents out.

`table_rows` flattens the per-realization records (`_study.run_realization`)
into CSV rows; `summarize` counts how often each parameter is named, the
spread of each identified value and, where the truth is known, how often the
localization names it; `report_files` draws the figures and the HTML page as
`{file name: bytes}` for the file layer to write (atomically).
"""

from __future__ import annotations

import html
import io
import math

import numpy as np

_GAIN_KEYS = (
    ("before_used", "max_abs_frequency_error_pct"), ("after_used", "max_abs_frequency_error_pct"),
    ("before_used", "min_mac"), ("after_used", "min_mac"),
    ("before_held_out", "max_abs_frequency_error_pct"), ("after_held_out", "max_abs_frequency_error_pct"),
    ("before_held_out", "min_mac"), ("after_held_out", "min_mac"),
)


def _gain(rec, group, key):
    g = (rec.get("gain") or {}).get(group) or {}
    v = g.get(key)
    return float("nan") if v is None else float(v)


def table_rows(records: list[dict]) -> tuple[list[str], list[list]]:
    """`(header, rows)` of the study table: one row per realization, one value and std column per parameter named."""
    names = sorted({s["name"] for r in records for s in r.get("selected", [])})
    header = ["id", "seed", "status", "selected", "truth", "exact", "true_named", "false_named"]
    header += [f"{g}.{k}" for g, k in _GAIN_KEYS] + ["chi2", "time_s", "worker", "error"]
    header += [c for n in names for c in (f"value:{n}", f"std:{n}")]
    rows = []
    for r in records:
        sel = {s["name"]: s for s in r.get("selected", [])}
        score = r.get("score") or {}
        row = [r["id"], r["seed"], r["status"], " ".join(s["name"] for s in r.get("selected", [])),
               " ".join(t["name"] for t in (r.get("truth") or [])), score.get("exact", ""), score.get("true_named", ""),
               score.get("false_named", "")]
        row += [_gain(r, g, k) for g, k in _GAIN_KEYS]
        row += [r.get("chi2", ""), r.get("time_s", ""), r.get("worker", ""), r.get("error", "")]
        for n in names:
            row += [sel[n]["value"], sel[n]["std"]] if n in sel else ["", ""]
        rows.append(row)
    return header, rows


def _stats(xs) -> dict:
    a = np.asarray([x for x in xs if x is not None and math.isfinite(x)], dtype=np.float64)
    if a.size == 0:
        return {"n": 0}
    return {"n": int(a.size), "mean": float(a.mean()), "std": float(a.std(ddof=1)) if a.size > 1 else 0.0,
            "min": float(a.min()), "median": float(np.median(a)), "max": float(a.max())}


def summarize(records: list[dict]) -> dict:
    """The study's summary (JSON-ready): counts, per-parameter spread, localization rates, errors, times."""
    done = [r for r in records if r["status"] == "done"]
    n = len(done)
    named: dict[str, dict] = {}
    for r in done:
        true = {t["name"]: t["value"] for t in (r.get("truth") or [])}
        for k, s in enumerate(r["selected"]):
            e = named.setdefault(s["name"], {"count": 0, "first": 0, "values": [], "stds": [], "errors": []})
            e["count"] += 1
            e["first"] += k == 0
            e["values"].append(s["value"])
            e["stds"].append(s["std"])
            if true.get(s["name"]) is not None:
                e["errors"].append(s["value"] - true[s["name"]])
    true_count: dict[str, int] = {}
    for r in done:
        for t in r.get("truth") or []:
            true_count[t["name"]] = true_count.get(t["name"], 0) + 1
    per_param = {}
    for name in sorted(named, key=lambda k: (-named[k]["count"], k)):
        e = named[name]
        per_param[name] = {
            "count": e["count"], "fraction": e["count"] / n, "first": e["first"], "true_in": true_count.get(name, 0),
            "value": _stats(e["values"]), "stated_std_median": float(np.median(e["stds"])),
            "error_vs_truth": _stats(e["errors"]) if e["errors"] else None,
        }
    out = {
        "n_realizations": len(records), "n_done": n, "n_failed": len(records) - n,
        "failed": [{"id": r["id"], "error": r.get("error")} for r in records if r["status"] != "done"],
        "named": per_param,
        "truth_never_named": sorted(set(true_count) - set(named)),
        "n_selected": _stats([len(r["selected"]) for r in done]),
        "time_s": _stats([r["time_s"] for r in records]),
        "workers": sorted({str(r.get("worker")) for r in records}),
    }
    scored = [r["score"] for r in done if r.get("score")]
    if scored:
        m = len(scored)
        out["localization"] = {
            "n": m,
            "rate_exact": sum(s["exact"] for s in scored) / m,
            "rate_all_true_named": sum(s["all_named"] for s in scored) / m,
            "rate_first_true": sum(s["first_true"] for s in scored) / m,
            "rate_sites_exact": sum(s["sites_exact"] for s in scored) / m,
            "mean_true_named": float(np.mean([s["true_named"] for s in scored])),
            "mean_false_named": float(np.mean([s["false_named"] for s in scored])),
            "mean_n_true": float(np.mean([s["n_true"] for s in scored])),
            "mean_sites_named": float(np.mean([s["sites_named"] for s in scored])),
        }
    out["errors"] = {f"{g}.{k}": _stats([_gain(r, g, k) for r in done]) for g, k in _GAIN_KEYS}
    return out


def summary_lines(summary: dict, top: int = 12) -> list[str]:
    """The summary in a few lines of plain text (the command prints them, the report shows them)."""
    n = summary["n_done"]
    lines = [f"{summary['n_realizations']} realizations: {n} done, {summary['n_failed']} failed."]
    for name, e in list(summary["named"].items())[:top]:
        v = e["value"]
        spread = f"value {v['mean']:+.4g} +- {v['std']:.2g} (range {v['min']:+.4g} .. {v['max']:+.4g})"
        truth = f", true in {e['true_in']}" if e["true_in"] else ""
        lines.append(f"  {name}: named in {e['count']} of {n} ({100 * e['fraction']:.0f} %), first in {e['first']}{truth}; {spread}")
    if len(summary["named"]) > top:
        lines.append(f"  ... and {len(summary['named']) - top} more parameters")
    loc = summary.get("localization")
    if loc:
        lines.append(
            f"localization against the truth ({loc['n']} realizations): exactly the true set {100 * loc['rate_exact']:.0f} %, "
            f"every true one named {100 * loc['rate_all_true_named']:.0f} %, first selection true {100 * loc['rate_first_true']:.0f} %; "
            f"on the mean {loc['mean_true_named']:.2f} of {loc['mean_n_true']:.2f} true named, {loc['mean_false_named']:.2f} false"
        )
    if summary["truth_never_named"]:
        lines.append(f"true effects never named: {', '.join(summary['truth_never_named'])}")
    e = summary["errors"]
    b, a = e["before_used.max_abs_frequency_error_pct"], e["after_used.max_abs_frequency_error_pct"]
    if b.get("n") and a.get("n"):
        lines.append(f"largest |frequency error| on used modes, median over realizations: {b['median']:.3g} % -> {a['median']:.3g} %")
    t = summary["time_s"]
    if t.get("n"):
        lines.append(f"time per realization: median {t['median']:.2f} s (max {t['max']:.2f} s) on {len(summary['workers'])} worker(s)")
    for f in summary["failed"][:5]:
        lines.append(f"failed {f['id']}: {f['error']}")
    return lines


def _png(fig) -> bytes:
    from ..report._figure import pyplot

    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=80)
    pyplot().close(fig)
    return buf.getvalue()


def _figures(records: list[dict], summary: dict, top: int = 20) -> list[tuple[str, str, str, bytes]]:
    from ..report._figure import pyplot

    plt = pyplot()
    figs = []
    named = list(summary["named"].items())[:top]
    done = [r for r in records if r["status"] == "done"]
    if named:
        fig, ax = plt.subplots(figsize=(7.0, 0.3 * len(named) + 1.2))
        y = np.arange(len(named))[::-1]
        ax.barh(y, [e["count"] for _, e in named], color=["tab:red" if e["true_in"] else "tab:blue" for _, e in named])
        if any(e["true_in"] for _, e in named):
            ax.plot([e["true_in"] for _, e in named], y, "k|", ms=12, label="realizations where it is true")
            ax.legend(fontsize=7)
        ax.set_yticks(y, [n for n, _ in named], fontsize=7)
        ax.set_xlabel(f"realizations naming it (of {len(done)})")
        figs.append(("named.png", "How often each parameter is named",
                     "Number of realizations whose selection holds the parameter (red: a true effect somewhere).", _png(fig)))
        fig, ax = plt.subplots(figsize=(7.0, 0.3 * len(named) + 1.2))
        for k, (name, _) in enumerate(named):
            vals = [s["value"] for r in done for s in r["selected"] if s["name"] == name]
            ax.plot(vals, np.full(len(vals), y[k]), "o", ms=3, alpha=0.5, color="tab:blue")
            tv = [t["value"] for r in done for t in (r.get("truth") or []) if t["name"] == name and t["value"] is not None]
            if tv:
                ax.plot(tv, np.full(len(tv), y[k]), "x", ms=5, color="tab:red")
        ax.set_yticks(y, [n for n, _ in named], fontsize=7)
        ax.set_xlabel("identified value (relative change; kg, N/m for extensions); x: true value")
        ax.grid(axis="x", alpha=0.3)
        figs.append(("values.png", "Spread of the identified values",
                     "Each dot is one realization's identified value; crosses are the true values where known.", _png(fig)))
    b = [_gain(r, "before_used", "max_abs_frequency_error_pct") for r in done]
    a = [_gain(r, "after_used", "max_abs_frequency_error_pct") for r in done]
    if done:
        fig, ax = plt.subplots(figsize=(6.0, 3.2))
        both = np.asarray([x for x in b + a if math.isfinite(x) and x > 0])
        bins = np.geomspace(max(both.min(), 1e-3), both.max() * 1.01, 25) if both.size else 10
        ax.hist([x for x in b if math.isfinite(x)], bins=bins, alpha=0.6, label="before")
        ax.hist([x for x in a if math.isfinite(x)], bins=bins, alpha=0.6, label="after")
        ax.set_xscale("log")
        ax.set_xlabel("largest |frequency error| on used modes, %")
        ax.set_ylabel("realizations")
        ax.legend()
        figs.append(("errors.png", "Frequency errors before and after updating",
                     "Per realization, the largest |frequency error| over the modes used in the fit.", _png(fig)))
    return figs


_CSS = """body{font-family:sans-serif;max-width:960px;margin:2em auto;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.5em;font-size:85%}td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}
th{background:#eee}img{max-width:100%;border:1px solid #ddd}h2{margin-top:1.6em}"""


def report_files(title: str, records: list[dict], summary: dict, max_rows: int = 200) -> dict[str, bytes]:
    """`index.html` and its PNG figures, as `{file name: content}`."""
    figs = _figures(records, summary)
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
             f"<style>{_CSS}</style></head><body><h1>{html.escape(title)}</h1>"]
    parts += [f"<p>{html.escape(line)}</p>" for line in summary_lines(summary)]
    for file, heading, caption, _ in figs:
        parts.append(f"<h2>{html.escape(heading)}</h2><p>{html.escape(caption)}</p><img src='{file}' alt='{html.escape(heading)}'>")
    header, rows = table_rows(records)
    keep = header.index("worker") + 1
    parts.append(f"<h2>Realizations</h2><p>The first {min(len(rows), max_rows)} of {len(rows)}; all of them in "
                 "<code>results.csv</code> and <code>results.json</code> beside this folder.</p><table><tr>")
    parts.append("".join(f"<th>{html.escape(h)}</th>" for h in header[:keep]) + "</tr>")
    for row in rows[:max_rows]:
        cells = [f"{v:.4g}" if isinstance(v, float) else str(v) for v in row[:keep]]
        parts.append("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in cells) + "</tr>")
    parts.append("</table></body></html>")
    out = {"index.html": "\n".join(parts).encode("utf-8")}
    out.update({file: data for file, _, _, data in figs})
    return out
