"""Measured modes as a Universal File, dataset 55: reader and writer (through pyuff).

Dataset 55 ("data at nodes", normal modes, analysis type 2) holds per node up
to six components `r1..r6`, read here as `ux, uy, uz, rx, ry, rz` (formats.md:
`r1`, `r2` are ux, uy and `r6` is rz). It stores values with six significant
digits (Fortran `E13.5`), so a write and read back loses digits beyond that; a
second write of what was read is exact. The uncertainty block, which dataset 55
has no field for, is kept in ID line 2. The exceptions of `pyuff` never leave
this module.
"""

from __future__ import annotations

import math
import re
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from ..base._errors import InputError, excerpt
from ..data._measured import MeasuredModes
from ._atomic import atomic_path, check_readable
from ._modes_json import FORMAT

#: Dataset 55 components r1..r6 and the DOF names they carry.
UFF_DOFS: tuple[str, ...] = ("ux", "uy", "uz", "rx", "ry", "rz")

#: Dataset 55 record 6, specific data type: the ones whose values at the
#: nodes are a normal mode's shape up to a scale and a sign (velocity and
#: acceleration of a normal mode are its displacement times i omega and
#: -omega^2); "unknown" and "general" are read as displacement with a warning;
#: every other type (stress, strain, force, temperature, ...) is refused.
SHAPE_SPEC_TYPES = (8, 11, 12)
UNKNOWN_SPEC_TYPES = (0, 1)
SPEC_TYPE_NAMES = {
    0: "unknown", 1: "general", 2: "stress", 3: "strain", 4: "element force", 5: "temperature", 6: "heat flux",
    7: "strain energy", 8: "displacement", 9: "reaction force", 10: "kinetic energy", 11: "velocity",
    12: "acceleration", 13: "strain energy density", 14: "kinetic energy density", 15: "hydrostatic pressure",
    16: "heat gradient", 17: "code check value", 18: "coefficient of pressure",
}

_UNC_LINE = re.compile(r"uncertainty\s+frequency_pct=(\S+)\s+shape_pct=(\S+)")


def _pyuff():
    import pyuff  # imported lazily: only the UFF readers need it

    return pyuff


def _uff_tags(data: bytes) -> list[int]:
    """Offsets of the `    -1` lines that open and close datasets, found as `pyuff` finds them."""
    tags, ind = [], -1
    while True:
        ind = data.find(b"    -1", ind + 1)
        if ind == -1:
            return tags
        end = ind + 6
        if end == len(data) or data[end] in (10, 13) or data[end : ind + 80] == b" " * 74:
            tags.append(ind)


def _check_uff_blocks(src: str, fail: Callable) -> None:
    """Refuse a file `pyuff` would read in part: a dataset left open, data outside the datasets.

    `pyuff` pairs the `-1` lines and silently drops whatever is not between a
    pair, so a truncated file would lose its last modes without a word.
    """
    try:
        data = Path(src).read_bytes()
    except OSError as exc:
        fail(f"cannot read the file: {exc.strerror or exc}")
    tags = _uff_tags(data)
    if len(tags) < 2:
        return  # no dataset at all: pyuff's reading says so
    line = lambda offset: data.count(b"\n", 0, offset) + 1
    if len(tags) % 2:
        fail(f"truncated: the dataset that opens at line {line(tags[-1])} is never closed by a -1 line")
    edges = [0] + [t + 6 for t in tags[1::2]]
    starts = tags[0::2] + [len(data)]
    for a, b in zip(edges, starts):
        if data[a:b].strip():
            fail(f"data outside any dataset at line {line(a + len(data[a:b]) - len(data[a:b].lstrip()))} "
                 "(a -1 line missing? the file may be damaged)")


