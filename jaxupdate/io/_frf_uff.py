"""Measured FRFs from and to a Universal File, dataset 58 (through `pyuff`).

Each dataset 58 of function type 4 (frequency response function) is one FRF:
response node and direction (`rsp_node`, `rsp_dir`), reference node and
direction (`ref_node`, `ref_dir`). Directions 1..6 are `ux uy uz rx ry rz` (a
negative direction flips the sign, as the format says); the ordinate type
gives the kind: 8 displacement (receptance), 11 velocity (mobility), 12
acceleration (accelerance). Datasets of function type 6 (ordinary coherence)
for the same pair are read as the coherence. All FRFs must share one frequency
axis, one kind, and form a full sensors x excitations set.

An abscissa flagged uneven (record 7, field 3 = 0: each line printed beside
its value, 6 or 5 significant digits) that is uniform to its printed precision
is re-snapped to that uniform grid, with a warning that says so
(`_frf_grid.uniform_grid`); one that is not uniform is refused, naming the
largest deviation in Hz, and not resampled.
"""

from __future__ import annotations

import warnings

import numpy as np

from ..base._errors import InputError
from ..data._frf_data import MeasuredFRF
from ._atomic import atomic_path, check_readable
from ._frf_grid import uniform_grid
from ._modes_uff import _check_uff_blocks, _pyuff

_DIRS = {1: "ux", 2: "uy", 3: "uz", 4: "rx", 5: "ry", 6: "rz"}
_CODES = {v: k for k, v in _DIRS.items()}
_KIND_OF = {8: "receptance", 11: "mobility", 12: "accelerance"}
_CODE_OF = {v: k for k, v in _KIND_OF.items()}
FRF_FUNC, COHERENCE_FUNC = 4, 6
# Fields pyuff's writer needs that carry nothing here (units, labels: SI, empty).
_RECORD_DEFAULTS = dict(
    id2="", id3="", id4="", id5="", ver_num=1, load_case_id=0, rsp_ent_name="NONE", ref_ent_name="NONE",
    z_axis_value=0.0, abscissa_len_unit_exp=0, abscissa_force_unit_exp=0, abscissa_temp_unit_exp=0,
    abscissa_axis_units_lab="Hz", ordinate_len_unit_exp=0, ordinate_force_unit_exp=0, ordinate_temp_unit_exp=0,
    ordinate_axis_units_lab="", orddenom_len_unit_exp=0, orddenom_force_unit_exp=0, orddenom_temp_unit_exp=0,
    orddenom_axis_units_lab="", z_axis_spec_data_type=0, z_axis_len_unit_exp=0, z_axis_force_unit_exp=0,
    z_axis_temp_unit_exp=0, z_axis_axis_units_lab="",
)


def uff_dataset_types(path) -> list[int]:
    """The dataset numbers of a Universal File, in file order (an `InputError` when it is not one)."""
    src = str(path)
    check_readable(path)

    def fail(message, field=None):
        raise InputError(message, source=src, field=field)

    _check_uff_blocks(src, fail)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return [int(t) for t in np.atleast_1d(_pyuff().UFF(src).get_set_types())]
    except Exception as exc:  # pyuff raises bare Exception on anything it cannot parse
        raise InputError(f"not a readable Universal File ({exc})", source=src) from None


def _point(node, direction, here, fail):
    try:
        node, direction = int(node), int(direction)
    except (TypeError, ValueError):
        fail(f"node and direction must be integers, got {node!r} {direction!r}", here)
    if abs(direction) not in _DIRS:
        fail(f"direction {direction} is not one of +-1..6 (ux uy uz rx ry rz)", here)
    return (node, _DIRS[abs(direction)]), (1.0 if direction > 0 else -1.0)


