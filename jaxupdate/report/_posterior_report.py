"""The posterior in the report (`update --posterior --report`): its tables and three figures.

- **Marginals**: a histogram of each parameter's draws, the Laplace
  (linearized) normal density of the fit beside it, the MAP and the 5-95 %
  interval marked: where they differ, the posterior is skewed or bounded in a
  way the linearization misses.
- **Pairs**: the draws of the (at most `PAIRS`) most strongly correlated
  pairs, with the Laplace 90 % ellipse of the same pair: a ridge or a curved
  valley shows as draws that leave the ellipse.
- **Predicted frequencies**: per paired test mode, the posterior predictive
  interval of a measurement (`_posterior.predict_frequencies`) and the
  model-only interval, as errors relative to the measured frequency, beside
  the measurement's own 90 % band; held-out modes marked.

Draws result arrays only (`Posterior`); matplotlib is imported on the first drawing.
"""

from __future__ import annotations

import html

import numpy as np

from ._figure import PAGE_WIDTH, pyplot, save, styled

#: The most correlated pairs drawn in the pair plot.
PAIRS = 3
#: Thinned draws in the pair plot (a scatter of every draw of four long chains only blurs).
SCATTER_DRAWS = 2000
#: The normal quantile of a central 90 % interval, and the chi-square(2) one of a 90 % ellipse.
Z90 = 1.6448536269514722
CHI2_2_90 = 4.605170185988091


def _flat(post) -> np.ndarray:
    return np.asarray(post.draws).reshape(-1, len(post.names))


