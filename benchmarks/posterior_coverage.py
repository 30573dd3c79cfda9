r"""Coverage of the posterior's 90 % intervals against the linearized ones, over noise seeds, on Dask.

A posterior's central 90 % interval `[q05, q95]` holds the true value in 90 %
of the realizations drawn from the model it assumes when the posterior is
right and, under the flat prior used here, the problem is near its
linear-Gaussian limit (there the credible interval is a confidence interval;
away from it, as in the `spring` case, neither interval is owed the nominal
rate, and the two may differ). This script draws many such realizations and
counts, per parameter,

- `posterior`: the truth inside `[q05, q95]` of `sample_posterior` (NUTS, the
  draws in the contract's units);
- `laplace` (the baseline, on the same realizations): the truth inside
  `value -+ z90 std` of `fit_parameters`, `z90 = Phi^{-1}(0.95) = 1.6449`
  (the linearized, Gaussian interval: symmetric by construction).

**Cases** (`--case`):

- `portal` (default): the portal frame of the tests (`tests/_frames.py`,
  4 elements per member, 35 free DOFs, pinned bases with a rotational spring),
  two bending stiffnesses `C1.EI`, `B1.EI` hidden at -10 % / +5 %, six modes
  at the 22 translational sensors of the interior nodes, 0.1 % / 1 % stated
  (as `benchmarks/posterior.py`). The parameters are well identified (Laplace
  standard deviation 1.4e-3): the posterior is near Gaussian and both
  intervals should cover at the nominal rate.
- `spring` (deliberately nonlinear, the case of
  `tests/test_posterior_ridge.py`, with noise): the same portal frame, the
  left column's `C1.EI` (nominal) and a rotational spring `spring.1.rz`
  added at its base (2e6 N m/rad; a log-scale parameter, flat prior in
  `log k`, reported in N m/rad), which the data see mostly through one
  combination, the stiffness of the column's foot: three modes at the same
  sensors, 1 % / 10 % stated. The spring's effect saturates as the base
  becomes rigid: its posterior in N m/rad has a long upper tail and the pair
  lies on a bent ridge (`tests/test_posterior_ridge.py` measures both),
  where the Laplace interval is symmetric.

**Noise exactly as the uncertainty block states it.** `_distance` reads the
stated `frequency_pct`, `shape_pct` as half-widths of uniform errors:
standard deviations `sigma_lambda = 2 frequency_pct / 100 / sqrt(3)` on each
eigenvalue (relative) and `sigma_z = shape_pct / 100 / sqrt(3)` times the
shape's largest sensor component on each shape component. Here the errors are
*normal* with these standard deviations (as `benchmarks/coverage.py`'s
`--noise gaussian`), so that the whitened residual is exactly standard normal
at the truth and the posterior (variance factor fixed at 1) is the one the
data support. Realization `s` draws its noise from
`numpy.random.default_rng(s)` and samples with `seed=s`.

**Per realization**: `fit_parameters`, then `sample_posterior(chains=2,
draws, warmup)` (defaults per case below, `--draws`, `--warmup`, `--chains`
to change them). The `portal` default, 2 chains of 250 draws after 200
warmup steps, is what gave a tail ESS of 200 or more in every realization
tried: 301-360 (the smaller over the two parameters) over seeds 0-3. Two
chains of 200 draws after 150 warmup steps (`--draws 200 --warmup 150`, 20 %
cheaper) gave a mean tail ESS of 245-252 per parameter over seeds 0-59, but
below 200 in 9 and 10 of the 60 realizations (the smallest 116), a bulk ESS
as small as 90 and an R-hat above 1.01 in 21 of them: enough for a coverage
count (the quantiles' error below), not for one posterior to be trusted.
The script prints the smallest ESS over the realizations. The `spring` case's
chains mix more slowly along its bent ridge and its long tail (fewer
effective draws per draw): 400 draws. The Monte Carlo
error of `q05`, `q95` makes the interval's ends noisy by
`sd = sqrt(a (1 - a) / ESS_tail) / phi(z90)` posterior standard deviations
(Vehtari et al. 2021, section 4.3, normal approximation), which lowers a
Gaussian posterior's coverage by about `z90 phi(z90) sd^2` (second order in
`sd`, both ends); the script prints this shortfall from the measured tail ESS
(it is far inside the binomial band for ESS near 200).

**Why not the study runner.** The study runner (`jaxupdate.study`,
`_study.run_realization`) runs `update` per realization and records its
selection, values and standard deviations: the posterior that `update(...,
posterior=...)` draws is not in the record, the study file's `[update]` table
has no `posterior` option (`UPDATE_OPTIONS`), `update` adds what this
benchmark must not have (a default hold-out of the highest quarter of the
paired modes, the channel check, cross-validation), and its synthetic noise reads
`eigenvalue_pct` as the half-width of the uniform errors or the standard
deviation of the normal ones (`Synthetic.distribution`), not as the stated
block's standard deviation. So the tasks run on Dask's distributed scheduler
directly: a `jaxupdate.local_cluster` of `--workers` single-threaded
processes (one BLAS thread each, float64 on), one task per realization,
gathered as they finish (`--serial`: in this process, for a check). Each
worker compiles the fit and the chains once (the chains are compiled per
sizes, `_posterior._chain`) and reuses them for every later realization.

**Printed** per parameter: the two coverages, the exact binomial 99 % band
around 0.90 for the realizations done (`scipy.stats.binom.interval`), the
mean R-hat and ESS (bulk, tail) and their worst, the divergences; the total
wall time and the tasks' time. `--json FILE` writes all of it with the
per-realization records and the machine's load average before and after.

    OPENBLAS_NUM_THREADS=1 python benchmarks/posterior_coverage.py [--seeds 100] [--workers 2]
        [--case portal|spring] [--draws N] [--warmup N] [--chains N] [--serial] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

# One BLAS thread: the solves are tiny, and on a loaded machine BLAS threads that wait for a core make
# each one far slower (the workers of `local_cluster` set it themselves).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import scipy.stats  # noqa: E402

#: The tests' folder (for `_frames.portal`), put on the path inside each task: the workers import it there.
TESTS = str(Path(__file__).resolve().parents[1] / "tests")
#: The nominal level of the central intervals.
LEVEL = 0.90
#: Its normal quantile: the Laplace interval is `value -+ Z90 std`.
Z90 = float(scipy.stats.norm.ppf(0.5 + LEVEL / 2.0))
#: The probability of the binomial band printed around `LEVEL`.
BAND = 0.99

#: The cases: model, truth, modes and stated noise, and the sampler's settings (chains, draws, warmup).
CASES = {
    "portal": {
        "truth": {"C1.EI": -0.1, "B1.EI": 0.05}, "n_modes": 6, "frequency_pct": 0.1, "shape_pct": 1.0,
        "chains": 2, "draws": 250, "warmup": 200,
    },
    "spring": {
        "truth": {"C1.EI": 0.0, "spring.1.rz": 2.0e6}, "n_modes": 3, "frequency_pct": 1.0, "shape_pct": 10.0,
        "chains": 2, "draws": 400, "warmup": 150,
    },
}


def _structure():
    """`(spec, sensors)`: the portal frame of both cases and its measured `(node, dof)` pairs."""
    if TESTS not in sys.path:
        sys.path.insert(0, TESTS)
    from _frames import portal

    spec = portal(4, pinned=True)
    return spec, [(n, d) for n, _, _ in spec.nodes[1:-1] for d in ("ux", "uy")]


def gaussian_noise(frequencies_hz, shapes, frequency_pct: float, shape_pct: float, rng):
    """Normal errors of exactly the standard deviations the uncertainty block states (module notes)."""
    s_lam = 2.0 * frequency_pct / 100.0 / np.sqrt(3.0)
    s_z = shape_pct / 100.0 / np.sqrt(3.0)
    lam = (2 * np.pi * np.asarray(frequencies_hz)) ** 2
    lam = lam * (1.0 + s_lam * rng.standard_normal(lam.shape))
    scale = np.max(np.abs(shapes), axis=0, keepdims=True)
    noisy = shapes + s_z * scale * rng.standard_normal(shapes.shape)
    return np.sqrt(lam) / (2 * np.pi), noisy


def realization(case: str, seed: int, chains: int, draws: int, warmup: int) -> dict:
    """One task: the realization's data, the fit, the posterior; a JSON-ready record (never raises)."""
    import traceback
    import warnings

    t0 = time.perf_counter()
    rec = {"seed": seed, "case": case}
    try:
        from jaxupdate import (MeasuredModes, ModalProblem, enable_x64, fit_parameters, frame_affine_model,
                               modal_analysis, sample_posterior)

        enable_x64()
        c = CASES[case]
        names = list(c["truth"])
        truth = np.array([c["truth"][n] for n in names])
        spec, sensors = _structure()
        model = frame_affine_model(spec, params=names)
        modes = modal_analysis(model, truth, count=c["n_modes"])
        rows = [model.dof_index(f"{n}:{d}") for n, d in sensors]
        f, z = gaussian_noise(modes.elastic_frequencies_hz, modes.elastic_shapes[rows], c["frequency_pct"],
                              c["shape_pct"], np.random.default_rng(seed))
        meas = MeasuredModes(sensors=tuple(sensors), frequencies_hz=f, shapes=z, frequency_pct=c["frequency_pct"],
                             shape_pct=c["shape_pct"])
        problem = ModalProblem(model, meas)
        fit = fit_parameters(problem, names)
        t_fit = time.perf_counter() - t0
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # an ESS under 400 is warned about: recorded instead
            post = sample_posterior(problem, fit, chains=chains, draws=draws, warmup=warmup, seed=seed)
    except Exception as exc:  # noqa: BLE001 - a failed realization is a record, not the run's end
        rec.update(status="failed", error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc(limit=4),
                   time_s=time.perf_counter() - t0)
        return rec
    lo, hi = fit.values - Z90 * fit.std, fit.values + Z90 * fit.std
    rec.update(
        status="done", names=names, truth=truth.tolist(),
        value=fit.values.tolist(), std=fit.std.tolist(), converged=bool(fit.converged), chi2=float(fit.chi2),
        dof=int(fit.dof),
        laplace_lo=lo.tolist(), laplace_hi=hi.tolist(),
        laplace_hit=((lo <= truth) & (truth <= hi)).tolist(),
        median=post.median.tolist(), q05=post.q05.tolist(), q95=post.q95.tolist(), post_std=post.std.tolist(),
        posterior_hit=((post.q05 <= truth) & (truth <= post.q95)).tolist(),
        r_hat=post.r_hat.tolist(), ess_bulk=post.ess_bulk.tolist(), ess_tail=post.ess_tail.tolist(),
        divergences=int(np.sum(post.divergences)), gradient_evaluations=int(np.sum(post.gradient_evaluations)),
        fit_s=t_fit, posterior_s=post.time_s, time_s=time.perf_counter() - t0, worker=_worker(),
    )
    return rec


