"""Pairing of two mode sets (test and model, or a model's modes along a parameter path).

Which test mode is which model mode is a decision, taken in numpy/scipy outside
`jit`: the Hungarian assignment on the MAC within a frequency window, with
clusters of (nearly) repeated model modes rotated to the test shapes first.
The measures it uses (MAC, COMAC, scale factors, frequency and shape errors)
are `_mac.py`; they are re-exported here for the modules that take them with
the pairing.

Mode shapes are `(sensor, mode)` arrays, columns are modes.

References:

- Allemang & Brown, "A correlation coefficient for modal vector analysis",
  IMAC 1 (1982).
- Friswell & Mottershead, *Finite Element Model Updating in Structural
  Dynamics* (1995), ch. 3 (pairing by MAC).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.optimize

from ..base._custom_types import Shapes
from ._mac import auto_mac as auto_mac
from ._mac import comac as comac
from ._mac import frequency_error_pct as frequency_error_pct
from ._mac import mac as mac
from ._mac import modal_scale_factor as modal_scale_factor
from ._mac import shape_error_pct as shape_error_pct
from ._mac import shape_norm_error_pct as shape_norm_error_pct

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
]


#: A pair is admissible when the model frequency lies within this fraction of
#: the test frequency, `|f_m - f_t| <= FREQ_WINDOW * f_t` (30 %: wider than the
#: errors of an initial model worth updating, GARTEUR's largest is about 20 %;
#: a partner at half or twice the test frequency is spatial aliasing through
#: few sensors, not the same mode) ...
FREQ_WINDOW = 0.3
#: ... or when its MAC is at least this: a shape match this clear is the same
#: mode even where the model's frequency is far off (a large local error).
MAC_OVERRIDE = 0.9
#: ... but never beyond this frequency ratio, `max(f_m / f_t, f_t / f_m)`: a
#: repeated-mode cluster nearly invisible at the sensors can reach a subspace
#: MAC above 0.9 with a test mode ten times lower in frequency (a frame with
#: local column modes, where such a pair made the fit diverge). A model that
#: far off is not the same mode, whatever the few sensors say.
OVERRIDE_RATIO = 2.0
#: ... and in the assignment a pair beyond the window costs this much MAC: it
#: wins only where it beats the in-window partners by more (through five
#: sensors a column's local mode at -10 % had MAC 0.88 with its own model mode
#: and 0.94 with one at +61 %; the MAC alone paired the latter, and the
#: localization named a beam for a column's joint).
OVERRIDE_MARGIN = 0.1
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


def two_d(phi) -> np.ndarray:
    """`phi` as float64 `(sensor, mode)`; a vector is one mode."""
    phi = np.asarray(phi, dtype=np.float64)
    return phi[:, None] if phi.ndim == 1 else phi


def _as_columns(phi_test, phi_model):
    phi_test, phi_model = two_d(phi_test), two_d(phi_model)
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


def _assign(m, admissible, rel, beyond=None):
    """Hungarian assignment maximizing the MAC over admissible pairs, those `beyond` the window less
    `OVERRIDE_MARGIN`; returns the admissible pairs."""
    n_test, n_model = m.shape
    if not (n_test and n_model):
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    cost = -m + np.where(admissible, 0.0, _INADMISSIBLE)
    if beyond is not None:
        cost = cost + OVERRIDE_MARGIN * beyond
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
    match) within a frequency ratio of `OVERRIDE_RATIO` (2). Through few
    sensors a shape can look like a mode eight times higher (spatial
    aliasing); no engineer pairs those. Without frequencies,
    or with `freq_window=None`, the window is off (MAC alone).

    **Assignment.** Among the admissible pairs, an optimal one-to-one
    assignment maximizing the total MAC (Hungarian / Jonker-Volgenant,
    `scipy.optimize.linear_sum_assignment`; Friswell & Mottershead 1995, sec.
    3.3), so a strong pair is never stolen by a weaker one; a pair beyond
    the window counts `OVERRIDE_MARGIN` (0.1) less, so that it wins only over
    in-window partners clearly worse in shape; the relative frequency
    distance enters with a weight of 1e-6 to break MAC ties only.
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
    rel = ratio = None
    if ft is not None:
        tiny = np.finfo(float).tiny
        rel = np.abs(fm[None, :] - ft[:, None]) / np.maximum(np.abs(ft[:, None]), tiny)
        a, b = np.abs(fm)[None, :], np.abs(ft)[:, None]
        ratio = np.maximum(a, b) / np.maximum(np.minimum(a, b), tiny)
    window = rel is not None and freq_window is not None

    def admissible(m):
        ok = m >= mac_threshold
        return ok & ((rel <= freq_window) | ((m >= mac_override) & (ratio <= OVERRIDE_RATIO))) if window else ok

    m = np.asarray(mac(phi_test, phi_model), dtype=np.float64).reshape(n_test, n_model)
    clusters = ()
    if fm is not None and n_test and n_model:
        found = model_clusters(fm, cluster_rtol)
        if found:
            clusters = tuple(_rotate_clusters(phi_test, phi_model, found, m, admissible))
            if clusters:
                m = np.asarray(mac(phi_test, _rotated(phi_model, clusters)), dtype=np.float64).reshape(n_test, n_model)
    rows, cols = _assign(m, admissible(m), rel, rel > freq_window if window else None)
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
