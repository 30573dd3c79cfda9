"""Matrix models `jaxupdate.matrices/1` (`.npz` or `.mat`): K0, M0, Kj, Mj, names, labels.

For models exported from another FE code. `.mat` files may hold sparse
matrices and cell arrays (scipy.io.loadmat). Constrained DOFs are already
removed; `M0` may be singular (massless DOFs are condensed).

Contract v1.2 adds `bounds` (p x 2, in `param_names` order; `NaN` or
`+-inf` for an open end) and `prior_std` (p); this reader adds `parts` (p
booleans: the parameter's `K_j`, `M_j` is a part of `K0`, `M0`, so its factor
`1 + p` must stay positive). Without `parts` the reader finds them
(`matrix_parts`).
"""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import numpy as np
import scipy.io
import scipy.sparse as sp

from ..model._affine import AffineModel, make_affine
from ..model._sparse import SPARSE_THRESHOLD, make_sparse_affine
from ..model._dofs import parse_dof_label
from ..base._errors import InputError
from ._mat5_check import check_mat5
from ..model._limits import Limits, check_bound, check_prior

SYMMETRY_RTOL = 1e-8
_KEYS = ("K0", "M0", "Kj", "Mj", "param_names", "dof_labels", "bounds", "prior_std", "parts")
#: Largest support (DOFs) on which `matrix_parts` checks definiteness densely; a larger one is not checked.
PARTS_MAX_DOF = 2000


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
    if suffix == ".mat":
        raw = path.read_bytes()
        check_mat5(raw, src)  # loadmat's compiled parser crashes the process on some damaged bytes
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
            return {k: v for k, v in scipy.io.loadmat(io.BytesIO(raw)).items() if not k.startswith("__")}
    except MemoryError:
        raise InputError("cannot read matrix model: it claims more memory than there is", source=src) from None
    except Exception as exc:  # noqa: BLE001 - numpy, zipfile, zlib and scipy.io raise many types on hostile bytes
        raise InputError(f"cannot read matrix model: {' '.join(str(exc).split()) or type(exc).__name__}", source=src) from None
    raise InputError(f"unknown matrix model type {suffix!r} (expected .npz or .mat)", source=src)


def read_matrix_model(path) -> AffineModel:
    """Read and validate a matrix model; returns its `AffineModel` with all its parameters."""
    return read_matrix_file(path)[0]


def read_matrix_file(path) -> tuple[AffineModel, Limits]:
    """Read and validate a matrix model: its `AffineModel` and its `Limits` (bounds, parts)."""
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
    limits = Limits(bounds=_bounds(raw, names, src), parts=_parts(raw, K0, M0, Kj, Mj, names, src), source=src,
                    priors=_priors(raw, names, src))
    if n >= SPARSE_THRESHOLD:
        # Large models stay sparse (shift-invert eigsh, sparse Nelson); the dense
        # definiteness checks are left to the eigensolver, which refuses a
        # singular or indefinite K - sigma M.
        Ks, Ms = sp.csc_matrix(K0), sp.csc_matrix(M0)
        if np.any(Ms.diagonal() < 0):
            raise InputError("negative diagonal entries (not a mass matrix)", source=src, field="M0")
        if Ms.nnz == 0 or not np.any(Ms.data):
            raise InputError("zero at every entry (no DOF carries mass)", source=src, field="M0")
        return make_sparse_affine(Ks, Ms, entries, names, labels, expected_rigid=None), limits
    dense = lambda m: m.toarray() if sp.issparse(m) else m
    K0d, M0d = dense(K0), dense(M0)
    if np.any(np.diag(M0d) < 0):
        raise InputError("negative diagonal entries (not a mass matrix)", source=src, field="M0")
    if not np.any(M0d):
        raise InputError("zero at every entry (no DOF carries mass)", source=src, field="M0")
    _check_semidefinite(K0d, src, "K0", "stiffness", labels)
    _check_semidefinite(M0d, src, "M0", "mass", labels)
    return make_affine(K0d, M0d, entries, names, labels, expected_rigid=None), limits


