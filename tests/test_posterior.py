"""The posterior by NUTS (`_posterior`), against references it does not use.

1. **Closed form.** The shear building whose parameters scale the whole
   stiffness (`test_priors.py`): the whitened residual is exactly affine in
   `p`, `r(p) = b - A p`, and a matrix parameter fitted plain has `theta = p`,
   so with Gaussian priors `N(0, diag(s^2))` the posterior is Gaussian with
   precision `A^T A + diag(1 / s^2)`. Two parameters that the data see only
   through their sum make it strongly correlated (the prior resolves the
   difference). Every moment of the draws (means, variances, the covariance)
   is z-tested against its closed form with its own Monte Carlo standard error
   `sd(f) / sqrt(ESS(f))` (ESS of `f` over the chains, Geyer's initial
   monotone sequence as in `blackjax.diagnostics.effective_sample_size`):
   `|z| < 4` per moment (a false alarm about 6e-5 per moment). Two chains of
   300 draws: a gradient through the modal solve costs milliseconds even on
   four DOFs (the host callbacks), so the chains are kept short.
2. **Laplace.** A well-identified portal frame (two bending stiffnesses
   moved by a hidden -10 %, +5 %; 0.1 % / 1 % stated noise): the posterior is
   near Gaussian, so its standard deviations and its 5-95 % intervals agree
   with the linearized ones (`CorrectionResult.std`, `1.645 std` either side)
   within Monte Carlo error.
"""

import json
import warnings

import jax
import numpy as np
import pytest

from blackjax.diagnostics import effective_sample_size

from jaxupdate import MeasuredModes, frame_affine_model, modal_analysis
from jaxupdate.base._errors import InputError
from jaxupdate.correlation._distance import ModalProblem
from jaxupdate.examples.garteur import add_noise
from jaxupdate.io import load_model
from jaxupdate.updating._correction import fit_parameters
from jaxupdate.updating._posterior import Posterior, _trust_warnings, sample_posterior

from _frames import portal
from test_priors import _affine_residual, _model, measured  # noqa: F401  (the fixture)

Z_MAX = 4.0


def _z(f: np.ndarray, expected: float) -> float:
    """`(mean(f) - expected) / (sd(f) / sqrt(ESS(f)))` of a function `f` of the draws, `(chain, draw)`."""
    ess = float(effective_sample_size(f))
    return (f.mean() - expected) / (f.std(ddof=1) / np.sqrt(ess))


def _assert_gaussian_quantiles(post, mu, sd):
    """The 5 %, 50 % and 95 % quantiles of the draws against those of `N(mu, sd^2)`, within `Z_MAX` Monte
    Carlo standard errors: `sqrt(a (1 - a) / ESS) / density` at the quantile (ESS: the smaller of the tail and
    the bulk one; Vehtari et al. 2021, section 4.3, in its normal approximation)."""
    for q, level in ((post.q05, -1.6449), (post.median, 0.0), (post.q95, 1.6449)):
        a = 0.5 if level == 0.0 else 0.05
        mcse = np.sqrt(a * (1 - a) / np.minimum(post.ess_bulk, post.ess_tail)) * sd / (
            np.exp(-0.5 * level**2) / np.sqrt(2 * np.pi))
        z = (q - (mu + level * sd)) / mcse
        assert np.all(np.abs(z) < Z_MAX), (level, z)


