"""Modal correlation: MAC, COMAC, scale factors, frequency and shape errors, pairing.

Mode shapes are `(sensor, mode)` arrays, columns are modes, as in sdypy's
`MAC(phi_X, phi_A)`. The array maths is written with `jax.numpy` so that
`mac`, `comac`, `modal_scale_factor` and the error measures can sit inside a
jitted residual; `pair_modes` and `correlation_table` are decisions and reports
and run in numpy/scipy outside `jit`.

Conventions: in functions taking two shape sets, columns are compared pairwise
(`comac`, `modal_scale_factor`, the shape errors: column `r` of one with column
`r` of the other) except in `mac`, which compares every column with every
column. A one-dimensional argument is a single mode.

References:

- Allemang & Brown, "A correlation coefficient for modal vector analysis",
  IMAC 1 (1982): the MAC and the modal scale factor.
- Lieven & Ewins, "Spatial correlation of mode shapes, the coordinate modal
  assurance criterion (COMAC)", IMAC 6 (1988).
- Friswell & Mottershead, *Finite Element Model Updating in Structural
  Dynamics* (1995), ch. 3 (pairing by MAC).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize

from ._custom_types import Array, Float, Shapes

__all__ = [
    "mac",
    "auto_mac",
    "comac",
    "modal_scale_factor",
    "frequency_error_pct",
    "shape_error_pct",
    "shape_norm_error_pct",
    "Pairing",
    "pair_modes",
    "model_clusters",
    "correlation_table",
]


def _traced(*arrays) -> bool:
    return any(isinstance(a, jax.core.Tracer) for a in arrays)


def _kernel(f):
    """Run the kernel `f(*arrays, xp=...)` with `jax.numpy` inside a trace, with numpy otherwise.

    Eager calls (the correlation tables, the pairing, the report) then compile
    nothing: a jitted kernel compiled once per shape, which on a job's many
    shapes cost about 3 s of the bundled frame's `update`.
    """

    @functools.wraps(f)
    def run(*arrays):
        if _traced(*arrays):
            return f(*arrays, xp=jnp)
        return f(*(np.asarray(a) for a in arrays), xp=np)

    return run


def _columns(phi, name: str):
    """`phi` as a 2-D `(sensor, mode)` array; a vector is one mode."""
    phi = phi if _traced(phi) else np.asarray(phi)
    if phi.ndim == 1:
        phi = phi[:, None]
    if phi.ndim != 2:
        raise ValueError(f"{name}: expected a (sensor, mode) array, got shape {phi.shape}")
    return phi


def _same_rows(a, x, name_a: str, name_x: str) -> None:
    if a.shape[0] != x.shape[0]:
        raise ValueError(
            f"{name_a} has {a.shape[0]} sensors (rows) but {name_x} has {x.shape[0]}; "
            "shapes must be given at the same sensors in the same order"
        )


def _same_shape(a, x, name_a: str, name_x: str) -> None:
    _same_rows(a, x, name_a, name_x)
    if a.shape[1] != x.shape[1]:
        raise ValueError(
            f"{name_a} has {a.shape[1]} modes (columns) but {name_x} has {x.shape[1]}; "
            "paired shapes need one column per pair"
        )


def _normalize_columns(phi, xp=jnp):
    # Every quantity here is invariant to the scale of a column; dividing by the
    # largest component first keeps products of tiny or huge shapes (unscaled
    # test data, mass-normalized shapes of a heavy model) away from under/overflow.
    scale = xp.max(xp.abs(phi), axis=0)
    safe = xp.where(scale > 0, scale, 1.0)
    return phi / safe


def _safe_divide(num, den, xp=jnp):
    """`num / den`, and 0 where `den` is 0 (so zero vectors give 0, not NaN, in value and gradient)."""
    ok = den > 0
    return xp.where(ok, num / xp.where(ok, den, 1.0), 0.0)


def _colnorm2(phi, xp=jnp):
    return xp.real(xp.sum(xp.conj(phi) * phi, axis=0))


def mac(phi_a, phi_x) -> Float[Array, "mode_a mode_x"]:
    r"""Modal assurance criterion between every column of `phi_a` and every column of `phi_x`.

    $$\mathrm{MAC}(a, x) = \frac{|a^H x|^2}{(a^H a)(x^H x)}$$

    (Allemang & Brown 1982). It is 1 for shapes that are multiples of each other
    (any scale, any sign) and 0 for orthogonal shapes; a zero column gives 0, not
    NaN. Complex shapes are accepted (conjugate transpose); for real shapes this
    is $|a^T x|^2 / ((a^T a)(x^T x))$.

    **Arguments:**

    - `phi_a`: `(sensor, n_a)` shapes, or one shape `(sensor,)`.
    - `phi_x`: `(sensor, n_x)` shapes at the same sensors, or one shape.

    **Returns:**

    The `(n_a, n_x)` MAC matrix, entry `[i, j]` for column `i` of `phi_a` and
    column `j` of `phi_x`; a scalar when both arguments are vectors.
    """
    vectors = jnp.ndim(phi_a) == 1 and jnp.ndim(phi_x) == 1
    a = _columns(phi_a, "phi_a")
    x = _columns(phi_x, "phi_x")
    _same_rows(a, x, "phi_a", "phi_x")
    out = _mac(a, x)
    return out[0, 0] if vectors else out


@_kernel
def _mac(a, x, xp):
    a = _normalize_columns(a, xp)
    x = _normalize_columns(x, xp)
    cross = xp.abs(xp.conj(a).T @ x) ** 2
    return _safe_divide(cross, _colnorm2(a, xp)[:, None] * _colnorm2(x, xp)[None, :], xp)


def auto_mac(phi) -> Float[Array, "mode mode"]:
    """MAC of a shape set with itself, `mac(phi, phi)`.

    Off-diagonal terms near 1 mean that the sensors cannot tell two modes apart
    (spatial aliasing), which is worth checking before pairing test and model.

    **Arguments:**

    - `phi`: `(sensor, mode)` shapes.

    **Returns:**

    The symmetric `(mode, mode)` MAC matrix, 1 on the diagonal (0 for a zero column).
    """
    return mac(phi, phi)


def modal_scale_factor(phi_a, phi_x) -> Float[Array, " mode"]:
    r"""Modal scale factor of each column pair: the multiple of `x` closest to `a`.

    $$\mathrm{MSF}(a, x) = \frac{x^H a}{x^H x}$$

    (Allemang & Brown 1982), the least-squares solution of $\mathrm{MSF}\,x \approx a$,
    so `msf * phi_x` is `phi_x` brought to the scale and sign of `phi_a`. A zero
    column of `phi_x` gives 0.

    **Arguments:**

    - `phi_a`: `(sensor, mode)` reference shapes (or one shape).
    - `phi_x`: `(sensor, mode)` shapes to scale, column `r` paired with column `r` of `phi_a`.

    **Returns:**

    One factor per column pair, `(mode,)`; a scalar when both arguments are vectors.
    """
    vectors = jnp.ndim(phi_a) == 1 and jnp.ndim(phi_x) == 1
    a = _columns(phi_a, "phi_a")
    x = _columns(phi_x, "phi_x")
    _same_shape(a, x, "phi_a", "phi_x")
    out = _msf(a, x)
    return out[0] if vectors else out


@_kernel
def _msf(a, x, xp):
    # Scale out x's size before the ratio (it cancels) to keep x^H x representable.
    sx = xp.max(xp.abs(x), axis=0)
    sx = xp.where(sx > 0, sx, 1.0)
    xn = x / sx
    return _safe_divide(xp.sum(xp.conj(xn) * a, axis=0), _colnorm2(xn, xp), xp) / sx


def comac(phi_a, phi_x) -> Float[Array, " sensor"]:
    r"""Coordinate modal assurance criterion of each sensor over paired modes.

    With `x` first scaled to `a` column by column by the modal scale factor
    ($\tilde x_r = \mathrm{MSF}(a_r, x_r)\, x_r$), for sensor (DOF) $i$

    $$\mathrm{COMAC}_i = \frac{\left(\sum_r |a_{ir} \tilde x_{ir}|\right)^2}
    {\sum_r a_{ir}^2 \; \sum_r \tilde x_{ir}^2}$$

    (Lieven & Ewins 1988). It is 1 at a sensor where the paired shapes agree up to
    one scale per mode and drops where they disagree; a sensor that is zero in
    every mode of either set gives 0. The MSF scaling makes the weighting of modes
    the same in both sets, and each column of `phi_a` is first brought to a
    largest component of 1, so the result depends on neither set's scaling (the
    textbook formula assumes consistently scaled sets, e.g. mass-normalized).
    Because of the absolute values in the numerator a sign flip at one sensor
    alone is not detected (MAC is).

    **Arguments:**

    - `phi_a`: `(sensor, mode)` shapes, e.g. the test shapes of the pairs.
    - `phi_x`: `(sensor, mode)` shapes of the same pairs, column `r` with column `r`.

    **Returns:**

    One value in $[0, 1]$ per sensor, `(sensor,)`.
    """
    a = _columns(phi_a, "phi_a")
    x = _columns(phi_x, "phi_x")
    _same_shape(a, x, "phi_a", "phi_x")
    return _comac(a, x)


@_kernel
def _comac(a, x, xp):
    a = _normalize_columns(a, xp)
    x = x * _msf(a, x)[None, :]
    num = xp.sum(xp.abs(a * x), axis=1) ** 2
    den = xp.sum(xp.abs(a) ** 2, axis=1) * xp.sum(xp.abs(x) ** 2, axis=1)
    return _safe_divide(num, den, xp)


def frequency_error_pct(f_test, f_model, *, absolute: bool = False):
    r"""Relative natural-frequency error in percent, per pair.

    $$e_f = \frac{f^{(m)} - f^{(s)}}{f^{(s)}} \times 100$$

    signed: positive when the model is too stiff (its frequency above the test's).
    With `absolute=True` this is the reference paper's $\mathrm{Err}_f$, the same
    with $|f^{(s)} - f^{(m)}|$.

    **Arguments:**

    - `f_test`: measured frequencies (any unit, the same as `f_model`), one per pair.
    - `f_model`: model frequencies of the same pairs.
    - `absolute`: return $|e_f|$ instead of the signed error.

    **Returns:**

    An array like the broadcast of the arguments.
    """
    xp = jnp if _traced(f_test, f_model) else np
    f_test = xp.asarray(f_test)
    f_model = xp.asarray(f_model)
    err = (f_model - f_test) / f_test * 100.0
    return xp.abs(err) if absolute else err


def _paired_columns(z_test, z_model):
    z_s = _columns(z_test, "z_test")
    z_m = _columns(z_model, "z_model")
    _same_shape(z_s, z_m, "z_test", "z_model")
    return z_s, z_m


def _norm(z, xp=jnp):
    # sqrt with a zero-safe derivative (the gradient of sqrt at 0 is inf).
    n2 = _colnorm2(z, xp)
    ok = n2 > 0
    return xp.where(ok, xp.sqrt(xp.where(ok, n2, 1.0)), 0.0)


@_kernel
def _shape_errors(z_s, z_m, xp):
    """(Err_ev, Errn_ev) in percent, the test shape `z_s` first scaled to `z_m` by the MSF."""
    z_s = z_s * _msf(z_m, z_s)[None, :]
    n_s = _norm(z_s, xp)
    return (_safe_divide(_norm(z_s - z_m, xp), n_s, xp) * 100.0,
            _safe_divide(n_s - _norm(z_m, xp), n_s, xp) * 100.0)


def shape_error_pct(z_test, z_model) -> Float[Array, " mode"]:
    r"""The reference paper's eigenvector error $\mathrm{Err}_{ev}$, per pair, in percent.

    $$\mathrm{Err}_{ev} = \frac{\|z^{(s)} - z^{(m)}\|}{\|z^{(s)}\|} \times 100$$

    where $z^{(s)}$ is the **test** shape scaled to the model shape by the modal
    scale factor, $z^{(s)} = \mathrm{MSF}(z^{(m)}, z^{(s)}_{\text{raw}})\, z^{(s)}_{\text{raw}}$
    (sign included), so the error does not depend on how the test shapes were
    scaled. With this least-squares scaling $z^{(s)}$ is the projection of
    $z^{(m)}$ on the test shape and $\mathrm{Err}_{ev} = 100\sqrt{(1 - \mathrm{MAC})/\mathrm{MAC}}$:
    0 for identical shapes, 100 % at MAC = 0.5. A zero test shape gives 0.

    **Arguments:**

    - `z_test`: `(sensor, mode)` test shapes of the pairs (any scale and sign).
    - `z_model`: `(sensor, mode)` model shapes at the same sensors, column `r` with column `r`.

    **Returns:**

    One value per pair, `(mode,)`; a scalar when both arguments are vectors.
    """
    vectors = jnp.ndim(z_test) == 1 and jnp.ndim(z_model) == 1
    z_s, z_m = _paired_columns(z_test, z_model)
    out = _shape_errors(z_s, z_m)[0]
    return out[0] if vectors else out


def shape_norm_error_pct(z_test, z_model) -> Float[Array, " mode"]:
    r"""The reference paper's eigenvector norm error $\mathrm{Errn}_{ev}$, per pair, in percent.

    $$\mathrm{Errn}_{ev} = \frac{\|z^{(s)}\| - \|z^{(m)}\|}{\|z^{(s)}\|} \times 100$$

    signed, with $z^{(s)}$ the test shape scaled to the model shape by the modal
    scale factor, as in `shape_error_pct`. With this scaling
    $\|z^{(s)}\| = \sqrt{\mathrm{MAC}}\,\|z^{(m)}\|$, so the value is
    $100\,(1 - 1/\sqrt{\mathrm{MAC}}) \le 0$: 0 for shapes that agree, more negative as
    they diverge. A zero test shape gives 0.

    **Arguments:**

    - `z_test`: `(sensor, mode)` test shapes of the pairs (any scale and sign).
    - `z_model`: `(sensor, mode)` model shapes, column `r` with column `r`.

    **Returns:**

    One value per pair, `(mode,)`; a scalar when both arguments are vectors.
    """
    vectors = jnp.ndim(z_test) == 1 and jnp.ndim(z_model) == 1
    z_s, z_m = _paired_columns(z_test, z_model)
    out = _shape_errors(z_s, z_m)[1]
    return out[0] if vectors else out


#: A pair is admissible when the model frequency lies within this fraction of
#: the test frequency, `|f_m - f_t| <= FREQ_WINDOW * f_t` (30 %: wider than the
#: errors of an initial model worth updating, GARTEUR's largest is about 20 %;
#: a partner at half or twice the test frequency is spatial aliasing through
#: few sensors, not the same mode) ...
FREQ_WINDOW = 0.3
#: ... or when its MAC is at least this: a shape match this clear is the same
#: mode even where the model's frequency is far off (a large local error).
MAC_OVERRIDE = 0.9
#: Model modes whose frequencies differ by less than this (relative) form a
#: cluster (repeated or nearly repeated eigenvalues of a symmetric structure):
#: within it any rotation of the basis is an equally valid set of model
#: modes, so the basis is rotated to the test shapes before pairing.
CLUSTER_RTOL = 1e-3
#: Cost of an inadmissible pair in the assignment: more than any MAC sum can
#: gain, so the Hungarian method takes the most admissible pairs first.
_INADMISSIBLE = 1e3


@dataclasses.dataclass(frozen=True, eq=False)
class Pairing:
    """Test-model mode pairs found by `pair_modes`.

    Indices are 0-based columns of the shape arrays given to `pair_modes`; pairs
    are sorted by test index.

    **Fields:**

    - `test`: test mode index of each pair, `(pair,)` int.
    - `model`: model mode index of each pair, `(pair,)` int.
    - `mac`: MAC of each pair, `(pair,)` float (with the cluster bases rotated).
    - `unpaired_test`: test modes left without an admissible partner (no model
      mode left, the best one below the MAC threshold, or only partners
      outside the frequency window), sorted.
    - `unpaired_model`: model modes not used by any pair, sorted.
    - `mac_threshold`: the threshold the pairs passed.
    - `freq_window`, `mac_override`: the admissibility rule (`pair_modes`).
    - `clusters`: `((model indices, Q), ...)`, one entry per cluster of model
      modes that the pairing rotated: the model shapes `phi[:, idx] @ Q` are
      the cluster's basis turned to the test shapes (`Q` orthogonal, so an
      M-orthonormal basis stays M-orthonormal); see `rotate`.
    - `out_of_window`: test modes whose best MAC partner was refused for its
      frequency (the MAC alone would have paired them), sorted.
    """

    test: np.ndarray
    model: np.ndarray
    mac: np.ndarray
    unpaired_test: np.ndarray
    unpaired_model: np.ndarray
    mac_threshold: float
    freq_window: float | None = None
    mac_override: float = MAC_OVERRIDE
    clusters: tuple = ()
    out_of_window: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    @property
    def n_pairs(self) -> int:
        return int(self.test.shape[0])

    def __len__(self) -> int:
        return self.n_pairs

    def __repr__(self) -> str:
        pairs = ", ".join(f"{t}-{m} ({c:.3f})" for t, m, c in zip(self.test, self.model, self.mac))
        return f"Pairing([{pairs}], unpaired_test={self.unpaired_test.tolist()})"

    def rotate(self, phi_model):
        """`phi_model` (any rows: sensors or all DOFs) with each cluster's columns turned by its `Q`."""
        return _rotated(phi_model, self.clusters)

    @staticmethod
    def rotate_columns(phi_model, clusters):
        """`rotate` with the `clusters` of a pairing given apart."""
        return _rotated(phi_model, clusters)


