"""The package's one atomic writer, and the check that an input file is readable.

Every output goes to a temporary file in the target's folder and is renamed
over the target (`os.replace`, atomic on POSIX and Windows): a reader sees the
old file or the new one, never half of one, and on any failure the target is
left as it was. Input files are never overwritten. The temporary file is created
private (`mkstemp`, 0600) and given the mode the user's umask asks for before
the rename, as any other tool's output would have.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path

from ..base._errors import InputError


def check_readable(path) -> Path:
    """`path` as a `Path`; an `InputError` naming it when it is missing or not a regular file."""
    p = Path(path)
    if not p.exists():
        raise InputError("file not found", source=str(path))
    if not p.is_file():
        raise InputError("not a regular file", source=str(path))
    return p


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve() or (a.exists() and b.exists() and os.path.samefile(a, b))
    except OSError:
        return False


def _umask() -> int:
    # os.umask can only be read by setting it; set it straight back.
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def check_not_input(path, inputs: Iterable) -> None:
    """Refuse to write over any of `inputs` (input files are never overwritten)."""
    out = Path(path)
    for src in inputs:
        if src is not None and _same_file(out, Path(src)):
            raise InputError(
                "refusing to overwrite an input file; write to another file", source=str(path), field="output"
            )
    if out.is_dir():
        raise InputError("is a folder, not a file", source=str(path), field="output")


@contextlib.contextmanager
def atomic_path(path, inputs: Iterable = ()):
    """Yield a temporary path in the target's folder; rename it over `path` on success.

    On any exception the temporary file is removed and `path` is untouched; an
    `OSError` (a full disk, a lost folder) becomes an `InputError` naming `path`.
    """
    out = Path(path)
    check_not_input(out, inputs)
    folder = out.parent if str(out.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(f"folder {folder} does not exist", source=str(path), field="output")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise InputError(f"cannot write here: {exc.strerror or exc}", source=str(path), field="output") from None
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, out)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise InputError(
                f"could not write the file: {exc.strerror or exc}", source=str(path), field="output"
            ) from None
        raise


def atomic_write_text(path, text: str, inputs: Iterable = ()) -> None:
    with atomic_path(path, inputs) as tmp:
        tmp.write_text(text, encoding="utf-8")


def atomic_write_bytes(path, data: bytes, inputs: Iterable = ()) -> None:
    with atomic_path(path, inputs) as tmp:
        tmp.write_bytes(data)
