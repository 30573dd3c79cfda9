"""Localization on the reconstructed GARTEUR frame over many seeds: the paper's two methods, the default, chance.

Each seed draws a random perturbation (`garteur_perturbation(seed)`: 15 of the
156 sub-beams in 8 of the 33 subdomains, as in the reference paper) and the
paper's noise (`garteur_measured(seed)`: 1 % on eigenvalues, 10 % of the
largest component on shapes). The frame is a *reconstruction* of the paper's
test case (`shared/reference/garteur-frame.md`), not the paper's structure.

Per seed, on the same data:

- the test modes are paired with the nominal model by MAC (>= 0.5); the
  default hold-out rule of `update` keeps the highest quarter of the paired
  modes out of the fit (`held_out`); the rest are `used`;
- `subspace` and `fuzzy` (the paper's methods) rank 13 parameters, as the
  paper reports (`stop=False, max_params=13`; where each method's own rule
  would have stopped is recorded as `rule_keeps`). Two updated models each:
  `linear`, the paper's (nominal plus the localization's least-squares
  corrections, values below -0.9 clipped to -0.9 so that no stiffness or mass
  turns negative, the number clipped recorded), and `nonlinear`, the same 13
  parameters refitted by `correct` (Levenberg-Marquardt);
- `default` (`localize` with its defaults: stepwise selection with nonlinear
  refits and chi-square stopping), ranked on to 13 selections like the
  paper's methods (`stop=False`); its update is its own fit where its rule
  stopped (`rule_keeps` selections);
- `oracle`: exactly the truly perturbed parameters fitted (`correct`), and
  how many perturbed subdomains the data *detect*: dropping one subdomain's
  parameters from that set (the rest refitted) raises chi-square by more than
  the 99 % quantile of `chi2(1)`. It bounds what a fit-based localization can
  find in these data;
- `truth`: the perturbed structure itself against the noisy data, the noise
  floor of the frequency errors and MACs;
- `random`: 13 parameters drawn at random among the 66, exactly (hypergeometric)
  and by draws.

Counted: perturbed subdomains named (a subdomain is named when one of its
two parameters is selected) among the first 8 and the first 13 selections;
perturbed parameters among the first 13 (the paper's count: a subdomain's `A`
is perturbed when one of its area sub-beams is, `EI` when an inertia one is);
whether the first selection is a perturbed parameter; after updating, the
largest |frequency error| and the smallest MAC over the used pairs and over
the held-out pairs (modes left unpaired are counted); the time.

    python benchmarks/localization.py [--seeds 1-8] [--budget-s 900] [--workers 1] [--scheduler ADDR] [--json out.json]
    python benchmarks/localization.py --quick     # 2 seeds, paper methods, linear updates only: about a minute

`--budget-s` stops starting new seeds once that much wall time has passed.
`--workers N` runs the seeds as tasks on a local Dask cluster of N
single-threaded processes, `--scheduler ADDRESS` on a running one (the study
engine's, `jaxupdate/_study_run.py`); `benchmarks/garteur_study.toml` is the
same data as a `jaxupdate study` of the default update.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

import numpy as np

N_PARAMS, N_SUBDOMAINS, N_PERTURBED_SD = 66, 33, 8
PAPER = {
    "subspace": {"perturbed_params_in_13": 4, "first_perturbed": False, "max_freq_error_used_pct": 20.91,
                 "min_mac_used": 0.7197},
    "fuzzy": {"perturbed_params_in_13": 4, "first_perturbed": True, "max_freq_error_used_pct": 13.86,
              "min_mac_used": 0.9271},
}
CLIP = -0.9


def _setup():
    import jax

    jax.config.update("jax_enable_x64", True)


def _gain(corr, used, held):
    out = {}
    for group, modes in (("used", used), ("held_out", held)):
        rows = [r for r in corr.pairs if r["test"] in modes]
        out[group] = {
            "max_freq_error_pct": max((abs(r["frequency_error_pct"]) for r in rows), default=float("nan")),
            "min_mac": min((r["mac"] for r in rows), default=float("nan")),
            "n_unpaired": len(modes) - len(rows),
        }
    return out


def _selection_counts(selected, truth_sd, truth_p):
    sd = lambda names: {n.split(".")[0] for n in names}  # noqa: E731
    return {
        "sd_in_8": len(sd(selected[:8]) & set(truth_sd)),
        "sd_in_13": len(sd(selected[:13]) & set(truth_sd)),
        "params_in_13": len(set(selected[:13]) & set(truth_p)),
        "first_perturbed": bool(selected) and selected[0] in truth_p,
        "n_selected": len(selected),
    }


def run_seed(seed: int, methods: tuple[str, ...], nonlinear: bool = True, priors: bool = True) -> dict:
    """Every method on one seed (see the module notes); `priors=False` drops the default priors
    (`--prior none`)."""
    _setup()
    from jaxupdate import correct, correlate, default_hold_out, localize
    from jaxupdate.examples.garteur import (
        garteur_measured,
        garteur_model,
        garteur_nominal,
        garteur_perturbation,
        garteur_truth_model,
        perturbed_parameters,
        perturbed_subdomains,
    )
    from jaxupdate import LoadedModel

    from jaxupdate import Limits

    model = LoadedModel(garteur_model(), garteur_nominal(), "garteur", Limits(default_priors=priors))
    pert = garteur_perturbation(seed)
    meas = garteur_measured(seed, perturbation=pert)
    truth_sd, truth_p = perturbed_subdomains(pert), perturbed_parameters(pert)
    before = correlate(model, meas, np.zeros(model.affine.n_params))
    held = default_hold_out([r["test"] for r in before.pairs])
    used = [r["test"] for r in before.pairs if r["test"] not in held]
    data = meas.select([k for k in range(meas.n_modes) if k + 1 not in held])
    out = {"seed": seed, "perturbed_subdomains": truth_sd, "perturbed_params": truth_p, "used": used, "held_out": held,
           "unpaired_nominal": before.unpaired_test, "before": _gain(before, used, held)}
    out["truth"] = _gain(correlate(garteur_truth_model(pert), meas, np.zeros(0)), used, held)
    if "oracle" in methods:
        out["oracle"] = oracle(model, data, meas, pert, used, held)
    for method in methods:
        t0 = time.perf_counter()
        if method == "oracle":
            continue
        if method == "default":
            # ranked to 13 like the paper's methods; the update is the fit where its own rule stopped
            loc = localize(model, data, stop=False, max_params=13)
            rule_sel = list(loc.details.get("rule_selected", loc.selected))
            rule_p = np.asarray(loc.details.get("rule_p", loc.correction.p if loc.correction else np.zeros(model.affine.n_params)))
            row = {"selected": list(loc.selected), "rule_selected": rule_sel, "stop_reason": loc.stop_reason,
                   "rule_keeps": len(rule_sel), **_selection_counts(list(loc.selected), truth_sd, truth_p)}
            row["rule_sd_named"] = len({n.split(".")[0] for n in rule_sel} & set(truth_sd))
            row.update(_detectable_counts(loc, rule_sel, truth_sd, out.get("oracle", {}).get("detectable")))
            row["default"] = _gain(correlate(model, meas, rule_p), used, held)
            row["time_s"] = time.perf_counter() - t0
            out["default"] = row
            continue
        loc = localize(model, data, method, stop=False, max_params=13)
        t_loc = time.perf_counter() - t0
        row = {"selected": list(loc.selected), "rule_keeps": int(loc.details.get("stop_index", len(loc.selected))),
               **_selection_counts(list(loc.selected), truth_sd, truth_p), "time_localize_s": t_loc}
        p = np.zeros(model.affine.n_params)
        vals = np.asarray(loc.values, dtype=np.float64)
        row["n_clipped"] = int(np.sum(vals < CLIP))
        for n, v in zip(loc.selected, vals):
            p[model.affine.param_index(n)] = max(float(v), CLIP)
        row["linear"] = _gain(correlate(model, meas, p), used, held)
        if nonlinear:
            t1 = time.perf_counter()
            fit = correct(model, data, list(loc.selected))
            row["nonlinear"] = _gain(correlate(model, meas, np.asarray(fit.p)), used, held)
            row["nonlinear"]["converged"] = bool(fit.converged)
            row["time_correct_s"] = time.perf_counter() - t1
        row["time_s"] = time.perf_counter() - t0
        out[method] = row
    out["random"] = random_baseline(truth_sd, truth_p, np.random.default_rng(10_000 + seed))
    return out


def _detectable_counts(loc, rule_sel, truth_sd, detectable) -> dict:
    """The issue-12 goals: detectable perturbed subdomains named outright or as an equally good alternative
    among the first 13, alternatives per pick, and the precision where the rule stops."""
    sd = lambda name: name.split(".")[0]  # noqa: E731
    picks = list(loc.selected[:13])
    alts = [[a.name for a in loc.alternatives_of(k)] for k in range(len(picks))]
    out = {"alternatives": alts, "alts_per_pick": float(np.mean([len(a) for a in alts])) if alts else 0.0,
           "rule_precision": (sum(sd(n) in truth_sd for n in rule_sel) / len(rule_sel)) if rule_sel else float("nan"),
           "variance": getattr(loc, "variance", None)}
    if detectable is not None:
        named = {sd(n) for n in picks}
        listed = named | {sd(a) for aa in alts for a in aa}
        out.update({"det_total": len(detectable), "det_named": len(named & set(detectable)),
                    "det_named_or_alt": len(listed & set(detectable))})
    return out


def oracle(model, data, meas, pert, used, held) -> dict:
    """`garteur_oracle` (the truly perturbed parameters fitted; per-subdomain detectability) and its update."""
    from jaxupdate import correlate
    from jaxupdate.examples.garteur import garteur_oracle

    t0 = time.perf_counter()
    o = garteur_oracle(model, data, pert)
    fit = o["fit"]
    return {
        "chi2": float(fit.chi2), "dof": int(fit.dof), "chi2_q99": o["chi2_q99"], "sd_drop_chi2": o["drop"],
        "sd_detectable": len(o["detectable"]), "detectable": o["detectable"],
        "oracle": _gain(correlate(model, meas, np.asarray(fit.p)), used, held), "time_s": time.perf_counter() - t0,
    }


def random_baseline(truth_sd, truth_p, rng, k: int = 13, k8: int = 8, draws: int = 20_000) -> dict:
    """Hits of `k` parameters drawn at random among the 66: exactly and by `draws` draws.

    Exact: a perturbed subdomain is missed by `k` picks with probability
    `C(64, k) / C(66, k)` (its two parameters both left out), so the expected
    count of named perturbed subdomains is `8 (1 - C(64, k) / C(66, k))`; the
    perturbed parameters among `k` picks are hypergeometric, mean `k n_p / 66`.
    """
    n_p = len(truth_p)
    miss = lambda kk: math.comb(N_PARAMS - 2, kk) / math.comb(N_PARAMS, kk)  # noqa: E731
    exact = {
        "sd_in_8": N_PERTURBED_SD * (1 - miss(k8)),
        "sd_in_13": N_PERTURBED_SD * (1 - miss(k)),
        "params_in_13": k * n_p / N_PARAMS,
        "first_perturbed": n_p / N_PARAMS,
    }
    from jaxupdate.examples.garteur import garteur_model

    names = list(garteur_model().param_names)
    sd_of = np.array([n.split(".")[0] for n in names])
    is_sd = np.isin(sd_of, truth_sd)
    is_p = np.isin(np.array(names), truth_p)
    picks = np.argsort(rng.random((draws, N_PARAMS)), axis=1)[:, :k]
    sd_codes = np.unique(sd_of, return_inverse=True)[1]

    def named(cols):
        hit = np.zeros((draws, N_SUBDOMAINS), dtype=bool)
        np.put_along_axis(hit, sd_codes[cols], True, axis=1)
        pert_sd = np.zeros(N_SUBDOMAINS, dtype=bool)
        pert_sd[np.unique(sd_codes[is_sd])] = True
        return (hit & pert_sd[None, :]).sum(axis=1)

    drawn = {
        "sd_in_8": float(named(picks[:, :k8]).mean()),
        "sd_in_13": float(named(picks).mean()),
        "params_in_13": float(is_p[picks].sum(axis=1).mean()),
        "first_perturbed": float(is_p[picks[:, 0]].mean()),
    }
    return {"exact": exact, "drawn": drawn, "draws": draws}


def _mean(xs):
    xs = [float(x) for x in xs if x is not None and np.isfinite(float(x))]
    return float(np.mean(xs)) if xs else float("nan")


def summarize(results: list[dict], methods) -> dict:
    out = {}
    for m in methods:
        rows = [r[m] for r in results if m in r]
        if not rows:
            continue
        if m == "oracle":
            s = {"sd_detectable": _mean([r["sd_detectable"] for r in rows]), "chi2": _mean([r["chi2"] for r in rows]),
                 "chi2_q99": _mean([r["chi2_q99"] for r in rows]), "time_s": _mean([r["time_s"] for r in rows])}
        else:
            s = {k: _mean([r[k] for r in rows]) for k in ("sd_in_8", "sd_in_13", "params_in_13", "first_perturbed", "n_selected",
                                                         "rule_keeps", "time_s")}
        if m not in ("default", "oracle"):
            s["n_clipped"] = _mean([r["n_clipped"] for r in rows])
        if m == "default":
            s["rule_sd_named"] = _mean([r["rule_sd_named"] for r in rows])
            s["rule_precision"] = _mean([r["rule_precision"] for r in rows])
            s["alts_per_pick"] = _mean([r["alts_per_pick"] for r in rows])
            for k in ("det_total", "det_named", "det_named_or_alt"):
                s[k] = float(sum(r.get(k, 0) for r in rows))
        for upd in ("linear", "nonlinear", "default", "oracle"):
            got = [r[upd] for r in rows if r.get(upd)]
            if not got:
                continue
            for g in ("used", "held_out"):
                s[f"{upd}_{g}_max_freq_error_pct"] = _mean([x[g]["max_freq_error_pct"] for x in got])
                s[f"{upd}_{g}_worst_max_freq_error_pct"] = max(float(x[g]["max_freq_error_pct"]) for x in got)
                s[f"{upd}_{g}_min_mac"] = _mean([x[g]["min_mac"] for x in got])
                s[f"{upd}_{g}_unpaired"] = _mean([x[g]["n_unpaired"] for x in got])
        s["n_seeds"] = len(rows)
        out[m] = s
    rnd = [r["random"] for r in results]
    out["random"] = {kind: {k: _mean([x[kind][k] for x in rnd]) for k in rnd[0][kind]} for kind in ("exact", "drawn")}
    for key in ("before", "truth"):
        out[key] = {g: {k: _mean([r[key][g][k] for r in results]) for k in ("max_freq_error_pct", "min_mac")}
                    for g in ("used", "held_out")}
        out[key]["used"]["worst_min_mac"] = min(float(r[key]["used"]["min_mac"]) for r in results)
    return out


def _f(x, fmt="{:.2f}"):
    return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else fmt.format(x)


def print_table(summary: dict, n_seeds: int) -> None:
    cols = [("sd_in_8", "sd/8 in 8"), ("sd_in_13", "sd/8 in 13"), ("params_in_13", "params in 13"),
            ("first_perturbed", "1st pert."), ("time_s", "time s")]
    print(f"\nLocalization on the reconstructed GARTEUR frame, {n_seeds} seeds (means)")
    print(f"{'method':<22}" + "".join(f"{h:>13}" for _, h in cols))
    for m in ("subspace", "fuzzy", "default"):
        if m in summary:
            print(f"{m:<22}" + "".join(f"{_f(summary[m].get(k)):>13}" for k, _ in cols))
    for kind in ("exact", "drawn"):
        r = summary["random"][kind]
        print(f"{'random 13 (' + kind + ')':<22}" + "".join(f"{_f(r.get(k)):>13}" for k, _ in cols[:4]) + f"{'-':>13}")
    if "default" in summary:
        d = summary["default"]
        print(f"default: its own rule stops after {_f(d['rule_keeps'])} selections (mean) and names "
              f"{_f(d['rule_sd_named'])} of the 8 perturbed subdomains there (precision {_f(d['rule_precision'])})")
        if d.get("det_total"):
            print(f"default among its 13: {d['det_named']:.0f} of the {d['det_total']:.0f} detectable perturbed subdomains "
                  f"named ({100 * d['det_named'] / d['det_total']:.0f} %), {d['det_named_or_alt']:.0f} named or an "
                  f"equally good alternative ({100 * d['det_named_or_alt'] / d['det_total']:.0f} %); "
                  f"{_f(d['alts_per_pick'])} alternatives per pick")
    if "oracle" in summary:
        o = summary["oracle"]
        print(f"oracle (the truly perturbed parameters fitted): {_f(o['sd_detectable'])} of the 8 perturbed subdomains are "
              f"detectable (dropping them costs more than the chi2(1) 99 % quantile); its chi2 {_f(o['chi2'], '{:.0f}')} "
              f"against the 99 % quantile {_f(o['chi2_q99'], '{:.0f}')} (model-form error: sub-beams vs subdomains)")
    print("\nAfter updating: mean over seeds of the largest |freq error| % and of the smallest MAC (worst seed in brackets)")
    print(f"{'model':<22}{'used err%':>16}{'used MAC':>10}{'held err%':>16}{'held MAC':>10}{'unpaired u/h':>14}")
    for key, label in (("before", "initial"), ("truth", "true structure (floor)")):
        b = summary[key]
        print(f"{label:<22}{_f(b['used']['max_freq_error_pct']):>16}{_f(b['used']['min_mac'], '{:.3f}'):>10}"
              f"{_f(b['held_out']['max_freq_error_pct']):>16}{_f(b['held_out']['min_mac'], '{:.3f}'):>10}")
    for m in ("subspace", "fuzzy", "default", "oracle"):
        if m not in summary:
            continue
        s = summary[m]
        for upd in ("linear", "nonlinear", "default", "oracle"):
            key = f"{upd}_used_max_freq_error_pct"
            if key not in s:
                continue
            name = m if upd in ("default", "oracle") else f"{m} {upd}"
            print(f"{name:<22}{_f(s[key]) + ' (' + _f(s[f'{upd}_used_worst_max_freq_error_pct']) + ')':>16}"
                  f"{_f(s[f'{upd}_used_min_mac'], '{:.3f}'):>10}"
                  f"{_f(s[f'{upd}_held_out_max_freq_error_pct']) + ' (' + _f(s[f'{upd}_held_out_worst_max_freq_error_pct']) + ')':>16}"
                  f"{_f(s[f'{upd}_held_out_min_mac'], '{:.3f}'):>10}"
                  f"{_f(s[f'{upd}_used_unpaired']) + '/' + _f(s[f'{upd}_held_out_unpaired']):>14}")
    print("\nThe paper (its own structure, one case): 13 selected, 4 perturbed parameters among them for both methods;")
    print("first selection perturbed: subspace no, fuzzy yes; largest frequency error after updating 20.91 % / 13.86 %;")
    print("smallest MAC 0.720 / 0.927 (initial largest frequency error 86.8 %).")
    if "default" in summary:
        s = summary["default"]
        goal = {
            ">= 7 of 8 subdomains in 13": s["sd_in_13"] >= 7,
            "used freq error <= 1 %": s["default_used_max_freq_error_pct"] <= 1.0,
            "held-out freq error <= 3 %": s["default_held_out_max_freq_error_pct"] <= 3.0,
            "used MAC >= 0.98": s["default_used_min_mac"] >= 0.98,
        }
        print("goal for the default (on the means): " + "; ".join(f"{k}: {'met' if v else 'NOT met'}" for k, v in goal.items()))
        if s.get("det_total"):
            t = summary["truth"]["used"]
            goal12 = {
                ">= 75 % of detectable named in 13": s["det_named"] >= 0.75 * s["det_total"],
                ">= 90 % named or alternative": s["det_named_or_alt"] >= 0.90 * s["det_total"],
                "<= 2 alternatives per pick": s["alts_per_pick"] <= 2.0,
                ">= 70 % of the rule's picks perturbed": s["rule_precision"] >= 0.70,
                "used MAC within 0.005 of the truth's": s["default_used_min_mac"] >= t["min_mac"] - 0.005,
            }
            print("issue-12 goals: " + "; ".join(f"{k}: {'met' if v else 'NOT met'}" for k, v in goal12.items()))
        t = summary["truth"]["used"]
        print(f"(the true structure itself, against the same noisy data: smallest used MAC {t['min_mac']:.3f} on the mean, "
              f"{t['worst_min_mac']:.3f} on the worst seed)")


def _seeds(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b) + 1)) if b else [int(a)]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1-8", help="seeds, e.g. 1-8 or 1,3,5 (default 1-8)")
    ap.add_argument("--methods", default="subspace,fuzzy,default,oracle")
    ap.add_argument("--budget-s", type=float, default=None, help="start no new seed after this many seconds")
    ap.add_argument("--workers", type=int, default=1, help="seeds run on a local Dask cluster of this many processes")
    ap.add_argument("--scheduler", metavar="ADDRESS", help="run the seeds on a running Dask cluster")
    ap.add_argument("--no-nonlinear", action="store_true", help="skip the nonlinear refit of the paper methods' selections")
    ap.add_argument("--prior", choices=("default", "none"), default="default",
                    help="the engine's default priors (default) or none (maximum likelihood, as before v1.2's defaults)")
    ap.add_argument("--quick", action="store_true", help="2 seeds, subspace and fuzzy only, linear updates only")
    ap.add_argument("--json", metavar="FILE", help="write per-method means (and per-seed rows) as JSON")
    args = ap.parse_args(argv)
    seeds = _seeds(args.seeds)
    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    if args.quick:
        seeds, methods = seeds[:2], tuple(m for m in methods if m not in ("default", "oracle"))
        args.no_nonlinear = True
    t0 = time.perf_counter()
    results = []
    if args.workers > 1 or args.scheduler:
        # The seeds as tasks on the study engine's Dask cluster (as `jaxupdate study`), at most one
        # per worker in flight so that --budget-s can stop starting new ones.
        from distributed import Client, as_completed

        from jaxupdate import local_cluster

        cluster = None if args.scheduler else local_cluster(args.workers)
        client = Client(args.scheduler or cluster)
        try:
            slots = len(client.scheduler_info()["workers"])
            queue, pending, ac = list(seeds), {}, as_completed()

            def submit():
                while queue and len(pending) < slots and (args.budget_s is None or time.perf_counter() - t0 < args.budget_s):
                    s = queue.pop(0)
                    fut = client.submit(run_seed, s, methods, not args.no_nonlinear, args.prior != "none", pure=False, key=f"localization-seed-{s}")
                    pending[fut] = s
                    ac.add(fut)

            submit()
            for fut in ac:
                s = pending.pop(fut)
                results.append(fut.result())
                print(f"seed {s} done at {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
                submit()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    else:
        for s in seeds:
            if args.budget_s is not None and time.perf_counter() - t0 >= args.budget_s:
                break
            results.append(run_seed(s, methods, not args.no_nonlinear, args.prior != "none"))
            print(f"seed {s} done at {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    results.sort(key=lambda r: r["seed"])
    summary = summarize(results, methods)
    print_table(summary, len(results))
    wall = time.perf_counter() - t0
    print(f"\nseeds {[r['seed'] for r in results]}; wall {wall:.0f} s on {os.cpu_count()} CPUs ({platform.machine()}), "
          f"{args.workers} worker(s)")
    if args.json:
        doc = {"seeds": [r["seed"] for r in results], "methods": list(methods), "means": summary, "paper": PAPER,
               "per_seed": results, "wall_s": wall, "cpus": os.cpu_count(), "workers": args.workers}
        with open(args.json, "w") as fh:
            json.dump(doc, fh, indent=1, default=float)
    return 0


if __name__ == "__main__":
    sys.exit(main())
