"""Property-based and fuzz tests (hypothesis): random valid frames must solve,
random corruptions of valid files must be refused cleanly.

"Cleanly" means an `InputError` (the CLI's exit 2) naming the file, or for a
model that reads but cannot be solved a `NumericalError` (exit 3); never another
exception type, never a hang (every reader call runs under an alarm). Where an
independent judgement finds the file structurally damaged (a required key
gone, a number replaced by a non-number or a non-finite one, bytes the
format's own parser cannot read, a cut-short Universal File, a non-finite
matrix), it must be refused: accepting it fails the test. Every
setting is derandomized, so CI sees the same examples on every run.

With `JAXUPDATE_TALLY=FILE` in the environment, each module appends one JSON
line with its counts (distinct inputs by kind and outcome) to FILE: the table
of the reliability issue is made from it.
"""

import collections
import contextlib
import copy
import io
import json
import os
import signal
import subprocess
import sys
import tomllib
import warnings

import numpy as np
import pytest
import scipy.io
import scipy.linalg
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxupdate.cli._main import main
from jaxupdate.base._errors import InputError, NumericalError
from jaxupdate.model._frame import FrameSpec, validate
from jaxupdate.modal._analysis import modal_analysis
from jaxupdate.model._frames import frame_affine_model
from jaxupdate.correlation._correlate import correlate
from jaxupdate import MeasuredModes
from jaxupdate.io import (
    load_model,
    read_modes,
    read_model_file,
    spec_to_dict,
    write_matrix_model,
    write_model_file,
    write_modes_json,
    write_modes_uff,
)

from _frames import portal
from test_model_file import GOOD, shear_building

#: `JAXUPDATE_FUZZ_SCALE=k` multiplies every example count (a longer sweep, same seeds).
SCALE = max(1, int(os.environ.get("JAXUPDATE_FUZZ_SCALE", "1")))