def _frozen(a, dtype) -> np.ndarray:
    a = np.asarray(a, dtype=dtype)
    a.flags.writeable = False
    return a


def _as_columns(phi_test, phi_model):
    phi_test = np.asarray(phi_test, dtype=np.float64)
    phi_model = np.asarray(phi_model, dtype=np.float64)
    if phi_test.ndim == 1:
        phi_test = phi_test[:, None]
    if phi_model.ndim == 1:
        phi_model = phi_model[:, None]
    if phi_test.ndim != 2 or phi_model.ndim != 2:
        raise ValueError("phi_test, phi_model: expected (sensor, mode) arrays")
    if not (np.all(np.isfinite(phi_test)) and np.all(np.isfinite(phi_model))):
        raise ValueError("phi_test, phi_model: shapes contain NaN or inf")
    return phi_test, phi_model


def _frequencies(f_test, f_model, n_test, n_model):
    if f_test is None or f_model is None:
        return None, None
    ft = np.asarray(f_test, dtype=np.float64).reshape(-1)
    fm = np.asarray(f_model, dtype=np.float64).reshape(-1)
    if ft.shape != (n_test,) or fm.shape != (n_model,):
        raise ValueError(
            f"f_test, f_model: expected {n_test} and {n_model} frequencies, got {ft.size} and {fm.size}"
        )
    return ft, fm