def read_modes_uff(path, sensors: Sequence[tuple[int, str]] | None = None) -> MeasuredModes:
    """Read normal modes from a Universal File, dataset 55 (as written by `pyuff`).

    Each dataset 55 with analysis type 2 (normal mode) is one mode, in file order;
    its frequency is record 8 field 1. Node numbers are model node ids and the
    components `r1..r6` are the DOFs `ux, uy, uz, rx, ry, rz`. Without `sensors`,
    the sensors are the components that are non-zero in at least one mode,
    ordered by node (in the order of the first dataset) then component. Other
    dataset types (nodes, trace lines, ...) are ignored.

    **Arguments:**

    - `path`: the file (`.uff` or `.unv`).
    - `sensors`: optional `(node, dof)` pairs to read, in this order.

    **Returns:**

    A `MeasuredModes` with `source = str(path)`; the uncertainty is the one that
    `write_modes_uff` keeps in ID line 2; otherwise the defaults, with
    `uncertainty_stated = False` (a plain dataset 55 states none).

    **Raises:**

    `InputError` naming the file: not a Universal File, no normal-mode dataset 55,
    complex data, node lists that differ between modes, a bad frequency, a
    requested sensor absent from the file.
    """
    src = str(path)
    check_readable(path)

    def fail(message, field=None):
        raise InputError(message, source=src, field=field)

    _check_uff_blocks(src, fail)
    where, dsets = _mode_datasets(src, fail)
    nodes: list[int] | None = None
    freqs: list[float] = []
    columns: list[np.ndarray] = []
    unc = {}
    assumed = False
    for i, d in zip(where, dsets):
        here = f"dataset[{i}]"
        node_nums, freq, spec_type = _mode_header(d, here, fail)
        if spec_type in UNKNOWN_SPEC_TYPES:
            if not assumed:
                warnings.warn(
                    f"{src}: {here}.spec_data_type: specific data type {spec_type} ({SPEC_TYPE_NAMES[spec_type]}); "
                    "the values are read as displacement mode shapes",
                    UserWarning,
                    stacklevel=2,
                )
            assumed = True
        nodes = _same_nodes(node_nums, nodes, here, fail)
        if not math.isfinite(freq) or freq <= 0.0:
            fail(f"frequency must be a positive finite number, got {freq}", f"{here}.freq")
        freqs.append(freq)
        columns.append(_mode_components(d, node_nums, nodes, here, fail))
        if not unc:
            unc = _uncertainty(d, here, fail)

    if nodes is None or not columns:
        fail("no mode shape could be read from the datasets 55")
    all_sensors = [(n, dof) for n in nodes for dof in UFF_DOFS]
    shapes = np.stack(columns, axis=1)
    keep = _kept_rows(shapes, all_sensors, sensors, fail)
    return MeasuredModes(
        sensors=tuple(all_sensors[k] for k in keep),
        frequencies_hz=np.asarray(freqs),
        shapes=shapes[np.asarray(keep, dtype=int), :],
        source=src,
        **unc,
        uncertainty_stated=bool(unc),  # no line: the file states none, the engine estimates it
    )


def _mode_datasets(src: str, fail: Callable) -> tuple[list[int], list[dict]]:
    """The indices of the datasets 55 in the file and their contents, as `pyuff` reads them."""
    pyuff = _pyuff()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            uff = pyuff.UFF(src)
            types = [int(t) for t in np.atleast_1d(uff.get_set_types())]
            where = [i for i, t in enumerate(types) if t == 55]
            dsets = uff.read_sets(where) if where else []
    except Exception as exc:  # pyuff raises bare Exception on anything it cannot parse
        fail(f"not a readable Universal File ({exc})")
    if isinstance(dsets, dict):
        dsets = [dsets]
    if not types:
        fail("not a Universal File: no dataset found (expected datasets 55 with mode shapes)")
    if not where:
        fail(f"no dataset 55 (data at nodes) with mode shapes; found datasets {sorted(set(types))}")
    return where, dsets