def _bounds(raw, names, src) -> tuple[tuple[str, float, float], ...]:
    """The `bounds` key (p x 2) as bound rules by parameter name; `NaN` is an open end."""
    if "bounds" not in raw:
        return ()
    try:
        b = np.asarray(raw["bounds"], dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("expected a p x 2 numeric array", source=src, field="bounds") from None
    if b.shape != (len(names), 2):
        raise InputError(f"expected {len(names)} x 2 (one [LO, HI] per parameter), got shape {b.shape}",
                         source=src, field="bounds")
    lo = np.where(np.isnan(b[:, 0]), -np.inf, b[:, 0])
    hi = np.where(np.isnan(b[:, 1]), np.inf, b[:, 1])

    def fail(message, j):
        raise InputError(message, source=src, field=f"bounds[{j}]")

    # a row open at both ends is no rule (a pattern or a kind of the command line still applies to it)
    return tuple(check_bound(names[j], lo[j], hi[j], lambda m, j=j: fail(m, j)) for j in range(len(names))
                 if np.isfinite(lo[j]) or np.isfinite(hi[j]))


def _priors(raw, names, src) -> tuple[tuple[str, float], ...]:
    """The `prior_std` key (p) as prior rules by parameter name; `NaN` is no prior."""
    if "prior_std" not in raw:
        return ()
    try:
        s = np.asarray(raw["prior_std"], dtype=np.float64).ravel()
    except (TypeError, ValueError):
        raise InputError("expected p numbers", source=src, field="prior_std") from None
    if s.shape != (len(names),):
        raise InputError(f"expected {len(names)} numbers (one per parameter), got {s.size}", source=src, field="prior_std")

    def fail(message, j):
        raise InputError(message, source=src, field=f"prior_std[{j}]")

    return tuple(check_prior(names[j], s[j], lambda m, j=j: fail(m, j)) for j in range(len(names)) if not np.isnan(s[j]))


def _parts(raw, K0, M0, Kj, Mj, names, src) -> frozenset[str]:
    """The names of the parameters that are factors of parts: the file's `parts`, else `matrix_parts`."""
    if "parts" not in raw:
        return matrix_parts(K0, M0, Kj, Mj, names)
    flags = np.asarray(raw["parts"]).ravel()
    if flags.shape != (len(names),) or flags.dtype.kind not in "biu" or not np.all(np.isin(flags, (0, 1))):
        raise InputError(f"expected {len(names)} booleans (one per parameter)", source=src, field="parts")
    return frozenset(n for n, f in zip(names, flags) if f)


def _semidefinite(A, scale: float) -> bool | None:
    """Whether sparse or dense symmetric `A` is positive semidefinite to `SEMIDEFINITE_RTOL * scale`, checked
    on its support (the rows with entries); `None` when the support exceeds `PARTS_MAX_DOF`."""
    A = sp.csr_matrix(A)
    keep = np.flatnonzero(np.asarray(abs(A).sum(axis=1)).ravel() > 0.0)
    if keep.size == 0:
        return True
    if keep.size > PARTS_MAX_DOF:
        return None
    w = np.linalg.eigvalsh(A[keep][:, keep].toarray())
    return bool(w[0] >= -SEMIDEFINITE_RTOL * scale)


def matrix_parts(K0, M0, Kj, Mj, names) -> frozenset[str]:
    """The parameters whose influence matrices are parts of the nominal ones.

    `K(p) = R + sum_j (1 + p_j) K_j` with `R = K0 - sum_j K_j` (and so for
    `M`): when `R` and every `K_j`, `M_j` are positive semidefinite, each
    factor `1 + p_j >= 0` keeps `K(p)`, `M(p)` so, and `p_j = -1` removes the
    part (a slab, a spring of the export). Checked on the set of parameters
    whose own matrices are semidefinite; when its remainder is not, each such
    parameter is a part alone when `K0 - K_j` and `M0 - M_j` are. Definiteness
    is checked densely on each matrix's support, up to `PARTS_MAX_DOF` DOFs
    (a larger one is not taken for a part: the file's `parts` says so).
    """
    Mj = [m if m is not None else sp.csr_matrix(K0.shape) for m in Mj]
    k_scale = float(abs(sp.csr_matrix(K0)).max()) or 1.0
    m_scale = float(abs(sp.csr_matrix(M0)).max()) or 1.0
    own = [j for j in range(len(names))
           if _semidefinite(Kj[j], k_scale) and _semidefinite(Mj[j], m_scale) and (abs(sp.csr_matrix(Kj[j])).max() > 0
                                                                                     or abs(sp.csr_matrix(Mj[j])).max() > 0)]
    if not own:
        return frozenset()
    R_k = sp.csr_matrix(K0) - sum(sp.csr_matrix(Kj[j]) for j in own)
    R_m = sp.csr_matrix(M0) - sum(sp.csr_matrix(Mj[j]) for j in own)
    if _semidefinite(R_k, k_scale) and _semidefinite(R_m, m_scale):
        return frozenset(names[j] for j in own)
    return frozenset(names[j] for j in own if _semidefinite(sp.csr_matrix(K0) - sp.csr_matrix(Kj[j]), k_scale)
                     and _semidefinite(sp.csr_matrix(M0) - sp.csr_matrix(Mj[j]), m_scale))


def _entries(Kj, Mj, n):
    """COO `(rows, cols, k, m)` of one parameter on the union of the patterns of `K_j` and `M_j`."""
    k = sp.csr_matrix(Kj)
    m = sp.csr_matrix(Mj) if Mj is not None else sp.csr_matrix((n, n))
    both = (abs(k) + abs(m)).tocoo()
    r, c = both.row, both.col
    return r, c, np.asarray(k[r, c]).ravel(), np.asarray(m[r, c]).ravel()


#: Largest `.npz` matrix model written (its matrices are dense, n x n x p):
#: above it the command asks for `.mat`, whose matrices stay sparse.
MAX_DENSE_NPZ_BYTES = 2 ** 31


def dense_npz_bytes(n_dof: int, n_params: int) -> int:
    """Bytes of the dense arrays of an `.npz` matrix model: `K0`, `M0` and the n x n x p `Kj`, `Mj`."""
    return 8 * n_dof * n_dof * (2 * n_params + 2)


def check_matrix_output(path, n_dof: int, n_params: int) -> None:
    """Refuse, before any work, an `.npz` output whose dense matrices would exceed `MAX_DENSE_NPZ_BYTES`."""
    size = dense_npz_bytes(n_dof, n_params)
    if Path(path).suffix.lower() == ".npz" and size > MAX_DENSE_NPZ_BYTES:
        raise InputError(f"an .npz matrix model of {n_dof} DOFs and {n_params} parameters holds {size / 2**30:.1f} "
                         "GiB of dense matrices: write .mat (sparse matrices) instead", source=str(path), field="--out")


def _stacked(mats, n) -> np.ndarray:
    """An n x n x p dense array from a list of matrices (dense or sparse) or an array already stacked."""
    if isinstance(mats, np.ndarray):
        return np.asarray(mats, float)
    if not mats:
        return np.zeros((n, n, 0))
    return np.stack([m.toarray() if sp.issparse(m) else np.asarray(m, float) for m in mats], axis=2)


def _cells(mats) -> np.ndarray:
    """A `.mat` cell array (object array) of sparse matrices from a list or an n x n x p array."""
    if isinstance(mats, np.ndarray):
        mats = [mats[:, :, j] for j in range(mats.shape[2])]
    cells = np.empty((len(mats),), dtype=object)
    for j, m in enumerate(mats):
        cells[j] = sp.csc_matrix(m, dtype=np.float64)
    return cells


def write_matrix_model(path, K0, M0, Kj, Mj, param_names, dof_labels, inputs=()) -> None:
    """Write a `.npz` or `.mat` matrix model, atomically.

    `K0`, `M0`: dense or `scipy.sparse`; `Kj`, `Mj`: an n x n x p array or a
    list of p matrices (dense or sparse). `.npz` holds dense arrays
    (compressed: the zeros of sparse matrices cost little on disk);
    `.mat` keeps `K0`, `M0` sparse and writes `Kj`, `Mj` as cell arrays of
    sparse matrices (the contract's two forms).
    """
    from ._atomic import atomic_path

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".npz", ".mat"):
        raise InputError(f"unknown matrix model type {suffix!r}", source=str(path), field="output")
    n = K0.shape[0]
    with atomic_path(path, inputs) as tmp:
        if suffix == ".npz":
            dense = lambda m: m.toarray() if sp.issparse(m) else np.asarray(m, float)
            data = {"K0": dense(K0), "M0": dense(M0), "Kj": _stacked(Kj, n), "Mj": _stacked(Mj, n),
                    "param_names": np.array(list(param_names), dtype=str),
                    "dof_labels": np.array(list(dof_labels), dtype=str)}
            with open(tmp, "wb") as fh:
                np.savez_compressed(fh, **data)
        else:
            sparse = lambda m: sp.csc_matrix(m, dtype=np.float64)
            data = {"K0": sparse(K0), "M0": sparse(M0), "Kj": _cells(Kj), "Mj": _cells(Mj),
                    "param_names": np.array(list(param_names), dtype=object),
                    "dof_labels": np.array(list(dof_labels), dtype=object)}
            scipy.io.savemat(tmp, data)
