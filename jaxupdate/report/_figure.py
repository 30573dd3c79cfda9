"""What every figure shares: the page's width and resolution, one style, markers of model extensions, and
matplotlib imported on the first drawing (Agg backend).
"""

from __future__ import annotations

import functools


#: Figure width, inches: at `DPI` it fills the report's 960 px column without scaling the text.
PAGE_WIDTH = 8.6
DPI = 110
#: How the change figures draw a model extension: kind -> (marker, colour).
EXTENSION_MARKERS = {"mass": ("o", "C1"), "spring": ("D", "C2"), "joint": ("*", "C5")}
#: One style for every figure of the report (readable at the page's width).
STYLE = {
    "font.size": 9.5,
    "axes.titlesize": 10,
    "axes.labelsize": 9.5,
    "xtick.labelsize": 8.5,
    "ytick.labelsize": 8.5,
    "legend.fontsize": 8.5,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.grid": False,
    "figure.dpi": DPI,
}


def pyplot():
    """matplotlib.pyplot on the Agg backend, imported on the first drawing."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def styled(draw):
    """Run a figure function under `STYLE` (a local rc context: the caller's settings stay as they were)."""

    @functools.wraps(draw)
    def wrapper(*args, **kwargs):
        with pyplot().rc_context(STYLE):
            return draw(*args, **kwargs)

    return wrapper


def save(fig, path) -> None:
    """Lay out `fig`, write it to `path` at the page's resolution and close it."""
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    pyplot().close(fig)