def _mode_header(d: dict, here: str, fail: Callable) -> tuple[list[int], float, int]:
    """`(node numbers, frequency, specific data type)` of one dataset 55, refused unless a real normal mode."""
    try:
        analysis = int(d["analysis_type"])
        data_type = int(d.get("data_type", 2))
        node_nums = [int(n) for n in np.atleast_1d(d["node_nums"])]
        freq = float(d["freq"]) if analysis == 2 else None
    except (KeyError, TypeError, ValueError, OverflowError) as exc:
        fail(f"incomplete dataset 55 ({exc})", here)
    if analysis != 2:
        fail(f"dataset 55 of analysis type {analysis}; only normal modes (analysis type 2) are read", here)
    if data_type != 2:
        fail("complex mode shapes (data type 5); only real normal modes are read", here)
    try:
        spec_type = int(d.get("spec_data_type", 8))
    except (TypeError, ValueError, OverflowError):
        fail(f"specific data type is not an integer: {str(d.get('spec_data_type'))[:40]!r}", f"{here}.spec_data_type")
    if spec_type not in UNKNOWN_SPEC_TYPES and spec_type not in SHAPE_SPEC_TYPES:
        fail(
            f"specific data type {spec_type} ({SPEC_TYPE_NAMES.get(spec_type, 'not a known type')}) is not a mode "
            "shape; expected displacement (8), velocity (11) or acceleration (12)",
            f"{here}.spec_data_type",
        )
    return node_nums, freq, spec_type


def _same_nodes(node_nums: list[int], nodes: list[int] | None, here: str, fail: Callable) -> list[int]:
    """The first mode's node list, checked against this mode's (distinct, positive, the same set)."""
    if len(set(node_nums)) != len(node_nums):
        fail("a node appears twice", f"{here}.node_nums")
    if any(n <= 0 for n in node_nums):
        fail("node numbers must be positive", f"{here}.node_nums")
    if nodes is None:
        return node_nums
    if set(node_nums) != set(nodes):
        fail(
            f"node list differs from the first mode's (nodes {sorted(set(node_nums) ^ set(nodes))[:5]} "
            "in one but not the other); every mode must be given at the same nodes",
            f"{here}.node_nums",
        )
    return nodes


def _mode_components(d: dict, node_nums: list[int], nodes: list[int], here: str, fail: Callable) -> np.ndarray:
    """One mode's `r1..r6` at `nodes` (in the first mode's order), flattened node by node."""
    order = {n: k for k, n in enumerate(node_nums)}
    rows = [order[n] for n in nodes]
    comp = np.zeros((len(nodes), len(UFF_DOFS)))
    for c in range(len(UFF_DOFS)):
        values = d.get(f"r{c + 1}")
        if values is None:
            continue
        try:
            values = np.atleast_1d(np.asarray(values, dtype=np.float64))
        except (TypeError, ValueError, OverflowError):
            fail(f"r{c + 1} is not a list of real numbers", f"{here}.r{c + 1}")
        if values.size != len(node_nums):
            fail(f"r{c + 1} has {values.size} values for {len(node_nums)} nodes", f"{here}.r{c + 1}")
        comp[:, c] = values[rows]
    if not np.all(np.isfinite(comp)):
        fail("shape contains NaN or inf", here)
    return comp.reshape(-1)


def _uncertainty(d: dict, here: str, fail: Callable) -> dict:
    """The uncertainty block `write_modes_uff` keeps in ID line 2, `{}` when there is none."""
    match = _UNC_LINE.search(str(d.get("id2", "")))
    if not match:
        return {}
    try:
        return {"frequency_pct": float(match.group(1)), "shape_pct": float(match.group(2))}
    except ValueError:
        fail(f"cannot read the uncertainty in ID line 2: {match.group(0)!r}", f"{here}.id2")