FUZZ = settings(
    max_examples=40 * SCALE,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

# ---------------------------------------------------------------- bookkeeping

#: kind -> {sha of the input: outcome}; distinct inputs only.
SEEN: dict[str, dict[str, str]] = collections.defaultdict(dict)


def _record(kind: str, content: bytes, outcome: str) -> None:
    import hashlib

    SEEN[kind][hashlib.sha256(content).hexdigest()] = outcome


@pytest.fixture(scope="module", autouse=True)
def _tally():
    yield
    path = os.environ.get("JAXUPDATE_TALLY")
    if path:
        counts = {k: dict(collections.Counter(v.values())) for k, v in SEEN.items()}
        with open(path, "a") as fh:
            fh.write(json.dumps({"module": "test_fuzz", "counts": counts}) + "\n")


class Hang(Exception):
    pass


@contextlib.contextmanager
def no_hang(seconds=20.0):
    """Fail instead of hanging: a reader must return (or refuse) in time."""

    def alarm(signum, frame):
        raise Hang(f"no answer within {seconds} s")

    old = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def outcome_of(fn, path) -> str:
    """Run `fn`; 'accepted', 'refused' (InputError naming the file) or 'numerical'."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # unknown keys are warned about; the warning is tested elsewhere
        try:
            with no_hang():
                fn()
        except InputError as exc:
            line = str(exc)
            assert "\n" not in line and "Traceback" not in line
            assert str(path) in line, line
            return "refused"
        except NumericalError as exc:
            assert "\n" not in str(exc)
            return "numerical"
    return "accepted"


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


# ---------------------------------------------------------------- random valid frames


@st.composite
def frames(draw):
    """A connected plane frame with supports that leave no mechanism."""
    layout = draw(st.sampled_from(["tree", "grid"]))
    if layout == "tree":
        n = draw(st.integers(2, 6))
        cells = draw(
            st.lists(st.tuples(st.integers(0, 5), st.integers(0, 5)), min_size=n, max_size=n, unique=True)
        )
        links = [(draw(st.integers(0, k - 1)), k) for k in range(1, n)]
    else:
        nx, ny = draw(st.sampled_from([(2, 2), (3, 2), (2, 3)]))
        cells = [(i, j) for j in range(ny) for i in range(nx)]
        at = {c: k for k, c in enumerate(cells)}
        links = [(at[(i, j)], at[(i + 1, j)]) for j in range(ny) for i in range(nx - 1)]
        links += [(at[(i, j)], at[(i, j + 1)]) for j in range(ny - 1) for i in range(nx)]
        n = len(cells)
    dx = draw(st.floats(0.5, 3.0))
    dy = draw(st.floats(0.5, 3.0))
    ids = draw(st.lists(st.integers(1, 10**6), min_size=n, max_size=n, unique=True))
    eids = draw(st.lists(st.integers(1, 10**6), min_size=len(links), max_size=len(links), unique=True))
    n_mat = draw(st.integers(1, 2))
    materials = {
        f"m{k}": {"E": draw(st.floats(1e9, 3e11)), "rho": draw(st.floats(500.0, 8000.0))} for k in range(n_mat)
    }
    sections = {}
    for k in range(draw(st.integers(1, 3))):
        a = draw(st.floats(1e-4, 1e-2))
        sections[f"s{k}"] = {"A": a, "I": a * a * draw(st.floats(0.05, 1.0))}
    elements = tuple(
        (eids[k], ids[a], ids[b], f"m{draw(st.integers(0, n_mat - 1))}", f"s{draw(st.integers(0, len(sections) - 1))}")
        for k, (a, b) in enumerate(links)
    )
    nodes = tuple((ids[k], cells[k][0] * dx, cells[k][1] * dy) for k in range(n))
    kind = draw(st.sampled_from(["clamp", "pins", "free", "pin+spring"]))
    two = draw(st.lists(st.sampled_from(ids), min_size=2, max_size=2, unique=True))
    supports, springs = (), ()
    if kind == "clamp":
        supports = ((two[0], ("ux", "uy", "rz")),)
    elif kind == "pins":
        supports = ((two[0], ("ux", "uy")), (two[1], ("ux", "uy")))
    elif kind == "pin+spring":
        supports = ((two[0], ("ux", "uy")),)
        springs = ((two[0], "rz", draw(st.floats(1e4, 1e8))),)
    masses = tuple(
        (node, draw(st.floats(0.1, 100.0))) for node in draw(st.lists(st.sampled_from(ids), max_size=2, unique=True))
    )
    spec = FrameSpec(
        name="random",
        mass=draw(st.sampled_from(["consistent", "lumped"])),
        materials=materials,
        sections=sections,
        nodes=nodes,
        elements=elements,
        supports=supports,
        springs=springs,
        point_masses=masses,
        subdomains={"S1": tuple(e[0] for e in elements[: max(1, len(elements) // 2)])},
    )
    return validate(spec, "random"), (3 if kind == "free" else 0)


def _reference_eigenvalues(K, M, massless):
    """scipy's eigenvalues, after static condensation of the massless DOFs."""
    if massless:
        m = np.asarray(massless)
        t = np.setdiff1d(np.arange(K.shape[0]), m)
        K = K[np.ix_(t, t)] - K[np.ix_(t, m)] @ np.linalg.solve(K[np.ix_(m, m)], K[np.ix_(m, t)])
        M = M[np.ix_(t, t)]
    return scipy.linalg.eigh(K, M, eigvals_only=True)


# Few sizes on purpose: each new size costs JAX compilations (seconds), the
# variety is in the layouts, supports, properties and ids.
@settings(FUZZ, max_examples=16 * SCALE)
@given(frames(), st.sampled_from([".toml", ".json"]))
def test_random_valid_frames_build_and_solve(work, case, suffix):
    spec, n_rigid = case
    path = work / f"frame{suffix}"
    write_model_file(spec, path)
    back = read_model_file(path)
    assert spec_to_dict(back) == spec_to_dict(spec)
    model = frame_affine_model(back, params=[])
    modes = modal_analysis(model)
    K, M = (np.asarray(a) for a in model.matrices())
    lam, phi = modes.eigenvalues, modes.shapes
    assert np.all(np.isfinite(lam)) and np.all(np.isfinite(phi))
    assert modes.n_rigid == n_rigid, (modes.n_rigid, lam[:5])
    assert np.all(modes.elastic_frequencies_hz > 0.0)
    # M-orthonormal and a small residual, on every mode
    np.testing.assert_allclose(phi.T @ M @ phi, np.eye(phi.shape[1]), atol=1e-8)
    scale = np.abs(lam).max()
    res = K @ phi - M @ phi * lam
    assert np.abs(res).max() <= 1e-7 * scale * max(1.0, np.abs(M @ phi).max())
    # eigenvalues against scipy (elastic ones; rigid ones are round-off in both)
    ref = _reference_eigenvalues(K, M, model.massless)
    np.testing.assert_allclose(modes.elastic_eigenvalues, ref[n_rigid:], rtol=1e-7, atol=1e-10 * scale)
    _record("random frame", path.read_bytes(), "solved")


# ---------------------------------------------------------------- corruption machinery

HOSTILE = [
    None, "", "x", "ux uy rz", -1, 0, -0.0, 1.5, -2.5, 1e-300, 1e300, -1e300, 10**400, -(10**30), 10**30,
    float("nan"), float("inf"), float("-inf"), True, False, [], {}, [1], [1, 2, 3, 4, 5, 6], [None, None],
    {"a": 1}, [[1, 2], [3]], "1", "consistent", "steel",
]


def _paths(obj, prefix=()):
    if prefix:
        yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, prefix + (i,))


