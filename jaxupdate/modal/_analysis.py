"""Modal analysis of an `AffineModel`: checks, rigid-body modes, suspension modes, elastic modes.

The jitted core (`eigenpairs`) computes every eigenpair of `K(p), M(p)`;
`modal_analysis` wraps it with the checks that must happen outside `jit`
(positive-definite mass, no mechanism) and separates rigid-body modes, then
suspension modes, from the elastic ones.

**Mechanisms.** The model says how many rigid-body modes its physics leaves
(`expected_rigid`: the rigid-body motions that neither supports nor springs
restrain, `model/_rigid.py`); more zero-energy modes than that are a
mechanism (a hinge chain, a member end free to turn), refused in one line.

**Suspension modes.** A structure with no supports held by soft springs (a
test structure on bungees or soft mounts) has, besides its rigid-body modes,
one mode per rigid-body motion the springs restrain (`model.suspension`: 2
for a plane frame on two vertical springs, bounce and pitch). They are
suspension modes when they lie below `SUSPENSION_RATIO` (1/5) of the first
mode above them, the first elastic one: the separation test practice asks of
a free-free suspension (Ewins, *Modal Testing*, 2000, sec. 3.2: suspension
frequencies a small fraction of the lowest elastic one), and below which the
shape of such a mode is the rigid-body motion to within a few per cent.
Closer to the elastic modes they mix with them and stay elastic modes.
`Modes.elastic_*` leave suspension modes out, as they leave rigid-body modes,
so the pairing and the data drawn from a model never see them;
`pairing_modes` keeps them when a measured mode lies in the suspension band.

**Threshold.** A mode is rigid when `lambda < rigid_rtol * lambda_max` with
`rigid_rtol = 1e-13`: the eigenvalues of rigid-body modes computed by a
Cholesky-reduced dense eigensolve are round-off, of the order of
`eps * lambda_max` (`eps = 2.2e-16`), so the threshold sits a few hundred times
above that floor. `lambda_max` grows with mesh refinement (`h^-4` for
condensed bending), which is why a fixed ratio of the order of 1e-10 would call
the first modes of a finely meshed beam rigid.
"""

from __future__ import annotations

import dataclasses
import warnings

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ..model._affine import AffineModel
from ..base._config import check_x64
from ..linalg._eigen import condensation_sets, condensed_eigh
from ..base._errors import NumericalError
from ..linalg._host import host_eigh, massless_directions

RIGID_RTOL = 1e-13
#: An eigenvalue below `-NEGATIVE_RTOL * lambda_max` is not round-off but a
#: stiffness that is not positive semidefinite (a sign slip, a negative
#: parameter); it would otherwise be counted as a rigid-body mode.
NEGATIVE_RTOL = 1e-10
#: A suspension mode lies below this fraction of the first elastic frequency (module notes).
SUSPENSION_RATIO = 0.2


@eqx.filter_jit
def eigenpairs(model: AffineModel, p):
    """All eigenpairs `(lam, phi)` of the model at parameters `p` (ascending)."""
    K, M = model.matrices(p)
    return condensed_eigh(K, M, model.massless, model.stiff)


@dataclasses.dataclass(frozen=True)
class Modes:
    """Eigenpairs of a model.

    `eigenvalues` (rad^2/s^2) and `shapes` (`(dof, mode)`, mass-normalized)
    hold the `n_rigid` rigid-body modes first, then the `n_suspension`
    suspension modes, then the elastic ones, as many as asked.
    """

    eigenvalues: np.ndarray
    shapes: np.ndarray
    n_rigid: int
    dof_labels: tuple[str, ...]
    n_suspension: int = 0

    @property
    def first_elastic(self) -> int:
        """Index of the first elastic mode (after the rigid-body and the suspension modes)."""
        return self.n_rigid + self.n_suspension

    @property
    def frequencies_hz(self) -> np.ndarray:
        return np.sqrt(np.maximum(self.eigenvalues, 0.0)) / (2.0 * np.pi)

    @property
    def elastic_eigenvalues(self) -> np.ndarray:
        return self.eigenvalues[self.first_elastic :]

    @property
    def elastic_frequencies_hz(self) -> np.ndarray:
        return self.frequencies_hz[self.first_elastic :]

    @property
    def elastic_shapes(self) -> np.ndarray:
        return self.shapes[:, self.first_elastic :]

    @property
    def suspension_frequencies_hz(self) -> np.ndarray:
        return self.frequencies_hz[self.n_rigid : self.first_elastic]

    @property
    def suspension_shapes(self) -> np.ndarray:
        return self.shapes[:, self.n_rigid : self.first_elastic]


