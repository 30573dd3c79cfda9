r"""The distance between a model and measured modes: pairing, the paper's `b`, whitened residuals.

The reference paper's distance vector (its eq. 6) stacks, for the paired modes,
the shape differences `z^(s) - z^(m)` at the sensors and the eigenvalue
differences `lambda^(s) - lambda^(m)`. Measured shapes have an arbitrary scale
and sign and a mass-normalized model shape has units of `kg^-1/2`, so the raw
difference is meaningless; the paper solves "after the introduction of
dimensionless quantities". Here every row is made dimensionless:

- shape rows: `(MSF * z^(s) - z^(m)) / max|z^(m)|`, the test shape scaled to
  the model shape by the modal scale factor (Allemang & Brown 1982) and the
  difference taken relative to the model shape's largest sensor component;
- eigenvalue rows: `(lambda^(s) - lambda^(m)) / lambda^(s)`, relative.

**Weighting between eigenvalue and shape rows** (`weighting=`):

- `"unit"`: the dimensionless rows as they are (weight 1 each). With the paper's
  data a shape row then carries errors of about 10 % and an eigenvalue row
  about 1 %, so the `m c` shape rows dominate `||b||`.
- `"uncertainty"`: each row divided by the standard deviation the uncertainty
  block states, i.e. *whitened*: eigenvalue rows by
  `sigma_lambda = (2 frequency_pct / 100) / sqrt(3)` and shape rows by
  `sigma_z = (shape_pct / 100) / sqrt(3)`. The stated imprecision is read as
  the half-width of a uniform error, as in the paper's noise model (its eqs.
  11-12: `r` uniform in `[-1, 1]`), whose standard deviation is the half-width
  over `sqrt(3)`; the eigenvalue imprecision is twice the frequency one. Then
  `||b||^2` is a chi-square statistic when the model is right.

Pairing: the test modes used are those that pair at the nominal model by MAC
(optimal assignment, `pair_modes`) above `mac_threshold`; as the model
changes they are re-paired (same assignment, no threshold) among a window of
the lowest `n_test + n_extra` elastic model modes, so a mode swap is followed.
The residual keeps one fixed length, and the jitted functions compile once
per model size.

A test mode the nominal model cannot pair *joins* once a model being fitted
pairs it (`joinable`, `joined`): a copy of the problem with the mode's rows
unmasked, the arrays and so the compiled programs unchanged. The rows of a
problem never change inside a fit, so a chi-square compares with another of
the same problem only; the callers refit their selection on the copy before
the next comparison, and say which modes joined where (`_stepwise`, the
`join` of `correct`).
"""

from __future__ import annotations

import copy
import dataclasses
import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from ..model._affine import AffineModel
from ..base._arguments import count, fraction
from ..base._config import check_x64
from ..base._constants import EXTRA_MODES, MAC_THRESHOLD
from ..modal._pairing import FREQ_WINDOW, Pairing, modal_scale_factor, model_clusters, pair_modes
from ..base._errors import InputError
from ..modal._analysis import modal_analysis, pairing_modes
from ..modal._nelson import CLUSTER_RTOL, close_matrix, cluster_flags_of, mode_subset
from ..model._assembly import SUBDOMAIN_KINDS
from ..modal._tracked import tracked_modes
from ..model._limits import Limits
from ..model._loaded import sensor_rows
from ..data._measured import MeasuredModes

WEIGHTINGS = ("unit", "uncertainty")
#: Standard deviation of a uniform error per unit half-width.
UNIFORM_STD = 1.0 / np.sqrt(3.0)
#: Transform codes of the correction parameters (see `_correction`).
PLAIN, RELATIVE, POSITIVE, JOINT = 0, 1, 2, 3
#: The model extensions, fitted on a log scale (`POSITIVE`; `JOINT` for joints).
EXTENSIONS = ("mass", "spring", "joint")
#: The eigensolver path of `mode_subset` used here: `"auto"` (host LAPACK
#: subset solve and banded Nelson on CPU, pure JAX elsewhere). The host path once
#: disagreed on a symmetric frame through a sign-convention tie; `normalize_sign`
#: now breaks ties the same way in every eigensolver (tests/test_sparse.py).
MODE_SOLVER = "auto"


def param_kind(name: str) -> str:
    """`"mass"`, `"spring"`, `"joint"`, a subdomain kind (`EA`, `EI`, `rhoA`, `A`) or `"other"` (matrix models)."""
    head, _, tail = name.partition(".")
    if head in EXTENSIONS and tail:
        return head
    kind = name.rsplit(".", 1)[-1]
    return kind if "." in name and kind in SUBDOMAIN_KINDS else "other"


def parameter_references(model: AffineModel) -> np.ndarray:
    """A natural unit of every parameter, for scaling and for log-scale starting points.

    1 for relative changes (subdomain and matrix-model parameters); for
    `mass.<node>` the mean diagonal of `M0` at the node's DOFs (kg) and for
    `spring.<node>.<dof>` the diagonal of `K0` at the DOF (N/m or N m/rad), so
    that a value of 1 in these units is as large as what the node already has;
    for `joint.<element>.<end>.<dof>` the joint's nominal (rigid) stiffness
    `k_0`, the entry of its `K_j` (`_joints`), so that `k = k_0 (1 + p)`.
    """
    kdiag, mdiag = model.nominal_diagonals()
    rows = np.asarray(model.rows)
    cols = np.asarray(model.cols)
    kv, mv = np.asarray(model.k_vals), np.asarray(model.m_vals)
    refs = np.ones(model.n_params)
    for j, name in enumerate(model.param_names):
        kind = param_kind(name)
        if kind == "joint":
            refs[j] = float(np.max(np.abs(kv[j])))
            continue
        if kind not in ("mass", "spring"):
            continue
        diag = rows[j] == cols[j]
        vals = mv[j] if kind == "mass" else kv[j]
        d = rows[j][diag & (vals != 0.0)]
        base = (mdiag if kind == "mass" else kdiag)[d] if d.size else np.zeros(0)
        ref = float(np.mean(np.abs(base))) if base.size else 0.0
        if not ref > 0.0:
            allm = np.abs(mdiag if kind == "mass" else kdiag)
            ref = float(np.mean(allm[allm > 0])) if np.any(allm > 0) else 1.0
        refs[j] = ref
    return refs