@st.composite
def mutated(draw, doc):
    """`doc` with 1 to 3 random edits: a value swapped for a hostile one, a deletion, a duplicate."""
    doc = copy.deepcopy(doc)
    for _ in range(draw(st.integers(1, 3))):
        paths = list(_paths(doc))
        if not paths:
            break
        path = paths[draw(st.integers(0, len(paths) - 1))]
        parent = doc
        for key in path[:-1]:
            parent = parent[key]
        op = draw(st.sampled_from(["swap", "swap", "swap", "delete", "duplicate"]))
        if op == "swap":
            parent[path[-1]] = copy.deepcopy(draw(st.sampled_from(HOSTILE)))
        elif op == "delete":
            del parent[path[-1]]
        elif isinstance(parent, list):
            parent.append(copy.deepcopy(parent[path[-1]]))
        else:
            parent[f"{path[-1]}_extra"] = copy.deepcopy(parent[path[-1]])
    return doc


@st.composite
def damaged_bytes(draw, good: bytes):
    """`good` truncated, with bytes overwritten, lines dropped or doubled, or random bytes outright."""
    op = draw(st.sampled_from(["truncate", "flip", "digits", "lines", "random"]))
    b = bytearray(good)
    if op == "truncate":
        return bytes(b[: draw(st.integers(0, len(b) - 1))])
    if op == "flip":
        for k in draw(st.lists(st.integers(0, len(b) - 1), min_size=1, max_size=12)):
            b[k] = draw(st.integers(0, 255))
        return bytes(b)
    if op == "digits":
        for k in draw(st.lists(st.integers(0, len(b) - 1), min_size=1, max_size=6)):
            b[k] = draw(st.sampled_from(b"0123456789-+.eE \n,[]{}\""))
        return bytes(b)
    if op == "lines":
        lines = bytes(b).splitlines(keepends=True)
        k = draw(st.integers(0, len(lines) - 1))
        lines[k : k + 1] = [] if draw(st.booleans()) else [lines[k], lines[k]]
        return b"".join(lines)
    return draw(st.binary(min_size=0, max_size=600))


# ---------------------------------------------------------------- what must be refused
#
# An independent judgement of structural damage: where it finds some, the
# reader must refuse (an accepted file there is a failure, not a tally entry).
# It judges only what is certainly wrong whatever the reader's rules: a
# required key gone, a number of the valid file replaced by a non-number or a
# non-finite one, bytes that the format's own parser cannot read.

#: How many inputs the judgement found damaged (True) or left to the reader (False).
JUDGED: collections.Counter = collections.Counter()

REQUIRED = {"model": ("format", "nodes", "elements", "materials", "sections"), "modes": ("format", "sensors", "modes")}


