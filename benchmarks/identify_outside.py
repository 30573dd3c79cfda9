"""Coverage of `identify`'s stated intervals on FRFs from an outside simulator, beside the project's own.

Outside data (`benchmarks/_outside_frf.py`, written apart from `_identify.py`):
a six-mass chain between walls, receptance by direct solution of
$(K - \\omega^2 M + i\\omega C) H = F$ per line, Rayleigh damping (2 % at modes
1 and 4, 1.6-2.4 % between), noise 2 % of |H| on each line plus 0.1 % of each
FRF's peak, excitation at mass 2, six sensors (mass 3 near a node of mode 2),
band 30-294 Hz whose top lies inside mode 5's half-power band. Cases: 0.5 Hz
lines, 0.25 Hz lines, the driving point moved to mass 3 (near nodes of modes
2 and 4), and structural (hysteretic) damping instead of Rayleigh. Own data:
`examples/three_modes.py` at 0.3 % additive and 2 % proportional noise.

Per true mode, over the seeds where it was found (within 1 %): the coverage of
the stated frequency interval f (1 +- frequency_pct/100) and of the damping
interval zeta +- sqrt(3) damping_std, against `INTERVAL_COVERAGE` with the
exact binomial 99 % band for that number of seeds; the ratio of the actual
error scatter to the stated standard deviation (RMS of error / stated std, 1
when honest); the fraction of seeds flagged unreliable. Baseline in the same
run: every mode's interval taken as stated (before the flags: "all"); after:
the intervals of the modes not flagged ("unflagged"), with their count; and
the intervals as the modes file writes them ("as written": a flagged mode's
widened by `UNRELIABLE_INFLATION`, what an updating run reads).

Run: `OPENBLAS_NUM_THREADS=1 nice -n 10 python benchmarks/identify_outside.py [--seeds 100] [--json out.json]`
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import jax
import numpy as np
import scipy.stats

jax.config.update("jax_enable_x64", True)
sys.path.insert(0, str(Path(__file__).resolve().parent))

from jaxupdate import HALF_WIDTH_SIGMAS, identify, INTERVAL_COVERAGE  # noqa: E402
from jaxupdate.examples.three_modes import DAMPING, FREQUENCIES_HZ, three_mode_frf  # noqa: E402

import _outside_frf  # noqa: E402


#: The reasons of `_identify_checks.unreliable_reasons` by their first words.
_REASONS = (("half-power band", "edge"), ("driving point near a node", "node"), ("fit residual correlated", "misfit"))


def binomial_band(n: int, p: float = INTERVAL_COVERAGE, level: float = 0.99) -> tuple[float, float]:
    """The central `level` range of the fraction of `n` Bernoulli(p) trials (exact binomial quantiles)."""
    if n == 0:
        return (float("nan"), float("nan"))
    lo, hi = scipy.stats.binom.ppf([(1 - level) / 2, (1 + level) / 2], n, p)
    return float(lo / n), float(hi / n)


def measure(make, band, f_true, zeta_true, seeds: int, max_order: int = 40) -> dict:
    """Per true mode: coverage (all found, and unflagged), scatter ratio, flag rate, over `seeds` identifications."""
    m = len(f_true)
    found = np.zeros((seeds, m), bool)
    flagged = np.zeros((seeds, m), bool)
    zf = np.full((seeds, m), np.nan)
    zd = np.full((seeds, m), np.nan)
    zw = np.full((seeds, m), np.nan)  # the error in the modes file's standard deviations (flagged ones widened)
    reasons = [dict() for _ in range(m)]
    t = time.perf_counter()
    for s in range(seeds):
        ident = identify(make(s), band, max_order=max_order)
        for j, (f, z) in enumerate(zip(f_true, zeta_true)):
            k = int(np.argmin(np.abs(ident.frequencies_hz - f)))
            if abs(ident.frequencies_hz[k] - f) > 0.01 * f:
                continue
            found[s, j] = True
            zf[s, j] = (ident.frequencies_hz[k] - f) / ident.frequency_std_hz[k]
            zd[s, j] = (ident.damping[k] - z) / ident.damping_std[k]
            flagged[s, j] = not ident.uncertainty_reliable[k]
            zw[s, j] = zf[s, j] / ident.inflation[k]
            for why in ident.unreliable_because[k]:
                key = next(name for start, name in _REASONS if why.startswith(start))
                reasons[j][key] = reasons[j].get(key, 0) + 1
    out = []
    for j in range(m):
        ok, keep = found[:, j], found[:, j] & ~flagged[:, j]

        def cov(z, sel):
            return None if not sel.any() else round(float(np.mean(np.abs(z[sel]) <= HALF_WIDTH_SIGMAS)), 3)

        def ratio(z, sel):
            return None if not sel.any() else round(float(np.sqrt(np.mean(z[sel] ** 2))), 2)

        out.append({
            "f_hz": round(float(f_true[j]), 2), "zeta": round(float(zeta_true[j]), 4),
            "found": int(ok.sum()), "flagged": int(flagged[:, j].sum()), "reasons": reasons[j],
            "all": {"n": int(ok.sum()), "band99": [round(b, 3) for b in binomial_band(int(ok.sum()))],
                    "freq_coverage": cov(zf[:, j], ok), "damping_coverage": cov(zd[:, j], ok),
                    "freq_scatter_to_stated": ratio(zf[:, j], ok), "damping_scatter_to_stated": ratio(zd[:, j], ok),
                    "freq_mean_error_in_stds": None if not ok.any() else round(float(np.mean(zf[ok, j])), 2)},
            "as_written": {"freq_coverage": cov(zw[:, j], ok), "freq_scatter_to_stated": ratio(zw[:, j], ok)},
            "unflagged": {"n": int(keep.sum()), "band99": [round(b, 3) for b in binomial_band(int(keep.sum()))],
                          "freq_coverage": cov(zf[:, j], keep), "damping_coverage": cov(zd[:, j], keep),
                          "freq_scatter_to_stated": ratio(zf[:, j], keep)},
        })
    return {"seeds": seeds, "seconds_per_identification": round((time.perf_counter() - t) / seeds, 3), "modes": out}


def cases(seeds: int) -> dict:
    f, zeta, _ = _outside_frf.normal_modes()
    f5, z5 = f[:5], zeta[:5]
    band = _outside_frf.band_hz()
    own_f, own_z = np.asarray(FREQUENCIES_HZ), np.asarray(DAMPING)
    return {
        "outside, 0.5 Hz lines": measure(lambda s: _outside_frf.outside_frf(s), band, f5, z5, seeds),
        "outside, 0.25 Hz lines": measure(lambda s: _outside_frf.outside_frf(s, df_hz=0.25), band, f5, z5, seeds),
        "outside, driven at mass 3 (near nodes of modes 2, 4)":
            measure(lambda s: _outside_frf.outside_frf(s, excitations=((3, "ux"),)), band, f5, z5, seeds),
        "outside, hysteretic damping": measure(lambda s: _outside_frf.outside_frf(s, damping="hysteretic"), band, f5,
                                               np.full(5, _outside_frf.RAYLEIGH_ZETA), seeds),
        "own, 0.3 % additive": measure(lambda s: three_mode_frf(3e-3, s), (5.0, 190.0), own_f, own_z, seeds, 24),
        "own, 2 % proportional": measure(lambda s: three_mode_frf(0.02, s, multiplicative=True), (5.0, 190.0), own_f,
                                         own_z, seeds, 24),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--json")
    args = ap.parse_args()
    out = {"machine": f"{platform.machine()}, {platform.node()}, {platform.processor() or '?'}",
           "load": open("/proc/loadavg").read().split()[:3], "nominal_coverage": round(INTERVAL_COVERAGE, 3),
           "cases": cases(args.seeds)}
    for name, c in out["cases"].items():
        print(f"## {name} ({c['seeds']} seeds, {c['seconds_per_identification']} s each)")
        for md in c["modes"]:
            a, u = md["all"], md["unflagged"]
            print(f"  {md['f_hz']:7.2f} Hz found {md['found']:3d} flagged {md['flagged']:3d} | all: f {a['freq_coverage']} "
                  f"zeta {a['damping_coverage']} band {a['band99']} scatter/stated f {a['freq_scatter_to_stated']} "
                  f"zeta {a['damping_scatter_to_stated']} mean {a['freq_mean_error_in_stds']} | unflagged n {u['n']}: "
                  f"f {u['freq_coverage']} zeta {u['damping_coverage']} band {u['band99']} | as written: f "
                  f"{md['as_written']['freq_coverage']} scatter/stated {md['as_written']['freq_scatter_to_stated']} "
                  f"{md['reasons'] or ''}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
