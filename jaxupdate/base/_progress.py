"""Progress a person can read: stage lines and a bar of the fits, on stderr.

The numerical code reports what it does through `report_fit()` and
`steps(total)`; nothing is shown unless a front end (the command line)
installs a display with `show_progress(...)`. The bar is `tqdm`'s (elapsed time,
rate and, where the total is known, the estimated time left); it is drawn only
when stderr is a terminal, and never with `--quiet`.
"""

from __future__ import annotations

import contextlib
import sys

_state = {"bar": None, "enabled": False}


@contextlib.contextmanager
def show_progress(enabled: bool = True, stream=None):
    """Show a bar of the fits while the block runs (only when `stream`, default stderr, is a terminal)."""
    stream = sys.stderr if stream is None else stream
    on = bool(enabled) and hasattr(stream, "isatty") and stream.isatty()
    previous = dict(_state)
    _state.update(enabled=on, bar=None, stream=stream)
    try:
        yield
    finally:
        if _state["bar"] is not None:
            _state["bar"].close()
        _state.clear()
        _state.update(previous)


def _bar():
    if not _state.get("enabled"):
        return None
    if _state["bar"] is None:
        from tqdm import tqdm

        _state["bar"] = tqdm(desc="jaxupdate: fits", unit="fit", file=_state["stream"], leave=False,
                             dynamic_ncols=True)
    return _state["bar"]


def report_fit(kind: str, n_params: int) -> None:
    """One least-squares solve finished (`kind`: "screening" or "fit", of `n_params` parameters)."""
    bar = _bar()
    if bar is not None:
        bar.set_postfix_str(f"{kind} of {n_params}", refresh=False)
        bar.update(1)


def set_stage(text: str, total: int | None = None, done: int = 0) -> None:
    """Name the current stage on the bar; `total` steps (for the time-left estimate) when known."""
    bar = _bar()
    if bar is not None:
        bar.set_description_str(f"jaxupdate: {text}", refresh=False)
        if total is not None:
            bar.reset(total=total)
            bar.update(done)