def model_clusters(f_model, rtol: float = CLUSTER_RTOL) -> list[list[int]]:
    """Groups (two or more) of model modes whose frequencies chain within `rtol` (relative), by frequency."""
    fm = np.asarray(f_model, dtype=np.float64).reshape(-1)
    order = np.argsort(fm, kind="stable")
    out, cur = [], [int(order[0])] if fm.size else []
    for a, b in zip(order[:-1], order[1:]):
        if abs(fm[b] - fm[a]) <= rtol * max(abs(fm[a]), abs(fm[b])):
            cur.append(int(b))
        else:
            if len(cur) > 1:
                out.append(cur)
            cur = [int(b)]
    if len(cur) > 1:
        out.append(cur)
    return out


def _subspace_mac(phi_test, basis):
    """Squared cosine between each test shape and its projection on `span(basis)`, and the coefficients."""
    coef, *_ = np.linalg.lstsq(basis, phi_test, rcond=None)
    proj = basis @ coef
    den = np.sum(phi_test**2, axis=0)
    return np.where(den > 0, np.sum(proj**2, axis=0) / np.where(den > 0, den, 1.0), 0.0), coef


def _cluster_rotation(coef):
    """Orthogonal `Q` (k x k) whose first m columns best fit the unit coefficient columns `coef` (k x m).

    Orthogonal Procrustes (Schoenemann 1966): `Q_m = U V^T` of the thin SVD of
    the normalized coefficients; the remaining columns complete an orthonormal basis.
    """
    m = coef.shape[1]
    n = np.linalg.norm(coef, axis=0)
    u, _, vt = np.linalg.svd(coef / np.where(n > 0, n, 1.0), full_matrices=False)
    qm = u @ vt
    full, _ = np.linalg.qr(qm, mode="complete")
    return np.column_stack([qm, full[:, m:]])