def _quiet(fn, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return fn(*args, **kwargs)


@pytest.fixture(scope="module")
def gaussian(tmp_path_factory, measured):  # noqa: F811
    tmp_path = tmp_path_factory.mktemp("gauss")
    names = ["left.k", "right.k"]
    s = np.array([0.1, 0.2])
    model = load_model(_model(tmp_path, names, priors=s))
    b, A = _affine_residual(model, measured)
    precision = A.T @ A + np.diag(1.0 / s**2)
    cov = np.linalg.inv(precision)
    mu = cov @ (A.T @ b)
    problem = ModalProblem(model.affine, measured, limits=model.limits)
    fit = fit_parameters(problem, names)
    post = _quiet(sample_posterior, problem, fit, draws=300, chains=2, warmup=200, seed=1)
    return problem, fit, post, mu, cov


def test_gaussian_posterior_moments_match_the_closed_form(gaussian):
    _, fit, post, mu, cov = gaussian
    assert isinstance(post, Posterior) and post.draws.shape == (2, 300, 2)
    assert np.corrcoef(post.draws.reshape(-1, 2).T)[0, 1] < -0.9  # what makes it a test of the dense metric
    x = post.draws
    zs = {}
    for i in range(2):
        zs[f"mean {i}"] = _z(x[:, :, i], mu[i])
        zs[f"var {i}"] = _z((x[:, :, i] - mu[i]) ** 2, cov[i, i])
    zs["cov 01"] = _z((x[:, :, 0] - mu[0]) * (x[:, :, 1] - mu[1]), cov[0, 1])
    # and the sum, which only the data see (its variance 1e-3 of the parts')
    total = x.sum(axis=2)
    zs["mean sum"] = _z(total, mu.sum())
    zs["var sum"] = _z((total - mu.sum()) ** 2, cov.sum())
    assert all(abs(z) < Z_MAX for z in zs.values()), zs
    # the summaries are those of the draws; quantiles of a Gaussian within a few Monte Carlo errors
    np.testing.assert_allclose(post.mean, x.reshape(-1, 2).mean(axis=0), rtol=1e-12)
    _assert_gaussian_quantiles(post, mu, np.sqrt(np.diag(cov)))
    # diagnostics: converged and mixed, no divergence (600 draws in all: an ESS near 400, which the warning
    # threshold asks for; the short chains are for the test's time)
    assert np.all(post.r_hat < 1.01) and np.all(post.ess_bulk > 300) and np.all(post.ess_tail > 250)
    assert post.divergences.sum() == 0
    assert post.trusted == bool(min(post.ess_bulk.min(), post.ess_tail.min()) >= 400)
    assert all("effective sample size below 400" in w for w in post.warnings)
    # the MAP where the chains started is the closed-form mean
    np.testing.assert_allclose(fit.values, mu, rtol=1e-8)


def test_json_has_the_contract_keys_and_npz_is_arviz_shaped(gaussian, tmp_path):
    _, _, post, _, _ = gaussian
    js = json.loads(json.dumps(post.to_json()))
    for key in ("r_hat", "ess_bulk", "ess_tail", "divergences"):
        assert key in js
    assert js["divergences"] == 0 and js["r_hat"] == pytest.approx(post.r_hat.max())
    rows = js["parameters"]
    assert [r["name"] for r in rows] == ["left.k", "right.k"]
    for j, r in enumerate(rows):
        assert r["median"] == pytest.approx(post.median[j]) and r["q05"] < r["median"] < r["q95"]
        assert r["ess_bulk"] == pytest.approx(post.ess_bulk[j]) and r["r_hat"] == pytest.approx(post.r_hat[j])
    z = np.load(post.to_npz(tmp_path / "post.npz"))
    assert z["posterior/left.k"].shape == (2, 300)
    np.testing.assert_array_equal(z["posterior/right.k"], post.draws[:, :, 1])
    assert z["sample_stats/diverging"].shape == (2, 300) and z["sample_stats/lp"].shape == (2, 300)


@pytest.mark.slow
def test_vectorized_chains_draw_the_same_as_sequential(gaussian):
    problem, fit, _, _, _ = gaussian
    a = _quiet(sample_posterior, problem, fit, draws=20, chains=2, warmup=20, seed=3)
    b = _quiet(sample_posterior, problem, fit, draws=20, chains=2, warmup=20, seed=3, vectorized=True)
    # the same chains: vmap batches the linear algebra (another summation order), so the draws agree to
    # round-off grown along 40 leapfrog trajectories (3e-8 relative seen), not bit for bit; an independent
    # chain differs at the posterior's own scale (about 0.1 here)
    np.testing.assert_allclose(a.draws, b.draws, rtol=1e-6, atol=1e-9)
    # and the seed is what makes them: another seed, other draws
    c = _quiet(sample_posterior, problem, fit, draws=20, chains=2, warmup=20, seed=4)
    assert not np.allclose(a.draws, c.draws)


def test_bad_arguments_are_refused_naming_them(gaussian):
    problem, fit, _, _, _ = gaussian
    for kw, name in (({"draws": 0}, "draws"), ({"chains": 1.5}, "chains"), ({"warmup": 5}, "warmup"),
                     ({"seed": -1}, "seed")):
        with pytest.raises(InputError, match=name):
            sample_posterior(problem, fit, **kw)
    with pytest.raises(InputError, match="fit"):
        sample_posterior(problem, "not a fit")
    with pytest.raises(InputError, match="problem"):
        sample_posterior(None, fit)


def test_few_draws_are_warned_about():
    names = ("x",)
    lines = _trust_warnings(names, np.array([1.05]), np.array([50.0]), np.array([500.0]), np.array([0, 2]))
    assert len(lines) == 3 and "R-hat" in lines[0] and "x (bulk 50" in lines[1] and "2 divergent" in lines[2]
    assert _trust_warnings(names, np.array([1.001]), np.array([500.0]), np.array([450.0]), np.array([0])) == ()


# ---------------------------------------------------------------------------
# A frame through the modal solve: the posterior agrees with the Laplace approximation
# ---------------------------------------------------------------------------


@pytest.mark.slow
def test_well_identified_frame_posterior_agrees_with_laplace():
    assert jax.config.jax_enable_x64
    spec = portal(4, pinned=True)
    names = ["C1.EI", "B1.EI"]
    model = frame_affine_model(spec, params=names)
    md = modal_analysis(model, np.array([-0.1, 0.05]), count=6)
    sensors = [(n, d) for n, _, _ in spec.nodes[1:-1] for d in ("ux", "uy")]
    rows = [model.dof_index(f"{n}:{d}") for n, d in sensors]
    f, z = add_noise(md.elastic_frequencies_hz, md.elastic_shapes[rows], 0.2, 1.0, np.random.default_rng(0))
    meas = MeasuredModes(sensors=tuple(sensors), frequencies_hz=f, shapes=z, frequency_pct=0.1, shape_pct=1.0)
    problem = ModalProblem(model, meas)
    fit = fit_parameters(problem, names)
    assert fit.converged
    post = sample_posterior(problem, fit, draws=400, chains=2, warmup=200, seed=0)
    x = post.draws
    for j in range(2):
        # std: the MCSE of a standard deviation from the ESS of the squared deviations
        dev2 = (x[:, :, j] - x[:, :, j].mean()) ** 2
        z_var = _z(dev2, fit.std[j] ** 2)
        assert abs(z_var) < Z_MAX, (names[j], post.std[j], fit.std[j], z_var)
        # the mean (the MAP in a near-Gaussian posterior)
        assert abs(_z(x[:, :, j], fit.values[j])) < Z_MAX
    # the 5 %, 50 % and 95 % quantiles against the Laplace ones (value -+ 1.645 std)
    _assert_gaussian_quantiles(post, fit.values, fit.std)
    assert post.divergences.sum() == 0 and np.all(post.r_hat < 1.02)
