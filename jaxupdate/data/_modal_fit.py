r"""The pole-residue model of FRFs fitted by nonlinear least squares, with its covariance.

Every FRF row $k$ (one sensor, one excitation) in the band is modelled as
(Ewins, *Modal Testing*, 2000, sec. 4.3; the LSFD model of sdypy-EMA)

$$H_k(\omega) = \sum_r \frac{A_{kr}}{i\omega - \lambda_r} + \frac{\bar A_{kr}}{i\omega - \bar\lambda_r}
  - \frac{L_k}{\omega^2} + U_k + V_k \omega^2,$$

with poles $\lambda_r$ common to all rows, complex residues $A_{kr}$ and lower
and residual terms $L_k, U_k, V_k$ for the modes below and above the band. The residues and residuals enter
linearly, the poles nonlinearly: the fit is a variable projection
Gauss-Newton (Golub & Pereyra, SIAM J. Numer. Anal. 10, 1973; Kaufman's
Jacobian, BIT 15, 1975) started from the LSCF poles, so that the poles are the
least-squares (for white noise, maximum-likelihood) estimates given the data.

The covariance is the linearized one of a least-squares estimate in its
sandwich form, $(J^T J)^{-1} J^T \mathrm{diag}(r^2/(1-h)^2) J (J^T J)^{-1}$
with the leverages $h$ (White, Econometrica 48, 1980; HC3 of MacKinnon &
White, J. Econom. 29, 1985), which needs no model of how the noise varies along
the lines; rows are first weighted by $1/s_k$, their noise level estimated
from the residual, so that sensors of different noise levels count as they
should. The poles' block uses the projected Jacobians $\tilde J_k$, whose
$\sum_k \tilde J_k^T \tilde J_k$ is the Schur complement of the full one (Pintelon,
Guillaume & Schoukens, "Uncertainty calculation in (operational) modal
analysis", MSSP 21, 2007). Where the FRFs come with coherence, each line is
weighted by $|\gamma| / \sqrt{1 - \gamma^2}\,/\,|H|$, the inverse of the
FRF's relative standard deviation (Bendat & Piersol, *Random Data*, 2010, eq. 9.73).
"""

from __future__ import annotations

import dataclasses

import numpy as np

#: Gauss-Newton steps on the poles at most, and the relative cost change that ends them.
MAX_STEPS = 30
STEP_TOL = 1e-10


@dataclasses.dataclass(frozen=True)
class PoleResidueFit:
    """The fitted model and its uncertainty.

    **Fields:**

    - `poles`: `(mode,)` complex poles, rad/s.
    - `residues`: `(row, mode)` complex residues.
    - `pole_cov`: `(2 mode, 2 mode)` covariance of `[Re lambda, Im lambda]`.
    - `residue_cov`: `(row, 2 mode, 2 mode)` covariance of each row's `[Re A, Im A]`
      (pole uncertainty included, rows taken as independent).
    - `noise_std`: `(row,)` estimated noise standard deviation of each row (m/N, unweighted rows).
    - `reconstruction`: `(row, line)` the fitted FRFs.
    - `steps`: Gauss-Newton steps taken.
    """

    poles: np.ndarray
    residues: np.ndarray
    pole_cov: np.ndarray
    residue_cov: np.ndarray
    noise_std: np.ndarray
    reconstruction: np.ndarray
    steps: int


N_RESIDUAL = 6


def _basis(poles, w):
    r"""`(line, 2m + 6)` complex columns: Re A, Im A per mode, then L, U, V (re, im each).

    $V\,\omega^2$ is the next term of the modes above the band,
    $\phi\phi^T/\omega_r^2\,(1 + \omega^2/\omega_r^2 + \dots)$: with the constant $U$
    alone a mode just above the band biases the highest poles.
    """
    a = 1.0 / (1j * w[:, None] - poles[None, :])
    b = 1.0 / (1j * w[:, None] - np.conj(poles)[None, :])
    lo = -1.0 / w**2
    one = np.ones_like(w)
    sq = (w / w[-1]) ** 2
    extra = np.stack([lo, 1j * lo, one, 1j * one, sq, 1j * sq], axis=1)
    return np.concatenate([a + b, 1j * (a - b), extra], axis=1), a, b


def _real(z):
    """Stack the real and imaginary parts of a complex `(line, ...)` array along the first axis."""
    return np.concatenate([z.real, z.imag], axis=0)