def _numeric_paths(obj, prefix=()):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _numeric_paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _numeric_paths(v, prefix + (i,))
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        yield prefix


def structural_damage(doc, base, kind) -> str | None:
    """Why `doc` (an edit of the valid `base`) is certainly invalid, or `None` when it may be valid."""
    if not isinstance(doc, dict):
        return "the top level is not an object"
    for key in REQUIRED[kind]:
        if key not in doc:
            return f"required key {key!r} deleted"
    for path in _numeric_paths(base):
        node = doc
        for key in path:
            if isinstance(node, dict) and key in node or isinstance(node, list) and isinstance(key, int) and key < len(node):
                node = node[key]
            else:
                node = None  # moved or deleted with its container: not judged
                break
        else:
            if isinstance(node, bool) or not isinstance(node, (int, float)):
                return f"{'.'.join(map(str, path))}: number replaced by {node!r}"
            if isinstance(node, float) and not np.isfinite(node):
                return f"{'.'.join(map(str, path))}: {node}"
    return None


def unparsable(content: bytes, suffix: str) -> str | None:
    """Why `content` is not even a JSON or TOML document, by the standard library's parsers, or `None`."""
    try:
        text = content.decode("utf-8")
        doc = tomllib.loads(text) if suffix == ".toml" else json.loads(text)
    except (UnicodeDecodeError, ValueError) as exc:  # TOMLDecodeError and JSONDecodeError are ValueErrors
        return f"{suffix} parser: {type(exc).__name__}"
    return None if isinstance(doc, dict) else "the top level is not an object"


def unclosed_uff(content: bytes) -> str | None:
    """A Universal File whose last dataset is not closed by its `-1` line (cut short), or `None`."""
    lines = [l.strip() for l in content.splitlines() if l.strip()]
    return None if lines and lines[-1] == b"-1" else "the last dataset is not closed (file cut short)"