def _rotated(phi_model, clusters):
    phi = np.array(phi_model, dtype=np.float64, copy=True)
    for idx, q in clusters:
        phi[:, list(idx)] = phi[:, list(idx)] @ q
    return phi


def _assign(m, admissible, rel):
    """Hungarian assignment maximizing the MAC over admissible pairs; returns the admissible pairs."""
    n_test, n_model = m.shape
    if not (n_test and n_model):
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    cost = -m + np.where(admissible, 0.0, _INADMISSIBLE)
    if rel is not None:
        cost = cost + 1e-6 * np.minimum(rel, 1.0)
    rows, cols = scipy.optimize.linear_sum_assignment(cost)
    keep = admissible[rows, cols]
    return rows[keep], cols[keep]


def _rotate_clusters(phi_test, phi_model, clusters, m, admissible_fn):
    """Turn each cluster's basis to the test shapes that a first assignment gives it (module notes)."""
    out = []
    m_sub = m.copy()
    subs = []
    for idx in clusters:
        sm, coef = _subspace_mac(phi_test, phi_model[:, idx])
        subs.append(coef)
        m_sub[:, idx] = sm[:, None]
    rows, cols = _assign(m_sub, admissible_fn(m_sub), None)
    for idx, coef in zip(clusters, subs):
        mine = [r for r, c in zip(rows, cols) if c in idx][: len(idx)]
        if not mine:
            continue
        q = _cluster_rotation(coef[:, mine])
        out.append((tuple(int(i) for i in idx), q))
    return out


