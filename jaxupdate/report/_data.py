"""The report of an update run gathered from its result: tables, figures' arrays, the summary.

`report_data(result, measured)` is what `_report.write_report` draws; the
FRF part of a run from FRFs is added by `_frf_report.with_frf_report`.
"""

from __future__ import annotations

import numpy as np

from ..base._output import fmt
from ..correlation._frf import frequency_grid, receptance, scaled_test_shapes
from ..data._measured import MeasuredModes
from ..updating._update import UpdateResult
from ._report import ReportData
from ._story import report_fields


def report_data(result: UpdateResult, measured: MeasuredModes, *, frf_sensor: int = 0, true_names=()):
    """The `ReportData` of an update run (figures and tables of `write_report`)."""
    loc = result.localization
    path_names = path_values = None
    label = "criterion"
    fuzzy_cuts = alphas = None
    if loc is not None and len(loc.selected):
        off = 0 if loc.criterion == "average_surface" else 1
        path_names = list(loc.selected)
        path_values = np.asarray(loc.path)[off : off + len(loc.selected)]
        label = {"chi2": "chi-square of the fit", "residual_error": "residual error eps_d", "average_surface": "average surface"}[loc.criterion]
        if loc.fuzzy:
            alphas = np.asarray(loc.fuzzy["alphas"])
            fuzzy_cuts = {
                n: np.stack([np.asarray(c["lower"]), np.asarray(c["upper"])], axis=1) for n, c in loc.fuzzy["cuts"].items()
            }
    # FRF at one sensor, driving point: test (identified modes scaled to the
    # updated model's paired shapes), initial and updated model.
    rows = result.after.rows
    k = int(frf_sensor)
    f_grid = frequency_grid(1.15 * float(np.max(measured.frequencies_hz)))
    curves = {}
    pairs = result.after.pairs
    if pairs:
        t = [r["test"] - 1 for r in pairs]
        m = [r["model"] - 1 for r in pairs]
        z = scaled_test_shapes(measured.shapes[:, t], result.after.modes.elastic_shapes[rows][:, m])
        curves["test (identified modes)"] = np.asarray(receptance(measured.frequencies_hz[t], z[k : k + 1], z[k : k + 1], f_grid))[:, 0, 0]
    for name, corr in (("initial model", result.before), ("updated model", result.after)):
        phi = corr.modes.elastic_shapes[rows][k : k + 1]
        curves[name] = np.asarray(receptance(corr.modes.elastic_frequencies_hz, phi, phi, f_grid))[:, 0, 0]
    node, dof = measured.sensors[k]
    highlight, nodes = {}, {}
    for r in result.selected():
        parts = r["name"].split(".")
        if parts[0] in ("mass", "spring"):
            nodes[int(parts[1])] = r["name"]
        elif parts[0] == "joint" and result.model.spec is not None:  # drawn at the element end's node
            e = result.model.spec.elements[result.model.spec.element_index[int(parts[1])]]
            nodes[int(e[1] if parts[2] == "i" else e[2])] = r["name"]
        else:
            highlight[parts[0]] = ", ".join(filter(None, [highlight.get(parts[0]), r["name"]]))
    g = result.gain()
    summary = [
        f"Model {result.model.source}, measured modes {measured.source}: {len(result.used)} test modes used in the fit "
        f"({', '.join(map(str, result.used))}), {len(result.held_out)} held out ({', '.join(map(str, result.held_out)) or 'none'})"
        + (f"; {', '.join(map(str, result.joined))} of them unpaired at the initial model, joined once the fitted "
           "model paired them" if result.joined else "")
        + (f", {len(result.not_in_fit)} not in the fit (paired by no fitted model: {', '.join(map(str, result.not_in_fit))})." if result.not_in_fit else "."),
        f"Method: {result.method}; {len(result.correction.names)} parameters corrected; "
        f"{result.correction.iterations} Levenberg-Marquardt steps; {result.time_s:.1f} s.",
    ]
    if loc is not None:
        summary.append(f"Selection stopped: {loc.stop_reason}.")
    c = result.correction
    if c.rank is not None:
        summary.append(f"Identifiability: the whitened Jacobian has rank {c.rank} of {len(c.names)}, "
                       f"condition number {fmt(c.condition, '.3g')}.")
    for group in ("used", "held_out"):
        b, a = g[f"before_{group}"], g[f"after_{group}"]
        if b["n_pairs"] and a["n_pairs"]:
            summary.append(
                f"{group.replace('_', ' ')} modes: largest frequency error {fmt(b['max_abs_frequency_error_pct'], '.2f')} % -> "
                f"{fmt(a['max_abs_frequency_error_pct'], '.2f')} %, smallest MAC {fmt(b['min_mac'], '.4f')} -> "
                f"{fmt(a['min_mac'], '.4f')}."
            )
    posterior = {}
    if result.posterior is not None:
        from ._posterior_report import posterior_figures, posterior_sections

        posterior = dict(extra_figures=posterior_figures(result.posterior, result.correction.covariance),
                         sections=posterior_sections(result.posterior))
    return ReportData(
        title=f"jaxupdate: {result.model.source}",
        summary=summary,
        selected=result.selected(),
        before_pairs=result.before.pairs,
        after_pairs=result.after.pairs,
        mac_before=result.before.mac_matrix,
        mac_after=result.after.mac_matrix,
        held_out=result.held_out,
        not_in_fit=result.not_in_fit,
        path_names=path_names,
        path_values=path_values,
        path_label=label,
        true_names=set(true_names),
        fuzzy_cuts=fuzzy_cuts,
        alphas=alphas,
        frf_hz=f_grid,
        frf_curves=curves,
        frf_title=f"driving-point receptance at sensor {node}:{dof}",
        spec=result.model.spec,
        highlight=highlight,
        highlight_nodes=nodes,
        **report_fields(result, measured),  # the summary block, flags, grouped warnings, changes, shapes
        **posterior,  # its tables and figures (`update --posterior`)
    )