def read_frf_uff(path) -> MeasuredFRF:
    """Read FRFs (dataset 58, function type 4) and any coherence (type 6) from a Universal File."""
    src = str(path)
    types = uff_dataset_types(path)

    def fail(message, field=None):
        raise InputError(message, source=src, field=field)

    where = [i for i, t in enumerate(types) if t == 58]
    if not where:
        fail(f"no dataset 58 (function at nodes); found datasets {sorted(set(types)) or 'none'}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            dsets = _pyuff().UFF(src).read_sets(where)
    except Exception as exc:  # noqa: BLE001 - pyuff's bare Exception
        fail(f"cannot read dataset 58 ({exc})")
    if isinstance(dsets, dict):
        dsets = [dsets]
    frfs, coh, x0, kinds = {}, {}, None, set()
    printed, grid, snapped = None, None, 0
    for i, d in zip(where, dsets):
        here = f"dataset[{i}]"
        try:
            func = int(d["func_type"])
            rsp, s1 = _point(d["rsp_node"], d["rsp_dir"], here, fail)
            ref, s2 = _point(d["ref_node"], d["ref_dir"], here, fail)
            x = np.asarray(d["x"], dtype=float)
            y = np.asarray(d["data"])
            uneven = int(d.get("abscissa_spacing", 1)) == 0
        except KeyError as exc:
            fail(f"incomplete dataset 58 (no {exc})", here)
        if func not in (FRF_FUNC, COHERENCE_FUNC):
            continue
        if uneven:
            if printed is None or x.shape != printed.shape or not np.array_equal(x, printed):
                printed, grid = x, uniform_grid(x, fail, f"{here}.x")
            if grid is not None:
                x, snapped = grid.lines, snapped + 1
        if x0 is None:
            x0 = x
        elif x.shape != x0.shape or not np.allclose(x, x0, rtol=1e-9, atol=0):
            fail(f"frequency axis ({x.size} lines, {x[0]:g}-{x[-1]:g} Hz) differs from the first FRF's "
                 f"({x0.size} lines, {x0[0]:g}-{x0[-1]:g} Hz)", here)
        if y.shape != x.shape:
            fail(f"{y.size} ordinates for {x.size} abscissae", here)
        key = (rsp, ref)
        if func == FRF_FUNC:
            code = int(d.get("ordinate_spec_data_type", 8))
            if code not in _KIND_OF:
                fail(f"ordinate type {code} is not displacement (8), velocity (11) or acceleration (12)", here)
            kinds.add(_KIND_OF[code])
            if key in frfs:
                fail(f"a second FRF for response {rsp} and reference {ref}", here)
            frfs[key] = y.astype(complex) * s1 * s2
        else:
            coh[key] = np.abs(y).astype(float)
    if not frfs:
        fail("no dataset 58 of function type 4 (frequency response function)")
    if len(kinds) > 1:
        fail(f"FRFs of different kinds ({', '.join(sorted(kinds))}); convert them to one")
    sensors = list(dict.fromkeys(k[0] for k in frfs))
    refs = list(dict.fromkeys(k[1] for k in frfs))
    missing = [(s, r) for s in sensors for r in refs if (s, r) not in frfs]
    if missing:
        (s, r) = missing[0]
        fail(f"no FRF for response {s[0]}:{s[1]} and reference {r[0]}:{r[1]} (sensors x references must be complete)")
    if snapped:
        warnings.warn(f"{src}: {snapped} dataset(s) 58 with the abscissa flagged uneven: {grid.describe()}",
                      UserWarning, stacklevel=2)
    H = np.array([[frfs[(s, r)] for r in refs] for s in sensors])
    C = None
    if coh:
        if any((s, r) not in coh for s in sensors for r in refs):
            fail("coherence is given for some FRFs, not for all")
        C = np.array([[coh[(s, r)] for r in refs] for s in sensors])
    return MeasuredFRF(frequencies_hz=x0, frf=H, sensors=sensors, excitations=refs, kind=kinds.pop(), coherence=C, source=src)


def write_frf_uff(data: MeasuredFRF, path, inputs=()) -> None:
    """Write FRFs (and coherence) as datasets 58, atomically."""
    pyuff = _pyuff()
    f = data.frequencies_hz
    sets = []
    for o, (sn, sd) in enumerate(data.sensors):
        for i, (en, ed) in enumerate(data.excitations):
            for func, y in [(FRF_FUNC, data.frf[o, i])] + ([(COHERENCE_FUNC, data.coherence[o, i])] if data.coherence is not None else []):
                sets.append(pyuff.prepare_58(
                    func_type=func, rsp_node=sn, rsp_dir=_CODES.get(sd, 0), ref_node=en, ref_dir=_CODES.get(ed, 0),
                    ord_data_type=6 if func == FRF_FUNC else 4, num_pts=f.size, abscissa_spacing=1,
                    abscissa_min=float(f[0]), abscissa_inc=float(f[1] - f[0]), abscissa_spec_data_type=18,
                    ordinate_spec_data_type=_CODE_OF[data.kind] if func == FRF_FUNC else 0,
                    data=np.asarray(y, dtype=complex if func == FRF_FUNC else float), x=f,
                    id1="jaxupdate FRF" if func == FRF_FUNC else "jaxupdate coherence",
                    orddenom_spec_data_type=13 if func == FRF_FUNC else 0, **_RECORD_DEFAULTS,
                ))
    for k, (n, d) in enumerate(data.sensors + data.excitations):
        if d not in _CODES:
            raise InputError(f"direction {d!r} has no Universal File code (ux uy uz rx ry rz)", source=str(path), field=f"point {n}:{d}")
    with atomic_path(path, [data.source, *inputs]) as tmp:
        uff = pyuff.UFF(str(tmp))
        uff.write_sets(sets, mode="overwrite")