def pair_modes(
    phi_test: Shapes,
    phi_model: Shapes,
    f_test=None,
    f_model=None,
    *,
    mac_threshold: float = 0.5,
    freq_window: float | None = FREQ_WINDOW,
    mac_override: float = MAC_OVERRIDE,
    cluster_rtol: float = CLUSTER_RTOL,
) -> Pairing:
    r"""Pair test modes with model modes, one to one, by MAC within a frequency window.

    **Admissible pairs.** Test mode `i` and model mode `j` may pair when
    $\mathrm{MAC}_{ij} \ge$ `mac_threshold` and either
    $|f^{(m)}_j - f^{(s)}_i| \le$ `freq_window` $f^{(s)}_i$ (default 30 %) or
    $\mathrm{MAC}_{ij} \ge$ `mac_override` (default 0.9: an overwhelming shape
    match). Through few sensors a shape can look like a mode eight times
    higher (spatial aliasing); no engineer pairs those. Without frequencies,
    or with `freq_window=None`, the window is off (MAC alone).

    **Assignment.** Among the admissible pairs, an optimal one-to-one
    assignment maximizing the total MAC (Hungarian / Jonker-Volgenant,
    `scipy.optimize.linear_sum_assignment`; Friswell & Mottershead 1995, sec.
    3.3), so a strong pair is never stolen by a weaker one; the relative
    frequency distance enters with a weight of 1e-6 to break MAC ties only.
    Test modes without an admissible partner are reported as unpaired
    (`unpaired_test`; those refused for frequency alone also in `out_of_window`).

    **Clusters.** Model modes whose frequencies agree within `cluster_rtol`
    (repeated eigenvalues of a symmetric structure) span an eigenspace in
    which the eigensolver's basis is arbitrary. Each test mode is first
    scored against the cluster by the squared cosine to its projection on
    the cluster's span (a subspace MAC); for the test modes the assignment
    gives the cluster, the basis is rotated to them (orthogonal Procrustes
    on the least-squares coefficients), and the pairs and MACs are those of
    the rotated basis (`Pairing.clusters`, `Pairing.rotate`).

    **Arguments:**

    - `phi_test`: `(sensor, n_test)` measured shapes.
    - `phi_model`: `(sensor, n_model)` model shapes at the same sensors, same order.
    - `f_test`, `f_model`: frequencies `(n_test,)`, `(n_model,)` (Hz or any one unit).
    - `mac_threshold`: smallest MAC accepted for a pair, in $[0, 1]$.
    - `freq_window`: relative frequency window (`None`: off).
    - `mac_override`: MAC above which the window does not apply.
    - `cluster_rtol`: relative frequency gap below which model modes cluster.

    **Returns:**

    A `Pairing`.
    """
    if not 0.0 <= float(mac_threshold) <= 1.0:
        raise ValueError(f"mac_threshold: must be in [0, 1], got {mac_threshold}")
    if freq_window is not None and not float(freq_window) > 0.0:
        raise ValueError(f"freq_window: must be positive, got {freq_window}")
    phi_test, phi_model = _as_columns(phi_test, phi_model)
    ft, fm = _frequencies(f_test, f_model, phi_test.shape[1], phi_model.shape[1])
    return _pair(phi_test, phi_model, ft, fm, float(mac_threshold), freq_window, float(mac_override), cluster_rtol)