def structure_mass(model: AffineModel) -> float | None:
    """The structure's mass on its free DOFs: the largest `r^T M0 r` over the unit translations `r` in x, y
    and z (the scale of a point mass's default prior, `_limits.MASS_PRIOR_FRACTION`); `None` when the DOF
    labels name no translation (matrix models)."""
    labels = [str(label).rsplit(":", 1)[-1] for label in model.dof_labels]
    r = np.array([[lab == d for d in ("ux", "uy", "uz")] for lab in labels], dtype=np.float64).reshape(-1, 3)
    if not r.any():
        return None
    mr = np.asarray(model.mass_times(jnp.zeros(model.n_params), jnp.asarray(r)))
    m = float(np.max(np.sum(r * mr, axis=0)))
    return m if np.isfinite(m) and m > 0.0 else None


def row_weights(measured: MeasuredModes, weighting: str) -> tuple[float, float]:
    """`(w_lambda, w_shape)`: the factors applied to the dimensionless rows (module notes)."""
    if weighting not in WEIGHTINGS:
        raise ValueError(f"weighting must be one of {', '.join(WEIGHTINGS)}, got {weighting!r}")
    if weighting == "unit":
        return 1.0, 1.0
    s_lam = 2.0 * measured.frequency_pct / 100.0 * UNIFORM_STD
    s_z = measured.shape_pct / 100.0 * UNIFORM_STD
    if not (s_lam > 0.0 and s_z > 0.0):
        raise InputError(
            "weighting by the uncertainty needs frequency_pct > 0 and shape_pct > 0",
            source=measured.source,
            field="uncertainty",
        )
    return 1.0 / s_lam, 1.0 / s_z


# ---------------------------------------------------------------------------
# Jitted residuals (module level, the data one pytree: one compilation per shape)
# ---------------------------------------------------------------------------


class DistanceArgs(eqx.Module):
    """Everything the residual needs after `p`: the model, the tracked references and the data.

    Arrays are traced and the mode window and sensor rows are static, so one
    compilation serves every data set of the same sizes (a new uncertainty
    statement or hold-out does not recompile). The slots are the test modes,
    then the companions (`cluster_slots`: model modes of a partially paired
    cluster, tracked so that a test mode's shape is compared with the best
    vector of the cluster's span; none mostly). `phi_ref` `(dof, slot)` are the
    model shapes the slots track (`tracked_modes`); `lam_t`, `z_t` and `use`
    are per test mode (`use` is 1 for a used test mode and 0 for one left out:
    its rows are exactly zero; companions are always tracked); `order`
    `(2 + sensor, slot)` the group (`tracking_groups`, `-1` for none), the
    test eigenvalue (0 for a companion) and the test shape of each slot
    (`_tracked.assign_slots`); `joined` `(slot, slot)` the slots of each
    cluster of the reference point (`cluster_slots`), or `None` without one.
    """

    model: AffineModel
    phi_ref: Float[Array, "dof slot"]
    lam_t: Float[Array, " test"]
    z_t: Float[Array, "sensor test"]
    w_lam: Float[Array, ""]
    w_z: Float[Array, ""]
    use: Float[Array, " test"]
    order: Float[Array, "guide slot"]
    joined: Bool[Array, "slot slot"] | None
    window: tuple[int, ...] = eqx.field(static=True)
    sensors: tuple[int, ...] = eqx.field(static=True)


def _modes(p, args: DistanceArgs, rule: str, active=None):
    n_companions = args.phi_ref.shape[1] - args.use.shape[0]
    use = jnp.concatenate([args.use, jnp.ones(n_companions, args.use.dtype)])
    return tracked_modes(args.model, p, args.phi_ref, use, window=args.window, sensors=args.sensors,
                         solver=MODE_SOLVER, rule=rule, active=active, order=args.order)


def whitened_distance(p, args: DistanceArgs, rule: str = "directional", active=None):
    """The weighted dimensionless distance `b(p)` (measured minus model), shape rows first.

    `rule`: the derivative rule of `tracked_modes` (`"directional"` for fits of
    a few parameters, `"products"` for the full sensitivity matrix); `active`:
    the fitted parameters' indices, outside which `p` has no tangent (`tracked_modes`).
    """
    lam, z, _, _ = _modes(p, args, rule, active)
    return distance_of_modes(lam, z, args)


#: Ridge of the sensor Gram matrix of a partially paired cluster (relative to its mean
#: diagonal, `cluster_turn`): keeps the projection defined where the sensors barely tell
#: the cluster's modes apart, and moves a well-seen one's by rounding only.
GRAM_RIDGE = 1e-10
#: Iterations of the scaled Newton iteration of `polar_factor` (quadratic convergence after
#: the scaling stage: 15 reach rounding for condition numbers far beyond those of a pairing).
POLAR_ITERATIONS = 15


def polar_factor(B, empty=None):
    r"""The orthogonal polar factor `Q` of a nonsingular square `B` (`B = Q H`, `H` symmetric positive).

    Newton's iteration $X \leftarrow (\gamma X + X^{-T}/\gamma)/2$ from $X_0 = B$
    with the Frobenius-norm scaling $\gamma = (\|X^{-1}\|_F / \|X\|_F)^{1/2}$
    (Higham, "Computing the polar decomposition", SIAM J. Sci. Stat. Comput.
    7(4), 1986), a fixed number of steps so that it differentiates through
    (`jnp.linalg.svd`'s derivative is NaN at repeated singular values, which a
    block-diagonal `B` has; this iteration keeps the blocks apart and has none).

    `empty` `(column,)`: columns of `B` that are zero. The others are then
    turned to the orthonormal polar factor `B_c (B_c^T B_c)^{-1/2}` of their
    tall block `B_c` and the empty ones stay zero: the iteration with the
    pseudo-inverse, $X^{+T} = X (X^T X + D)^{-1}$, `D` the identity on the
    empty columns (Higham, "Functions of Matrices", 2008, sec. 8.3).
    """
    def step(X, _):
        Xi_t = jnp.linalg.inv(X).T if empty is None else X @ jnp.linalg.inv(X.T @ X + jnp.diag(empty * 1.0))
        g = jnp.sqrt(jnp.linalg.norm(Xi_t) / jnp.linalg.norm(X))
        return 0.5 * (g * X + Xi_t / g), None

    return jax.lax.scan(step, B, None, length=POLAR_ITERATIONS)[0]


