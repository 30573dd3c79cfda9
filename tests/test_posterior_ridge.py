r"""A poorly identified pair: the posterior shows the ridge (correlation, skew) that the linearization misses,
and the prior bounds it.

**The case.** The portal frame of the tests (`_frames.portal`, pinned bases,
the nominal rotational spring of 2e6 N m/rad at the left base) with two
parameters: the bending stiffness of the left column `C1.EI` (a relative
change) and a rotational spring `spring.1.rz` added at that base (N m/rad, on a
log scale: `k = ref exp(theta)`, flat prior in `log k`: the spring's default
prior dropped, `Limits(default_priors=False)`; `_correction`). The
data see the two mostly through one combination, the rotational stiffness of
the column's foot: a stiffer column and a softer spring move the sway modes
alike. The truth adds 2e6 N m/rad (the base's spring doubled, the column
nominal); the data are the truth model's three lowest modes at the 22
translational sensors, without noise, stated at 1 % / 10 %: the stated
uncertainty alone sets the posterior's width, and the MAP is the truth (no
noise draw to be lucky or unlucky with: the posterior's shape is the case's own). The spring's
effect saturates as the base becomes rigid, so in N m/rad its posterior has a
long upper tail, and the ridge bends; the Laplace approximation
(`CorrectionResult.std`, `covariance`) is a Gaussian centred on the MAP.

**What is asserted, each with its Monte Carlo standard error** (two chains of
400 draws after 150 warmup steps, fixed seeds). The standard error of a
statistic `T` of the draws is `sd(IF) / sqrt(ESS(IF))`, `IF` the influence
function of `T` evaluated at every draw and `ESS` its effective sample size
over the chains (`blackjax.diagnostics.effective_sample_size`, Geyer's initial
monotone sequence): the delta method's variance, with the autocorrelation of
the chains taken into account.

(a) *The ridge.* The correlation of the draws `rho` (influence function
`u v - rho (u^2 + v^2) / 2` of the standardized draws) is strong: `rho +
Z_SIG se < -RHO_MIN`; and in the sampler's own scale of the spring,
`(C1.EI, log k)`, it is the Laplace correlation or stronger (the Laplace
correlation is the same in `k` and `log k`: the change of variable is
diagonal): `rho_log <= rho_laplace + Z se`. In `k` the draws' correlation is
weaker than the Laplace one: the upper tail of `k` is not linear in `C1.EI`.

(b) *The skew the linearization misses.* Beyond the ends of the Laplace 90 %
interval `value -+ 1.6449 std` a Gaussian puts 5 % each side; the posterior
puts far more above than below: `D = P(k > hi) - P(k < lo)`, influence
function the difference of the two indicators, `D > Z_SIG se`. And its own
5 %, 50 %, 95 % quantiles are asymmetric about the median, `A = q95 + q05 - 2
q50 > Z_SIG se(A)`, where the Laplace interval is symmetric by construction.
The influence function of a quantile is `(a - 1{x <= q_a}) / f(q_a)`; the
density `f(q_a)` is read off the draws' quantile function over `a -+ s_a`,
`s_a = sqrt(a (1 - a) / ESS(1{x <= q_a}))` (so that one quantile's standard
error is Vehtari et al. 2021's, section 4.3); `A`'s influence function is
the sum of the three, which carries their covariances. The sample skewness is printed
but not asserted: for a marginal with a tail this long its standard error is
itself poorly estimated from 800 draws (the influence function
`u^3 - 3 u - 3/2 g u^2` has a heavy-tailed square), so a z-test on it would
be a test of luck.

(c) *The prior bounds it.* With a Gaussian prior of `PRIOR_STD` on `C1.EI`
(`Limits(priors=...)`), the posterior standard deviation of `C1.EI` is finite
and no larger than the prior's (`sd - Z se <= PRIOR_STD`; in the
linear-Gaussian limit the data can only narrow it), and both standard
deviations, the spring's too, are smaller than without the prior by more than
`Z` times their Monte Carlo errors combined (`se` of `sd` from the influence
function of the variance, `(x - mean)^2`, over `2 sd`).

Thresholds: `Z = 4` where a statement must hold ("consistent", "no larger"):
a two-sided false alarm of 6e-5 per check; `Z_SIG = 3` where the draws must
show an effect ("strong", "skewed"): a posterior without it passes by chance
with probability 1.3e-3 per check. Each test prints its statistics and their
z (`pytest -s`); over the sampler seeds 0, 1, 2 the effects' z were 4.7 (the
quantile asymmetry, seed 1) and more.
"""