def _pair(phi_test, phi_model, ft, fm, mac_threshold, freq_window, mac_override, cluster_rtol) -> Pairing:
    """`pair_modes` on checked arrays (its notes)."""
    n_test, n_model = phi_test.shape[1], phi_model.shape[1]
    rel = None
    if ft is not None:
        rel = np.abs(fm[None, :] - ft[:, None]) / np.maximum(np.abs(ft[:, None]), np.finfo(float).tiny)
    window = rel is not None and freq_window is not None

    def admissible(m):
        ok = m >= mac_threshold
        return ok & ((rel <= freq_window) | (m >= mac_override)) if window else ok

    m = np.asarray(mac(phi_test, phi_model), dtype=np.float64).reshape(n_test, n_model)
    clusters = ()
    if fm is not None and n_test and n_model:
        found = model_clusters(fm, cluster_rtol)
        if found:
            clusters = tuple(_rotate_clusters(phi_test, phi_model, found, m, admissible))
            if clusters:
                m = np.asarray(mac(phi_test, _rotated(phi_model, clusters)), dtype=np.float64).reshape(n_test, n_model)
    rows, cols = _assign(m, admissible(m), rel)
    order = np.argsort(rows, kind="stable")
    rows, cols = rows[order], cols[order]
    unpaired = np.setdiff1d(np.arange(n_test), rows)
    by_mac = (m >= mac_threshold) & ~admissible(m)
    return Pairing(
        test=_frozen(rows, np.int64),
        model=_frozen(cols, np.int64),
        mac=_frozen(m[rows, cols], np.float64),
        unpaired_test=_frozen(unpaired, np.int64),
        unpaired_model=_frozen(np.setdiff1d(np.arange(n_model), cols), np.int64),
        mac_threshold=mac_threshold,
        freq_window=float(freq_window) if window else None,
        mac_override=mac_override,
        clusters=clusters,
        out_of_window=_frozen([i for i in unpaired if by_mac[i].any()], np.int64),
    )