def cluster_turn(lam, z, z_t, used, cluster_rtol: float = CLUSTER_RTOL, joined=None):
    r"""The model sensor rows `z` with each cluster's basis turned to the test shapes `z_t`.

    Slots `i, j` are in one cluster when both are used and their eigenvalues
    are close as `_nelson.close_matrix` says (the closeness of the cluster
    flags of `tracked_modes`). In an eigenspace the model basis is arbitrary,
    so each cluster's columns are replaced by `z Q`, `Q` the orthogonal polar
    factor of `B = (z^T \hat z_t) \circ C` (`\hat z_t` the test shapes of
    unit norm, `C` the cluster adjacency): the rotation of the cluster basis
    closest to the test shapes (orthogonal Procrustes, Schoenemann 1966).
    Under a change `z_c R` of a cluster's basis (`R` orthogonal) `B_c` becomes
    `R^T B_c` and `z_c Q_c` is unchanged, so the residual depends on the
    eigenspace only, when every mode of the cluster is a slot. A slot outside
    every cluster keeps its column as it is. `joined` `(slot, slot)`: slots
    turned together besides the close ones (`cluster_slots`: the clusters
    of the pairing's 0.1 % at the reference point).

    **Partially paired clusters** (`z` has a column per companion after the
    test modes' `z_t.shape[1]`, `used` one entry per slot, `joined` holds
    them): a cluster's test modes, fewer than its modes (a repeated
    pair that the test structure barely splits, measured as one mode), are
    compared with the vectors of the cluster's span that fit them best. The
    columns of `Q` for the test modes are the orthonormal polar factor of the
    coefficients `C = (z_c^T z_c)^{-1} z_c^T \hat z_t` of the test shapes'
    projection on the span (each column normalized, as `pair_modes` turns a
    cluster): for one test mode the normalized projection, the model vector
    of the span with the largest MAC. `z_c` the cluster's columns, companions
    included; those get no column of their own (zero). Under `z_c R` the
    coefficients become `R^T C` and the turned columns are unchanged, so the
    residual depends on the span only.
    """
    lam_s = jax.lax.stop_gradient(lam)
    close = close_matrix(lam_s, lam_s, lam_s, cluster_rtol)
    n, n_test = lam.shape[0], z_t.shape[1]
    eye = jnp.eye(n, dtype=bool)
    C = close & used[:, None] & used[None, :]
    if joined is not None:
        C = C | joined
    inside = jnp.any(C & ~eye, axis=1)
    block = C & inside[:, None] & inside[None, :]
    zt_hat = z_t / jnp.maximum(jnp.linalg.norm(z_t, axis=0, keepdims=True), jnp.finfo(z_t.dtype).tiny)
    zt_hat = jnp.pad(zt_hat, ((0, 0), (0, n - n_test)))  # a companion has no test shape
    B = jnp.where(block, z.T @ zt_hat, jnp.eye(n, dtype=z.dtype))
    if n == n_test:
        Q = polar_factor(B)
    else:
        companion = jnp.arange(n) >= n_test
        part = jnp.any(joined & companion[None, :], axis=1)  # the slots of a cluster with a companion
        P = block & part[:, None] & part[None, :]
        zp = jnp.where(part[None, :], z, 0.0)
        G = zp.T @ zp
        ridge = GRAM_RIDGE * jnp.trace(G) / jnp.maximum(jnp.count_nonzero(part), 1)
        G = jnp.where(P, G + ridge * jnp.eye(n), jnp.eye(n, dtype=z.dtype))
        coef = jnp.linalg.solve(G, jnp.where(P, zp.T @ zt_hat, 0.0))
        empty = part & companion  # the companions' columns: zero
        # (the norm of a zero column has no derivative: 1 there instead)
        coef = coef / jnp.sqrt(jnp.sum(coef**2, axis=0, keepdims=True) + ~part[None, :] + empty[None, :])
        Q = polar_factor(jnp.where(P, coef, B), empty=empty)
    # the columns outside clusters zeroed first: a NaN of an unused slot must not reach a used one
    return jnp.where(inside[None, :], jnp.where(inside[None, :], z, 0.0) @ Q, z)


def distance_of_modes(lam, z, args: DistanceArgs):
    """`b` from the slots' eigenvalues `lam` `(slot,)` and sensor rows `z` `(sensor, slot)`.

    Slots in a cluster of close eigenvalues compare the test shapes with the
    model basis turned to them (`cluster_turn`); the companions' columns
    (after the test modes') enter the turn only.
    """
    used = args.use > 0
    n_test = used.shape[0]
    used_all = jnp.concatenate([used, jnp.ones(lam.shape[0] - n_test, dtype=bool)])
    z = cluster_turn(lam, z, args.z_t, used_all, joined=args.joined)[:, :n_test]
    lam = lam[:n_test]
    zs = args.z_t * modal_scale_factor(z, args.z_t)[None, :]
    scale = jnp.max(jnp.abs(z), axis=0)
    # `where`, not a product with `use`: a NaN in an unused slot stays out of the residual
    rz = jnp.where(used[None, :], (zs - z) / scale[None, :] * args.w_z, 0.0)
    rl = jnp.where(used, (args.lam_t - lam) / args.lam_t * args.w_lam, 0.0)
    return jnp.concatenate([rz.T.ravel(), rl])