class _LeastSquares:
    """Least squares on a real basis `B` `(2 line, col)` by its column-scaled normal equations.

    The basis is small (`2 mode + 6` columns) and tall; Cholesky of the scaled
    Gram matrix is a hundred times cheaper than a QR here and accurate enough
    once the columns have unit norm (their scales differ by decades).
    """

    def __init__(self, B):
        import scipy.linalg

        self.norms = np.linalg.norm(B, axis=0)
        self.norms[self.norms == 0] = 1.0
        self.Bs = B / self.norms
        self.chol = scipy.linalg.cho_factor(self.Bs.T @ self.Bs)
        self._solve = lambda x: scipy.linalg.cho_solve(self.chol, x)

    def coefficients(self, Y):
        """Coefficients of the columns of `Y` `(2 line, k)` (unscaled basis)."""
        return self._solve(self.Bs.T @ Y) / self.norms[:, None]

    def residual_of(self, J):
        """`(I - P) J`, the part of `J` the basis cannot fit."""
        return J - self.Bs @ self._solve(self.Bs.T @ J)

    def sandwich(self, r):
        """`(B^T B)^{-1} B^T diag(r^2) B (B^T B)^{-1}`: the coefficients' covariance for residuals `r` of any variances."""
        X = self.Bs * r[:, None]
        A = self._solve(X.T @ X)
        return self._solve(A.T) / np.outer(self.norms, self.norms)

    def leverage(self):
        """`(2 line,)` diagonal of the hat matrix `B (B^T B)^{-1} B^T`."""
        return np.einsum("ij,ji->i", self.Bs, self._solve(self.Bs.T))

    def gram_inverse(self):
        """`(B^T B)^{-1}` of the unscaled basis."""
        gi = self._solve(np.eye(self.Bs.shape[1]))
        return gi / np.outer(self.norms, self.norms)


def _solve_rows(B, H, W):
    """Linear least squares of each row on the basis, with line weights `W` `(row, line)`.

    Returns the coefficients and, per row, the solver of its weighted basis and
    that row's weight factor. Rows whose weights differ only by a factor (no
    coherence) share one solver.
    """
    rows, cols = H.shape[0], B.shape[1]
    scale = np.sqrt(np.mean(W**2, axis=1))
    shape = W / scale[:, None]
    if np.allclose(shape, shape[0], rtol=1e-12, atol=0):
        ls = _LeastSquares(_real(B * shape[0][:, None]))
        theta = ls.coefficients(_real((H * shape[0]).T)).T
        return theta, [(ls, scale[k]) for k in range(rows)]
    theta = np.empty((rows, cols))
    out = []
    for k in range(rows):
        ls = _LeastSquares(_real(B * W[k][:, None]))
        theta[k] = ls.coefficients(_real(H[k] * W[k])[:, None])[:, 0]
        out.append((ls, 1.0))
    return theta, out


def _pole_jacobian(theta_k, a, b, m):
    """`(line, 2m)` complex derivatives of a row's model by `[Re lambda, Im lambda]`."""
    A = theta_k[:m] + 1j * theta_k[m:2 * m]
    da = A[None, :] * a**2
    db = np.conj(A)[None, :] * b**2
    return np.concatenate([da + db, 1j * (da - db)], axis=1)


def _cost_and_parts(poles, w, H, W):
    B, a, b = _basis(poles, w)
    theta, qs = _solve_rows(B, H, W)
    resid = H - theta @ B.T
    cost = float(np.sum(np.abs(resid * W) ** 2))
    return cost, B, a, b, theta, qs, resid


def _reduced(poles, w, H, W):
    """Cost, residual, projected pole Jacobians `(row, 2 line, 2m)` and the rows' parts."""
    m = poles.size
    cost, B, a, b, theta, qs, resid = _cost_and_parts(poles, w, H, W)
    Jt, raw = [], []
    for k, (ls, c) in enumerate(qs):
        Jk = _real(_pole_jacobian(theta[k], a, b, m) * W[k][:, None])
        raw.append(Jk)
        Jt.append(ls.residual_of(Jk / c) * c)
    return cost, resid, np.array(Jt), raw, B, theta, qs


def _gauss_newton(poles, w, H, W):
    m = poles.size
    lam = 1e-6
    steps = 0
    cost, resid, Jt, *_ = _reduced(poles, w, H, W)
    for steps in range(1, MAX_STEPS + 1):
        g = sum(Jt[k].T @ _real(resid[k] * W[k]) for k in range(H.shape[0]))
        F = sum(Jt[k].T @ Jt[k] for k in range(H.shape[0]))
        improved = False
        for _ in range(12):
            delta = np.linalg.solve(F + lam * np.diag(np.diag(F)), g)
            trial = poles + delta[:m] + 1j * delta[m:]
            if np.all(trial.imag > 0) and np.all(trial.real < 0):
                c_new, r_new, J_new, *_ = _reduced(trial, w, H, W)
                if c_new < cost:
                    rel = (cost - c_new) / cost
                    poles, cost, resid, Jt = trial, c_new, r_new, J_new
                    lam = max(lam / 10, 1e-12)
                    improved = True
                    break
            lam *= 10
        if not improved or rel < STEP_TOL:
            break
    return poles, steps