import dataclasses
import warnings

import numpy as np
import pytest

from blackjax.diagnostics import effective_sample_size

from jaxupdate import Limits, MeasuredModes, ModalProblem, fit_parameters, frame_affine_model, modal_analysis
from jaxupdate.updating._posterior import sample_posterior

from _frames import portal

NAMES = ["C1.EI", "spring.1.rz"]
#: The truth: the column nominal, 2e6 N m/rad added at its base (the nominal spring's own value).
TRUTH = np.array([0.0, 2.0e6])
#: Modes measured, and the uncertainty they state (frequency, shape; `_distance`).
N_MODES = 3
FREQUENCY_PCT, SHAPE_PCT = 1.0, 10.0
#: The prior standard deviation of (c), on the relative change of `C1.EI` (about a third of its Laplace
#: standard deviation without a prior, 0.074).
PRIOR_STD = 0.03
#: The sampler's settings: two short chains (a gradient through the modal solve costs a few milliseconds).
CHAINS, DRAWS, WARMUP, SEED = 2, 400, 150, 0
#: Two-sided, a statement that must hold: false alarm 6e-5 per check.
Z = 4.0
#: One-sided, an effect the draws must show: a posterior without it passes with probability 1.3e-3.
Z_SIG = 3.0
#: How strong "strong" is: the draws' |rho| (the Laplace one is 0.92).
RHO_MIN = 0.7
#: The Laplace interval's normal quantile (90 %).
Z90 = 1.6449


def _mcse(f: np.ndarray) -> float:
    """Monte Carlo standard error of the mean of `f`, `(chain, draw)`: `sd(f) / sqrt(ESS(f))`."""
    return float(f.std(ddof=1) / np.sqrt(float(effective_sample_size(f))))


