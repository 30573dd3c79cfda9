"""Cost of the sensitivity matrix S against one eigensolve, on the bundled frame.

In one process, on the same model (the GARTEUR frame: 222 DOF, free-free,
66 parameters, 9 elastic modes, 40 sensors by default):

- `eigensolve_s`: one `scipy.linalg.eigh(K, M)` (dense LAPACK), the faster of
  all modes and the wanted subset (`subset_by_index`, rigid modes included);
- `fd_s`: S by central finite differences on that scipy eigensolve
  (2 eigensolves per parameter, matrices updated from the dense influence
  matrices);
- `jacfwd_eigh_s`: S by `jax.jacfwd` through `jnp.linalg.eigh` (jitted);
- `ours_s`: S by Nelson's method, from parameters to S, the modal solve
  included (`sensitivity_array`, jitted, default `solver="auto"`: on CPU the
  LAPACK subset eigensolve and banded LU on the host through
  `jax.pure_callback`, the sensor-row (adjoint) form);
- `ours_jax_s` (extra): the same with `solver="jax"` (pure JAX: full `eigh`,
  batched dense LU), the accelerator path;

after JIT warm-up, median of repeats. The fast timings (eigensolve, ours,
ours with the JAX solver) are *interleaved*, one of each per round, so that
the load of other processes falls on all of them alike. Prints each time and
its ratio to one eigensolve; `--json FILE` writes them.

    OPENBLAS_NUM_THREADS=1 python benchmarks/sensitivity.py [--repeats 100] [--json out.json]
    OPENBLAS_NUM_THREADS=1 python benchmarks/sensitivity.py --frame 3x8x6 --repeats 20   # a larger dense model

(On a loaded 2-core machine, one BLAS thread makes every timing faster and
steadier, the baseline's included.)
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import scipy.linalg  # noqa: E402

from jaxupdate import sensitivity_array, sensor_indices, sign_normalize  # noqa: E402
from jaxupdate.examples.garteur import garteur_model, garteur_sensors  # noqa: E402


def interleaved(fns: dict, repeats: int) -> dict:
    """Median time of each function, one call of each per round (after a warm-up call)."""
    for fn in fns.values():
        fn()
    times = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t0)
    return {k: statistics.median(v) for k, v in times.items()}


def median_time(fn, repeats: int) -> float:
    fn()  # warm-up (JIT compilation, caches)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modes", type=int, default=9, help="elastic modes (default 9)")
    ap.add_argument("--repeats", type=int, default=100, help="rounds of the fast timings (default 100)")
    ap.add_argument("--fd-repeats", type=int, default=3, help="repeats of the finite differences (default 3)")
    ap.add_argument("--frame", metavar="BxSxP",
                    help="instead of the bundled frame: a meshed storey frame (benchmarks/scale.py's storey_frame, "
                         "B bays, S storeys, P elements per member, 33 subdomains with A and EI) and 40 DOFs as sensors")
    ap.add_argument("--json", metavar="FILE", help="write the timings as JSON")
    args = ap.parse_args(argv)

    if args.frame:
        from scale import storey_frame

        from jaxupdate import frame_affine_model

        bays, storeys, per = (int(x) for x in args.frame.lower().split("x"))
        model = frame_affine_model(storey_frame(bays, storeys, per, n_groups=33), kinds=("A", "EI"))
        sensors = tuple(int(i) for i in np.linspace(0, model.n_dof - 1, 40).astype(int))
    else:
        model = garteur_model()
        sensors = sensor_indices(model, garteur_sensors())
    n_rigid = model.expected_rigid or 0
    modes = tuple(range(n_rigid, n_rigid + args.modes))
    top = modes[-1]
    p = jnp.zeros(model.n_params)
    K, M = (np.asarray(a) for a in model.matrices(p))
    if model.massless:
        raise SystemExit("this benchmark expects a model without massless DOFs")

    run = lambda method, solver="auto": jax.block_until_ready(
        sensitivity_array(model, p, modes, sensors, method, solver=solver)
    )
    # one eigensolve (the faster of all modes and the subset 0..top), ours, ours on the JAX solver
    fast = interleaved(
        {
            "all": lambda: scipy.linalg.eigh(K, M),
            "subset": lambda: scipy.linalg.eigh(K, M, subset_by_index=[0, top]),
            "ours": lambda: run("nelson"),
            "ours_jax": lambda: run("nelson", "jax"),
        },
        args.repeats,
    )
    t_all, t_sub, t_ours, t_ours_jax = fast["all"], fast["subset"], fast["ours"], fast["ours_jax"]
    subset = [0, top] if t_sub <= t_all else None
    eigensolve = min(t_all, t_sub)

    # finite differences on scipy
    dense = [model.influence_dense(j) for j in range(model.n_params)]
    h = 1e-4
    w = np.asarray(modes)
    s = np.asarray(sensors)

    # the continuous branch through the package's sign convention at p: each
    # perturbed eigenvector signed like the unperturbed one (on a symmetric
    # frame two mirrored components tie for the largest, and signing each
    # perturbed vector by its own largest component would flip some of them)
    phi0 = sign_normalize(scipy.linalg.eigh(K, M, subset_by_index=subset)[1])
    M_phi0 = M @ phi0

    def aligned(f):
        return f * np.where(np.sum(M_phi0 * f, axis=0) < 0, -1.0, 1.0)

    def fd():
        rows_l = np.empty((len(modes), model.n_params))
        rows_z = np.empty((len(sensors), len(modes), model.n_params))
        for j, (Kj, Mj) in enumerate(dense):
            lp, fp = scipy.linalg.eigh(K + h * Kj, M + h * Mj, subset_by_index=subset)
            lm, fm = scipy.linalg.eigh(K - h * Kj, M - h * Mj, subset_by_index=subset)
            fp, fm = aligned(fp), aligned(fm)
            rows_l[:, j] = (lp[w] - lm[w]) / (2 * h)
            rows_z[:, :, j] = (fp[np.ix_(s, w)] - fm[np.ix_(s, w)]) / (2 * h)
        return np.concatenate([rows_z.transpose(1, 0, 2).reshape(-1, model.n_params), rows_l])

    t_fd = median_time(fd, args.fd_repeats)

    t_jac = median_time(lambda: run("jacfwd"), max(5, args.repeats // 10))

    S_ours, S_jac, S_fd = np.asarray(run("nelson")), np.asarray(run("jacfwd")), fd()
    agree = float(np.max(np.abs(S_ours - S_jac)) / np.max(np.abs(S_jac)))
    agree_fd = float(np.max(np.abs(S_ours - S_fd)) / np.max(np.abs(S_jac)))

    out = {
        "eigensolve_s": eigensolve,
        "fd_s": t_fd,
        "jacfwd_eigh_s": t_jac,
        "ours_s": t_ours,
        "ours_over_eigensolve": t_ours / eigensolve,
        "ours_jax_s": t_ours_jax,
        "ours_jax_over_eigensolve": t_ours_jax / eigensolve,
        "eigensolve_variant": "subset" if subset else "all",
        "eigensolve_all_s": t_all,
        "eigensolve_subset_s": t_sub,
        "model": f"storey frame {args.frame}" if args.frame else "GARTEUR (bundled)",
        "n_dof": model.n_dof,
        "n_params": model.n_params,
        "n_modes": len(modes),
        "n_sensors": len(sensors),
        "max_rel_diff_ours_jacfwd": agree,
        "max_rel_diff_ours_fd": agree_fd,
        "openblas_num_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "load_average": os.getloadavg()[0],
        "machine": f"{platform.machine()} {platform.processor() or ''} ({jax.devices()[0].platform})".strip(),
    }
    print(
        f"model: {model.n_dof} DOF, {model.n_params} parameters, {len(modes)} modes, {len(sensors)} sensors "
        f"(S is {S_ours.shape[0]} x {S_ours.shape[1]})"
    )
    print(f"one eigensolve (scipy, {out['eigensolve_variant']}): {eigensolve * 1e3:9.3f} ms   1.0")
    for key, name in (
        ("fd_s", "S by central FD on scipy"),
        ("jacfwd_eigh_s", "S by jacfwd through eigh"),
        ("ours_s", "S by Nelson (ours)"),
        ("ours_jax_s", "S by Nelson, solver='jax'"),
    ):
        print(f"{name:35s} {out[key] * 1e3:9.3f} ms   {out[key] / eigensolve:7.1f} x eigensolve")
    print(f"max |S_ours - S_jacfwd| / max |S|: {agree:.2e};  vs FD: {agree_fd:.2e}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
    return out


if __name__ == "__main__":
    main()