def correlation_table(
    phi_test: Shapes,
    phi_model: Shapes,
    f_test,
    f_model,
    pairing: Pairing | None = None,
    *,
    mac_threshold: float = 0.5,
) -> list[dict]:
    """One JSON-ready row per test-model pair: indices, frequencies, errors, MAC.

    Each row is a dict of Python ints and floats with keys

    - `test`, `model`: 1-based mode numbers (as in the `--json` output),
    - `f_test_hz`, `f_model_hz`,
    - `frequency_error_pct`: signed, `frequency_error_pct(f_test, f_model)`,
    - `mac`,
    - `shape_error_pct`, `shape_norm_error_pct`: the paper's Err_ev and Errn_ev,
      with the test shape scaled to the model shape,
    - `msf`: that scale factor (test shape times `msf` ~ model shape).

    **Arguments:**

    - `phi_test`, `phi_model`: `(sensor, mode)` shapes at the same sensors.
    - `f_test`, `f_model`: their frequencies in Hz.
    - `pairing`: the pairs to report; by default `pair_modes(phi_test, phi_model,
      f_test, f_model, mac_threshold=mac_threshold)`.
    - `mac_threshold`: used only when `pairing` is not given.

    **Returns:**

    A list of dicts, in the order of `pairing` (by test mode).
    """
    phi_test = np.asarray(phi_test, dtype=np.float64)
    phi_model = np.asarray(phi_model, dtype=np.float64)
    if phi_test.ndim == 1:
        phi_test = phi_test[:, None]
    if phi_model.ndim == 1:
        phi_model = phi_model[:, None]
    f_test = np.asarray(f_test, dtype=np.float64).reshape(-1)
    f_model = np.asarray(f_model, dtype=np.float64).reshape(-1)
    if f_test.size != phi_test.shape[1] or f_model.size != phi_model.shape[1]:
        raise ValueError(
            f"f_test, f_model: expected {phi_test.shape[1]} and {phi_model.shape[1]} frequencies, "
            f"got {f_test.size} and {f_model.size}"
        )
    if pairing is None:
        pairing = pair_modes(phi_test, phi_model, f_test, f_model, mac_threshold=mac_threshold)
    if pairing.n_pairs == 0:
        return []
    phi_model = pairing.rotate(phi_model)
    t, mm = pairing.test, pairing.model
    z_s, z_m = phi_test[:, t], phi_model[:, mm]
    df = np.asarray(frequency_error_pct(f_test[t], f_model[mm]))
    macs = np.asarray(mac(z_s, z_m)).diagonal()
    err = np.asarray(shape_error_pct(z_s, z_m))
    errn = np.asarray(shape_norm_error_pct(z_s, z_m))
    msf = np.asarray(modal_scale_factor(z_m, z_s))
    return [
        {
            "test": int(t[k]) + 1,
            "model": int(mm[k]) + 1,
            "f_test_hz": float(f_test[t[k]]),
            "f_model_hz": float(f_model[mm[k]]),
            "frequency_error_pct": float(df[k]),
            "mac": float(macs[k]),
            "shape_error_pct": float(err[k]),
            "shape_norm_error_pct": float(errn[k]),
            "msf": float(msf[k]),
        }
        for k in range(pairing.n_pairs)
    ]
