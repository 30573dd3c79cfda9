"""Correlation measures: MAC, COMAC, modal scale factors, frequency and shape errors.

Mode shapes are `(sensor, mode)` arrays, columns are modes, as in sdypy's
`MAC(phi_X, phi_A)`. The maths runs in `jax.numpy` inside a trace, so that
each measure can sit inside a jitted residual, and in numpy outside one (eager
tables compile nothing). The pairing that decides which modes are compared is
`_pairing.py`, in numpy outside `jit`.

Conventions: in functions taking two shape sets, columns are compared pairwise
(`comac`, `modal_scale_factor`, the shape errors: column `r` of one with column
`r` of the other) except in `mac`, which compares every column with every
column. A one-dimensional argument is a single mode.

References:

- Allemang & Brown, "A correlation coefficient for modal vector analysis",
  IMAC 1 (1982): the MAC and the modal scale factor.
- Lieven & Ewins, "Spatial correlation of mode shapes, the coordinate modal
  assurance criterion (COMAC)", IMAC 6 (1988).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..base._custom_types import Array, Float

__all__ = [
    "mac",
    "auto_mac",
    "comac",
    "modal_scale_factor",
    "frequency_error_pct",
    "shape_error_pct",
    "shape_norm_error_pct",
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