@styled
def marginals(path, post) -> None:
    """Histogram of each parameter's draws over the Laplace normal of the fit."""
    plt = pyplot()
    k = len(post.names)
    cols = min(k, 3)
    rows = -(-k // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(PAGE_WIDTH, 2.5 * rows), squeeze=False)
    x = _flat(post)
    for j, ax in enumerate(axes.flat):
        if j >= k:
            ax.axis("off")
            continue
        ax.hist(x[:, j], bins=40, density=True, color="C0", alpha=0.6, label="posterior draws")
        mu, sd = float(post.map_values[j]), float(post.laplace_std[j])
        if np.isfinite(sd) and sd > 0:
            g = np.linspace(min(x[:, j].min(), mu - 4 * sd), max(x[:, j].max(), mu + 4 * sd), 200)
            ax.plot(g, np.exp(-0.5 * ((g - mu) / sd) ** 2) / (sd * np.sqrt(2 * np.pi)), "k--", lw=1, label="Laplace")
        ax.axvline(mu, color="k", lw=0.8)
        for q in (post.q05[j], post.q95[j]):
            ax.axvline(float(q), color="C3", lw=0.8, ls=":")
        ax.set_title(post.names[j])
        ax.set_yticks([])
        if j == 0:
            ax.legend(fontsize=7)
    save(fig, path)


def strongest_pairs(post, n: int = PAIRS) -> list[tuple[int, int, float]]:
    """The `n` parameter pairs of largest |correlation| over the draws: `(i, j, rho)`."""
    x = _flat(post)
    if x.shape[1] < 2:
        return []
    rho = np.corrcoef(x, rowvar=False)
    pairs = [(i, j, float(rho[i, j])) for i in range(x.shape[1]) for j in range(i + 1, x.shape[1])]
    return sorted(pairs, key=lambda t: -abs(t[2]) if np.isfinite(t[2]) else 0.0)[:n]


@styled
def pair_plot(path, post, covariance) -> None:
    """Draws of the most correlated pairs with the fit's Laplace 90 % ellipse (`covariance`, contract units)."""
    plt = pyplot()
    pairs = strongest_pairs(post)
    fig, axes = plt.subplots(1, len(pairs), figsize=(PAGE_WIDTH, 3.0), squeeze=False)
    x = _flat(post)
    step = max(1, x.shape[0] // SCATTER_DRAWS)
    t = np.linspace(0, 2 * np.pi, 200)
    for ax, (i, j, rho) in zip(axes[0], pairs):
        ax.plot(x[::step, i], x[::step, j], ".", ms=2, alpha=0.4, color="C0")
        c = np.asarray(covariance)[np.ix_([i, j], [i, j])]
        if np.all(np.isfinite(c)):
            w, v = np.linalg.eigh(c)
            if np.all(w > 0):
                e = v @ (np.sqrt(CHI2_2_90 * w)[:, None] * np.stack([np.cos(t), np.sin(t)]))
                ax.plot(post.map_values[i] + e[0], post.map_values[j] + e[1], "k--", lw=1)
        ax.plot(post.map_values[i], post.map_values[j], "k+", ms=8)
        ax.set_xlabel(post.names[i])
        ax.set_ylabel(post.names[j])
        ax.set_title(f"correlation {rho:+.2f}")
    save(fig, path)


@styled
def predicted_frequencies(path, rows: list[dict]) -> None:
    """Per test mode: the predictive interval of a measurement and the model-only interval (error relative
    to the measured frequency, %), over the measurement's own 90 % band."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(PAGE_WIDTH, 3.2))
    y = np.arange(len(rows))
    for k, r in enumerate(rows):
        f = r["measured_hz"]
        rel = lambda v: 100.0 * (v - f) / f  # noqa: E731
        band = 100.0 * Z90 * r["measured_std_hz"] / f
        ax.fill_between([k - 0.35, k + 0.35], -band, band, color="0.85", lw=0)
        colour = "C3" if r["role"] != "used" else "C0"
        ax.plot([k, k], [rel(r["predictive_q05_hz"]), rel(r["predictive_q95_hz"])], "-", color=colour, lw=1.2)
        ax.plot([k, k], [rel(r["q05_hz"]), rel(r["q95_hz"])], "-", color=colour, lw=4, alpha=0.6)
        ax.plot(k, rel(r["median_hz"]), "o", color=colour, ms=4)
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xticks(y, [f"{r['test']}-{r['model']}" + ("*" if r["role"] == "held out" else "")
                      for r in rows], fontsize=8)
    ax.set_xlabel("test-model pair (* held out of the fit; red: not used in the fit)")
    ax.set_ylabel("predicted - measured, % of measured")
    save(fig, path)


def posterior_figures(post, covariance) -> list[tuple]:
    """`(file, heading, caption, draw)` of the posterior's figures (`ReportData.extra_figures`)."""
    n = post.chains * post.n_draws
    figs = [("posterior_marginals.png", "Posterior: marginals",
             f"Histograms of the {n} posterior draws (NUTS, {post.chains} chains) of each parameter; dashed: the "
             "Laplace (linearized) normal of the fit; solid: the fit's value; dotted: the posterior's 5-95 % "
             "interval. A histogram that leaves the dashed curve is skewed or bounded where the linearization is not.",
             lambda p: marginals(p, post))]
    if len(post.names) > 1:
        figs.append(("posterior_pairs.png", "Posterior: the most correlated pairs",
                     "Draws of the most strongly correlated parameter pairs; dashed: the Laplace 90 % ellipse of the "
                     "pair; +: the fit. Draws that bend away from the ellipse are a curved valley the linearization "
                     "misses.", lambda p: pair_plot(p, post, covariance)))
    if post.predicted:
        figs.append(("posterior_predictive.png", "Posterior: predicted frequencies",
                     "Per test mode, the frequency the posterior predicts, relative to the measured one: thin line, "
                     "the 90 % interval of a measurement (the parameters' uncertainty and the measurement noise); "
                     "thick line, the parameters' part alone; dot, the median; grey band, the measurement's own 90 % "
                     "band. A held-out mode (*) whose interval misses zero is a prediction the posterior gets wrong.",
                     lambda p: predicted_frequencies(p, list(post.predicted))))
    return figs


def posterior_sections(post) -> list[str]:
    """The HTML of the posterior's tables: the parameters, and the predictive of the frequencies."""
    from ._report import _table
    from ..updating._posterior import predictive_summary

    esc = html.escape
    rows = [{"name": n, "map": post.map_values[j], "laplace_std": post.laplace_std[j], "median": post.median[j],
             "q05": post.q05[j], "q95": post.q95[j], "r_hat": post.r_hat[j], "ess_bulk": post.ess_bulk[j],
             "ess_tail": post.ess_tail[j]} for j, n in enumerate(post.names)]
    out = [f"<h2>Posterior (NUTS, {post.chains} chains x {post.n_draws} draws, "
           f"{int(np.sum(post.divergences))} divergences, {post.time_s:.0f} s)</h2>",
           _table(rows, [("name", "parameter", ""), ("map", "fit", ".6g"), ("laplace_std", "Laplace std", ".3g"),
                         ("median", "median", ".6g"), ("q05", "5 %", ".5g"), ("q95", "95 %", ".5g"),
                         ("r_hat", "R-hat", ".3f"), ("ess_bulk", "ESS bulk", ".0f"), ("ess_tail", "ESS tail", ".0f")])]
    if post.warnings:
        out.append("<p>" + esc("Not to be trusted: " + "; ".join(post.warnings)) + "</p>")
    else:
        out.append("<p>R-hat, both effective sample sizes and the divergences are within their thresholds.</p>")
    if post.predicted:
        out.append("<h2>Posterior predictive of the frequencies</h2><p>" + esc(predictive_summary(post.predicted))
                   + "</p>")
        out.append(_table([{**r, "pair": f"{r['test']}-{r['model']}", "in": "yes" if r["inside"] else "NO"}
                           for r in post.predicted],
                          [("pair", "test-model", ""), ("role", "use", ""), ("measured_hz", "f test Hz", ".5g"),
                           ("measured_std_hz", "std Hz", ".3g"), ("median_hz", "median Hz", ".5g"),
                           ("predictive_q05_hz", "5 % Hz", ".5g"), ("predictive_q95_hz", "95 % Hz", ".5g"),
                           ("z", "z", "+.2f"), ("in", "inside", "")]))
    return out
