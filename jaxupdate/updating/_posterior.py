r"""The full posterior of the identified parameters: NUTS through the differentiable modal solve.

After the final fit of a selection (`fit_parameters`), `sample_posterior`
draws from the posterior of the fitted parameters with the No-U-Turn sampler
(Hoffman & Gelman 2014) of BlackJAX, its step size and dense mass matrix
tuned by Stan's window adaptation.

**The density sampled.** Let `theta` be the fitted variable of the
correction (`_correction`: `p = exp(theta) - 1` for a relative change, a log
scale for point masses, springs and joints, user bounds through `Box`), so
that every draw lies in the physical domain and inside the bounds. Let `g` be
the coordinate in which a prior is stated (`_correction`, "Priors"): the
relative change `p` (a subdomain, a matrix parameter), the mass in kg
(`mass.<node>`), `log(k / ref)` (`spring.*`, `joint.*`). The posterior is
stated in `g`:

$$\pi(g) \propto \exp\big(-\tfrac12 \|r_d(g)\|^2\big)\,\prod_j \pi_j(g_j),$$

`r_d` the whitened data rows of `_fit_residual` and `pi_j` the prior of
parameter `j`: Gaussian `N(0, s_j^2)` where one is stated (its row `g_j / s_j`
of `_fit_residual`), flat in `g_j` where none is; either is truncated to the
user bounds and to the physical domain's clip range (`THETA_RANGE`), which
makes every flat prior of a subdomain, a mass, a spring or a joint proper
(a matrix parameter fitted plain and unbounded keeps an improper flat prior:
the data must identify it). The maximum of `pi(g)` is the fit's MAP estimate
(it minimizes the same `||r||^2`). The sampler works in `theta`, whose density
is `pi(g(theta)) |dg/dtheta|`:

$$\log \pi_\theta(\theta) = -\tfrac12 \|r(\theta)\|^2 + \sum_j \log \Big|\frac{dg_j}{d\theta_j}\Big| + \text{const},$$

`r` the whole residual of `_fit_residual` (data rows and prior rows). The
log-Jacobian is elementwise (each transform is): that of the box (`0`,
`-softplus(-theta)`, `-softplus(theta)`, `log(hi - lo) - softplus(theta) -
softplus(-theta)` for none, a lower, an upper or both bounds), plus `u` for a
relative change (`dp/du = e^u`) and `log ref + u` for a point mass, `0` for a
spring or a joint (its `g` is `u` itself) and for a matrix parameter fitted
plain. Beyond the clip range the transform is constant, the density zero
(`-inf`, a divergent trajectory, never a draw).

**Noise scale.** The rows are whitened by the stated uncertainty of the
measured modes (or the one estimated from the residual, `_estimated`, when
the data state none): `sigma = half-width / sqrt(3)` per row, as in the fit;
the variance factor `chi2 / dof` is *not* estimated: it is fixed at 1. A fit
whose variance factor is far from 1 has a posterior narrower (factor above 1)
or wider than the data support.

**What it is conditional on.** The test modes stay paired as at the MAP (the
model modes are tracked from there, `tracked_modes`); the parameters not
selected stay at the fit's values; the model-form error is not in it.

**Chains.** `chains` chains start at the MAP with a jitter drawn from
`JITTER` times the Laplace covariance of `theta` (the inverse Gauss-Newton
matrix `(J^T J)^{-1}` of the residual, its variances capped at 1). They run
in the coordinate `z` standardized by it, `theta = theta_MAP + L z` with
`L L^T` that covariance (affine: no Jacobian), where the posterior is near
`N(0, I)`: the scale that the adaptation's regularization of the dense mass
matrix assumes. They run one after the other
(`vectorized=False`, the default: the host callbacks of the eigensolve run
sequentially under `vmap`, so a vectorized run is no faster on a CPU; see
`benchmarks/posterior.py`) or under `jax.vmap` (`vectorized=True`).

**Diagnostics** (Vehtari, Gelman, Simpson, Carpenter & Bürkner 2021,
"Rank-normalization, folding, and localization: an improved R-hat",
Bayesian Analysis 16(2), as implemented by `blackjax.diagnostics`):
rank-normalized split R-hat (the larger of the bulk and the folded one),
bulk ESS (rank-normalized split chains) and tail ESS (the smaller of the ESS
of the 5 % and 95 % quantile indicators), per parameter, and the divergent
transitions. A result with `r_hat > 1.01`, an ESS below 400 or any
divergence is warned about: it is not to be trusted.

References: Hoffman & Gelman, "The No-U-Turn sampler", JMLR 15 (2014);
Betancourt, "A conceptual introduction to Hamiltonian Monte Carlo" (2017);
Cabezas et al., "BlackJAX: composable Bayesian inference in JAX" (2024);
Vehtari et al. (2021) above.
"""

