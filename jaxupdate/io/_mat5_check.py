"""A MAT-file (level 5) walked before `scipy.io.loadmat` reads it: every size checked against what holds it.

`scipy.io.loadmat` parses level-5 files in compiled code that trusts the
sizes the file states. On damaged bytes it crashes the process (a
segmentation fault: about 5 % of byte-damaged copies of a valid matrix model,
found by `tests/test_fuzz.py`; scipy 1.17) instead of raising. A user's
damaged file must get a one-line error naming it, so the structure is walked
here first, in Python, and refused where it cannot be what it says:

- the 128-byte header with its endian indicator (`IM` / `MI`);
- every data element's tag (the small-element form too) inside the bytes
  that hold it, and padded to 8 bytes;
- a compressed element (`miCOMPRESSED`) inflated (`zlib`, bounded by
  `MAX_INFLATED`) and walked in turn;
- a matrix (`miMATRIX`): its array flags, dimensions and name sub-elements;
  then, by class, numeric and character data of exactly `prod(dims)` entries
  (real and, when flagged complex, imaginary part), a sparse matrix's `ir`,
  `jc` (`ncols + 1` entries) and data of `jc[-1]` entries at least, a cell's
  `prod(dims)` matrices walked in turn. Structs, objects and the other
  classes are refused: a `jaxupdate.matrices/1` file holds none.

Reference: MathWorks, "MAT-File Format" (level 5 MAT-files: data element
tags, `miMATRIX` sub-elements, array classes).
"""

from __future__ import annotations

import math
import struct
import zlib

from ..base._errors import InputError

#: Sizes in bytes of the level-5 data types (miINT8 .. miUINT64; miUTF8 .. miUTF32 for characters).
_SIZES = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, 7: 4, 9: 8, 12: 8, 13: 8, 16: 1, 17: 2, 18: 4}
_MATRIX, _COMPRESSED = 14, 15
_CELL, _STRUCT, _OBJECT, _CHAR, _SPARSE = 1, 2, 3, 4, 5
_NUMERIC = frozenset(range(6, 16))  # double, single, int8 .. uint64
_COMPLEX = 0x0800
#: The most bytes a compressed element may inflate to (a matrix model of 1e4 DOFs with a few dozen
#: sparse matrices is far below).
MAX_INFLATED = 1 << 31
_MAX_DEPTH = 8


class _Damaged(Exception):
    pass


def check_mat5(raw: bytes, source: str) -> None:
    """Refuse (`InputError`, naming `source`) a level-5 MAT-file whose structure `loadmat` cannot trust.

    Files that are not level 5 (level 4, or HDF5-based 7.3) are left to `loadmat` and the reader.
    """
    if len(raw) < 128 or raw[126:128] not in (b"IM", b"MI") or raw[:4] == b"\x89HDF":
        return
    order = "<" if raw[126:128] == b"IM" else ">"
    try:
        for what, data in _elements(raw, 128, len(raw), order, top=True):
            _variable(what, data, order, 0)
    except _Damaged as exc:
        raise InputError(f"cannot read matrix model: damaged MAT-file ({exc})", source=source) from None


def _elements(buf: bytes, start: int, end: int, order: str, top: bool = False):
    """`(type, bytes)` of each data element in `buf[start:end]`."""
    off = start
    while off < end:
        if end - off < 8:
            if top and not buf[off:end].strip(b"\x00"):
                return  # zero padding at the end of the file
            raise _Damaged(f"a data element cut short at byte {off}")
        first, n = struct.unpack_from(order + "II", buf, off)
        if first >> 16:  # small data element: type and size in the first word, data in the second
            t, n = first & 0xFFFF, first >> 16
            if n > 4:
                raise _Damaged(f"a small data element of {n} bytes at byte {off}")
            yield t, buf[off + 4: off + 4 + n]
            off += 8
            continue
        body = off + 8
        if n > end - body:
            raise _Damaged(f"an element of {n} bytes at byte {off}, where {end - body} remain")
        yield first, buf[body: body + n]
        off = body + n + (0 if first == _COMPRESSED else (-n) % 8)
        if off > end and first != _COMPRESSED:
            if top and off - end < 8:
                return
            raise _Damaged(f"an element's padding runs past its end at byte {end}")


