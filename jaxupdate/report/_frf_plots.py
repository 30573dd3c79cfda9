"""Figures of FRF work: the stabilization diagram and measured-against-model FRFs.

Draws result arrays only; matplotlib is imported lazily (Agg backend) through `_plots`.
"""

from __future__ import annotations

import numpy as np

from ._figure import pyplot, save


def _db(h):
    return 20 * np.log10(np.maximum(np.abs(h), 1e-300))


def stabilization_diagram(path, stab, freq_hz: np.ndarray, rows: np.ndarray, chosen_hz, title: str) -> None:
    """Poles per model order (stable filled, others open), chosen modes as lines, over the summed FRF magnitude."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8.0, 4.6))
    for k, (p, s) in enumerate(zip(stab.poles, stab.stable)):
        f = np.abs(p) / (2 * np.pi)
        ax.plot(f[~s], np.full((~s).sum(), stab.orders[k]), "o", mfc="none", mec="0.6", ms=3)
        ax.plot(f[s], np.full(s.sum(), stab.orders[k]), "o", color="C0", ms=3)
    for f in chosen_hz:
        ax.axvline(f, color="C3", lw=0.9, ls="--")
    ax.set_xlabel("frequency Hz")
    ax.set_ylabel("model order (pole pairs)")
    ax.set_xlim(freq_hz[0], freq_hz[-1])
    tw = ax.twinx()
    tw.plot(freq_hz, _db(np.sqrt(np.mean(np.abs(rows) ** 2, axis=0))), "k-", lw=0.8, alpha=0.6)
    tw.set_ylabel("RMS |H| dB re 1 m/N")
    ax.set_title(title + " (filled: stable, red: chosen)", fontsize=9)
    save(fig, path)


def frf_comparison(path, freq_hz: np.ndarray, curves: dict[str, np.ndarray], labels: list[str], frac: dict[str, np.ndarray]) -> None:
    """One panel per FRF (rows of each curve), measured and models, FRAC of each model in the legend."""
    plt = pyplot()
    n = len(labels)
    fig, axes = plt.subplots(n, 1, figsize=(7.5, 1.9 * n + 0.6), sharex=True, squeeze=False)
    styles = ["k-", "C3--", "C0-", "C2-."]
    for r, ax in enumerate(axes[:, 0]):
        for k, (name, h) in enumerate(curves.items()):
            tag = f" (FRAC {frac[name][r]:.3f})" if name in frac else ""
            ax.plot(freq_hz, _db(h[r]), styles[k % len(styles)], lw=1.0, label=name + tag)
        ax.set_ylabel("dB re 1 m/N", fontsize=8)
        ax.set_title(labels[r], fontsize=8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[-1, 0].set_xlabel("frequency Hz")
    save(fig, path)
