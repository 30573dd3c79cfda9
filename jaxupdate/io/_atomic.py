"""Atomic output: write a temporary file beside the target, then rename."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path

from .._errors import InputError


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve() or (a.exists() and b.exists() and os.path.samefile(a, b))
    except OSError:
        return False


def check_not_input(path, inputs: Iterable) -> None:
    """Refuse to write over any of `inputs` (input files are never overwritten)."""
    out = Path(path)
    for src in inputs:
        if src is not None and _same_file(out, Path(src)):
            raise InputError("refusing to overwrite an input file", source=str(path), field="output")
    if out.is_dir():
        raise InputError("is a folder, not a file", source=str(path), field="output")


@contextlib.contextmanager
def atomic_path(path, inputs: Iterable = ()):
    """Yield a temporary path in the target's folder; rename it over `path` on success.

    On any exception the temporary file is removed and `path` is untouched.
    """
    out = Path(path)
    check_not_input(out, inputs)
    folder = out.parent if str(out.parent) else Path(".")
    if not folder.is_dir():
        raise InputError("folder does not exist", source=str(path), field="output")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise InputError(f"cannot write here: {exc.strerror or exc}", source=str(path), field="output") from None
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, out)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError):  # a full disk, a lost folder: the target is untouched
            raise InputError(f"cannot write: {exc.strerror or exc}", source=str(path), field="output") from None
        raise


def atomic_write_text(path, text: str, inputs: Iterable = ()) -> None:
    with atomic_path(path, inputs) as tmp:
        tmp.write_text(text, encoding="utf-8")


def atomic_write_bytes(path, data: bytes, inputs: Iterable = ()) -> None:
    with atomic_path(path, inputs) as tmp:
        tmp.write_bytes(data)