def fit_pole_residue(freq_hz, H, poles0, coherence=None) -> PoleResidueFit:
    """Fit the pole-residue model to receptance rows and estimate its covariance.

    **Arguments:**

    - `freq_hz`: `(line,)` lines of the band, all > 0.
    - `H`: `(row, line)` complex receptance.
    - `poles0`: `(mode,)` starting poles (LSCF).
    - `coherence`: optional `(row, line)` coherence, for line weights.

    **Returns:**

    A `PoleResidueFit`.
    """
    w = 2 * np.pi * np.asarray(freq_hz, dtype=float)
    H = np.asarray(H, dtype=complex)
    rows, n = H.shape
    m = len(poles0)
    if coherence is not None:
        g2 = np.clip(np.asarray(coherence, dtype=float), 1e-6, 1 - 1e-6)
        W = np.sqrt(g2 / (1 - g2)) / np.maximum(np.abs(H), 1e-300)
    else:
        W = np.ones((rows, n))
    W = W / np.sqrt(np.mean(W**2, axis=1, keepdims=True))
    poles = np.asarray(poles0, dtype=complex)
    steps = 0
    # Two passes: the second weights each row by its estimated noise level.
    dof = 2 * n - (2 * m + N_RESIDUAL)
    for _ in range(2):
        poles, s = _gauss_newton(poles, w, H, W)
        steps += s
        _, resid, *_ = _reduced(poles, w, H, W)
        s_row = np.sqrt(np.sum(np.abs(resid * W) ** 2, axis=1) / dof)
        W = W / np.maximum(s_row, 1e-300)[:, None]
    cost, resid, Jt, raw, B, theta, qs = _reduced(poles, w, H, W)
    # Sandwich (heteroscedasticity-consistent) covariance with the HC3 leverage
    # correction (White, Econometrica 48, 1980; MacKinnon & White, J. Econom.
    # 29, 1985): it stays honest when the noise varies along the lines (noise
    # proportional to |H|, no coherence to say so), where s^2 (J^T J)^{-1} was
    # ten times too small; the leverage matters at a sharp peak, a few lines
    # wide, that fixes a lightly damped pole. The hat matrix of [B, J] is
    # P_B + P_Jt since Jt is orthogonal to B.
    F_inv = np.linalg.pinv(sum(Jt[k].T @ Jt[k] for k in range(rows)))
    r_w = []
    for k, (ls, _) in enumerate(qs):
        h = ls.leverage() + np.einsum("ij,jk,ik->i", Jt[k], F_inv, Jt[k])
        r_w.append(_real(resid[k] * W[k]) / np.maximum(1.0 - h, 0.05))
    meat = sum((Jt[k] * r_w[k][:, None]).T @ (Jt[k] * r_w[k][:, None]) for k in range(rows))
    pole_cov = F_inv @ meat @ F_inv
    res_cov = np.empty((rows, 2 * m, 2 * m))
    for k, (ls, c) in enumerate(qs):
        # Row k's weighted basis is c times ls's basis.
        lin = ls.sandwich(r_w[k] / c)
        G = ls.coefficients(raw[k] / c)  # d theta_k / d poles, up to sign
        full = lin + G @ pole_cov @ G.T
        res_cov[k] = full[:2 * m, :2 * m]
    noise = np.sqrt(np.sum(np.abs(resid) ** 2, axis=1) / dof) if coherence is None else \
        np.sqrt(np.sum(np.abs(resid * W) ** 2, axis=1) / dof) / np.sqrt(np.mean(W**2, axis=1))
    residues = theta[:, :m] + 1j * theta[:, m:2 * m]
    return PoleResidueFit(poles, residues, pole_cov, res_cov, noise, theta @ B.T, steps)


def frequency_and_damping(poles, cov):
    """Natural frequencies (Hz), damping ratios and their standard deviations from poles and their covariance."""
    x, y = poles.real, poles.imag
    r = np.abs(poles)
    m = poles.size
    f = r / (2 * np.pi)
    zeta = -x / r
    sf, sz = np.empty(m), np.empty(m)
    for j in range(m):
        c = cov[np.ix_([j, m + j], [j, m + j])]
        gf = np.array([x[j], y[j]]) / r[j] / (2 * np.pi)
        gz = np.array([-(y[j] ** 2), x[j] * y[j]]) / r[j] ** 3
        sf[j] = np.sqrt(max(gf @ c @ gf, 0.0))
        sz[j] = np.sqrt(max(gz @ c @ gz, 0.0))
    return f, zeta, sf, sz
