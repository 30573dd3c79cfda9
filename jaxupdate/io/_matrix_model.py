"""Matrix models `jaxupdate.matrices/1` (`.npz` or `.mat`): K0, M0, Kj, Mj, names, labels.

For models exported from another FE code. `.mat` files may hold sparse
matrices and cell arrays (scipy.io.loadmat). Constrained DOFs are already
removed; `M0` may be singular (massless DOFs are condensed).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import scipy.io
import scipy.sparse as sp

from ..model._affine import AffineModel, make_affine
from ..model._sparse import SPARSE_THRESHOLD, make_sparse_affine
from ..model._dofs import parse_dof_label
from ..base._errors import InputError

SYMMETRY_RTOL = 1e-8
_KEYS = ("K0", "M0", "Kj", "Mj", "param_names", "dof_labels")


def _as_str_list(value, src, field) -> list[str]:
    arr = np.asarray(value, dtype=object).ravel() if not isinstance(value, str) else np.array([value], dtype=object)
    if arr.dtype.kind in "US":
        return [str(s).strip() for s in arr]
    out = []
    for k, item in enumerate(arr):
        if isinstance(item, np.ndarray):
            item = item.ravel()
            item = item[0] if item.size == 1 else "".join(map(str, item))
        if not isinstance(item, (str, np.str_)):
            raise InputError(f"expected strings, got {type(item).__name__}", source=src, field=f"{field}[{k}]")
        out.append(str(item).strip())
    return out


def _real_dtype(dtype, src, field) -> None:
    # Only real numbers: a complex matrix would lose its imaginary part in the
    # float conversion, booleans and strings are a type slip.
    if dtype.kind not in "fiu":
        what = {"c": "complex", "b": "boolean", "U": "text", "S": "text", "O": "non-numeric"}.get(dtype.kind, str(dtype))
        raise InputError(f"expected a real numeric matrix, got {what} entries", source=src, field=field)


def _matrix(value, src, field):
    if sp.issparse(value):
        _real_dtype(value.dtype, src, field)
        m = sp.csr_matrix(value, dtype=np.float64)
        data = m.data
    else:
        try:
            arr = np.asarray(value)
            if arr.dtype.kind == "O":
                arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError, OverflowError):
            raise InputError("expected a numeric matrix", source=src, field=field) from None
        _real_dtype(arr.dtype, src, field)
        m = np.asarray(arr, dtype=np.float64)
        data = m
    if not np.all(np.isfinite(data)):
        raise InputError("contains NaN or inf", source=src, field=field)
    if m.ndim != 2 or m.shape[0] != m.shape[1]:
        raise InputError(f"expected a square matrix, got shape {m.shape}", source=src, field=field)
    if sp.issparse(m):
        d = m - m.T
        asym_max = abs(d).max() if d.nnz else 0.0
        scale = abs(m).max() if m.nnz else 0.0
    else:
        asym_max = np.abs(m - m.T).max() if m.size else 0.0
        scale = np.abs(m).max() if m.size else 0.0
    if asym_max > SYMMETRY_RTOL * max(scale, np.finfo(float).tiny):
        raise InputError(f"not symmetric (largest asymmetry {asym_max:.3g}, largest entry {scale:.3g})", source=src, field=field)
    return m


#: An eigenvalue below `-SEMIDEFINITE_RTOL * max |eigenvalue|` is not round-off.
SEMIDEFINITE_RTOL = 1e-10


def _check_semidefinite(A: np.ndarray, src, field, what, labels) -> None:
    """Refuse a symmetric matrix with a clearly negative eigenvalue.

    Round-off gives eigenvalues of the order of `n * eps * max |lambda|`; a
    negative one above `SEMIDEFINITE_RTOL` times that scale is a sign error or
    a matrix of another kind, and would otherwise be taken for a rigid-body mode.
    """
    w, v = np.linalg.eigh(A)
    scale = max(float(np.max(np.abs(w))), np.finfo(float).tiny)
    if w[0] < -SEMIDEFINITE_RTOL * scale:
        worst = labels[int(np.argmax(np.abs(v[:, 0])))]
        raise InputError(
            f"not positive semidefinite (eigenvalue {w[0]:.3g} against a largest of {scale:.3g}, "
            f"mostly at DOF {worst}): not a {what} matrix",
            source=src,
            field=field,
        )


def _influence(value, n, src, field) -> list:
    """A list of n x n matrices from an n x n x p array or a cell array."""
    if sp.issparse(value):
        value = [value]
    arr = value if isinstance(value, list) else np.asarray(value)
    if isinstance(arr, np.ndarray) and arr.dtype == object:
        items = list(arr.ravel())
    elif isinstance(arr, np.ndarray):
        if arr.ndim == 2 and arr.shape == (n, n):
            arr = arr[:, :, None]
        if arr.ndim != 3 or arr.shape[:2] != (n, n):
            raise InputError(f"expected an {n} x {n} x p array, got shape {arr.shape}", source=src, field=field)
        items = [arr[:, :, j] for j in range(arr.shape[2])]
    else:
        items = list(arr)
    mats = []
    for j, item in enumerate(items):
        m = _matrix(item, src, f"{field}[{j}]")
        if m.shape != (n, n):
            raise InputError(f"expected {n} x {n}, got {m.shape}", source=src, field=f"{field}[{j}]")
        mats.append(m)
    return mats


def _load_raw(path: Path) -> dict:
    src = str(path)
    if not path.is_file():
        raise InputError("no such file", source=src)
    suffix = path.suffix.lower()
    try:
        if suffix == ".npz":
            # np.load on a file object leaves closing it to us, also when it fails.
            with open(path, "rb") as fh:
                z = np.load(fh, allow_pickle=False)
                if not isinstance(z, np.lib.npyio.NpzFile):
                    raise ValueError("not an .npz archive (a single .npy array?)")
                with z:
                    return {k: z[k] for k in z.files}
        if suffix == ".mat":
            return {k: v for k, v in scipy.io.loadmat(path).items() if not k.startswith("__")}
    except MemoryError:
        raise InputError("cannot read matrix model: it claims more memory than there is", source=src) from None
    except Exception as exc:  # noqa: BLE001 - numpy, zipfile, zlib and scipy.io raise many types on hostile bytes
        raise InputError(f"cannot read matrix model: {' '.join(str(exc).split()) or type(exc).__name__}", source=src) from None
    raise InputError(f"unknown matrix model type {suffix!r} (expected .npz or .mat)", source=src)


def read_matrix_model(path) -> AffineModel:
    """Read and validate a matrix model; returns its `AffineModel` with all its parameters."""
    path = Path(path)
    src = str(path)
    raw = _load_raw(path)
    unknown = sorted(set(raw) - set(_KEYS))
    if unknown:
        warnings.warn(f"{src}: unknown keys ignored: {', '.join(unknown)} (known: {', '.join(_KEYS)})", stacklevel=2)
    for key in ("K0", "M0", "dof_labels"):
        if key not in raw:
            raise InputError("missing", source=src, field=key)
    K0 = _matrix(raw["K0"], src, "K0")
    n = K0.shape[0]
    if n == 0:
        raise InputError("empty matrix (no DOF)", source=src, field="K0")
    M0 = _matrix(raw["M0"], src, "M0")
    if M0.shape != (n, n):
        raise InputError(f"expected {n} x {n} like K0, got {M0.shape}", source=src, field="M0")
    labels = _as_str_list(raw["dof_labels"], src, "dof_labels")
    if len(labels) != n:
        raise InputError(f"{len(labels)} labels for {n} DOFs", source=src, field="dof_labels")
    for k, lab in enumerate(labels):
        parse_dof_label(lab, source=src, field=f"dof_labels[{k}]")
    if len(set(labels)) != n:
        dup = next(l for l in labels if labels.count(l) > 1)
        raise InputError(f"duplicate label {dup!r}", source=src, field="dof_labels")
    names = _as_str_list(raw["param_names"], src, "param_names") if "param_names" in raw else []
    Kj = _influence(raw["Kj"], n, src, "Kj") if "Kj" in raw else []
    if len(Kj) != len(names):
        raise InputError(f"{len(Kj)} influence matrices for {len(names)} parameter names", source=src, field="Kj")
    Mj = _influence(raw["Mj"], n, src, "Mj") if "Mj" in raw else [None] * len(names)
    if len(Mj) != len(names):
        raise InputError(f"{len(Mj)} matrices for {len(names)} parameter names", source=src, field="Mj")
    if len(set(names)) != len(names) or any(not s for s in names):
        raise InputError("parameter names must be non-empty and unique", source=src, field="param_names")
    entries = [_entries(Kj[j], Mj[j], n) for j in range(len(names))]
    if n >= SPARSE_THRESHOLD:
        # Large models stay sparse (shift-invert eigsh, sparse Nelson); the dense
        # definiteness checks are left to the eigensolver, which refuses a
        # singular or indefinite K - sigma M.
        Ks, Ms = sp.csc_matrix(K0), sp.csc_matrix(M0)
        if np.any(Ms.diagonal() < 0):
            raise InputError("negative diagonal entries (not a mass matrix)", source=src, field="M0")
        if Ms.nnz == 0 or not np.any(Ms.data):
            raise InputError("zero at every entry (no DOF carries mass)", source=src, field="M0")
        return make_sparse_affine(Ks, Ms, entries, names, labels, expected_rigid=None)
    dense = lambda m: m.toarray() if sp.issparse(m) else m
    K0d, M0d = dense(K0), dense(M0)
    if np.any(np.diag(M0d) < 0):
        raise InputError("negative diagonal entries (not a mass matrix)", source=src, field="M0")
    if not np.any(M0d):
        raise InputError("zero at every entry (no DOF carries mass)", source=src, field="M0")
    _check_semidefinite(K0d, src, "K0", "stiffness", labels)
    _check_semidefinite(M0d, src, "M0", "mass", labels)
    return make_affine(K0d, M0d, entries, names, labels, expected_rigid=None)


def _entries(Kj, Mj, n):
    """COO `(rows, cols, k, m)` of one parameter on the union of the patterns of `K_j` and `M_j`."""
    k = sp.csr_matrix(Kj)
    m = sp.csr_matrix(Mj) if Mj is not None else sp.csr_matrix((n, n))
    both = (abs(k) + abs(m)).tocoo()
    r, c = both.row, both.col
    return r, c, np.asarray(k[r, c]).ravel(), np.asarray(m[r, c]).ravel()


def write_matrix_model(path, K0, M0, Kj, Mj, param_names, dof_labels, inputs=()) -> None:
    """Write a `.npz` or `.mat` matrix model (dense `Kj`, `Mj` as n x n x p), atomically."""
    from ._atomic import atomic_path

    path = Path(path)
    data = {
        "K0": np.asarray(K0, float),
        "M0": np.asarray(M0, float),
        "Kj": np.asarray(Kj, float),
        "Mj": np.asarray(Mj, float),
        "param_names": np.array(list(param_names), dtype=str),
        "dof_labels": np.array(list(dof_labels), dtype=str),
    }
    suffix = path.suffix.lower()
    if suffix not in (".npz", ".mat"):
        raise InputError(f"unknown matrix model type {suffix!r}", source=str(path), field="output")
    with atomic_path(path, inputs) as tmp:
        if suffix == ".npz":
            with open(tmp, "wb") as fh:
                np.savez(fh, **data)
        else:
            data["param_names"] = np.array(list(param_names), dtype=object)
            data["dof_labels"] = np.array(list(dof_labels), dtype=object)
            scipy.io.savemat(tmp, data)