def _worker() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().name)
    except (ImportError, ValueError):
        return f"serial:{os.getpid()}"


def run(case: str, seeds, chains: int, draws: int, warmup: int, workers: int, serial: bool, say) -> tuple[list, str]:
    """The records of `seeds`, in this process or one task each on a local Dask cluster; `(records, engine)`."""
    records = []

    def got(rec):
        records.append(rec)
        what = (f"posterior {rec['posterior_hit']} laplace {rec['laplace_hit']} ESS tail "
                f"{min(rec['ess_tail']):.0f} R-hat {max(rec['r_hat']):.3f}" if rec["status"] == "done"
                else rec["error"])
        say(f"{len(records)}/{len(seeds)} seed {rec['seed']} {rec['status']} on {rec.get('worker')} "
            f"({rec['time_s']:.1f} s): {what}")

    if serial:
        for s in seeds:
            got(realization(case, s, chains, draws, warmup))
        return records, "serial (this process)"
    from distributed import Client, as_completed

    from jaxupdate import local_cluster

    cluster = local_cluster(workers)
    client = Client(cluster)
    try:
        engine = f"dask LocalCluster, {len(cluster.workers)} workers"
        say(f"{len(seeds)} tasks on {engine}")
        futures = [client.submit(realization, case, s, chains, draws, warmup, key=f"posterior-coverage-{case}-{s}",
                                 pure=False) for s in seeds]
        for fut in as_completed(futures):
            got(fut.result())
    finally:
        client.close()
        cluster.close()
    return records, engine


