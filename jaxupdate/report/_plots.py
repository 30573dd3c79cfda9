"""Figures of the report, in one style (`_figure.STYLE`, at the page's width). Draws result arrays only; imports matplotlib lazily (Agg backend)."""

from __future__ import annotations

import numpy as np

from ._figure import DPI, EXTENSION_MARKERS, PAGE_WIDTH, pyplot, save, styled

@styled
def mac_matrices(path, matrices: dict[str, np.ndarray]) -> None:
    """Heat maps of MAC matrices (test rows, model columns), side by side."""
    plt = pyplot()
    n = len(matrices)
    rows, cols = next(iter(matrices.values())).shape
    # as wide as the page; tall enough for square cells
    height = min(max(2.6, (PAGE_WIDTH / n - 1.0) * rows / max(cols, 1) + 1.0), 6.5)
    fig, axes = plt.subplots(1, n, figsize=(PAGE_WIDTH if n > 1 else PAGE_WIDTH * 0.6, height), squeeze=False, layout="constrained")
    for ax, (title, m) in zip(axes[0], matrices.items()):
        im = ax.imshow(m, vmin=0.0, vmax=1.0, cmap="viridis", origin="upper")
        ax.set_title(title)
        ax.set_xlabel("model mode")
        ax.set_ylabel("test mode")
        ax.set_xticks(range(m.shape[1]), [str(k + 1) for k in range(m.shape[1])], fontsize=8)
        ax.set_yticks(range(m.shape[0]), [str(k + 1) for k in range(m.shape[0])], fontsize=8)
        for (i, j), v in np.ndenumerate(m):
            if v >= 0.3:
                ax.text(j, i, f"{v:.2f}", ha="center", va="center", fontsize=7 if max(m.shape) < 14 else 5.5, color="w" if v < 0.7 else "k")
    fig.colorbar(im, ax=axes[0].tolist(), shrink=0.9, label="MAC")
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


