"""Figures of the report. Draws result arrays only; imports matplotlib lazily (Agg backend)."""

from __future__ import annotations

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)


def mac_matrices(path, matrices: dict[str, np.ndarray]) -> None:
    """Heat maps of MAC matrices (test rows, model columns), side by side."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(matrices), figsize=(4.2 * len(matrices), 3.8), squeeze=False)
    for ax, (title, m) in zip(axes[0], matrices.items()):
        im = ax.imshow(m, vmin=0.0, vmax=1.0, cmap="viridis", origin="upper")
        ax.set_title(title)
        ax.set_xlabel("model mode")
        ax.set_ylabel("test mode")
        ax.set_xticks(range(m.shape[1]), [str(k + 1) for k in range(m.shape[1])], fontsize=7)
        ax.set_yticks(range(m.shape[0]), [str(k + 1) for k in range(m.shape[0])], fontsize=7)
        for (i, j), v in np.ndenumerate(m):
            if v >= 0.3:
                ax.text(j, i, f"{v:.2f}", ha="center", va="center", fontsize=6, color="w" if v < 0.7 else "k")
    fig.colorbar(im, ax=axes[0].tolist(), shrink=0.8, label="MAC")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def frequency_errors(path, labels: list[str], series: dict[str, np.ndarray], held_out: set[str] = frozenset()) -> None:
    """Bar chart of |frequency error| per pair, one bar group per series (before / after)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    x = np.arange(len(labels))
    w = 0.8 / max(len(series), 1)
    for k, (name, values) in enumerate(series.items()):
        ax.bar(x + (k - (len(series) - 1) / 2) * w, np.abs(values), w, label=name)
    ax.set_xticks(x, [f"{l}*" if l in held_out else l for l in labels], fontsize=8)
    ax.set_xlabel("test-model pair (* held out of the fit)" if held_out else "test-model pair")
    ax.set_ylabel("|frequency error| %")
    ax.set_yscale("symlog", linthresh=1.0)
    ax.grid(axis="y", alpha=0.3)
    ax.legend()
    _save(fig, path)


def frf_overlay(path, f_hz: np.ndarray, curves: dict[str, np.ndarray], title: str) -> None:
    """Receptance magnitude (dB re 1 m/N) of several models at one sensor."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    styles = ["k-", "C3--", "C0-", "C2-."]
    for k, (name, h) in enumerate(curves.items()):
        ax.plot(f_hz, 20 * np.log10(np.maximum(np.abs(h), 1e-300)), styles[k % len(styles)], lw=1.1, label=name)
    ax.set_xlabel("frequency Hz")
    ax.set_ylabel("|H| dB re 1 m/N")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    _save(fig, path)


def selection_path(path, names: list[str], values: np.ndarray, ylabel: str, marked: set[str] = frozenset()) -> None:
    """Criterion after each selection step; names of truly changed parameters (if known) in red."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    x = np.arange(1, len(values) + 1)
    ax.plot(x, values, "o-", color="C0")
    ax.set_xticks(x, names, rotation=60, ha="right", fontsize=7)
    for tick, name in zip(ax.get_xticklabels(), names):
        if name in marked:
            tick.set_color("C3")
    positive = np.asarray(values)[np.isfinite(values)]
    if positive.size and positive.min() > 0 and positive.max() > 100 * positive.min():
        ax.set_yscale("log")
    ax.set_xlabel("selected parameter (step)")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    _save(fig, path)


def membership_triangles(path, cuts: dict[str, np.ndarray], alphas: np.ndarray) -> None:
    """Fuzzy corrections: for each parameter, the alpha-cut intervals `(alpha, 2)` as a membership function."""
    plt = _plt()
    n = len(cuts)
    cols = min(n, 4)
    rows = int(np.ceil(n / cols)) if n else 1
    fig, axes = plt.subplots(rows, cols, figsize=(3.0 * cols, 2.3 * rows), squeeze=False)
    for ax in axes.ravel():
        ax.set_visible(False)
    for ax, (name, iv) in zip(axes.ravel(), cuts.items()):
        ax.set_visible(True)
        iv = np.asarray(iv)
        xs = np.concatenate([iv[:, 0], iv[::-1, 1]])
        ys = np.concatenate([alphas, alphas[::-1]])
        ax.fill(xs, ys, alpha=0.35, color="C0")
        ax.plot(xs, ys, color="C0")
        ax.set_title(name, fontsize=8)
        ax.set_ylim(0, 1.05)
        ax.tick_params(labelsize=7)
    _save(fig, path)


def frame_drawing(path, spec, highlight: dict[str, str], nodes: dict[int, str], title: str) -> None:
    """The frame with highlighted subdomains (`name -> label`) and nodes (`id -> label`, extensions)."""
    if getattr(spec, "kind", "frame2d") == "frame3d":
        from ._plots3d import frame_drawing3d

        return frame_drawing3d(path, spec, highlight, nodes, title)
    plt = _plt()
    xy = {nid: (x, y) for nid, x, y in spec.nodes}
    owner = {e: sd for sd, els in spec.subdomains.items() for e in els}
    fig, ax = plt.subplots(figsize=(5.5, 5.0))
    for eid, a, b, _, _ in spec.elements:
        (x0, y0), (x1, y1) = xy[a], xy[b]
        sd = owner.get(eid)
        hot = sd in highlight
        ax.plot([x0, x1], [y0, y1], "-", color="C3" if hot else "0.6", lw=4 if hot else 1.5, zorder=2 if hot else 1)
    ends = {eid: (a, b) for eid, a, b, _, _ in spec.elements}
    for sd, label in highlight.items():
        pts = np.array([xy[n] for e in spec.subdomains.get(sd, ()) for n in ends[e]])
        if len(pts):
            cx, cy = pts.mean(axis=0)
            ax.annotate(label, (cx, cy), fontsize=7, color="C3", xytext=(4, 4), textcoords="offset points")
    for nid, label in nodes.items():
        if nid in xy:
            ax.plot(*xy[nid], "s", color="C1", ms=8, zorder=3)
            ax.annotate(label, xy[nid], fontsize=7, color="C1", xytext=(5, -10), textcoords="offset points")
    for nid, dofs in spec.supports:
        ax.plot(*xy[nid], "^", color="k", ms=9, zorder=3)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    ax.axis("off")
    _save(fig, path)


def per_mode_comparison(path, labels: list[str], one_minus_mac, freq_err, shape_err, title: str) -> None:
    """The paper's Figs. 11-12: per mode, 1 - MAC, |frequency error| and shape error."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 3.4))
    x = np.arange(len(labels))
    w = 0.27
    ax.bar(x - w, 100 * np.asarray(one_minus_mac), w, label="(1 - MAC) x 100")
    ax.bar(x, np.abs(freq_err), w, label="|frequency error| %")
    ax.bar(x + w, np.asarray(shape_err), w, label="Err_ev %")
    ax.set_xticks(x, labels, fontsize=8)
    ax.set_yscale("symlog", linthresh=1.0)
    ax.set_title(title, fontsize=9)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7)
    _save(fig, path)
