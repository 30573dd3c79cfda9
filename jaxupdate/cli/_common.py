"""What the commands share: option types (the library's own checks), JSON and output-path handling, progress.

Used by `_main.py` (every command but `study`) and `_study.py`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..base._arguments import count, fraction, open_fraction
from ..base._errors import InputError, excerpt
from ..base._output import json_safe
from ..io._atomic import atomic_write_text, check_not_input


def option(parse, check, what: str):
    """An argparse type: `parse` the text, then the library's own check (`_arguments`), one message."""

    def convert(text: str):
        try:
            return check(parse(text), "option")
        except ValueError:  # a parse error, or the check's InputError (a ValueError)
            raise argparse.ArgumentTypeError(f"expected {what}, got {excerpt(text)}") from None

    return convert


positive_int = option(int, count, "a positive integer")
fraction_arg = option(float, fraction, "a number in [0, 1]")
open_fraction_arg = option(float, open_fraction, "a number strictly between 0 and 1")
seed_arg = option(int, lambda value, name: count(value, name, minimum=0), "an integer >= 0")


def write_json(path, data, inputs) -> None:
    """`data` as JSON at `path`, atomically, never over one of `inputs`."""
    # A non-finite number that reached this far is written as null with the
    # reason beside it (`_output.json_safe`), never the end of the run.
    atomic_write_text(path, json.dumps(json_safe(data), indent=1, allow_nan=False) + "\n", inputs)


def check_output(path, inputs, option: str = "--json") -> None:
    """Refuse a bad output path before any work is done (the refusal names `option`)."""
    if path is None:
        return
    try:
        check_not_input(path, inputs)
    except InputError as exc:
        raise InputError(exc.message, source=exc.source, field=option) from None
    folder = Path(path).parent
    if str(folder) and not folder.is_dir():
        raise InputError(f"folder {folder} does not exist", source=str(path), field=option)


#: `--quiet`: no progress lines (set by `_main.main`).
QUIET = {"on": False}


def progress(msg: str) -> None:
    """One progress line on stderr (`jaxupdate: msg ...`) unless `--quiet`."""
    if not QUIET["on"]:
        print(f"jaxupdate: {msg} ...", file=sys.stderr, flush=True)