def summarize(records: list[dict], names: list[str]) -> dict:
    """Coverages, the binomial band, the sampler's diagnostics and the quantiles' expected shortfall."""
    done = [r for r in records if r["status"] == "done"]
    n = len(done)
    out = {"n_done": n, "n_failed": len(records) - n, "parameters": {}}
    if not n:
        return out
    lo, hi = scipy.stats.binom.interval(BAND, n, LEVEL)
    out["band"] = [lo / n, hi / n]
    a = (1.0 - LEVEL) / 2.0
    dens = scipy.stats.norm.pdf(Z90)
    for j, name in enumerate(names):
        ess_tail = np.array([r["ess_tail"][j] for r in done])
        # the ends' Monte Carlo error in posterior standard deviations, and the coverage it costs (module notes)
        sd_end = np.sqrt(a * (1.0 - a) / ess_tail) / dens
        col = lambda key: np.array([r[key][j] for r in done], dtype=float)  # noqa: E731
        out["parameters"][name] = {
            "posterior_coverage": float(np.mean(col("posterior_hit"))),
            "laplace_coverage": float(np.mean(col("laplace_hit"))),
            "mean_r_hat": float(np.mean(col("r_hat"))), "max_r_hat": float(np.max(col("r_hat"))),
            "mean_ess_bulk": float(np.mean(col("ess_bulk"))), "min_ess_bulk": float(np.min(col("ess_bulk"))),
            "mean_ess_tail": float(np.mean(ess_tail)), "min_ess_tail": float(np.min(ess_tail)),
            "quantile_shortfall": float(np.mean(Z90 * dens * sd_end**2)),
            "mean_post_std": float(np.mean(col("post_std"))), "mean_laplace_std": float(np.mean(col("std"))),
        }
    out["divergences"] = int(sum(r["divergences"] for r in done))
    out["realizations_with_divergences"] = int(sum(r["divergences"] > 0 for r in done))
    out["not_converged_fits"] = int(sum(not r["converged"] for r in done))
    out["mean_chi2"] = float(np.mean([r["chi2"] for r in done]))
    out["dof"] = done[0]["dof"]
    out["task_s_median"] = float(np.median([r["time_s"] for r in done]))
    out["task_s_sum"] = float(np.sum([r["time_s"] for r in done]))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=100, help="realizations, seeds 0..N-1 (default 100)")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2, help="local Dask cluster size (default 2)")
    ap.add_argument("--case", choices=sorted(CASES), default="portal")
    ap.add_argument("--chains", type=int, default=None, help="default: the case's")
    ap.add_argument("--draws", type=int, default=None, help="per chain; default: the case's")
    ap.add_argument("--warmup", type=int, default=None, help="per chain; default: the case's")
    ap.add_argument("--serial", action="store_true", help="run the realizations in this process")
    ap.add_argument("--json", metavar="FILE")
    a = ap.parse_args(argv)
    c = CASES[a.case]
    chains, draws, warmup = (c[k] if getattr(a, k) is None else getattr(a, k) for k in ("chains", "draws", "warmup"))
    names = list(c["truth"])
    seeds = list(range(a.first_seed, a.first_seed + a.seeds))
    load_before = os.getloadavg()
    say = lambda m: print(f"  {m}", file=sys.stderr, flush=True)  # noqa: E731
    t0 = time.perf_counter()
    records, engine = run(a.case, seeds, chains, draws, warmup, a.workers, a.serial, say)
    wall = time.perf_counter() - t0
    records.sort(key=lambda r: r["seed"])
    s = summarize(records, names)
    out = {
        "case": a.case, "truth": c["truth"], "n_modes": c["n_modes"], "frequency_pct": c["frequency_pct"],
        "shape_pct": c["shape_pct"], "chains": chains, "draws": draws, "warmup": warmup, "level": LEVEL, "z90": Z90,
        "band_probability": BAND, "seeds": [seeds[0], seeds[-1]], "engine": engine, "wall_s": wall,
        "machine": f"{platform.machine()}, {os.cpu_count()} cores", "load_before": load_before,
        "load_after": os.getloadavg(), "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS"),
        "summary": s, "records": records,
    }
    print(f"\ncase {a.case}: {s['n_done']} realizations done, {s['n_failed']} failed; {chains} chains x {draws} draws "
          f"after {warmup} warmup; {engine}")
    if s["n_done"]:
        lo, hi = s["band"]
        print(f"nominal {LEVEL:.2f}; binomial {100 * BAND:.0f} % band for n = {s['n_done']}: [{lo:.3f}, {hi:.3f}]")
        for name, p in s["parameters"].items():
            print(f"{name:12s} posterior [q05, q95] {p['posterior_coverage']:.3f}   Laplace value -+ {Z90:.4f} std "
                  f"{p['laplace_coverage']:.3f}   R-hat mean {p['mean_r_hat']:.4f} max {p['max_r_hat']:.4f}   "
                  f"ESS bulk mean {p['mean_ess_bulk']:.0f} min {p['min_ess_bulk']:.0f}, tail mean "
                  f"{p['mean_ess_tail']:.0f} min {p['min_ess_tail']:.0f}   quantile-error shortfall "
                  f"{p['quantile_shortfall']:.4f}   mean std posterior {p['mean_post_std']:.4g} "
                  f"Laplace {p['mean_laplace_std']:.4g}")
        print(f"divergences {s['divergences']} (in {s['realizations_with_divergences']} realizations); fits not "
              f"converged {s['not_converged_fits']}; mean chi-square {s['mean_chi2']:.1f} on {s['dof']} dof")
        print(f"time: {wall:.0f} s wall in all (cluster start and compiles included), median task "
              f"{s['task_s_median']:.1f} s, tasks' sum {s['task_s_sum']:.0f} s")
    for r in records:
        if r["status"] != "done":
            print(f"seed {r['seed']} failed: {r['error']}")
    print(f"{out['machine']}, load average {load_before[0]:.2f} before, {out['load_after'][0]:.2f} after")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    return 0 if s["n_done"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