@styled
def frequency_errors(path, labels: list[str], series: dict[str, np.ndarray], held_out: set[str] = frozenset()) -> None:
    """Bar chart of |frequency error| per pair, one bar group per series (before / after)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(PAGE_WIDTH, 3.4))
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
    save(fig, path)


@styled
def frf_overlay(path, f_hz: np.ndarray, curves: dict[str, np.ndarray], title: str, unit: str = "m/N") -> None:
    """Receptance magnitude (dB re 1 `unit`, the model's length per force) of several models at one sensor."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(PAGE_WIDTH, 3.4))
    styles = ["k-", "C3--", "C0-", "C2-."]
    for k, (name, h) in enumerate(curves.items()):
        ax.plot(f_hz, 20 * np.log10(np.maximum(np.abs(h), 1e-300)), styles[k % len(styles)], lw=1.1, label=name)
    ax.set_xlabel("frequency Hz")
    ax.set_ylabel(f"|H| dB re 1 {unit}")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    save(fig, path)


@styled
def selection_path(path, names: list[str], values: np.ndarray, ylabel: str, marked: set[str] = frozenset()) -> None:
    """Criterion after each selection step; names of truly changed parameters (if known) in red."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(PAGE_WIDTH, 3.4))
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
    save(fig, path)


@styled
def membership_triangles(path, cuts: dict[str, np.ndarray], alphas: np.ndarray) -> None:
    """Fuzzy corrections: for each parameter, the alpha-cut intervals `(alpha, 2)` as a membership function."""
    plt = pyplot()
    n = len(cuts)
    cols = min(n, 4)
    rows = int(np.ceil(n / cols)) if n else 1
    fig, axes = plt.subplots(rows, cols, figsize=(PAGE_WIDTH, 2.3 * rows), squeeze=False)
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
    save(fig, path)


@styled
def frame_drawing(path, spec, highlight: dict[str, str], nodes: dict[int, str], title: str) -> None:
    """The frame with highlighted subdomains (`name -> label`) and nodes (`id -> label`, extensions)."""
    if getattr(spec, "kind", "frame2d") == "frame3d":
        from ._plots3d import frame_drawing3d

        return frame_drawing3d(path, spec, highlight, nodes, title)
    plt = pyplot()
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
    save(fig, path)


@styled
def per_mode_comparison(path, labels: list[str], one_minus_mac, freq_err, shape_err, title: str) -> None:
    """The paper's Figs. 11-12: per mode, 1 - MAC, |frequency error| and shape error."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(PAGE_WIDTH, 3.4))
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
    save(fig, path)


@styled
def frame_changes(
    path,
    spec,
    changes: dict[str, tuple[float, str]],
    extensions: dict[int, list[tuple[str, str]]],
    alternatives: set[str] = frozenset(),
    title: str = "",
) -> None:
    """The frame with each changed subdomain coloured by its identified relative change.

    **Arguments:**

    - `changes`: subdomain -> `(value, label)`: the relative change that
      colours it (diverging scale, red softer or lighter, blue stiffer or
      heavier, symmetric about zero, with a colour bar) and its label.
    - `extensions`: node -> `[(kind, label), ...]` with kind `mass`,
      `spring` or `joint`: drawn as symbols (circle, diamond, star); a kind
      ending in `-alternative` (an extension the data cannot tell from a
      selected one) is drawn hollow.
    - `alternatives`: subdomains the data cannot tell from a selected one,
      drawn dashed.
    """
    if getattr(spec, "kind", "frame2d") == "frame3d":
        from ._plots3d import frame_changes3d

        return frame_changes3d(path, spec, changes, extensions, alternatives, title)
    plt = pyplot()
    from matplotlib import colors, lines

    xy = {nid: (x, y) for nid, x, y in spec.nodes}
    owner = {e: sd for sd, els in spec.subdomains.items() for e in els}
    xs = [x for x, _ in xy.values()]
    ys = [y for _, y in xy.values()]
    span_x, span_y = max(xs) - min(xs), max(ys) - min(ys)
    height = min(max(3.2, PAGE_WIDTH * 0.8 * span_y / max(span_x, 1e-30)), 7.5)
    fig, ax = plt.subplots(figsize=(PAGE_WIDTH, height), layout="constrained")
    vmax = max([abs(v) for v, _ in changes.values()] + [1e-3])
    norm = colors.TwoSlopeNorm(vcenter=0.0, vmin=-vmax, vmax=vmax)
    cmap = plt.get_cmap("RdBu")
    for eid, a, b, _, _ in spec.elements:
        (x0, y0), (x1, y1) = xy[a], xy[b]
        sd = owner.get(eid)
        if sd in changes:
            ax.plot([x0, x1], [y0, y1], "-", color=cmap(norm(changes[sd][0])), lw=5, zorder=2, solid_capstyle="butt")
        elif sd in alternatives:
            ax.plot([x0, x1], [y0, y1], "--", color="C4", lw=2.5, zorder=1.5)
        else:
            ax.plot([x0, x1], [y0, y1], "-", color="0.7", lw=1.4, zorder=1)
    ends = {eid: (a, b) for eid, a, b, _, _ in spec.elements}
    for sd, (_, label) in changes.items():
        pts = np.array([xy[n] for e in spec.subdomains.get(sd, ()) for n in ends[e]])
        if len(pts):
            cx, cy = pts.mean(axis=0)
            ax.annotate(label, (cx, cy), fontsize=8, xytext=(5, 5), textcoords="offset points",
                        bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "0.8", "alpha": 0.85}, zorder=4)
    for nid, items in extensions.items():
        if nid not in xy:
            continue
        for k, (kind, label) in enumerate(items):
            m, c = EXTENSION_MARKERS.get(kind.split("-")[0], ("s", "C1"))
            hollow = kind.endswith("-alternative")
            ax.plot(*xy[nid], m, color=c, mfc="white" if hollow else c, ms=11 if m == "*" else 9, mec=c if hollow else "k",
                    mew=2 if hollow else 1, zorder=5)
            ax.annotate(label, xy[nid], fontsize=8, color="k", xytext=(7, -12 - 11 * k), textcoords="offset points", zorder=5)
    for nid, _ in spec.supports:
        ax.plot(*xy[nid], "^", color="k", ms=9, zorder=3)
    sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
    fig.colorbar(sm, ax=ax, shrink=0.8, label="identified relative change (red: less, blue: more)", format="{x:+.0%}")
    handles = [lines.Line2D([], [], marker=m, color=c, ls="", mec="k", label=f"{kind} added") for kind, (m, c) in EXTENSION_MARKERS.items()
               if any(kind == k for items in extensions.values() for k, _ in items)]
    if alternatives:
        handles.append(lines.Line2D([], [], ls="--", color="C4", lw=2.5, label="alternative the data cannot rule out"))
    if any(k.endswith("-alternative") for items in extensions.values() for k, _ in items):
        handles.append(lines.Line2D([], [], marker="o", color="0.3", mfc="white", mew=2, ls="", label="alternative extension (hollow)"))
    handles.append(lines.Line2D([], [], marker="^", color="k", ls="", label="support"))
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(0.0, -0.02), ncol=4, frameon=False)
    ax.set_aspect("equal")
    ax.set_title(title)
    ax.axis("off")
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


@styled
def mode_shapes(path, panels: list[tuple[str, np.ndarray, np.ndarray | None, np.ndarray | None]], sensor_labels: list[str]) -> None:
    """Paired mode shapes at the sensors, test over model before and after updating.

    `panels` are `(title, test, model_before, model_after)`, each shape a
    `(sensor,)` vector already scaled to the test's (MSF); `None` where a
    mode had no partner.
    """
    plt = pyplot()
    n = len(panels)
    cols = min(n, 3)
    rows = int(np.ceil(n / cols)) if n else 1
    fig, axes = plt.subplots(rows, cols, figsize=(PAGE_WIDTH, 2.2 * rows + 0.4), squeeze=False, sharex=True, layout="constrained")
    for ax in axes.ravel():
        ax.set_visible(False)
    x = np.arange(len(sensor_labels))
    for ax, (title, test, before, after) in zip(axes.ravel(), panels):
        ax.set_visible(True)
        ax.axhline(0.0, color="0.85", lw=0.8)
        ax.plot(x, test, "o", color="k", ms=3.5, label="test")
        if before is not None:
            ax.plot(x, before, "--", color="C3", lw=1.2, label="model before")
        if after is not None:
            ax.plot(x, after, "-", color="C0", lw=1.2, label="model after")
        ax.set_title(title, fontsize=9)
        ax.tick_params(labelsize=7.5)
    for ax in axes[-1]:
        if ax.get_visible():
            ax.set_xlabel("sensor (in file order)")
    for r in range(rows):
        axes[r, 0].set_ylabel("component")
    if n:
        axes.ravel()[0].legend(loc="best", fontsize=7.5)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