def check_mass(model: AffineModel, M: np.ndarray) -> bool:
    """Refuses a mass matrix that is not positive semi-definite on the DOFs with mass; **returns**
    whether it is singular there (along directions that are no DOF: `_host._eigh_semidefinite`)."""
    t, _ = condensation_sets(model.n_dof, model.massless)
    if t.size == 0:
        raise NumericalError(
            f"no free DOF carries mass (all {model.n_dof} are massless, e.g. the rotations of a lumped-mass "
            "frame whose translations are all fixed): the model has no natural frequency"
        )
    Mt = M[np.ix_(t, t)]
    try:
        np.linalg.cholesky(Mt)
    except np.linalg.LinAlgError:
        if massless_directions(Mt) is not None:
            return True
        w, v = np.linalg.eigh(Mt)
        worst = model.dof_labels[t[int(np.argmax(np.abs(v[:, 0])))]]
        raise NumericalError(
            f"mass matrix is not positive semi-definite (smallest eigenvalue {w[0]:.3g}, mostly at DOF {worst})"
        ) from None
    return False


def count_rigid(lam: np.ndarray, rigid_rtol: float = RIGID_RTOL) -> int:
    scale = max(float(np.max(np.abs(lam))), np.finfo(float).tiny)
    return int(np.sum(lam < rigid_rtol * scale))


def count_suspension(lam: np.ndarray, n_rigid: int, model) -> int:
    """How many modes after the `n_rigid` rigid-body ones of ascending `lam` are suspension modes: of the
    `expected_rigid + suspension - n_rigid` that the springs lift off zero, those below `SUSPENSION_RATIO`
    of the first frequency above them (module notes). 0 when that mode is not computed."""
    n = (model.expected_rigid or 0) + model.suspension - n_rigid if model.suspension else 0
    if n <= 0 or lam.size <= n_rigid + n:
        return 0
    f = np.sqrt(np.maximum(lam[n_rigid : n_rigid + n + 1], 0.0))
    return int(np.sum(f[:-1] < SUSPENSION_RATIO * f[-1]))


def pairing_modes(modes: Modes, measured_hz) -> Modes:
    """The modes a pairing with measured frequencies `measured_hz` takes: `modes`, whose elastic modes
    leave the suspension modes out, unless a measured frequency lies below `SUSPENSION_RATIO` of the first
    elastic one (the test saw a suspension mode): then the suspension modes count as elastic ones, and
    the model's modes are numbered from the first of them (said in a warning)."""
    f = modes.elastic_frequencies_hz
    measured_hz = np.asarray(measured_hz, dtype=np.float64)
    if not modes.n_suspension or not f.size or not measured_hz.size or measured_hz.min() >= SUSPENSION_RATIO * f[0]:
        return modes
    warnings.warn(
        f"a measured mode at {measured_hz.min():.4g} Hz lies in the model's suspension band (below "
        f"{SUSPENSION_RATIO * f[0]:.4g} Hz): its {modes.n_suspension} suspension mode(s) "
        f"({', '.join(f'{x:.4g}' for x in modes.suspension_frequencies_hz)} Hz) take part in the pairing, and "
        "model modes are numbered from the first of them",
        UserWarning,
        stacklevel=3,
    )
    return dataclasses.replace(modes, n_suspension=0)


def modal_analysis(model: AffineModel, p=None, count: int | None = None, *, rigid_rtol: float = RIGID_RTOL) -> Modes:
    """Rigid-body modes and the lowest `count` elastic modes (all when `None`).

    Raises `NumericalError` for a non-positive-definite mass, for massless DOFs
    without stiffness, and for a mechanism (more zero-energy modes than the
    supports and springs leave: `model.expected_rigid`). The suspension modes
    of a structure on springs (module notes) come between the rigid-body and
    the elastic modes, on top of the `count` elastic ones.
    """
    check_x64("modal_analysis")
    if not model.dense:
        return _sparse_modal_analysis(model, p, count)
    p = jnp.zeros(model.n_params) if p is None else jnp.asarray(p, dtype=jnp.float64)
    K, M = (np.asarray(a) for a in model.matrices(p))
    semidefinite = check_mass(model, M)
    if model.massless:
        m = np.asarray(model.massless)
        try:
            np.linalg.cholesky(K[np.ix_(m, m)])
        except np.linalg.LinAlgError:
            raise NumericalError(
                "massless DOFs without stiffness (a mechanism): e.g. "
                + ", ".join(model.dof_labels[i] for i in m[:5])
            ) from None
    if semidefinite:  # the JAX eigensolve needs a Cholesky factor of M: the host condenses its null space
        lam, phi, _ = host_eigh(K, M, model.massless, stiff=model.stiff)
    else:
        lam, phi = (np.asarray(a) for a in eigenpairs(model, p))
    if not np.all(np.isfinite(lam)):
        raise NumericalError("the eigensolution is not finite (ill-conditioned K or M)")
    scale = max(float(np.max(np.abs(lam))), np.finfo(float).tiny)
    if lam[0] < -NEGATIVE_RTOL * scale:
        worst = model.dof_labels[int(np.argmax(np.abs(phi[:, 0])))]
        raise NumericalError(
            f"the stiffness is not positive semidefinite: eigenvalue {lam[0]:.3g} against a largest of "
            f"{scale:.3g} (the mode moves DOF {worst} most; a negative stiffness or parameter?)"
        )
    def hint():
        d = np.abs(np.diag(K))
        if d.size and np.min(d) > 0.0 and np.max(d) > 1e8 * np.median(d):
            return (f"; or the stiffness is badly scaled (diagonal of K from {np.min(d):.3g} to {np.max(d):.3g}: "
                    "a penalty spring or a very short element?)")
        return _soft_hint(model, rigid_rtol * scale)

    return _kept_modes(model, lam, phi, count_rigid(lam, rigid_rtol), count, hint)


