"""Cost of the posterior by NUTS against random-walk Metropolis, on a small frame, in one process.

The portal frame of the tests (`tests/_frames.py`: 4 elements per member, 37
free DOFs, pinned bases with a rotational spring), two bending stiffnesses
(`C1.EI`, `B1.EI`) identified from simulated data with a hidden -10 % / +5 %
(0.1 % / 1 % stated noise, six modes). After the fit (`fit_parameters`):

- `nuts`: `sample_posterior` (NUTS, window adaptation, dense metric), chains
  one after the other;
- `nuts_vectorized`: the same chains under `jax.vmap` (`vectorized=True`);
- `random_walk` (the baseline): `sample_posterior(sampler="random-walk")`,
  Metropolis with the Laplace covariance scaled by `2.38^2 / k` (optimally
  tuned for a Gaussian target: nothing to adapt), `--rw-factor` times the
  draws of NUTS.

`--case garteur`: the bundled GARTEUR frame (222 DOF, `make demo`'s data,
`garteur_measured(0)`, test modes 1-7 as the demo's fit uses them), the first
five parameters the demo's selection names (`D11_1.EI`, `V10_2.EI`,
`H01_3.EI`, `V10_2.A`, `V11_1.EI`), fitted; NUTS and the random walk only,
each run once and timed with its compilation (what a user waits for: issue
32's goal is 1,000 effective draws of a 5-parameter posterior there in 2
minutes on the 2-core box). `--case 1e3`: `benchmarks/update.py`'s 1e3 case
(a meshed 3-bay, 10-storey frame, 960 DOF, a hidden -35 % on `C1_2.EI`), that
column and the one above it fitted; run once as the GARTEUR case.

Each portal run is run twice with the same shapes; the second run is timed (the first
pays the compilation, reported apart). ESS is the smallest bulk ESS over the
parameters (`blackjax.diagnostics.ess_bulk`, Vehtari et al. 2021). Prints the
time per effective sample and the ESS per second of each, and the ratio of
NUTS's ESS/s to the baseline's; `--json FILE` writes them with the machine's
load average.

    OPENBLAS_NUM_THREADS=1 python benchmarks/posterior.py [--draws 1000] [--chains 4] [--json out.json]
    OPENBLAS_NUM_THREADS=1 python benchmarks/posterior.py --case garteur --draws 300 --warmup 300 --rw-factor 5
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import warnings
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from jaxupdate import MeasuredModes, ModalProblem, fit_parameters, frame_affine_model, modal_analysis  # noqa: E402
from jaxupdate import sample_posterior  # noqa: E402
from jaxupdate.examples.garteur import add_noise  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _frames import portal  # noqa: E402


def problem_and_fit():
    spec = portal(4, pinned=True)
    names = ["C1.EI", "B1.EI"]
    model = frame_affine_model(spec, params=names)
    md = modal_analysis(model, np.array([-0.1, 0.05]), count=6)
    sensors = [(n, d) for n, _, _ in spec.nodes[1:-1] for d in ("ux", "uy")]
    rows = [model.dof_index(f"{n}:{d}") for n, d in sensors]
    f, z = add_noise(md.elastic_frequencies_hz, md.elastic_shapes[rows], 0.2, 1.0, np.random.default_rng(0))
    meas = MeasuredModes(sensors=tuple(sensors), frequencies_hz=f, shapes=z, frequency_pct=0.1, shape_pct=1.0)
    problem = ModalProblem(model, meas)
    return problem, fit_parameters(problem, names)


#: The GARTEUR case's parameters: the first five the demo's stepwise selection names.
GARTEUR_NAMES = ("D11_1.EI", "V10_2.EI", "H01_3.EI", "V10_2.A", "V11_1.EI")


def garteur_problem_and_fit():
    from jaxupdate.examples import garteur_measured, garteur_model

    meas = garteur_measured(0).select(list(range(7)))
    problem = ModalProblem(garteur_model(("A", "EI")), meas)
    return problem, fit_parameters(problem, GARTEUR_NAMES)


#: The 1e3 case's parameters: the hidden column (`benchmarks/update.py`'s `1e3` case, 960 DOF) and the one above it.
FRAME_1E3_NAMES = ("C1_2.EI", "C2_2.EI")


def frame_1e3_problem_and_fit():
    import tempfile

    from jaxupdate.io import load_model, read_modes_json
    from update import write_case

    with tempfile.TemporaryDirectory() as tmp:
        model_path, measured_path, _, _ = write_case("1e3", Path(tmp))
        model = load_model(model_path, params=list(FRAME_1E3_NAMES))
        meas = read_modes_json(measured_path)
    problem = ModalProblem(model.affine, meas, model_source=model.source)
    return problem, fit_parameters(problem, FRAME_1E3_NAMES)


def timed(problem, fit, once=False, **kw):
    """(first run's time, second run's Posterior): the second has the compilation cached."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        t = time.perf_counter()
        post = sample_posterior(problem, fit, **kw)
        first = time.perf_counter() - t
        if not once:
            post = sample_posterior(problem, fit, **kw)
    return first, post


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=1000)
    ap.add_argument("--chains", type=int, default=4)
    ap.add_argument("--warmup", type=int, default=500)
    ap.add_argument("--rw-factor", type=int, default=10, help="random-walk draws per NUTS draw")
    ap.add_argument("--case", choices=("portal", "garteur", "1e3"), default="portal")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args(argv)
    once = a.case != "portal"
    problem, fit = {"portal": problem_and_fit, "garteur": garteur_problem_and_fit,
                    "1e3": frame_1e3_problem_and_fit}[a.case]()
    runs = {
        "nuts": {"draws": a.draws, "chains": a.chains, "warmup": a.warmup},
        "nuts_vectorized": {"draws": a.draws, "chains": a.chains, "warmup": a.warmup, "vectorized": True},
        "random_walk": {"draws": a.rw_factor * a.draws, "chains": a.chains, "warmup": a.rw_factor * a.warmup,
                        "sampler": "random-walk"},
    }
    if once:
        del runs["nuts_vectorized"]
    out = {"machine": f"{platform.machine()}, {os.cpu_count()} cores, load average {os.getloadavg()}",
           "parameters": list(fit.names), "laplace_std": [float(s) for s in fit.std], "runs": {}}
    for name, kw in runs.items():
        first, post = timed(problem, fit, once, **kw)
        ess = float(np.min(post.ess_bulk))
        row = {"first_run_s": first, "time_s": post.time_s, "ess_bulk_min": ess,
               "ess_tail_min": float(np.min(post.ess_tail)), "r_hat_max": float(np.max(post.r_hat)),
               "ess_per_s": ess / post.time_s, "s_per_effective_sample": post.time_s / ess,
               "evaluations": int(post.gradient_evaluations.sum()), "divergences": int(post.divergences.sum()),
               "std": [float(s) for s in post.std], **{k: v for k, v in kw.items() if k != "sampler"}}
        out["runs"][name] = row
        print(f"{name:16s} {post.time_s:8.1f} s (first run {first:6.1f} s)  ESS bulk {ess:7.0f}  "
              f"{row['ess_per_s']:7.2f} ESS/s  {1e3 * row['s_per_effective_sample']:8.1f} ms per effective sample  "
              f"R-hat {row['r_hat_max']:.4f}  evaluations {row['evaluations']}", flush=True)
    r = out["runs"]
    out["nuts_over_random_walk_ess_per_s"] = r["nuts"]["ess_per_s"] / r["random_walk"]["ess_per_s"]
    print(f"NUTS / random walk, ESS per second: {out['nuts_over_random_walk_ess_per_s']:.2f}")
    if "nuts_vectorized" in r:
        out["vectorized_over_sequential_time"] = r["nuts_vectorized"]["time_s"] / r["nuts"]["time_s"]
        print(f"vectorized / sequential chains, time: {out['vectorized_over_sequential_time']:.2f}")
    else:
        ess = min(r["nuts"]["ess_bulk_min"], r["nuts"]["ess_tail_min"])
        out["seconds_for_1000_effective"] = 1000.0 * r["nuts"]["time_s"] / ess
        print(f"NUTS: {r['nuts']['time_s']:.0f} s with compilation for {ess:.0f} effective draws (the smaller of bulk "
              f"and tail): {out['seconds_for_1000_effective']:.0f} s per 1,000")
    print(out["machine"])
    if a.json:
        a.json.write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
