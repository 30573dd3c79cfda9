"""Coverage of the 95 % intervals of `fit_parameters` over noise seeds.

A hidden-effect case on a small frame (a cantilever of 6 elements: the
outer half's bending stiffness 20 % low, the inner half's nominal); the
measured modes are the truth model's 4 lowest at every translational sensor
with noise as the uncertainty block states it (`frequency_pct = 0.5`,
`shape_pct = 10`: standard deviations `(2 frequency_pct / 100) / sqrt(3)` on
each eigenvalue, relative, and `(shape_pct / 100) / sqrt(3)` of the largest
component on each shape component, `_distance`'s reading of the block).
`--noise gaussian` (default) draws normal errors with these standard
deviations, so that `value +- 1.96 std` is a 95 % interval if and only if the
standard deviation is right; `--noise uniform` draws the paper's uniform
errors of the same standard deviation (eqs. 11-12), for which a Gaussian
interval over-covers when few rows dominate an estimate (a sum of few
uniform errors has lighter tails than a normal one). Each seed fits
`left.EI` and `right.EI` and asks whether `value +- 1.96 std` holds the
truth. With a right standard deviation the count of hits is binomial
(n, 0.95); the script prints the fraction per parameter, the binomial 99 %
band around 0.95, and the mean chi-square against its degrees of freedom
(the whitening's own check). The baseline in the same run is the nominal
rate 0.95 itself: a standard deviation off by a factor of 2 gives a
coverage of 0.68 (too small) or 0.9999 (too large), far outside the band.

    python benchmarks/coverage.py [--seeds 200] [--noise gaussian|uniform] [--json out.json]

`tests/test_uncertainty.py::test_coverage_of_the_95_percent_interval` runs it
with 100 seeds (marked slow).
"""

from __future__ import annotations

import argparse
import json
import os
import time

# One BLAS thread: the fits are tiny, and on a loaded machine BLAS threads
# that wait for a core make each LU solve a hundred times slower.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import scipy.stats  # noqa: E402

TRUTH = {"left.EI": 0.0, "right.EI": -0.2}
N_MODES = 4
EIG_PCT, SHAPE_PCT = 1.0, 10.0


def _case():
    from jaxupdate import FrameSpec, frame_affine_model, validate_frame

    n_el = 6
    spec = validate_frame(FrameSpec(
        name="cantilever", mass="consistent",
        materials={"steel": {"E": 2.1e11, "rho": 7850.0}}, sections={"bar": {"A": 6.0e-3, "I": 7.56e-6}},
        nodes=tuple((k + 1, 2.0 * k / n_el, 0.0) for k in range(n_el + 1)),
        elements=tuple((k + 1, k + 1, k + 2, "steel", "bar") for k in range(n_el)),
        supports=((1, ("ux", "uy", "rz")),),
        subdomains={"left": (1, 2, 3), "right": (4, 5, 6)},
    ))
    return spec, frame_affine_model(spec, params=list(TRUTH))


def _gaussian_noise(frequencies_hz, shapes, eig_pct, shape_pct, rng):
    """Normal errors with the standard deviations of the paper's uniform ones (half-width / sqrt(3))."""
    lam = (2 * np.pi * np.asarray(frequencies_hz)) ** 2
    lam = lam * (1.0 + rng.normal(0.0, 1.0, lam.shape) * eig_pct / 100.0 / np.sqrt(3.0))
    scale = np.max(np.abs(shapes), axis=0, keepdims=True)
    noisy = shapes + rng.normal(0.0, 1.0, shapes.shape) * scale * shape_pct / 100.0 / np.sqrt(3.0)
    return np.sqrt(lam) / (2 * np.pi), noisy


def coverage(n_seeds: int = 200, first_seed: int = 0, level: float = 0.95, noise: str = "gaussian") -> dict:
    """Fit `TRUTH`'s parameters for `n_seeds` noise seeds; the fraction of intervals holding the truth."""
    from jaxupdate import fit_parameters, MeasuredModes, ModalProblem, modal_analysis, sensor_indices
    from jaxupdate.examples.garteur import add_noise

    spec, model = _case()
    names = list(TRUTH)
    truth = np.array([TRUTH[n] for n in names])
    modes = modal_analysis(model, truth, count=N_MODES)
    sensors = [(n, d) for n, _, _ in spec.nodes for d in ("ux", "uy") if f"{n}:{d}" in model.dof_labels]
    rows = list(sensor_indices(model, sensors))
    z = float(scipy.stats.norm.ppf(0.5 + level / 2.0))
    hits = np.zeros(len(names), dtype=int)
    chi2, dof, stds = [], None, []
    t0 = time.perf_counter()
    for seed in range(first_seed, first_seed + n_seeds):
        rng = np.random.default_rng(seed)
        draw = _gaussian_noise if noise == "gaussian" else add_noise
        f, shapes = draw(modes.elastic_frequencies_hz, modes.elastic_shapes[rows], EIG_PCT, SHAPE_PCT, rng)
        measured = MeasuredModes(sensors=tuple(sensors), frequencies_hz=f, shapes=shapes,
                                 frequency_pct=EIG_PCT / 2.0, shape_pct=SHAPE_PCT)
        res = fit_parameters(ModalProblem(model, measured), names)
        hits += np.abs(res.values - truth) <= z * res.std
        chi2.append(res.chi2)
        stds.append(res.std)
        dof = res.dof
    elapsed = time.perf_counter() - t0
    lo, hi = scipy.stats.binom.interval(0.99, n_seeds, level)
    return {
        "n_seeds": n_seeds,
        "noise": noise,
        "level": level,
        "coverage": {n: float(h) / n_seeds for n, h in zip(names, hits)},
        "band_99": [lo / n_seeds, hi / n_seeds],
        "mean_std": {n: float(s) for n, s in zip(names, np.mean(stds, axis=0))},
        "mean_chi2": float(np.mean(chi2)),
        "dof": dof,
        "time_s": elapsed,
        "time_per_fit_s": elapsed / n_seeds,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=200)
    parser.add_argument("--noise", choices=["gaussian", "uniform"], default="gaussian")
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    from jaxupdate import enable_x64

    enable_x64()
    out = coverage(args.seeds, noise=args.noise)
    lo, hi = out["band_99"]
    for n, c in out["coverage"].items():
        print(f"{n}: coverage {c:.3f} (binomial 99 % band around 0.95: [{lo:.3f}, {hi:.3f}]), "
              f"mean std {out['mean_std'][n]:.4g}; ratio to the nominal 0.95: {c / 0.95:.3f}")
    print(f"noise: {out['noise']}; mean chi-square {out['mean_chi2']:.1f} on {out['dof']} degrees of freedom; "
          f"{out['n_seeds']} fits in {out['time_s']:.1f} s ({out['time_per_fit_s']:.2f} s each)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