from __future__ import annotations

import dataclasses
import io
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..base._arguments import count
from ..base._errors import InputError
from ..correlation._distance import JOINT, POSITIVE, RELATIVE, ModalProblem
from ._correction import BOTH, FREE, LOWER, THETA_RANGE, CorrectionResult, _fit_residual, _Slots, boxed, to_parameters

#: Thresholds under which a posterior is not to be trusted (Vehtari et al. 2021: R-hat below 1.01, a bulk and a
#: tail ESS of at least 100 per chain for 4 chains).
RHAT_MAX = 1.01
ESS_MIN = 400.0
#: The chains start at the MAP plus this many Laplace standard deviations of jitter (a draw scaled by it).
JITTER = 0.5
#: The Laplace variances of `theta` that seed the chains and the mass matrix are capped here (a direction the
#: data do not see would otherwise start a chain far out of the clip range).
THETA_VAR_MAX = 1.0
#: The fewest adaptation steps accepted (BlackJAX's window schedule needs a few; Stan's default is 1000).
WARMUP_MIN = 20
#: NUTS's largest tree depth (BlackJAX's and Stan's default 10: up to 1023 gradient evaluations per draw).
MAX_DOUBLINGS = 10


def _log_jacobian(theta, codes, refs, prior_log, box, clip):
    """`sum_j log |dg_j / dtheta_j|` of the module notes, `-inf` outside the clip range `clip = (lo, hi)` of `u`."""
    mode, lo, hi = box
    sp = jax.nn.softplus
    box_part = jnp.where(mode == FREE, 0.0, jnp.where(mode == LOWER, -sp(-theta), jnp.where(
        mode == BOTH, jnp.log(jnp.where(mode == BOTH, hi - lo, 1.0)) - sp(theta) - sp(-theta), -sp(theta))))
    u = boxed(theta, mode, lo, hi)
    p_part = jnp.where(codes == RELATIVE, u, jnp.where(codes == POSITIVE, jnp.log(refs) + u, jnp.where(
        codes == JOINT, u, 0.0)))
    p_part = jnp.where(prior_log, 0.0, p_part)
    inside = jnp.all((u >= clip[0]) & (u <= clip[1]))
    return jnp.where(inside, jnp.sum(box_part + p_part), -jnp.inf)


def _density_arrays(slots: _Slots, theta_map, L) -> tuple:
    """What `_log_density` needs besides the residual's arguments, as arrays (traced: one compilation of the
    chains serves every fit of the same sizes)."""
    box = tuple(jnp.asarray(a) for a in slots.host_box)
    clip = tuple(jnp.asarray([THETA_RANGE.get(int(c), (-np.inf, np.inf))[e] for c in slots.codes]) for e in (0, 1))
    return (jnp.asarray(slots.codes), jnp.asarray(slots.refs), jnp.asarray(slots.prior_log), box, clip,
            jnp.zeros(slots.pad), jnp.asarray(theta_map), jnp.asarray(L))


def _log_density(dens, args) -> Callable:
    """`log pi_theta` of the module notes at `theta = theta_MAP + L z`, a function of the standardized `z`.

    The chains run in `z` (`L L^T` the Laplace covariance): there the posterior is near `N(0, I)`, the
    scale that the adaptation's regularization of the mass matrix assumes (Stan's, towards `1e-3 I`, which
    would swamp a variance of `1e-6` in `theta`). The map is affine: no Jacobian.
    """
    codes, refs, prior_log, box, clip, pad, theta_map, L = dens

    def log_density(z):
        theta = theta_map + L @ z
        r = _fit_residual(jnp.concatenate([theta, pad]), args)
        value = -0.5 * (r @ r) + _log_jacobian(theta, codes, refs, prior_log, box, clip)
        # a residual that is not finite (a paired mode in a cluster): no density there, a divergence
        return jnp.where(jnp.isfinite(value), value, -jnp.inf)

    return log_density