def unreadable_arrays(path) -> str | None:
    """Why numpy or scipy themselves cannot read every array of an `.npz` / `.mat`, or `None`."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if path.suffix == ".npz":
                with np.load(path, allow_pickle=False) as z:
                    for k in z.files:
                        np.asarray(z[k])
            else:
                # in a process of its own: loadmat's compiled parser crashes on some damaged bytes (a
                # segmentation fault, jaxupdate/io/_mat5_check.py), which would take the test run with it
                run = subprocess.run([sys.executable, "-c", "import sys, scipy.io; scipy.io.loadmat(sys.argv[1])",
                                      str(path)], capture_output=True, timeout=120)
                if run.returncode:
                    return ".mat reader: " + ("crashed" if run.returncode < 0 else "refused")
    except Exception as exc:  # noqa: BLE001 - any failure of the format's own reader is damage
        return f"{path.suffix} reader: {type(exc).__name__}"
    return None


def matrix_damage(data: dict) -> str | None:
    """A matrix model certainly invalid: `K0`, `M0` or `dof_labels` gone, a matrix not finite or complex."""
    for key in ("K0", "M0", "dof_labels"):
        if key not in data:
            return f"{key} deleted"
    for key in ("K0", "M0", "Kj", "Mj"):
        a = data.get(key)
        if a is not None and a.dtype.kind in "fc" and a.size:
            if a.dtype.kind == "c" and np.any(a.imag != 0):
                return f"{key} complex"
            if not np.all(np.isfinite(a)):
                return f"{key} not finite"
    return None


def must_refuse(why, outcome, content):
    JUDGED[bool(why)] += 1
    assert not (why and outcome == "accepted"), f"accepted a damaged file ({why}): {content[:200]!r}"


def _dump(doc, suffix) -> bytes | None:
    try:
        if suffix == ".toml":
            return tomli_w.dumps(doc).encode()
        return json.dumps(doc).encode()
    except (TypeError, ValueError, OverflowError):  # a value TOML cannot hold (None, NaN-keys, ...)
        return None


# ---------------------------------------------------------------- model files


MODEL_BASES = {
    "good": tomllib.loads(GOOD),
    "portal": spec_to_dict(portal(2, pinned=True)),
}


def _solve_model(path):
    model = load_model(path)
    modes = modal_analysis(model.affine, count=4)
    assert np.all(np.isfinite(modes.eigenvalues)) and np.all(np.isfinite(modes.shapes))


@FUZZ
@given(st.sampled_from(sorted(MODEL_BASES)).flatmap(lambda k: st.tuples(st.just(k), mutated(MODEL_BASES[k]))),
       st.sampled_from([".toml", ".json"]))
def test_corrupted_model_files_are_refused_cleanly(work, case, suffix):
    base, doc = case
    content = _dump(doc, suffix) or _dump(doc, ".json")
    suffix = suffix if _dump(doc, suffix) else ".json"
    path = work / f"model{suffix}"
    path.write_bytes(content)
    outcome = outcome_of(lambda: _solve_model(path), path)
    _record("model file (edited)", content, outcome)
    must_refuse(structural_damage(doc, MODEL_BASES[base], "model"), outcome, content)


@FUZZ
@given(st.sampled_from([".toml", ".json"]).flatmap(
    lambda s: st.tuples(st.just(s), damaged_bytes(_dump(MODEL_BASES["good"], s)))))
def test_damaged_model_file_bytes_are_refused_cleanly(work, case):
    suffix, content = case
    path = work / f"model_bytes{suffix}"
    path.write_bytes(content)
    outcome = outcome_of(lambda: _solve_model(path), path)
    _record("model file (bytes)", content, outcome)
    must_refuse(unparsable(content, suffix), outcome, content)


# ---------------------------------------------------------------- matrix models

K0, M0, KJ, NAMES, LABELS = shear_building()
MATRIX_BASE = {
    "K0": K0, "M0": M0, "Kj": KJ, "Mj": np.zeros_like(KJ),
    "param_names": np.array(NAMES), "dof_labels": np.array(LABELS),
}
HOSTILE_ARRAYS = [
    lambda a: a * np.nan, lambda a: a * np.inf, lambda a: -a, lambda a: a[:-1], lambda a: a.T[..., None],
    lambda a: a + 1j, lambda a: a.astype(bool), lambda a: a.astype(str), lambda a: np.zeros((0,) * a.ndim),
    lambda a: np.asarray(a).ravel(), lambda a: np.asarray(3.0), lambda a: a + np.triu(np.ones(a.shape[:2]), 1).reshape(a.shape[:2] + (1,) * (a.ndim - 2)),
    lambda a: np.zeros_like(a), lambda a: a[..., :1] if a.ndim == 3 else a, lambda a: np.arange(a.size).reshape(a.shape),
    lambda a: a[:2], lambda a: np.concatenate([a, a]), lambda a: np.array(["1:ux"] * len(a)), lambda a: np.array([""] * len(a)),
    lambda a: np.array(["storey"] * len(a)), lambda a: a * 1e300,
]


@st.composite
def matrix_dicts(draw):
    data = {k: np.array(v, copy=True) for k, v in MATRIX_BASE.items()}
    for _ in range(draw(st.integers(1, 2))):
        key = draw(st.sampled_from(sorted(data)))
        op = draw(st.integers(0, len(HOSTILE_ARRAYS)))
        if op == len(HOSTILE_ARRAYS):
            del data[key]
        else:
            try:
                data[key] = HOSTILE_ARRAYS[op](data[key])
            except (TypeError, ValueError, IndexError):
                pass
    return data


def _solve_matrix(path):
    model = load_model(path)
    modes = modal_analysis(model.affine, count=4)
    assert np.all(np.isfinite(modes.eigenvalues)) and np.all(np.isfinite(modes.shapes))


@FUZZ
@given(matrix_dicts(), st.sampled_from([".npz", ".mat"]))
def test_corrupted_matrix_models_are_refused_cleanly(work, data, suffix):
    path = work / f"matrices{suffix}"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            if suffix == ".npz":
                np.savez(path, **data)
            else:
                scipy.io.savemat(path, {k: (np.array(list(v), dtype=object) if v.dtype.kind == "U" else v) for k, v in data.items()})
        except Exception:  # noqa: BLE001 - what the writer itself cannot store is no test of the reader
            return
    outcome = outcome_of(lambda: _solve_matrix(path), path)
    _record("matrix model (edited)", path.read_bytes(), outcome)
    must_refuse(matrix_damage(data), outcome, repr(sorted(data)).encode())


@pytest.fixture(scope="module")
def matrix_files(work):
    out = {}
    for suffix in (".npz", ".mat"):
        p = work / f"good_matrices{suffix}"
        write_matrix_model(p, K0, M0, KJ, np.zeros_like(KJ), NAMES, LABELS)
        out[suffix] = p.read_bytes()
    return out


@FUZZ
@given(st.sampled_from([".npz", ".mat"]), st.data())
def test_damaged_matrix_model_bytes_are_refused_cleanly(work, matrix_files, suffix, data):
    content = data.draw(damaged_bytes(matrix_files[suffix]))
    path = work / f"matrices_bytes{suffix}"
    path.write_bytes(content)
    outcome = outcome_of(lambda: _solve_matrix(path), path)
    _record("matrix model (bytes)", content, outcome)
    must_refuse(unreadable_arrays(path), outcome, content)


# ---------------------------------------------------------------- measured modes


@pytest.fixture(scope="module")
def frame_case(work):
    """The GOOD model file and its own first three modes as a measurement at four sensors."""
    model_path = work / "good_model.toml"
    model_path.write_text(GOOD)
    model = load_model(model_path, params=[])
    modes = modal_analysis(model.affine, count=3)
    sensors = ((2, "ux"), (2, "uy"), (3, "ux"), (3, "rz"))
    rows = [model.affine.dof_labels.index(f"{n}:{d}") for n, d in sensors]
    meas = MeasuredModes(sensors=sensors, frequencies_hz=modes.elastic_frequencies_hz,
                         shapes=modes.elastic_shapes[rows])
    good_json = work / "good_modes.json"
    write_modes_json(meas, good_json)
    good_uff = work / "good_modes.uff"
    write_modes_uff(meas, good_uff)
    return model, model_path, json.loads(good_json.read_text()), good_json.read_bytes(), good_uff.read_bytes()


def _read_and_correlate(model, path):
    measured = read_modes(path)
    corr = correlate(model, measured)
    json.dumps(corr.to_json(measured.sensors), allow_nan=False)  # never NaN in the output


@FUZZ
@given(st.data())
def test_corrupted_modes_json_is_refused_cleanly(work, frame_case, data):
    model, _, doc, _, _ = frame_case
    bad = data.draw(mutated(doc))
    content = _dump(bad, ".json")
    path = work / "modes.json"
    path.write_bytes(content)
    outcome = outcome_of(lambda: _read_and_correlate(model, path), path)
    _record("modes JSON (edited)", content, outcome)
    must_refuse(structural_damage(bad, doc, "modes"), outcome, content)


@FUZZ
@given(st.data())
def test_damaged_modes_json_bytes_are_refused_cleanly(work, frame_case, data):
    model, _, _, good, _ = frame_case
    content = data.draw(damaged_bytes(good))
    path = work / "modes_bytes.json"
    path.write_bytes(content)
    outcome = outcome_of(lambda: _read_and_correlate(model, path), path)
    _record("modes JSON (bytes)", content, outcome)
    must_refuse(unparsable(content, ".json"), outcome, content)


@FUZZ
@given(st.data())
def test_damaged_universal_files_are_refused_cleanly(work, frame_case, data):
    model, _, _, _, good = frame_case
    content = data.draw(damaged_bytes(good))
    path = work / "modes.uff"
    path.write_bytes(content)
    outcome = outcome_of(lambda: _read_and_correlate(model, path), path)
    _record("UFF 55 (bytes)", content, outcome)
    must_refuse(unclosed_uff(content), outcome, content)


# ---------------------------------------------------------------- the CLI on corrupted files


def _cli(argv):
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out), no_hang(60):
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


def _check_refusal(code, stdout, stderr, bad_path, out_path):
    assert "Traceback" not in stdout + stderr
    lines = stderr.strip().splitlines()
    errors = [l for l in lines if l.startswith("jaxupdate: error: ")]
    assert len(errors) == 1, stderr
    assert all(l.startswith("jaxupdate: warning: ") for l in lines if l not in errors)
    if code == 2:
        assert str(bad_path) in errors[0], errors[0]
    assert not out_path.exists()
    assert not [p for p in out_path.parent.iterdir() if p.name.startswith(f".{out_path.name}.")]  # no temp file


CLI = settings(FUZZ, max_examples=25 * SCALE)


@CLI
@given(st.data())
def test_cli_refuses_corrupted_inputs_and_writes_nothing(work, frame_case, data):
    _, model_path, doc, _, good_uff = frame_case
    which = data.draw(st.sampled_from(["model", "modes", "uff"]))
    good_modes = work / "good_modes.json"
    if which == "model":
        bad = data.draw(mutated(tomllib.loads(GOOD)))
        content = _dump(bad, ".json")
        bad_path = work / "cli_model.json"
        argv = ["correlate", bad_path, good_modes]
    elif which == "modes":
        content = _dump(data.draw(mutated(doc)), ".json")
        bad_path = work / "cli_modes.json"
        argv = ["correlate", model_path, bad_path]
    else:
        content = data.draw(damaged_bytes(good_uff))
        bad_path = work / "cli_modes.uff"
        argv = ["correlate", model_path, bad_path]
    bad_path.write_bytes(content)
    out = work / "cli_out.json"
    if out.exists():
        out.unlink()
    code, stdout, stderr = _cli([*argv, "--json", out])
    assert "Traceback" not in stdout + stderr
    if code == 0:
        json.loads(out.read_text(), parse_constant=lambda c: pytest.fail(f"{c} in the output"))
        out.unlink()
        outcome = "accepted"
    else:
        assert code in (2, 3), (code, stderr)
        _check_refusal(code, stdout, stderr, bad_path, out)
        outcome = {2: "refused", 3: "numerical"}[code]
    _record(f"CLI in-process ({which})", content, outcome)


def _subprocess(*args):
    proc = subprocess.run(
        [sys.executable, "-m", "jaxupdate", *map(str, args)], capture_output=True, text=True, timeout=120
    )
    assert "Traceback" not in proc.stdout + proc.stderr
    return proc


def test_cli_subprocess_on_a_sample_of_corrupted_files(work, frame_case):
    """The real command, a few times: exit 2, one line naming the file, no traceback, no output.

    The measured files are set against a matrix model, which reads in a blink,
    so that each run costs the import of JAX and little else.
    """
    _, _, _, _, good_uff = frame_case
    bad_model = work / "sub_model.toml"
    bad_model.write_text(GOOD.replace('[3, 2.0, 1.5]', '[3, "two", 1.5]'))
    K0b, M0b, Kj, names, labels = shear_building()
    npz = work / "sub_good.npz"
    write_matrix_model(npz, K0b, M0b, Kj, np.zeros_like(Kj), names, labels)
    bad_npz = work / "sub_matrices.npz"
    bad_npz.write_bytes(npz.read_bytes()[:400])
    meas = MeasuredModes(sensors=[(j + 1, "ux") for j in range(4)], frequencies_hz=[1.0, 2.0], shapes=np.ones((4, 2)))
    bad_json = work / "sub_modes.json"
    write_modes_json(meas, bad_json)
    doc = json.loads(bad_json.read_text())
    doc["modes"][1]["shape"] = {"oops": 1}
    bad_json.write_text(json.dumps(doc))
    bad_uff = work / "sub_modes.uff"
    bad_uff.write_bytes(good_uff[: len(good_uff) // 2])
    cases = [
        (["modes", bad_model], bad_model),
        (["modes", bad_npz], bad_npz),
        (["correlate", npz, bad_json], bad_json),
        (["correlate", npz, bad_uff], bad_uff),
    ]
    for argv, bad in cases:
        out = work / "sub_out.json"
        proc = _subprocess(*argv, "--json", out)
        assert proc.returncode == 2, (argv, proc.stderr)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("jaxupdate: error: ") and str(bad) in lines[0], proc.stderr
        assert not out.exists()
        _record("CLI subprocess", bad.read_bytes(), "refused")
