"""Measured FRFs as a `jaxupdate.frf/1` `.npz` file: reader and writer.

Keys (README, "FRF input"): `format`, `frequencies_hz` `(line,)`, `frf`
`(out, in, line)` complex, `sensors` `(out,)` and `excitations` `(in,)` labels
`"<node>:<dof>"`, optional `kind` (receptance, mobility, accelerance; default
receptance) and `coherence` `(out, in, line)`.
"""

from __future__ import annotations

import io
import zipfile

import numpy as np

from ..base._errors import InputError
from ..data._frf_data import MeasuredFRF
from ._atomic import atomic_write_bytes, check_readable

FORMAT = "jaxupdate.frf/1"
_KEYS = ("format", "frequencies_hz", "frf", "sensors", "excitations", "kind", "coherence")


def _labels(value, name: str, fail) -> list[tuple[int, str]]:
    arr = np.asarray(value)
    if arr.ndim != 1 or arr.dtype.kind not in "US":
        fail(f"must be a vector of \"<node>:<dof>\" strings, got {arr.dtype} of shape {arr.shape}", name)
    out = []
    for k, text in enumerate(arr.astype(str)):
        node, sep, dof = text.partition(":")
        try:
            out.append((int(node), dof))
        except ValueError:
            fail(f"label {text!r} is not \"<node>:<dof>\"", f"{name}[{k}]")
        if not sep:
            fail(f"label {text!r} is not \"<node>:<dof>\"", f"{name}[{k}]")
    return out


def _scalar_text(value, name: str, fail) -> str:
    arr = np.asarray(value)
    if arr.ndim != 0 or arr.dtype.kind not in "US":
        fail(f"must be a string, got {arr.dtype} of shape {arr.shape}", name)
    return str(arr)


def read_frf_npz(path) -> MeasuredFRF:
    """Read a `jaxupdate.frf/1` `.npz` file; an `InputError` naming the file and key for anything wrong."""
    src = str(path)
    check_readable(path)

    def fail(message, field=None):
        raise InputError(message, source=src, field=field)

    try:
        with np.load(src, allow_pickle=False) as z:
            doc = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        fail(f"not a readable .npz file ({' '.join(str(exc).split())})")
    if "format" not in doc:
        fail(f"missing key (expected {FORMAT!r})", "format")
    fmt = _scalar_text(doc["format"], "format", fail)
    if fmt != FORMAT:
        fail(f"expected {FORMAT!r}, got {fmt!r}", "format")
    for key in ("frequencies_hz", "frf", "sensors", "excitations"):
        if key not in doc:
            fail("missing key", key)
    unknown = sorted(set(doc) - set(_KEYS))
    if unknown:
        fail(f"unknown key(s) {', '.join(unknown)} (known: {', '.join(_KEYS)})", unknown[0])
    kind = _scalar_text(doc["kind"], "kind", fail) if "kind" in doc else "receptance"
    return MeasuredFRF(
        frequencies_hz=doc["frequencies_hz"], frf=doc["frf"],
        sensors=_labels(doc["sensors"], "sensors", fail), excitations=_labels(doc["excitations"], "excitations", fail),
        kind=kind, coherence=doc.get("coherence"), source=src,
    )


def write_frf_npz(data: MeasuredFRF, path, inputs=()) -> None:
    """Write FRFs as a `jaxupdate.frf/1` `.npz` file, atomically."""
    arrays = {
        "format": np.array(FORMAT),
        "frequencies_hz": data.frequencies_hz,
        "frf": data.frf,
        "sensors": np.array([f"{n}:{d}" for n, d in data.sensors]),
        "excitations": np.array([f"{n}:{d}" for n, d in data.excitations]),
        "kind": np.array(data.kind),
    }
    if data.coherence is not None:
        arrays["coherence"] = data.coherence
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue(), [data.source, *inputs])
