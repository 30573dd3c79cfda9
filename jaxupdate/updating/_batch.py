"""Batched studies: many noise realizations (or parameter draws) at once through `jax.vmap`.

`batched_sensitivity` maps `S(p)` over a batch of parameter vectors;
`batched_fit` runs a fixed number of Gauss-Newton steps of the sensitivity
method (the paper's `S dp = b`, re-linearized at every step, Friswell &
Mottershead 1995, ch. 7) for every realization of measured data in a batch.
Both are plain JAX functions of arrays, so the same code runs one realization,
a `vmap`ped batch on one machine, or (with `jax.sharding` over a multi-process
mesh) a batch spread over several machines. On a CPU backend the eigensolves
and factorizations are host callbacks; under `vmap` they run one realization
after the other (`vmap_method="sequential"`), the JAX parts are batched.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from ..modal._nelson import CLUSTER_RTOL, resolve_solver
from ..modal._sensitivity import _nelson_blocks_jit, residual_vector, sensitivity_array, stack_rows


def batched_sensitivity(model, P, modes: tuple[int, ...], sensors: tuple[int, ...], *, solver: str = "auto"):
    """`S` at every row of `P` (`(batch, param)`), `(batch, mode * (sensor + 1), param)`."""
    modes, sensors = tuple(modes), tuple(sensors)
    return jax.vmap(lambda p: sensitivity_array(model, p, modes, sensors, solver=solver))(jnp.asarray(P))


def batched_fit(
    model,
    measured_eigenvalues,
    measured_shapes,
    modes: tuple[int, ...],
    sensors: tuple[int, ...],
    p0=None,
    *,
    steps: int = 4,
    solver: str = "auto",
):
    r"""Gauss-Newton fits of the parameters to a batch of measured modes.

    Each step solves the least-squares problem $W S\,\delta p = W b$ (rows
    weighted to relative units: shape rows by the largest model component of
    their mode, eigenvalue rows by the eigenvalue) and updates `p`.

    **Arguments:**

    - `model`: an `AffineModel` or `SparseAffineModel`.
    - `measured_eigenvalues`: `(batch, mode)`; `measured_shapes`:
      `(batch, sensor, mode)`, paired with `modes` and at `sensors` (scaled to
      the model by their modal scale factors at every step).
    - `p0`: starting parameters (default zero); `steps`: Gauss-Newton steps.

    **Returns:** `(batch, param)` fitted parameters.
    """
    modes, sensors = tuple(modes), tuple(sensors)
    solver = resolve_solver(model, solver)
    lam_m = jnp.asarray(measured_eigenvalues)
    z_m = jnp.asarray(measured_shapes)
    p0 = jnp.zeros(model.n_params) if p0 is None else jnp.asarray(p0)
    return _fit(model, lam_m, z_m, modes, sensors, p0, steps, solver)


@eqx.filter_jit
def _fit(model, lam_m, z_m, modes, sensors, p0, steps, solver):
    ns = len(sensors)

    def one(lam_i, z_i):
        def step(p, _):
            lam, phi_s, dlam, dphi_s, _, _, _ = _nelson_blocks_jit(model, p, modes, sensors, CLUSTER_RTOL, solver)
            S = stack_rows(dlam, dphi_s)
            b = residual_vector(lam, phi_s, lam_i, z_i)
            w = jnp.concatenate([jnp.repeat(1.0 / jnp.max(jnp.abs(phi_s), axis=0), ns), 1.0 / jnp.abs(lam)])
            dp = jnp.linalg.lstsq(w[:, None] * S, w * b)[0]
            return p + dp, None

        return jax.lax.scan(step, p0, None, length=steps)[0]

    return jax.vmap(one)(lam_m, z_m)