@eqx.filter_jit
def _distance_by_chain(lam, z, dlam, dz, args: DistanceArgs):
    """`b` and `db/dp` from the modes and their derivatives (`dlam` `(slot, param)`, `dz` `(sensor, slot, param)`).

    The chain rule through `distance_of_modes`, a small program of its own:
    the full sensitivity matrix and the paper's system then share one
    compilation of the modal derivatives (`_raw_and_jacobian`).
    """
    def along(dl, dzz):
        return jax.jvp(lambda l, zz: distance_of_modes(l, zz, args), (lam, z), (dl, dzz))[1]

    return distance_of_modes(lam, z, args), jax.vmap(along, in_axes=(1, 2), out_axes=1)(dlam, dz)


@eqx.filter_jit
def _distance(p, args: DistanceArgs):
    return whitened_distance(p, args)


@eqx.filter_jit
def _raw_and_jacobian(p, args: DistanceArgs):
    def raw(q):
        lam, z, _, _ = _modes(q, args, "products")
        return lam, z

    return raw(p), jax.jacfwd(raw)(p)


@eqx.filter_jit
def _window_modes(p, model, which):
    return mode_subset(model, p, which, on_cluster="nan", solver=MODE_SOLVER)


# ---------------------------------------------------------------------------
# The problem: model, data, pairing
# ---------------------------------------------------------------------------


#: Relative frequency gap within which model modes next to a cluster join its tracking group.
GROUP_RTOL = 0.02


def _partial_clusters(pairing: Pairing, f_test, f_model, clusters) -> list[tuple[tuple[float, ...], tuple[float, ...]]]:
    """`(test frequencies, model frequencies)` of each cluster of the nominal model (`clusters`:
    `model_clusters`, 0.1 %) that some but not all of its members' test modes pair with.

    Such a cluster's test modes are compared with the best vectors of its
    span (`cluster_slots`, `cluster_turn`). On the square tower of
    `tests/test_symmetric3d_pairs.py` measured as FRFs, a column's damage split
    each bending pair by 2e-5 and the identification gave one mode per pair;
    compared with one member only, the true parameters fitted worse than the
    nominal model (chi-square 43,782 against 25,657; with the span, 4 against 5,311).
    """
    out = []
    for members in clusters:
        mine = [int(t) for t, m in zip(pairing.test, pairing.model) if int(m) in members]
        if mine and len(mine) < len(members):
            out.append((tuple(float(f_test[t]) for t in mine), tuple(float(f_model[i]) for i in members)))
    return out


def _turn_count(pairing: Pairing, clusters) -> int:
    """The angles fitted where the residual turns the test modes of the nominal `clusters` in their spans
    (`cluster_turn`): `n m - m (m + 1) / 2` for `m` test modes of an `n`-fold cluster (the dimension of
    the orthonormal `m`-frames in `R^n`: one angle for one mode of a pair, or for both)."""
    out = 0
    for members in clusters:
        m = sum(int(k) in members for k in pairing.model)
        out += len(members) * m - m * (m + 1) // 2
    return out


def cluster_slots(f_window, pairs, symmetric, capacity: int | None = None) -> tuple[np.ndarray, list[np.ndarray]]:
    """The clusters of the window modes (`model_clusters`, 0.1 %, the pairing's) that used test modes
    of nominal clusters pair with: the members no test mode pairs with (the *companions*), and each
    cluster's slots.

    `pairs`: the window mode of each used test mode; `symmetric`: per used
    test mode, whether it paired with a member of a nominal cluster (a
    symmetric structure's, whose near-repeated eigenvalues the test
    structure keeps). A near crossing of distinct modes is no such cluster:
    the test measures the test structure's own modes there, and turning
    them to the test shapes would lose what tells them apart (on the GARTEUR
    frame, whose nominal modes are at least 0.42 % apart, turning every
    cluster of the reference point made the fits stop early and worse:
    smallest used MAC 0.958 against 0.968, 8 seeds). **Returns:**
    `(companions, blocks)`: the unpaired members (window indices, by cluster)
    and, per cluster with at least two slots, the slot indices of its
    members, the test modes' first (their positions in `pairs`), then the
    companions' (`len(pairs) + k`, `k` their position in `companions`). The
    residual compares a cluster's test modes with the vectors of its span
    that fit them best (`cluster_turn`): the structure may split the cluster
    too little for a test to measure its own modes, and the test modes are
    then a basis of the span (two at one frequency from several references,
    or one where a single pole takes the pair). `capacity`: the most
    companions the slots can take (the window holds one mode per slot); a
    cluster whose companions would not fit is left out, its test modes
    compared with their own members (a warning says so: `partial_cluster_warnings`).
    """
    pairs = np.asarray(pairs)
    extra, blocks = [], []
    for chain in model_clusters(np.asarray(f_window, dtype=np.float64)):
        tested = np.flatnonzero(np.isin(pairs, chain))
        rest = [int(i) for i in chain if i not in pairs]
        fits = capacity is None or len(extra) + len(rest) <= capacity
        if np.any(np.asarray(symmetric)[tested]) and tested.size + len(rest) > 1 and fits:
            slots = np.arange(len(rest)) + pairs.size + len(extra)
            blocks.append(np.concatenate([tested, slots]))
            extra += rest
    return np.asarray(extra, dtype=np.int64), blocks


def tracking_groups(f_window, pairs) -> np.ndarray:
    """The tracking group of each slot (`-1`: none) from the window frequencies at the reference point.

    The slots that track the modes of a cluster of repeated eigenvalues
    (`model_clusters` within Nelson's `CLUSTER_RTOL`, 1e-6, where a basis of
    the eigenspace is arbitrary) have references that are an arbitrary basis
    of it: when the cluster splits, their overlaps with the split modes say
    nothing about which slot is which, and a split mode may veer with a mode
    next to the cluster. A group is a chain of window modes within
    `GROUP_RTOL` of each other that holds such a cluster; its slots share its
    modes by the pairing of their test modes (`_tracked.assign_slots`).
    Two distinct modes near a crossing are no such cluster: their references
    are well defined and the tracking follows them. (At the pairing's 1e-3 a
    fit on the GARTEUR frame, seed 4, ended where modes 5 and 6 were 8.7e-4
    apart; re-shared by the test pairing there, its residual jumped to
    chi-square 6232 where the tracked one is 835.)
    """
    f = np.asarray(f_window, dtype=np.float64)
    pairs = np.asarray(pairs)
    group = np.full(pairs.shape, -1.0)
    clustered = {i for c in model_clusters(f, CLUSTER_RTOL) for i in c}
    for g, chain in enumerate(model_clusters(f, GROUP_RTOL)):
        if clustered.intersection(chain):
            group[np.isin(pairs, chain)] = g
    return group