def _corr(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """The correlation of two `(chain, draw)` arrays and its standard error (its influence function)."""
    u, v = (x - x.mean()) / x.std(), (y - y.mean()) / y.std()
    rho = float(np.mean(u * v))
    return rho, _mcse(u * v - 0.5 * rho * (u**2 + v**2))


def _sd(x: np.ndarray) -> tuple[float, float]:
    """The standard deviation and its standard error (the variance's influence function over `2 sd`)."""
    sd = float(x.std(ddof=1))
    return sd, _mcse((x - x.mean()) ** 2) / (2.0 * sd)


def _skewness(x: np.ndarray) -> tuple[float, float]:
    """The sample skewness `g` and its standard error (influence function `u^3 - 3 u - 3/2 g u^2`)."""
    u = (x - x.mean()) / x.std()
    g = float(np.mean(u**3))
    return g, _mcse(u**3 - 3.0 * u - 1.5 * g * u**2)


def _quantile(x: np.ndarray, a: float) -> tuple[float, np.ndarray]:
    """The `a` quantile of `(chain, draw)` draws and its influence function `(a - 1{x <= q}) / f(q)` at every
    draw, `f(q)` from the draws' quantile function over `a -+ s_a` (module notes)."""
    flat = x.ravel()
    q = float(np.quantile(flat, a))
    below = (x <= q).astype(np.float64)
    s_a = np.sqrt(a * (1.0 - a) / float(effective_sample_size(below)))
    lo, hi = np.quantile(flat, [max(a - s_a, 0.0), min(a + s_a, 1.0)])
    return q, (a - below) * float(hi - lo) / (2.0 * s_a)


def _quiet(fn, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # an ESS under 400 is warned about; the tests use their own
        return fn(*args, **kwargs)


@pytest.fixture(scope="module")
def ridge():
    spec = portal(4, pinned=True)
    model = frame_affine_model(spec, params=NAMES)
    modes = modal_analysis(model, TRUTH, count=N_MODES)
    sensors = [(n, d) for n, _, _ in spec.nodes[1:-1] for d in ("ux", "uy")]
    rows = [model.dof_index(f"{n}:{d}") for n, d in sensors]
    meas = MeasuredModes(sensors=tuple(sensors), frequencies_hz=modes.elastic_frequencies_hz,
                         shapes=modes.elastic_shapes[rows], frequency_pct=FREQUENCY_PCT, shape_pct=SHAPE_PCT)
    out = {}
    # "flat": no prior at all, not even the spring's default (the ridge the data leave); "prior": one on C1.EI
    flat = Limits(default_priors=False)
    for tag, limits in (("flat", flat), ("prior", dataclasses.replace(flat, priors=((NAMES[0], PRIOR_STD),)))):
        problem = ModalProblem(model, meas, limits=limits)
        fit = fit_parameters(problem, NAMES)
        assert fit.converged
        post = _quiet(sample_posterior, problem, fit, chains=CHAINS, draws=DRAWS, warmup=WARMUP, seed=SEED)
        # the Monte Carlo errors below assume chains that agree and explored without divergence
        assert np.all(post.r_hat < 1.02) and post.divergences.sum() == 0, (tag, post.r_hat, post.divergences)
        out[tag] = (fit, post)
    return out


def test_the_draws_show_the_ridge(ridge):
    fit, post = ridge["flat"]
    # noise-free data: the MAP is the truth, to the fit's tolerance (rtol 1e-7) with room
    np.testing.assert_allclose(fit.values, TRUTH, rtol=1e-6, atol=1e-8)
    x = post.draws
    rho_laplace = fit.covariance[0, 1] / np.sqrt(fit.covariance[0, 0] * fit.covariance[1, 1])
    rho, se = _corr(x[:, :, 0], x[:, :, 1])
    rho_log, se_log = _corr(x[:, :, 0], np.log(x[:, :, 1]))
    msg = (f"rho {rho:.3f} +- {se:.3f} (z {(-RHO_MIN - rho) / se:.1f} beyond -{RHO_MIN}); in (C1.EI, log k) "
           f"{rho_log:.3f} +- {se_log:.3f}; Laplace {rho_laplace:.3f}")
    print(msg)
    assert rho + Z_SIG * se < -RHO_MIN, msg
    assert rho_log <= rho_laplace + Z * se_log, msg


def test_the_spring_is_skewed_where_the_laplace_interval_is_symmetric(ridge):
    fit, post = ridge["flat"]
    k = post.draws[:, :, 1]
    lo, hi = fit.values[1] - Z90 * fit.std[1], fit.values[1] + Z90 * fit.std[1]
    above, below = (k > hi).astype(np.float64), (k < lo).astype(np.float64)
    d, se_d = float(np.mean(above - below)), _mcse(above - below)
    (q05, f05), (q50, f50), (q95, f95) = (_quantile(k, a) for a in (0.05, 0.5, 0.95))
    a, se_a = q95 + q05 - 2.0 * q50, _mcse(f95 + f05 - 2.0 * f50)
    g, se_g = _skewness(k)
    msg = (f"beyond the Laplace 90 % interval [{lo:.4g}, {hi:.4g}]: {below.mean():.3f} below, {above.mean():.3f} "
           f"above (a Gaussian: 0.05 each), D {d:.3f} +- {se_d:.3f} (z {d / se_d:.1f}); quantiles {q05:.4g}, "
           f"{q50:.4g}, {q95:.4g}: A {a:.4g} +- {se_a:.3g} (z {a / se_a:.1f}); sample skewness {g:.2f} +- "
           f"{se_g:.2f} (z {g / se_g:.1f}, not asserted)")
    print(msg)
    assert d > Z_SIG * se_d, msg
    assert a > Z_SIG * se_a, msg


def test_a_prior_on_one_of_the_pair_bounds_both(ridge):
    _, flat = ridge["flat"]
    fit, post = ridge["prior"]
    assert fit.prior_std[0] == PRIOR_STD and not np.isfinite(fit.prior_std[1])
    lines, ok = [], []
    for j, name in enumerate(NAMES):
        sd_f, se_f = _sd(flat.draws[:, :, j])
        sd_p, se_p = _sd(post.draws[:, :, j])
        lines.append(f"{name}: sd {sd_f:.4g} +- {se_f:.2g} flat, {sd_p:.4g} +- {se_p:.2g} with the prior "
                     f"(z {(sd_f - sd_p) / np.hypot(se_f, se_p):.1f})")
        ok.append(np.isfinite(sd_p) and sd_p + Z * np.hypot(se_f, se_p) < sd_f)
    sd0, se0 = _sd(post.draws[:, :, 0])
    lines.append(f"C1.EI sd {sd0:.4f} against the prior's {PRIOR_STD}: z {(sd0 - PRIOR_STD) / se0:.1f}")
    msg = "; ".join(lines)
    print(msg)
    assert all(ok), msg
    assert sd0 - Z * se0 <= PRIOR_STD, msg