def _kept_modes(model, lam, phi, n_rigid: int, count, hint) -> Modes:
    """The modes `modal_analysis` returns: the rigid-body ones (more than the supports and springs allow is
    a mechanism, refused with `hint()` appended), the suspension ones, then `count` elastic (all: `None`)."""
    if model.expected_rigid is not None and n_rigid > model.expected_rigid:
        worst = model.dof_labels[int(np.argmax(np.abs(phi[:, n_rigid - 1])))]
        raise NumericalError(
            f"the model is a mechanism: {n_rigid} zero-energy modes where its supports and springs allow "
            f"{model.expected_rigid} (the last one moves DOF {worst} most){hint()}"
        )
    n_susp = count_suspension(lam, n_rigid, model)
    stop = lam.size if count is None else min(lam.size, n_rigid + n_susp + int(count))
    return Modes(eigenvalues=lam[:stop], shapes=phi[:, :stop], n_rigid=n_rigid, dof_labels=model.dof_labels,
                 n_suspension=n_susp)


def _soft_hint(model, floor: float) -> str:
    """The mechanism message's hint for a structure on springs: below the eigensolver's floor of round-off
    (eigenvalue `floor`), a suspension mode cannot be told from a rigid-body one."""
    if not model.suspension:
        return ""
    return (f"; or a spring too soft: a suspension mode below {np.sqrt(max(floor, 0.0)) / (2.0 * np.pi):.3g} Hz "
            "is round-off to the eigensolver")


#: Sparse path: only the lowest modes are known, so `lambda_max` is not; the
#: rigid-body test is the dense path's, `RIGID_RTOL` times a lower bound of
#: `lambda_max` that needs no eigensolve, `max_i k_ii / m_ii` (the Rayleigh
#: quotient of a unit vector, `_host.rayleigh_scale`). Shift-invert Lanczos
#: resolves eigenvalues near its shift to the round-off of the factorization
#: of `K - sigma M`, about `eps * ||K|| / ||M||`: the same floor as the dense
#: solve's, so one tolerance serves both (it was 1e-8 of the highest computed
#: eigenvalue here, which would call a low elastic mode rigid when few modes
#: are asked for and they are close together).
SPARSE_DEFAULT_COUNT = 20


def _sparse_modal_analysis(model, p, count) -> Modes:
    """`modal_analysis` of a `SparseAffineModel`: the lowest modes by shift-invert `eigsh`."""
    from ..model._sparse import sparse_eigenpairs

    n_exp = (model.expected_rigid or 0) + model.suspension
    want = n_exp + (SPARSE_DEFAULT_COUNT if count is None else int(count)) + 1
    lam, phi = (np.asarray(a) for a in sparse_eigenpairs(model, p, count=want))
    if not np.all(np.isfinite(lam)):
        raise NumericalError("the eigensolution is not finite (ill-conditioned K or M)")
    from ..linalg._host import rayleigh_scale

    K, M = model.matrices_sparse(np.zeros(model.n_params) if p is None else np.asarray(p, dtype=np.float64))
    scale = max(rayleigh_scale(K.diagonal(), M.diagonal(), model.stiff), float(np.max(np.abs(lam))),
                np.finfo(float).tiny)
    n_rigid = int(np.sum(lam < RIGID_RTOL * scale))
    return _kept_modes(model, lam, phi, n_rigid, count, lambda: _soft_hint(model, RIGID_RTOL * scale))