def _variable(t: int, data: bytes, order: str, depth: int) -> None:
    if t == _COMPRESSED:
        try:
            d = zlib.decompressobj()
            inflated = d.decompress(data, MAX_INFLATED)
            if d.unconsumed_tail:
                raise _Damaged(f"a compressed element inflates beyond {MAX_INFLATED} bytes")
        except zlib.error as exc:
            raise _Damaged(f"a compressed element does not inflate: {exc}") from None
        inner = list(_elements(inflated, 0, len(inflated), order, top=True))
        if len(inner) != 1:
            raise _Damaged(f"a compressed element holds {len(inner)} elements, not one")
        _variable(*inner[0], order, depth)
        return
    if t != _MATRIX:
        raise _Damaged(f"a top-level element of type {t}, not a matrix")
    _matrix(data, order, depth)


def _numbers(t: int, data: bytes, what: str) -> int:
    """How many numbers of type `t` `data` holds (whole: its size a multiple of the type's)."""
    size = _SIZES.get(t)
    if size is None:
        raise _Damaged(f"{what} of unknown data type {t}")
    if len(data) % size:
        raise _Damaged(f"{what}: {len(data)} bytes are not whole numbers of {size}")
    return len(data) // size


def _ints(t: int, data: bytes, what: str, order: str) -> list[int]:
    codes = {1: "b", 2: "B", 3: "h", 4: "H", 5: "i", 6: "I", 12: "q", 13: "Q"}
    if t not in codes:
        raise _Damaged(f"{what} of data type {t}, not integers")
    n = _numbers(t, data, what)
    return list(struct.unpack(f"{order}{n}{codes[t]}", data))


def _matrix(data: bytes, order: str, depth: int) -> None:
    if depth > _MAX_DEPTH:
        raise _Damaged(f"cells nested deeper than {_MAX_DEPTH}")
    parts = list(_elements(data, 0, len(data), order))
    if len(parts) < 3:
        raise _Damaged("a matrix without its flags, dimensions and name")
    (tf, flags), (td, dims_b), (tn, name) = parts[:3]
    words = _ints(tf, flags, "array flags", order)
    if len(words) != 2:
        raise _Damaged(f"array flags of {len(words)} words, not 2")
    cls, complex_ = words[0] & 0xFF, bool(words[0] & _COMPLEX)
    dims = _ints(td, dims_b, "dimensions", order)
    if len(dims) < 2 or any(d < 0 for d in dims):
        raise _Damaged(f"dimensions {dims}")
    if tn not in (1, 2, 16):
        raise _Damaged(f"an array name of data type {tn}")
    label = name.decode("latin-1") or "a matrix"
    count = math.prod(dims)
    rest = parts[3:]
    if cls in _NUMERIC or cls == _CHAR:
        want = 2 if complex_ else 1
        if len(rest) != want:
            raise _Damaged(f"{label}: {len(rest)} data parts, expected {want}")
        for t, d in rest:
            if cls == _CHAR and t == 16:  # UTF-8: a character may take several bytes
                continue
            n = _numbers(t, d, label)
            if n != count:
                raise _Damaged(f"{label}: {n} numbers for dimensions {dims}")
        return
    if cls == _SPARSE:
        if len(dims) != 2:
            raise _Damaged(f"{label}: a sparse matrix of dimensions {dims}")
        if len(rest) != (4 if complex_ else 3):
            raise _Damaged(f"{label}: {len(rest)} parts of a sparse matrix")
        ir = _numbers(rest[0][0], rest[0][1], f"{label} row indices")
        jc = _ints(rest[1][0], rest[1][1], f"{label} column starts", order)
        if len(jc) != dims[1] + 1 or jc[0] != 0 or any(b < a for a, b in zip(jc, jc[1:])):
            raise _Damaged(f"{label}: column starts inconsistent with {dims[1]} columns")
        nnz = jc[-1]
        if ir < nnz or any(_numbers(t, d, label) < nnz for t, d in rest[2:]):
            raise _Damaged(f"{label}: fewer than its {nnz} entries")
        return
    if cls == _CELL:
        if len(rest) != count:
            raise _Damaged(f"{label}: {len(rest)} cells for dimensions {dims}")
        for t, d in rest:
            if t != _MATRIX:
                raise _Damaged(f"{label}: a cell of data type {t}")
            _matrix(d, order, depth + 1)
        return
    what = {_STRUCT: "a struct", _OBJECT: "an object"}.get(cls, f"an array of class {cls}")
    raise _Damaged(f"{label} is {what}, which a matrix model does not hold")