@eqx.filter_jit
def _residual_jacobian(theta, pad, args):
    """`d r / d theta` of `_fit_residual` at `theta` (the fitted slots, `pad` the unused ones): compiled once per
    size, not per call."""
    return jax.jacfwd(lambda t: _fit_residual(jnp.concatenate([t, pad]), args))(theta)


def _laplace_theta(slots: _Slots, args, theta_map) -> np.ndarray:
    """The Laplace covariance of `theta` at the MAP: `(J^T J)^{-1}` of the whole residual, variances capped."""
    J = np.asarray(_residual_jacobian(theta_map, jnp.zeros(slots.pad), args))
    w, V = np.linalg.eigh(J.T @ J)
    return (V / np.maximum(w, 1.0 / THETA_VAR_MAX)) @ V.T


#: Progress lines per chain while it draws (`sample_posterior(progress=)`): one each tenth of the draws.
PROGRESS_LINES = 10
#: What the chains' host callback reports to: the `progress` function of the `sample_posterior` call running
#: and its chain's label (a module-level hook, so that the compiled chains do not depend on the function; one
#: sampling per process reports, the last started), and the last line said (vectorized chains call back once
#: per chain for the same draw: said once).
_progress_hook: dict = {"say": None, "label": "", "t0": 0.0, "last": None}


