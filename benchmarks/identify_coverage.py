"""Coverage of the stated frequency intervals of `jaxupdate identify` over noise seeds.

Known modes (30, 62, 130 Hz; damping 1, 3, 5 %), 4 sensors, one excitation at
a sensor (`jaxupdate.examples.three_modes`, the data `tests/test_identify.py`
checks the coverage on), complex Gaussian noise of a given fraction of each FRF's peak. For
each seed the modes are identified in 5-190 Hz and the true frequency is
checked against the stated interval f (1 +- frequency_pct / 100), the
half-width being sqrt(3) standard deviations (nominal coverage 0.917 for
Gaussian errors). Unkind cases: noise of 2 % of |H| on every line
(largest at the peaks), without and with the coherence that says so. At 1 % noise the 5 %-damped 130 Hz mode (its peak 100
times below the 30 Hz one) is lost in the noise and not reported. Baseline in the same run: the interval that adds the
scatter of the stable poles across model orders in quadrature (what the
issue suggested), to show why it is reported, not stated.

Run: `OPENBLAS_NUM_THREADS=1 python benchmarks/identify_coverage.py [--seeds 100] [--json out.json]`
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np

from jaxupdate import HALF_WIDTH_SIGMAS, identify, INTERVAL_COVERAGE
from jaxupdate.examples.three_modes import FREQUENCIES_HZ, three_mode_frf


def run(seeds: int, noise: float, multiplicative: bool = False, coherence: bool = False) -> dict:
    fr = np.asarray(FREQUENCIES_HZ)
    stated, with_orders, z, missed, t = [], [], [], 0, time.perf_counter()
    for seed in range(seeds):
        data = three_mode_frf(noise, seed, multiplicative=multiplicative, coherence=coherence)
        ident = identify(data, (5.0, 190.0), max_order=24)
        if ident.frequencies_hz.size != 3:
            missed += 1
            continue
        err = np.abs(ident.frequencies_hz - fr)
        stated.append(err <= HALF_WIDTH_SIGMAS * ident.frequency_std_hz)
        with_orders.append(err <= HALF_WIDTH_SIGMAS * np.hypot(ident.frequency_std_hz, ident.frequency_std_orders_hz))
        z.append((ident.frequencies_hz - fr) / ident.frequency_std_hz)
    z = np.array(z)
    return {
        "noise": noise, "multiplicative": multiplicative, "coherence": coherence, "seeds": seeds, "runs_with_a_mode_missed": missed,
        "nominal_coverage": INTERVAL_COVERAGE,
        "coverage_stated_per_mode": np.mean(stated, axis=0).round(3).tolist(),
        "coverage_with_order_scatter_per_mode": np.mean(with_orders, axis=0).round(3).tolist(),
        "std_of_normalized_error_per_mode": z.std(axis=0).round(3).tolist(),
        "mean_normalized_error_per_mode": z.mean(axis=0).round(3).tolist(),
        "seconds_per_identification": (time.perf_counter() - t) / seeds,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--json")
    args = ap.parse_args()
    out = {"machine": f"{platform.machine()}, {platform.node()}", "load": open("/proc/loadavg").read().split()[:3],
           "cases": [run(args.seeds, noise) for noise in (1e-3, 3e-3)]
           + [run(args.seeds, 0.02, True, False), run(args.seeds, 0.02, True, True)]}
    for c in out["cases"]:
        print(json.dumps(c))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