class ModalProblem:
    """A model and measured modes, paired, with the weighting of the rows.

    **Arguments:**

    - `model`: the `AffineModel` whose parameters are the candidates.
    - `measured`: the `MeasuredModes` (frequencies, shapes, uncertainty).
    - `weighting`: `"uncertainty"` (whitened rows, default) or `"unit"`.
    - `mac_threshold`: smallest MAC for a test mode to be used (at `p0`).
    - `freq_window`: relative frequency window of an admissible pair
      (`pair_modes`; `None`: MAC alone), at `p0` and at every re-pairing.
    - `n_extra`: model modes beyond the number of test modes in the pairing window.
    - `p0`: the parameters at which the used test modes are chosen (nominal).
    - `limits`: the model's `Limits` (user bounds, the factors of parts of a
      matrix model): resolved per parameter into `lower`, `upper` (contract
      units, `-inf`/`inf` where open), `prior_std` (`inf`: none; a kind's
      default where no rule applies, `_limits.DEFAULT_PRIORS`), `prior_default`
      and the transform codes.
    - `join`: test modes (0-based) used although the pairing at `p0` leaves
      them unpaired: modes that joined an earlier fit (`joined`; `modes_of`
      gives a fit's), so that a problem built for that fit has its rows.

    **Attributes:** `test` (used test modes, 0-based), `window` (model mode
    indices, rigid modes counted), `rows` (sensor DOFs), `n_rows`, `names`,
    `kinds`, `refs` (see `parameter_references`), `joined_modes` (the used
    test modes unpaired at `p0`, 0-based).
    """

    def __init__(
        self,
        model: AffineModel,
        measured: MeasuredModes,
        *,
        weighting: str = "uncertainty",
        mac_threshold: float = MAC_THRESHOLD,
        n_extra: int = EXTRA_MODES,
        p0=None,
        model_source: str | None = None,
        freq_window: float | None = FREQ_WINDOW,
        limits: Limits | None = None,
        join=(),
    ):
        check_x64("ModalProblem")
        mac_threshold = fraction(mac_threshold, "mac_threshold")
        n_extra = count(n_extra, "n_extra", minimum=0)
        self.model = model
        self.measured = measured
        self.weighting = weighting
        self.freq_window = freq_window
        self.mac_threshold = mac_threshold
        self.w_lam, self.w_z = row_weights(measured, weighting)
        self.rows = sensor_rows(model, measured.sensors, measured.source, model_source)
        p0 = np.zeros(model.n_params) if p0 is None else np.asarray(p0, dtype=np.float64)
        modes = pairing_modes(modal_analysis(model, p0, count=measured.n_modes + int(n_extra)),
                              measured.frequencies_hz)
        # the window starts at the first elastic mode: rigid-body and suspension modes stay out of the pairing
        self.first_elastic = modes.first_elastic
        n_el = modes.elastic_eigenvalues.size
        self.window = tuple(range(self.first_elastic, self.first_elastic + n_el))
        pairing = pair_modes(
            measured.shapes,
            modes.elastic_shapes[self.rows],
            measured.frequencies_hz,
            modes.elastic_frequencies_hz,
            mac_threshold=mac_threshold,
            freq_window=freq_window,
        )
        if pairing.n_pairs == 0:
            window = f" within {100 * freq_window:g} % in frequency" if freq_window is not None else ""
            raise InputError(
                f"no measured mode pairs with a model mode at MAC >= {mac_threshold:g}{window}",
                source=measured.source,
                field="modes",
            )
        self.nominal_pairing = pairing
        clusters = model_clusters(modes.elastic_frequencies_hz)
        self._partial = _partial_clusters(pairing, measured.frequencies_hz, modes.elastic_frequencies_hz, clusters)
        self.n_turns = _turn_count(pairing, clusters)
        # the members of the nominal clusters (window indices: `_symmetric`)
        self._in_cluster = sorted(int(i) for c in clusters for i in c)
        self.test = np.asarray(pairing.test)
        #: test modes unpaired at `p0` that may join once a fitted model pairs them (`joinable`)
        self._offered = frozenset(int(t) for t in pairing.unpaired_test)
        # All test modes stay in the arrays (unused ones masked), so the jitted
        # residuals keep one shape per model and data size.
        n_t = measured.n_modes
        self._use = np.zeros(n_t)
        self._use[self.test] = 1.0
        self.lam_test = (2.0 * np.pi * np.asarray(measured.frequencies_hz)) ** 2
        self.z_test = np.asarray(measured.shapes)
        self.names = tuple(model.param_names)
        self.kinds = tuple(param_kind(n) for n in self.names)
        self.refs = parameter_references(model)
        limits = limits if limits is not None else Limits()
        self.parts = frozenset(limits.parts) & frozenset(self.names)
        box = [limits.bound_of(n, k) or (-np.inf, np.inf) for n, k in zip(self.names, self.kinds)]
        self.lower = np.array([b[0] for b in box], dtype=np.float64)
        self.upper = np.array([b[1] for b in box], dtype=np.float64)
        mass = structure_mass(model) if "mass" in self.kinds else None
        prior = [limits.prior_of(n, k, mass) for n, k in zip(self.names, self.kinds)]
        self.prior_std = np.array([np.inf if s is None else s for s in prior], dtype=np.float64)
        #: per parameter: its prior is its kind's default (`_limits.DEFAULT_PRIORS`), not a stated rule
        self.prior_default = np.array([s is not None and limits.prior_is_default(n, k)
                                       for n, k, s in zip(self.names, self.kinds, prior)], dtype=bool)
        self.n_slots = n_t
        self.n_sensors = int(self.rows.size)
        self._j = dict(
            lam_t=jnp.asarray(self.lam_test),
            z_t=jnp.asarray(self.z_test),
            use=jnp.asarray(self._use),
        )
        self._pairs0 = np.zeros(n_t, dtype=np.int64)
        self._pairs0[self.test] = np.asarray(pairing.model)
        # Cluster bases turned to the test shapes by the pairing at a point
        # (`Pairing.clusters`, window columns), so that the pairs track the
        # turned basis from there (`jax_args`); the last few points only.
        self._turns: dict[bytes, tuple] = {}
        self._windows: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
        self._last_linearization = None
        self._last_args = None
        self._remember_turns(p0, pairing.clusters)
        join = sorted({int(t) for t in join} & self._offered)
        if join:
            self._admit(join, np.zeros(len(join), dtype=np.int64))
            # their starting partners: the best free model modes at `p0` (`pair` gives every used mode one)
            self._pairs0[join] = self.pair(p0)[0][join]

    @property
    def n_pairs(self) -> int:
        return int(self.test.size)

    @property
    def n_rows(self) -> int:
        return self.n_pairs * (self.n_sensors + 1)

    @property
    def joined_modes(self) -> np.ndarray:
        """The used test modes (0-based) that the pairing at `p0` left unpaired: they joined (`joined`, `join`)."""
        return np.setdiff1d(self.test, self.nominal_pairing.test).astype(np.int64)

    @property
    def _symmetric(self) -> np.ndarray:
        """Per used test mode: its starting partner is a member of a nominal cluster (`cluster_slots`)."""
        return np.isin(self._pairs0[self.test], self._in_cluster)

    def _admit(self, slots, partners) -> None:
        """Use the test modes `slots` (0-based, unused) from now on, their model modes `partners` (window
        indices) as their starting pairs: `use` unmasked, the arrays (and the programs compiled for them)
        unchanged."""
        slots = np.asarray(slots, dtype=np.int64)
        self.test = np.union1d(self.test, slots).astype(np.int64)
        self._pairs0 = self._pairs0.copy()
        self._pairs0[slots] = np.asarray(partners, dtype=np.int64)
        self._use = self._use.copy()
        self._use[slots] = 1.0
        self._j = {**self._j, "use": jnp.asarray(self._use)}
        self._offered = self._offered - {int(t) for t in slots}
        self._last_linearization = self._last_args = None

    def joinable(self, p, pairs) -> dict[int, int]:
        """The test modes unpaired at `p0` that the model at `p` pairs: `{test mode: window index}`.

        Every test mode given is paired at `p` as `correlate` pairs them
        (`pair_modes` with this problem's MAC threshold and frequency window);
        an unused one joins when it pairs there with a model mode that no used
        test mode holds in `pairs` (the used modes keep theirs).
        """
        if not self._offered:
            return {}
        lam_w, phi_w = self._window_at(p)
        z_w = phi_w[self.rows]
        if not np.all(np.isfinite(z_w)):
            return {}
        slots = np.array(sorted(set(int(t) for t in self.test) | self._offered))
        f_w = np.sqrt(np.maximum(lam_w, 0.0)) / (2.0 * np.pi)
        f_t = np.sqrt(self.lam_test[slots]) / (2.0 * np.pi)
        pr = pair_modes(self.z_test[:, slots], z_w, f_t, f_w, mac_threshold=self.mac_threshold,
                        freq_window=self.freq_window)
        held = {int(i) for i in np.asarray(pairs)[self.test]}
        return {int(slots[t]): int(m) for t, m in zip(pr.test, pr.model)
                if int(slots[t]) in self._offered and int(m) not in held}

    def joined(self, modes: dict[int, int]) -> "ModalProblem":
        """A copy of this problem with the test modes `modes` (`{test mode: window index}`, `joinable`)
        in its rows; this problem is left as it is."""
        if not modes:
            return self
        out = copy.copy(self)
        out._turns, out._windows = dict(self._turns), dict(self._windows)
        keys = sorted(modes)
        out._admit(keys, [modes[k] for k in keys])
        return out

    def without(self, slot: int) -> "ModalProblem":
        """This problem with used test mode `slot` (0-based among all test modes) left out of the rows.

        The arrays keep their shapes (the mode is masked, `use`), so the fits of
        the copy run the programs this problem compiled (leave-one-mode-out:
        `_cross_validation`). The pairing, the clusters and their turns are this
        problem's.
        """
        keep = self.test != int(slot)
        if keep.all():
            raise ValueError(f"test mode {slot} is not used")
        out = copy.copy(self)
        out.test = self.test[keep]
        out._use = self._use.copy()
        out._use[int(slot)] = 0.0
        out._j = {**self._j, "use": jnp.asarray(out._use)}
        out._pairs0 = self._pairs0.copy()
        out._offered = self._offered - {int(slot)}  # a mode left out does not come back by joining
        out._turns, out._windows = dict(self._turns), dict(self._windows)
        out._last_linearization = out._last_args = None
        return out

    def _remember_turns(self, p, clusters) -> None:
        if len(self._turns) >= 8:
            self._turns.pop(next(iter(self._turns)))
        self._turns[np.asarray(p, dtype=np.float64).tobytes()] = tuple(clusters)

    def partial_cluster_warnings(self) -> list[str]:
        """One line per cluster of (nearly) repeated nominal model modes that fewer test modes pair with
        than it has members (`_partial_clusters`)."""
        return [
            f"test mode(s) at {', '.join(f'{f:.4g}' for f in ft)} Hz pair with (nearly) repeated model modes at "
            f"{', '.join(f'{f:.4g}' for f in fm)} Hz, whose other member(s) no test mode pairs with: a test mode of a "
            "pair the structure barely splits is one combination of its members, so its shape rows compare it with "
            "the best-fitting vector of their span, and its shape cannot tell which way the structure splits them"
            for ft, fm in self._partial
        ] + self._companion_capacity_warning()

    def _companion_capacity_warning(self) -> list[str]:
        wanted = sum(len(fm) - len(ft) for ft, fm in self._partial)
        room = len(self.window) - self.n_slots
        if wanted <= room:
            return []
        return [
            f"the unmeasured members of those clusters ({wanted}) do not all fit the {len(self.window)} model modes "
            f"tracked beside the {self.n_slots} test modes: the test modes of the clusters left out are compared "
            "with their own member only (better held out)"
        ]

    # -- pairing -----------------------------------------------------------
    def pair(self, p) -> tuple[np.ndarray, np.ndarray]:
        """Re-pair the used test modes at `p`: window indices and MACs (`pair_modes`, same window).

        Indexed by test mode; unused test modes get window index 0 and MAC 0.
        Every used test mode keeps a partner (the residual has one length): one
        whose admissible partners are all taken gets the best remaining model
        mode by MAC, outside the window.
        """
        lam_w, phi_w = self._window_at(p)
        z_w = phi_w[self.rows]
        if not np.all(np.isfinite(z_w)):
            # No MAC exists for a shape that is not finite: the nominal pairs
            # are kept, said so, and their MACs are not determined (NaN), not 0.
            warnings.warn(
                "the model's mode shapes are not finite at these parameters (modes in a cluster of close "
                "eigenvalues?): the test modes keep their nominal pairs, MACs not determined",
                RuntimeWarning,
                stacklevel=2,
            )
            macs = np.zeros(self.n_slots)
            macs[self.test] = np.nan
            return self._pairs0.copy(), macs
        f_w = np.sqrt(np.maximum(lam_w, 0.0)) / (2.0 * np.pi)
        f_t = np.sqrt(self.lam_test[self.test]) / (2.0 * np.pi)
        pr = pair_modes(self.z_test[:, self.test], z_w, f_t, f_w, mac_threshold=0.0, freq_window=self.freq_window)
        self._remember_turns(p, pr.clusters)
        t_idx, m_idx, macs_k = list(pr.test), list(pr.model), list(pr.mac)
        if pr.unpaired_test.size:
            rest = np.asarray(pr.unpaired_model)
            extra = pair_modes(self.z_test[:, self.test[pr.unpaired_test]], z_w[:, rest], mac_threshold=0.0)
            t_idx += list(pr.unpaired_test[extra.test])
            m_idx += list(rest[extra.model])
            macs_k += list(extra.mac)
        out = np.zeros(self.n_slots, dtype=np.int64)
        macs = np.zeros(self.n_slots)
        out[self.test[t_idx]] = m_idx
        macs[self.test[t_idx]] = macs_k
        return out, macs

    def paired_in_cluster(self, p, pairs) -> bool:
        """Whether a used test mode is paired at `p` with a model mode of repeated eigenvalues (within
        `CLUSTER_RTOL`): a symmetric point, where the modes split along most directions."""
        lam_w = self._window_at(p)[0]
        return bool(np.any(cluster_flags_of(lam_w, np.asarray(pairs)[self.test], xp=np)))

    def _window_at(self, p) -> tuple[np.ndarray, np.ndarray]:
        """The window modes at `p` (`_window_modes`), kept for the last few points: the stepwise method
        re-pairs at a point, tests it for repeated eigenvalues and builds its residual there, each of
        which needs them (on the square tower, half of the window eigensolves of a localization repeated
        a point already solved)."""
        key = np.asarray(p, dtype=np.float64).tobytes()
        if key not in self._windows:
            if len(self._windows) >= 8:
                self._windows.pop(next(iter(self._windows)))
            lam_w, phi_w = _window_modes(jnp.asarray(p, dtype=jnp.float64), self.model, self.window)
            self._windows[key] = (np.asarray(lam_w), np.asarray(phi_w))
        return self._windows[key]

    @property
    def nominal_pairs(self) -> np.ndarray:
        return self._pairs0.copy()

    # -- residuals ---------------------------------------------------------
    def jax_args(self, pairs, p_ref) -> DistanceArgs:
        """The `DistanceArgs` of `whitened_distance`, for a residual used in `optimistix`.

        The slots track the model modes `pairs` (window indices) of the model
        at `p_ref` (see `tracked_modes`). The last point's arguments are kept:
        the stepwise method asks for the same point once per screened
        candidate, and each costs a window eigensolve.
        """
        key = self._point_key(p_ref, pairs)
        if self._last_args is not None and self._last_args[0] == key:
            return self._last_args[1]
        args = self._build_args(pairs, p_ref)
        self._last_args = (key, args)
        return args

    def _point_key(self, p_ref, pairs) -> tuple:
        """What `jax_args` depends on besides the data: `p_ref`, `pairs` and the cluster rotation at `p_ref`."""
        p = np.asarray(p_ref, dtype=np.float64).tobytes()
        return p, np.asarray(pairs).tobytes(), repr(self._turns.get(p))

    def _build_args(self, pairs, p_ref) -> DistanceArgs:
        j = self._j
        lam_w, phi_w = self._window_at(p_ref)
        f_w = np.sqrt(np.maximum(lam_w, 0.0))
        pairs = np.asarray(pairs)
        extra, blocks = cluster_slots(f_w, pairs[self.test], self._symmetric, len(self.window) - self.n_slots)
        joined = None
        if blocks:
            # slot numbers: the blocks count used test modes; the slots are all test modes, then companions
            n_all = self.n_slots + extra.size
            slot_of = np.concatenate([self.test, self.n_slots + np.arange(extra.size)])
            joined = np.zeros((n_all, n_all), dtype=bool)
            for b in blocks:
                joined[np.ix_(slot_of[b], slot_of[b])] = True
            pairs = np.concatenate([pairs, extra])
        group = tracking_groups(f_w, pairs)
        turns = self._turns.get(np.asarray(p_ref, dtype=np.float64).tobytes())
        if turns:
            # in a cluster the pairs track the basis the pairing turned to the test shapes
            phi_w = Pairing.rotate_columns(phi_w, turns)
        pad = np.zeros((1 + self.n_sensors, extra.size))  # a companion: no test eigenvalue, no test shape
        return DistanceArgs(
            model=self.model,
            phi_ref=jnp.asarray(phi_w[:, pairs]),
            lam_t=j["lam_t"],
            z_t=j["z_t"],
            w_lam=jnp.asarray(self.w_lam, dtype=jnp.float64),
            w_z=jnp.asarray(self.w_z, dtype=jnp.float64),
            use=j["use"],
            order=jnp.asarray(np.vstack([group, np.hstack([np.vstack([self.lam_test, self.z_test]), pad])])),
            joined=None if joined is None else jnp.asarray(joined),
            window=self.window,
            sensors=tuple(int(r) for r in self.rows),
        )

    def distance(self, p, pairs, p_ref=None) -> np.ndarray:
        """The weighted distance `b(p)` (measured minus model) with the model modes `pairs` at `p`
        (or at `p_ref`, tracked from there to `p`)."""
        p_ref = p if p_ref is None else p_ref
        return np.asarray(_distance(jnp.asarray(p, dtype=jnp.float64), self.jax_args(pairs, p_ref)))

    def _linearized(self, p, pairs):
        """`(args, ((lam, z), (dlam, dz)))` at `p` with `pairs`: the modal derivatives for every
        parameter, kept for the last point asked (the localization asks twice at the nominal model:
        the paper's system and the stepwise method's sensitivity)."""
        key = self._point_key(p, pairs)
        if self._last_linearization is None or self._last_linearization[0] != key:
            args = self.jax_args(pairs, p)
            self._last_linearization = (key, (args, _raw_and_jacobian(jnp.asarray(p, dtype=jnp.float64), args)))
        return self._last_linearization[1]

    def distance_and_sensitivity(self, p, pairs) -> tuple[np.ndarray, np.ndarray]:
        """`b(p)` and `S = -db/dp` (exact, the MSF's dependence on the model included).

        Rows of unused test modes are zero (they keep the shapes fixed).
        """
        args, ((lam, z), (dlam, dz)) = self._linearized(p, pairs)
        b, J = _distance_by_chain(lam, z, dlam, dz, args)
        return np.asarray(b), -np.asarray(J)

    def chi2(self, p, pairs, p_ref=None) -> float:
        b = self.distance(p, pairs, p_ref)
        return float(b @ b)

    def paper_system(self, p, pairs) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The paper's linear system `S dp = b` (eqs. 5-8) in dimensionless, weighted rows.

        `S` holds the plain derivatives of the model's shapes and eigenvalues
        (the paper's eq. 8), scaled like the rows of `b` (module notes);
        `b` uses the MSF-scaled test shapes.

        **Returns:** `(S, b, lam_model, z_model)`.
        """
        t = self.test
        _, ((lam, z), (dlam, dz)) = self._linearized(p, pairs)
        lam, z = np.asarray(lam)[t], np.asarray(z)[:, t]
        dlam, dz = np.asarray(dlam)[t], np.asarray(dz)[:, t]
        z_t, lam_t = self.z_test[:, t], self.lam_test[t]
        zs = z_t * np.asarray(modal_scale_factor(z, z_t))[None, :]
        scale = np.max(np.abs(z), axis=0)
        bz = ((zs - z) / scale[None, :]).T.ravel() * self.w_z
        bl = (lam_t - lam) / lam_t * self.w_lam
        Sz = (dz / scale[None, :, None]).transpose(1, 0, 2).reshape(-1, self.model.n_params) * self.w_z
        Sl = dlam / lam_t[:, None] * self.w_lam
        return np.concatenate([Sz, Sl]), np.concatenate([bz, bl]), lam, z

    def row_half_widths(self) -> np.ndarray:
        """Half-widths of the rows of `b` that the uncertainty block states, in the rows' units.

        Shape rows: `shape_pct / 100` (relative to the largest component);
        eigenvalue rows: `2 frequency_pct / 100`; both times the row weights.
        """
        hz = self.measured.shape_pct / 100.0 * self.w_z
        hl = 2.0 * self.measured.frequency_pct / 100.0 * self.w_lam
        return np.concatenate([np.full(self.n_pairs * self.n_sensors, hz), np.full(self.n_pairs, hl)])

    def dof(self, k: int, n_prior: int = 0) -> int:
        """Degrees of freedom of the chi-square with `k` fitted parameters (one MSF per mode fitted too,
        and the turns of the nominal clusters' test modes in their spans: `n_turns`), `n_prior` of them
        with a prior row each (the objective's rows: `_correction`)."""
        return self.n_rows + int(n_prior) - self.n_pairs - self.n_turns - int(k)

    def n_prior(self, params) -> int:
        """How many of the parameters `params` (names or indices) carry a prior."""
        index = {n: j for j, n in enumerate(self.names)}
        return int(sum(np.isfinite(self.prior_std[index[n] if isinstance(n, str) else int(n)]) for n in params))

    def transform_codes(self, bounds: bool = True) -> np.ndarray:
        """Per parameter: `PLAIN`, `RELATIVE` (p > -1: a subdomain, or a matrix model's factor of a part),
        `POSITIVE` (log scale) or `JOINT` (log scale of `1 + p`); all `PLAIN` without bounds."""
        if not bounds:
            return np.zeros(len(self.names), dtype=np.int64)
        code = {"mass": POSITIVE, "spring": POSITIVE, "joint": JOINT}
        return np.array([code.get(k, RELATIVE if k in SUBDOMAIN_KINDS or n in self.parts else PLAIN)
                         for n, k in zip(self.names, self.kinds)], dtype=np.int64)


@dataclasses.dataclass(frozen=True)
class PairInfo:
    """Which model mode (1-based among the elastic ones) each used test mode is paired with, and the MAC."""

    test: tuple[int, ...]
    model: tuple[int, ...]
    mac: tuple[float, ...]

    def to_json(self) -> list[dict]:
        return [{"test": t, "model": m, "mac": c} for t, m, c in zip(self.test, self.model, self.mac)]


def pair_info(problem: ModalProblem, pairs, macs) -> PairInfo:
    t = problem.test
    return PairInfo(
        test=tuple(int(k) + 1 for k in t),
        model=tuple(int(problem.window[int(i)]) - problem.first_elastic + 1 for i in np.asarray(pairs)[t]),
        mac=tuple(float(c) for c in np.asarray(macs)[t]),
    )