def _tick(i, n) -> None:
    """The host side of a chain's progress: a line when draw `i` (0-based) of `n` ends a tenth of them, or when
    the warmup ends (`i = -1`)."""
    say = _progress_hook["say"]
    if say is None:
        return
    i, n = int(i), int(n)
    every = max(1, n // PROGRESS_LINES)
    if (i < 0 or (i + 1) % every == 0 or i + 1 == n) and _progress_hook["last"] != (_progress_hook["label"], i):
        _progress_hook["last"] = (_progress_hook["label"], i)
        done = "warmup done" if i < 0 else f"{i + 1}/{n} draws"
        say(f"posterior: {_progress_hook['label']}{done} ({time.perf_counter() - _progress_hook['t0']:.0f} s)")


def _report(i, n, after):
    """`_tick(i, n)` on the host once `after` (a value of the chain) is computed; returns nothing."""
    jax.debug.callback(lambda a, b, _: _tick(a, b), i, n, after)


def _nuts_chain(log_density, warmup: int, draws: int):
    """One chain: window adaptation from `start`, then `draws` NUTS steps; a pure function of `(key, start)`.
    Reports its progress to `_progress_hook` (host callbacks: the warmup's end, each draw)."""
    import blackjax

    def run(key, start):
        k_warm, k_draw = jax.random.split(key)
        adapt = blackjax.window_adaptation(blackjax.nuts, log_density, is_mass_matrix_diagonal=False,
                                           max_num_doublings=MAX_DOUBLINGS, adaptation_info_fn=lambda *a: None)
        (state, params), _ = adapt.run(k_warm, start, num_steps=warmup)
        _report(-1, draws, params["step_size"])
        step = blackjax.nuts(log_density, **params).step  # params hold max_num_doublings too

        def one(state, xs):
            k, i = xs
            state, info = step(k, state)
            _report(i, draws, state.logdensity)
            return state, (state.position, state.logdensity, info.is_divergent, info.acceptance_rate,
                           info.num_integration_steps)

        _, out = jax.lax.scan(one, state, (jax.random.split(k_draw, draws), jnp.arange(draws)))
        return out, params["step_size"], params["inverse_mass_matrix"]

    return run


def _random_walk_chain(log_density, warmup: int, draws: int, k: int):
    """The baseline: random-walk Metropolis in `z` with the Gaussian proposal `N(0, (2.38^2 / k) I)`, the
    optimal scaling for a Gaussian target (Roberts, Gelman & Gilks 1997) in the coordinate where the posterior is
    near `N(0, I)`; `warmup` steps are discarded (nothing is adapted)."""
    import blackjax

    scale = 2.38 / np.sqrt(k)
    algo = blackjax.additive_step_random_walk.normal_random_walk(log_density, jnp.full(k, scale))

    def run(key, start):
        k_warm, k_draw = jax.random.split(key)

        def one(state, kk):
            state, info = algo.step(kk, state)
            return state, (state.position, state.logdensity, jnp.zeros((), bool), info.acceptance_rate,
                           jnp.ones((), jnp.int32))

        state, _ = jax.lax.scan(one, algo.init(start), jax.random.split(k_warm, warmup))
        _, out = jax.lax.scan(one, state, jax.random.split(k_draw, draws))
        return out, jnp.asarray(scale), jnp.eye(k)

    return run


def _run(key, start, dens, args, config):
    sampler, warmup, draws, k = config
    log_density = _log_density(dens, args)
    chain = _nuts_chain(log_density, warmup, draws) if sampler == "nuts" else _random_walk_chain(
        log_density, warmup, draws, k)
    return chain(key, start)


#: One chain, compiled once per sizes and `config = (sampler, warmup, draws, k)` (static).
_chain = eqx.filter_jit(_run)
#: The chains under `jax.vmap` (`vectorized=True`).
_chains_vmapped = eqx.filter_jit(eqx.filter_vmap(_run, in_axes=(0, 0, None, None, None)))


#: The samplers of `sample_posterior`: NUTS, and random-walk Metropolis as the baseline of `benchmarks/posterior.py`.
SAMPLERS = ("nuts", "random-walk")


@dataclasses.dataclass(frozen=True)
class Posterior:
    """Draws from the posterior of the fitted parameters, with their summaries and the chains' diagnostics.

    **Fields:**

    - `names`: the parameters, in the fit's order; `draws`: `(chain, draw,
      parameter)` in the contract's units (as `CorrectionResult.values`:
      relative changes, kg, N/m or N m/rad); `theta`: the same draws in the
      sampler's coordinate; `log_density`: `(chain, draw)`, `log pi_theta`.
    - `median`, `q05`, `q95`, `mean`, `std`: per parameter, over all chains.
    - `r_hat`, `ess_bulk`, `ess_tail`: per parameter (module notes);
      `divergences`: per chain; `acceptance_rate`: mean per chain;
      `gradient_evaluations`: per chain, in the draws (the warmup not counted; for the random walk, density
      evaluations); `sampler`;
      `step_size`: per chain after adaptation (in the standardized `z`).
    - `map_values`, `laplace_std`: the fit's estimate and linearized standard deviation.
    - `chains`, `n_draws`, `warmup`, `seed`, `vectorized`, `time_s` (warmup and draws, compilation included),
      `warnings`: the plain reasons not to trust it (empty: none).
    - `p_index`, `p_draws`, `p_base`: the model's parameter vector of each draw is `p_base` with
      `p_index` set to `p_draws[chain, draw]` (the model's `p`: a joint's relative change, not `k`).
    - `predicted`: the posterior predictive of the test modes' frequencies (`predict_frequencies`;
      empty until it is computed).
    """

    names: tuple[str, ...]
    draws: np.ndarray
    theta: np.ndarray
    log_density: np.ndarray
    median: np.ndarray
    q05: np.ndarray
    q95: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    r_hat: np.ndarray
    ess_bulk: np.ndarray
    ess_tail: np.ndarray
    divergences: np.ndarray
    acceptance_rate: np.ndarray
    gradient_evaluations: np.ndarray
    step_size: np.ndarray
    diverging: np.ndarray
    map_values: np.ndarray
    laplace_std: np.ndarray
    chains: int
    n_draws: int
    warmup: int
    seed: int
    vectorized: bool
    time_s: float
    sampler: str = "nuts"
    warnings: tuple[str, ...] = ()
    p_index: np.ndarray | None = None
    p_draws: np.ndarray | None = None
    p_base: np.ndarray | None = None
    predicted: tuple[dict, ...] = ()

    @property
    def trusted(self) -> bool:
        """No reason not to trust it: R-hat, both ESS and the divergences within the module's thresholds."""
        return not self.warnings

    def to_json(self) -> dict:
        """The contract's `posterior` key (v1.2): per parameter `median`, `q05`, `q95`, `r_hat`, `ess_bulk`,
        `ess_tail`; at the top the worst of them (`r_hat` the largest, each ESS the smallest) and the total
        `divergences`. Extras (README): per parameter `mean`, `std`, `map`, `laplace_std`; `chains`, `draws`,
        `warmup`, `seed`, `sampler`, `divergences_per_chain`, `acceptance_rate`, `step_size`, `gradient_evaluations`,
        `time_s`, `trusted`, `warnings`, `noise_scale`."""
        def num(x):
            x = float(x)
            return x if np.isfinite(x) else None

        params = [
            {"name": n, "median": num(self.median[j]), "q05": num(self.q05[j]), "q95": num(self.q95[j]),
             "r_hat": num(self.r_hat[j]), "ess_bulk": num(self.ess_bulk[j]), "ess_tail": num(self.ess_tail[j]),
             "mean": num(self.mean[j]), "std": num(self.std[j]), "map": num(self.map_values[j]),
             "laplace_std": num(self.laplace_std[j])}
            for j, n in enumerate(self.names)
        ]
        return {
            "parameters": params,
            "r_hat": num(np.max(self.r_hat)),
            "ess_bulk": num(np.min(self.ess_bulk)),
            "ess_tail": num(np.min(self.ess_tail)),
            "divergences": int(np.sum(self.divergences)),
            "divergences_per_chain": [int(d) for d in self.divergences],
            "chains": self.chains,
            "draws": self.n_draws,
            "warmup": self.warmup,
            "seed": self.seed,
            "acceptance_rate": [num(a) for a in self.acceptance_rate],
            "step_size": [num(s) for s in self.step_size],
            "gradient_evaluations": [int(g) for g in self.gradient_evaluations],
            "time_s": self.time_s,
            "sampler": self.sampler,
            "noise_scale": "the stated (or estimated) measurement uncertainty, variance factor fixed at 1",
            "trusted": self.trusted,
            "warnings": list(self.warnings),
            **({"predicted": [dict(r) for r in self.predicted],
                "predicted_summary": predictive_summary(self.predicted)} if self.predicted else {}),
        }

    def npz_bytes(self) -> bytes:
        """The draws as plain arrays, ArviZ's groups in the keys (an `.npz` file's bytes): `posterior/<name>`
        `(chain, draw)` in contract units, `sample_stats/lp` and `sample_stats/diverging` `(chain, draw)`,
        `sample_stats/acceptance_rate` and `sample_stats/step_size` `(chain,)`. Load with
        `az.from_dict(posterior={k[10:]: v for k, v in np.load(path).items() if k.startswith("posterior/")})`.
        The command line writes them atomically (`update --posterior-npz`)."""
        arrays = {f"posterior/{n}": self.draws[:, :, j] for j, n in enumerate(self.names)}
        arrays.update({
            "sample_stats/lp": self.log_density,
            "sample_stats/diverging": self.diverging,
            "sample_stats/acceptance_rate": self.acceptance_rate,
            "sample_stats/step_size": self.step_size,
        })
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        return buf.getvalue()

    def to_npz(self, path) -> Path:
        """Write `npz_bytes` to `path`."""
        path = Path(path)
        path.write_bytes(self.npz_bytes())
        return path


def _diagnostics(draws: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rank-normalized split R-hat, bulk and tail ESS per parameter of `(chain, draw, parameter)` draws."""
    from blackjax import diagnostics as dx

    x = jnp.asarray(draws)
    k = draws.shape[-1]  # blackjax squeezes a single parameter's axis away: one value per parameter, always
    return tuple(np.asarray(f(x, 0, 1)).reshape(k) for f in (dx.rhat, dx.ess_bulk, dx.ess_tail))


def _trust_warnings(names, r_hat, ess_bulk, ess_tail, divergences) -> tuple[str, ...]:
    out = []
    bad = [f"{n} ({r:.3f})" for n, r in zip(names, r_hat) if not r <= RHAT_MAX]
    if bad:
        out.append(f"R-hat above {RHAT_MAX}: {', '.join(bad)}: the chains do not agree")
    low = [f"{n} (bulk {b:.0f}, tail {t:.0f})" for n, b, t in zip(names, ess_bulk, ess_tail)
           if not min(b, t) >= ESS_MIN]
    if low:
        out.append(f"effective sample size below {ESS_MIN:.0f}: {', '.join(low)}: too few independent draws")
    n_div = int(np.sum(divergences))
    if n_div:
        out.append(f"{n_div} divergent transitions: the sampler did not explore the posterior faithfully")
    return tuple(out)


def sample_posterior(
    problem: ModalProblem,
    fit: CorrectionResult,
    *,
    bounds: bool = True,
    draws: int = 1000,
    chains: int = 4,
    warmup: int = 500,
    seed: int = 0,
    vectorized: bool = False,
    sampler: str = "nuts",
    progress: Callable[[str], None] | None = None,
) -> Posterior:
    """Draw from the posterior of the parameters of a fit with NUTS (module notes).

    **Arguments:**

    - `problem`: the `ModalProblem` the fit was made on (data, weighting, priors, bounds).
    - `fit`: its `CorrectionResult` (from `fit_parameters` or `correct`): the
      parameters sampled, the MAP where the chains start, the pairing.
    - `bounds`: as given to the fit (the same reparameterization).
    - `draws`, `chains`, `warmup`: draws kept per chain, chains, adaptation steps per chain.
    - `seed`: of the jitter of the starts and of the chains (`jax.random.key`).
    - `vectorized`: run the chains under `jax.vmap` instead of one after the other.
    - `sampler`: `"nuts"`, or `"random-walk"`: Metropolis with the Laplace covariance scaled by `2.38^2 / k`
      as its proposal (the baseline of `benchmarks/posterior.py`; `warmup` steps discarded).
    - `progress`: called with one line per chain at the end of its warmup and each tenth of its draws
      (`PROGRESS_LINES`), and one per chain finished, e.g. `print` (NUTS; the baseline reports chains only).

    **Returns:** a `Posterior`; warns (`RuntimeWarning`) when it is not to be trusted.
    """
    import blackjax  # noqa: F401  (refused here, with the fit done, if it is missing)

    if not isinstance(problem, ModalProblem):
        raise InputError(f"expected a ModalProblem, got {type(problem).__name__}", source="argument", field="problem")
    if not isinstance(fit, CorrectionResult):
        raise InputError(f"expected a CorrectionResult, got {type(fit).__name__}", source="argument", field="fit")
    draws, chains, warmup = count(draws, "draws", minimum=4), count(chains, "chains"), count(warmup, "warmup", minimum=WARMUP_MIN)
    seed = count(seed, "seed", minimum=0)
    if sampler not in SAMPLERS:
        raise InputError(f"expected one of {', '.join(SAMPLERS)}, got {sampler!r}", source="argument", field="sampler")
    if not np.all(np.isfinite(fit.values)):
        raise InputError("the fit's values are not finite: nothing to start the chains from", source="argument",
                         field="fit")
    t0 = time.perf_counter()
    slots = _Slots(problem, fit.names, bounds, fit.p)
    k = slots.k
    args = slots.args(problem.jax_args(fit.pairs_index, fit.p))
    # the MAP in theta from the fitted values (contract units: a joint's value is k, its p = k / ref - 1)
    joint = problem.transform_codes(True)[slots.idx] == JOINT
    p_map = np.where(joint, fit.values / slots.refs - 1.0, fit.values)
    theta_map = np.asarray(slots.theta(p_map))[:k]
    cov_theta = _laplace_theta(slots, args, jnp.asarray(theta_map))
    L = np.linalg.cholesky(cov_theta)
    dens = _density_arrays(slots, theta_map, L)
    rng = np.random.default_rng(seed)
    starts = jnp.asarray(JITTER * rng.standard_normal((chains, k)))
    keys = jax.random.split(jax.random.key(seed), chains)
    config = (sampler, warmup, draws, k)
    _progress_hook.update(say=progress if sampler == "nuts" else None, t0=t0, last=None)
    try:
        if vectorized:
            _progress_hook["label"] = f"{chains} chains (vectorized): "
            outs = [jax.block_until_ready(_chains_vmapped(keys, starts, dens, args, config))]
            if progress is not None:
                progress(f"posterior: {chains} chains done ({time.perf_counter() - t0:.1f} s)")
        else:
            outs = []
            for c in range(chains):
                _progress_hook["label"] = f"chain {c + 1}/{chains}: "
                out = jax.block_until_ready(_chain(keys[c], starts[c], dens, args, config))
                outs.append(jax.tree.map(lambda a: a[None], out))
                if progress is not None:
                    progress(f"posterior: chain {c + 1}/{chains} done ({time.perf_counter() - t0:.1f} s)")
    finally:
        _progress_hook["say"] = None
    (z, lp, diverging, accept, n_steps), step_size, _ = jax.tree.map(
        lambda *a: np.concatenate([np.asarray(x) for x in a]), *outs)
    theta = theta_map + z @ L.T
    # the model's p of each draw, and its contract value: p, or k = ref (1 + p) for a joint (`fit_parameters`)
    p_draws = to_parameters(np.asarray(theta), slots.codes, slots.refs, np, box=slots.host_box)
    values = np.where(joint, slots.refs * (1.0 + p_draws), p_draws)
    r_hat, ess_bulk, ess_tail = _diagnostics(values)
    divergences = np.sum(diverging, axis=1)
    flat = values.reshape(-1, k)
    reasons = _trust_warnings(fit.names, r_hat, ess_bulk, ess_tail, divergences)
    for line in reasons:
        warnings.warn(f"posterior not to be trusted: {line}", RuntimeWarning, stacklevel=2)
    return Posterior(
        names=tuple(fit.names),
        draws=values,
        theta=theta,
        log_density=lp,
        median=np.median(flat, axis=0),
        q05=np.quantile(flat, 0.05, axis=0),
        q95=np.quantile(flat, 0.95, axis=0),
        mean=flat.mean(axis=0),
        std=flat.std(axis=0, ddof=1),
        r_hat=r_hat,
        ess_bulk=ess_bulk,
        ess_tail=ess_tail,
        divergences=divergences,
        acceptance_rate=accept.mean(axis=1),
        gradient_evaluations=n_steps.sum(axis=1),
        step_size=np.asarray(step_size),
        diverging=diverging,
        map_values=np.asarray(fit.values, dtype=np.float64),
        laplace_std=np.asarray(fit.std, dtype=np.float64),
        chains=chains,
        n_draws=draws,
        warmup=warmup,
        seed=seed,
        vectorized=bool(vectorized),
        time_s=time.perf_counter() - t0,
        sampler=sampler,
        warnings=reasons,
        p_index=np.asarray(slots.idx),
        p_draws=p_draws,
        p_base=np.asarray(fit.p, dtype=np.float64).copy(),
    )


#: The draws (evenly spaced over the chains) whose eigensolutions make the posterior predictive.
PREDICTIVE_DRAWS = 200
#: The central interval of the predictive (as the parameters' q05-q95).
PREDICTIVE_LEVEL = 0.90


def predict_frequencies(
    model,
    measured,
    post: Posterior,
    after,
    roles: dict[int, str],
    *,
    n_draws: int = PREDICTIVE_DRAWS,
    seed: int = 0,
) -> tuple[dict, ...]:
    """The posterior predictive of the paired test modes' frequencies.

    For `n_draws` draws of `post` (evenly spaced over all chains), the model
    at that draw is solved and each test mode paired in `after` (the
    `Correlation` of the final model) is followed to the draw's mode of
    highest MAC with the final model's shape at the sensors (its cluster basis
    as paired), so a mode that changes order between draws stays itself. Per
    test mode: the model frequency's median and central `PREDICTIVE_LEVEL`
    interval over the draws (`q05_hz`, `q95_hz`: what the parameters'
    uncertainty leaves), and the predictive interval of a *measurement*
    (`predictive_q05_hz`, `predictive_q95_hz`: each draw's frequency times
    `1 + e`, `e` normal with the mode's stated relative standard deviation, the
    half-width's `UNIFORM_STD`, one draw of `e` per parameter draw, seeded by
    `seed`); `inside`: the measured frequency lies in that interval; `z`: its
    distance from the predictive median in predictive standard deviations;
    `mac_min`: the smallest MAC of the followed mode to the final one over the
    draws (well below 1: the draws' modes are not one mode). A held-out mode's
    row is the check of the posterior on data it never saw.

    **Arguments:** `model` (the `LoadedModel` of the fit), `measured` (every test mode), `post`,
    `after`, `roles` (1-based test mode: `"used"`, `"held out"`, `"not in fit"`), `n_draws`, `seed`.
    """
    from ..correlation._distance import UNIFORM_STD
    from ..modal._analysis import modal_analysis, pairing_modes
    from ..modal._mac import mac

    if post.p_draws is None or not after.pairs:
        return ()
    flat = post.p_draws.reshape(-1, post.p_draws.shape[-1])
    pick = np.unique(np.linspace(0, flat.shape[0] - 1, min(int(n_draws), flat.shape[0])).round().astype(int))
    n_modes = len(after.model_frequencies_hz)
    refs = np.asarray(after.model_shapes)
    f = np.full((pick.size, len(after.pairs)), np.nan)
    mac_min = np.ones(len(after.pairs))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the nominal correlation said what the pairing of its modes warns of
        for i, d in enumerate(pick):
            p = post.p_base.copy()
            p[post.p_index] = flat[d]
            modes = pairing_modes(modal_analysis(model.affine, p, count=n_modes), measured.frequencies_hz)
            phi = modes.elastic_shapes[after.rows]
            m = np.asarray(mac(refs, phi))  # (final model mode, draw mode)
            for j, row in enumerate(after.pairs):
                col = int(np.argmax(m[row["model"] - 1]))
                f[i, j] = modes.elastic_frequencies_hz[col]
                mac_min[j] = min(mac_min[j], float(m[row["model"] - 1, col]))
    rng = np.random.default_rng(seed)
    tail = (1.0 - PREDICTIVE_LEVEL) / 2.0
    half = measured.frequency_pct_of_modes()
    out = []
    for j, row in enumerate(after.pairs):
        t = int(row["test"])
        rel = float(half[t - 1]) / 100.0 * UNIFORM_STD
        noisy = f[:, j] * (1.0 + rel * rng.standard_normal(pick.size))
        f_test = float(measured.frequencies_hz[t - 1])
        lo, hi = np.quantile(noisy, [tail, 1.0 - tail])
        sd = float(np.std(noisy, ddof=1))
        out.append({
            "test": t, "model": int(row["model"]), "role": roles.get(t, "used"), "measured_hz": f_test,
            "measured_std_hz": rel * f_test, "median_hz": float(np.median(f[:, j])),
            "q05_hz": float(np.quantile(f[:, j], tail)), "q95_hz": float(np.quantile(f[:, j], 1.0 - tail)),
            "predictive_q05_hz": float(lo), "predictive_q95_hz": float(hi),
            "inside": bool(lo <= f_test <= hi),
            "z": float((f_test - np.median(noisy)) / sd) if sd > 0 else None,
            "mac_min": mac_min[j], "draws": int(pick.size),
        })
    return tuple(out)


def predictive_summary(rows) -> str:
    """One sentence on the posterior predictive: how many used and held-out modes lie inside their
    intervals."""
    words = []
    for role in ("used", "held out", "not in fit"):
        sel = [r for r in rows if r["role"] == role]
        if sel:
            inside = sum(r["inside"] for r in sel)
            outside = [str(r["test"]) for r in sel if not r["inside"]]
            words.append(f"{inside} of {len(sel)} {role} mode(s) inside"
                         + (f" (outside: {', '.join(outside)})" if outside else ""))
    level = f"{100 * PREDICTIVE_LEVEL:.0f} %"
    return f"posterior predictive ({level} intervals of a measured frequency): " + "; ".join(words)