def _kept_rows(shapes: np.ndarray, all_sensors: list, sensors, fail: Callable):
    """Rows of `shapes` to keep: the requested `sensors` in their order, or every row not zero in all modes."""
    if sensors is None:
        keep = np.flatnonzero(np.any(shapes != 0.0, axis=1))
        if keep.size == 0:
            fail("every mode shape is zero at every node")
        return keep
    index = {s: k for k, s in enumerate(all_sensors)}
    keep = []
    for k, entry in enumerate(sensors):
        try:
            key = (int(entry[0]), str(entry[1]))
        except (TypeError, ValueError, IndexError):
            raise InputError(f"a sensor is a (node, dof) pair, got {excerpt(entry)}", source="argument",
                             field=f"sensors[{k}]") from None
        if key[1] not in UFF_DOFS:
            raise InputError(f"{key[1]!r} is not a Universal File component; expected one of "
                             f"{', '.join(UFF_DOFS)}", source="argument", field=f"sensors[{k}]")
        if key not in index:
            fail(f"sensor [{key[0]}, {key[1]!r}]: node {key[0]} is not in the file", f"sensors[{k}]")
        keep.append(index[key])
    return keep


def write_modes_uff(data: MeasuredModes, path) -> None:
    """Write measured modes as a Universal File, one dataset 55 per mode, atomically.

    Normal modes (analysis type 2), displacement (specific data type 8), real
    data; 3 values per node (`ux, uy, uz`) when no sensor is a rotation, 6 (`ux,
    uy, uz, rx, ry, rz`) otherwise, zeros where a node has no sensor. The
    uncertainty is kept in ID line 2 (`read_modes_uff` reads it back), unless
    the data stated none (`MeasuredModes.uncertainty_stated`). Values keep
    six significant digits, the format's `E13.5`.

    **Arguments:**

    - `data`: the measured modes; every sensor DOF must be one of `ux, uy, uz, rx, ry, rz`.
    - `path`: the destination (`.uff` or `.unv`).

    **Raises:**

    `InputError` for a sensor DOF that a Universal File cannot hold, when `path`
    is the file `data` was read from, or when it cannot be written.
    """
    target = str(path)
    for k, (node, dof) in enumerate(data.sensors):
        if dof not in UFF_DOFS:
            raise InputError(
                f"sensor [{node}, {dof!r}]: a Universal File holds only {', '.join(UFF_DOFS)}",
                source=target,
                field=f"sensors[{k}]",
            )
    nodes = list(dict.fromkeys(node for node, _ in data.sensors))
    rotations = any(UFF_DOFS.index(dof) >= 3 for _, dof in data.sensors)
    n_comp = 6 if rotations else 3
    node_row = {n: k for k, n in enumerate(nodes)}
    unc_line = f"uncertainty frequency_pct={data.frequency_pct!r} shape_pct={data.shape_pct!r}"
    if len(unc_line) > 80:
        unc_line = f"uncertainty frequency_pct={data.frequency_pct:.10g} shape_pct={data.shape_pct:.10g}"
    if not data.uncertainty_stated:  # none stated: none written, so that it reads back as not stated
        unc_line = "NONE"
    dsets = []
    for j in range(data.n_modes):
        comp = np.zeros((len(nodes), 6))
        for (node, dof), value in zip(data.sensors, data.shapes[:, j]):
            comp[node_row[node], UFF_DOFS.index(dof)] = value
        fields = {f"r{c + 1}": comp[:, c].copy() for c in range(n_comp)}
        dsets.append(
            dict(
                type=55,
                id1=FORMAT,
                id2=unc_line,
                id3="NONE",
                id4="NONE",
                id5=f"mode {j + 1} frequency {float(data.frequencies_hz[j]):.6g} Hz",
                model_type=1,
                analysis_type=2,
                data_ch=3 if rotations else 2,
                spec_data_type=8,
                data_type=2,
                n_data_per_node=n_comp,
                load_case=1,
                mode_n=j + 1,
                freq=float(data.frequencies_hz[j]),
                modal_m=0.0,
                modal_damp_vis=0.0,
                modal_damp_his=0.0,
                node_nums=np.asarray(nodes, dtype=int),
                **fields,
            )
        )
    pyuff = _pyuff()

    with atomic_path(target, inputs=[data.source]) as tmp:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                pyuff.UFF(str(tmp)).write_sets(dsets, mode="overwrite")
        except Exception as exc:  # pyuff raises bare Exception
            raise InputError(f"could not write the file: {exc}", source=target, field="output") from exc
