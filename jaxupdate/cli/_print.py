"""What the `correlate` and `update` commands print: the pairs, the corrected parameters, the gain.

Plain-text tables (`_tables.table`) on stdout; the machine output is each
result's `to_json`, written by `_main`.
"""

from __future__ import annotations

from ..base._output import fmt
from ..base._tables import table


def print_correlation(corr, measured) -> None:
    """The pairs of `correlate` (a `Correlation`) against `measured`, and the unpaired test modes."""
    rows = [
        [
            f"{r['test']}-{r['model']}",
            fmt(r["f_test_hz"], ".2f"),
            fmt(r["f_model_hz"], ".2f"),
            fmt(r["frequency_error_pct"], "+.2f"),
            fmt(r["mac"], ".4f"),
            fmt(r["shape_error_pct"], ".2f"),
            fmt(r["shape_norm_error_pct"], ".2f"),
        ]
        for r in corr.pairs
    ]
    print(
        table(
            ["test-model", "f test Hz", "f model Hz", "freq err %", "MAC", "Err_ev %", "Errn_ev %"],
            rows,
            title=f"{len(corr.pairs)} of {measured.n_modes} test modes paired",
        )
    )
    for t in corr.unpaired_test:
        why = ("its MAC partner lies outside the frequency window (spatial aliasing?)" if t in corr.out_of_window
               else "no model partner with MAC >= threshold")
        print(f"test mode {t} ({measured.frequencies_hz[t - 1]:.2f} Hz): {why}")
    if corr.pairs:
        worst = max(corr.pairs, key=lambda r: abs(r["frequency_error_pct"]))
        print(
            f"largest frequency error {fmt(abs(worst['frequency_error_pct']), '.2f')} % (pair {worst['test']}-{worst['model']}), "
            f"smallest MAC {fmt(min(r['mac'] for r in corr.pairs), '.4f')}"
        )


def print_update(result, measured) -> None:
    """The localization, the corrected parameters and the correlation before and after of `update`."""
    ch = result.channels
    if ch is not None and ch.faults:
        then = "held out of the fit" if result.sensors_held_out else "kept in the fit (--keep-sensors)"
        for f in ch.faults:
            print(f"channel check: {f.reason()}: {then}")
        print()
    loc = result.localization
    if loc is not None:
        print(loc.format_table())
        print()
    elif result.uncertainty is not None:
        from ..updating._estimated import uncertainty_words

        print(uncertainty_words(result.uncertainty))
    selected = result.selected()
    rows = [[r["name"], fmt(r["value"], ".6g"), fmt(r["std"], ".3g"), r["unit"]] for r in selected]
    head = ["parameter", "value", "std", "unit"]
    if any(r.get("at_bound") for r in selected):  # the column only when an estimate sits at a bound
        head.append("at bound")
        for row, r in zip(rows, selected):
            row.append(r.get("at_bound") or "")
    if any(r.get("prior_std") is not None for r in selected):
        # how far the data moved each parameter against its prior (near 1: the prior's value, not the data's)
        head += ["prior std", "post/prior"]
        for row, r in zip(rows, selected):
            s = r.get("prior_std")
            row += ["none" if s is None else fmt(s, ".3g") + (" (default)" if r.get("prior_default") else ""),
                    "-" if s is None else fmt(r.get("posterior_to_prior"), ".2f")]
    c = result.correction
    print(table(head, rows,
                title=f"corrected {len(rows)} parameters ({c.iterations} steps, {'converged' if c.converged else 'NOT converged: ' + c.result})"))
    if c.rank is not None:
        print(f"whitened Jacobian: rank {c.rank} of {len(c.names)}, condition number {fmt(c.condition, '.3g')}")
    post = getattr(result, "posterior", None)
    if post is not None:
        prow = [[n, fmt(post.map_values[j], ".6g"), fmt(post.laplace_std[j], ".3g"), fmt(post.median[j], ".6g"),
                 f"{fmt(post.q05[j], '.4g')} .. {fmt(post.q95[j], '.4g')}", fmt(post.r_hat[j], ".3f"),
                 fmt(post.ess_bulk[j], ".0f"), fmt(post.ess_tail[j], ".0f")]
                for j, n in enumerate(post.names)]
        print(table(["parameter", "fit", "Laplace std", "median", "5 % .. 95 %", "R-hat", "ESS bulk", "ESS tail"],
                    prow, title=f"posterior (NUTS, {post.chains} chains x {post.n_draws} draws, "
                                f"{int(sum(post.divergences))} divergences, {post.time_s:.0f} s)"))
        if post.predicted:
            from ..updating._posterior import predictive_summary

            qrow = [[f"{r['test']}-{r['model']}", r["role"], fmt(r["measured_hz"], ".4g"),
                     fmt(r["measured_std_hz"], ".3g"), fmt(r["median_hz"], ".4g"),
                     f"{fmt(r['predictive_q05_hz'], '.4g')} .. {fmt(r['predictive_q95_hz'], '.4g')}",
                     fmt(r["z"], "+.2f"), "yes" if r["inside"] else "NO"] for r in post.predicted]
            print(table(["test-model", "use", "f test Hz", "std Hz", "median Hz", "predictive 5 % .. 95 %", "z",
                         "inside"], qrow, title=f"posterior predictive of the frequencies ({post.predicted[0]['draws']} "
                                             "draws, measurement noise included)"))
            print(predictive_summary(post.predicted))
        for w in post.warnings:
            print(f"warning: posterior: {w}")
    for w in c.warnings:
        if loc is None or w not in loc.warnings:  # the localization's table already said it
            print(f"warning: {w}")
    print()
    before = {r["test"]: r for r in result.before.pairs}
    trows = []
    for r in result.after.pairs:
        b = before.get(r["test"])
        trows.append([
            f"{r['test']}-{r['model']}",
            "held out" if r["test"] in result.held_out else (
                ("used (joined)" if r["test"] in result.joined else "used") if r["test"] in result.used else "not in fit"),
            fmt(r["f_test_hz"], ".2f"),
            fmt(b["frequency_error_pct"], "+.2f") if b else "-", fmt(r["frequency_error_pct"], "+.3f"),
            fmt(b["mac"], ".4f") if b else "-", fmt(r["mac"], ".4f"),
        ])
    print(table(["test-model", "use", "f test Hz", "err before %", "err after %", "MAC before", "MAC after"], trows,
                title="correlation before and after updating"))
    for t in result.after.unpaired_test:
        print(f"test mode {t}: no model partner with MAC >= threshold after updating")
    g = result.gain()
    for group in ("used", "held_out"):
        a = g[f"after_{group}"]
        if a["n_pairs"]:
            b = g["before_" + group]
            print(f"{group.replace('_', ' ')} modes ({a['n_pairs']}): largest |frequency error| "
                  f"{fmt(b['max_abs_frequency_error_pct'], '.2f')} % -> {fmt(a['max_abs_frequency_error_pct'], '.3f')} %, "
                  f"smallest MAC {fmt(b['min_mac'], '.4f')} -> {fmt(a['min_mac'], '.4f')}")
    ext = result.extension
    if ext is not None and not ext.before.explained:
        print(ext.summary())
    cv = result.cross_validation
    if cv is not None:
        print(cv.summary())
