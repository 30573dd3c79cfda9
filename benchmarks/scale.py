"""Scale: S for 10 modes x 200 parameters against one subset eigensolve, at 1e3 - 1e5 DOF.

Meshed multi-storey plane frames (`storey_frame`: `bays` bays, `storeys`
storeys, every column and beam meshed into `per_member` Euler-Bernoulli
elements, clamped at the base, consistent mass), about 1e3, 1e4 and 1e5 free
DOF, 200 parameters (`<subdomain>.EI` of 200 groups of consecutive elements),
10 modes, `--sensors` translational sensors (default 20) spread over the
height. Each size runs in a child process (so that its peak memory is its
own), building the model with `sparse_frame_affine_model` (never a dense
`n x n`), then, interleaved and after a warm-up:

- `eigensolve_s`: one subset eigensolve, `scipy.sparse.linalg.eigsh(K, 10, M,
  sigma=0)` (shift-invert Lanczos, SuperLU of `K`; the baseline);
- `ours_s`: `S` by `sensitivity_array(model, p, modes, sensors)` from `p`,
  the modal solve included (13 modes by the same shift-invert Lanczos: the
  wanted ones and the cluster window; then one SuperLU of the pinned
  `K - lambda_i M` per mode with `sensors + 1` right sides);
- `ratio`: `ours_s / eigensolve_s` (goal: <= 5 at 1e4 and 1e5 DOF);
- `peak_rss_mib`: the child's peak resident memory (`resource.getrusage`),
  model building included; `growth`: the ratio of time and memory to the
  previous size, next to the ratio of DOF.

    OPENBLAS_NUM_THREADS=1 python benchmarks/scale.py [--quick] [--repeats 3] [--json out.json]

`--quick` skips the 1e5-DOF frame.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time

SIZES = {"1e3": (5, 11, 4), "1e4": (16, 34, 4), "1e5": (52, 106, 4)}  # bays, storeys, elements per member


def storey_frame(bays: int, storeys: int, per_member: int, n_groups: int = 200, bay=6.0, height=3.5):
    """A `FrameSpec` of a meshed multi-storey frame and its `n_groups` subdomains."""
    from jaxupdate import FrameSpec

    nodes, elements, ids = [], [], {}

    def node(x, y):
        key = (round(x, 9), round(y, 9))
        if key not in ids:
            ids[key] = len(nodes) + 1
            nodes.append((ids[key], float(x), float(y)))
        return ids[key]

    def member(a, b, section):
        (xa, ya), (xb, yb) = a, b
        prev = node(xa, ya)
        for k in range(1, per_member + 1):
            t = k / per_member
            cur = node(xa + t * (xb - xa), ya + t * (yb - ya))
            elements.append((len(elements) + 1, prev, cur, "steel", section))
            prev = cur

    for s in range(storeys):
        for b in range(bays + 1):
            member((b * bay, s * height), (b * bay, (s + 1) * height), "column")
        for b in range(bays):
            member((b * bay, (s + 1) * height), ((b + 1) * bay, (s + 1) * height), "beam")
    base = [ids[(round(b * bay, 9), 0.0)] for b in range(bays + 1)]
    groups = {}
    n_el = len(elements)
    for g in range(n_groups):
        lo, hi = g * n_el // n_groups, (g + 1) * n_el // n_groups
        groups[f"g{g}"] = tuple(e[0] for e in elements[lo:hi])
    return FrameSpec(
        name=f"frame {bays}x{storeys}",
        mass="consistent",
        materials={"steel": {"E": 2.1e11, "rho": 7850.0}},
        sections={"column": {"A": 1.2e-2, "I": 2.5e-4}, "beam": {"A": 8e-3, "I": 1.5e-4}},
        nodes=tuple(nodes),
        elements=tuple(elements),
        supports=tuple((nid, ("ux", "uy", "rz")) for nid in base),
        subdomains=groups,
    )


def child(size: str, n_modes: int, n_sensors: int, repeats: int) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np
    import scipy.sparse.linalg

    from jaxupdate import sensitivity_array, sparse_frame_affine_model

    t0 = time.perf_counter()
    spec = storey_frame(*SIZES[size])
    model = sparse_frame_affine_model(spec, kinds=("EI",))
    t_build = time.perf_counter() - t0
    K, M = model.matrices_sparse()
    n = model.n_dof
    ux = [i for i, lab in enumerate(model.dof_labels) if lab.endswith(":ux")]
    sensors = tuple(int(ux[k]) for k in np.linspace(0, len(ux) - 1, n_sensors).round().astype(int))
    modes = tuple(range(n_modes))
    p = jnp.zeros(model.n_params)

    def eigensolve():
        return scipy.sparse.linalg.eigsh(K, n_modes, M, sigma=0.0, which="LM")

    def ours():
        return jax.block_until_ready(sensitivity_array(model, p, modes, sensors))

    S = np.asarray(ours())  # warm-up (compilation) and a check
    eigensolve()
    te, to = [], []
    for _ in range(repeats):
        t = time.perf_counter()
        eigensolve()
        te.append(time.perf_counter() - t)
        t = time.perf_counter()
        ours()
        to.append(time.perf_counter() - t)
    lam = eigensolve()[0]
    e, o = statistics.median(te), statistics.median(to)
    return {
        "size": size,
        "n_dof": n,
        "nnz_K": int(K.nnz),
        "n_params": model.n_params,
        "n_modes": n_modes,
        "n_sensors": n_sensors,
        "build_s": t_build,
        "eigensolve_s": e,
        "ours_s": o,
        "ratio": o / e,
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "S_shape": list(S.shape),
        "S_finite": bool(np.all(np.isfinite(S))),
        "lowest_hz": float(np.sqrt(max(np.min(lam), 0.0)) / (2 * np.pi)),
    }


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip the 1e5-DOF frame")
    ap.add_argument("--repeats", type=int, default=3, help="repeats per size (default 3)")
    ap.add_argument("--modes", type=int, default=10)
    ap.add_argument("--sensors", type=int, default=20)
    ap.add_argument("--json", metavar="FILE")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child, args.modes, args.sensors, args.repeats)))
        return {}
    sizes = ["1e3", "1e4"] + ([] if args.quick else ["1e5"])
    rows = []
    for size in sizes:
        cmd = [sys.executable, __file__, "--child", size, "--repeats", str(args.repeats),
               "--modes", str(args.modes), "--sensors", str(args.sensors)]
        out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.strip().splitlines()[-1]
        r = json.loads(out)
        if rows:
            prev = rows[-1]
            r["growth"] = {
                "dof": r["n_dof"] / prev["n_dof"],
                "eigensolve": r["eigensolve_s"] / prev["eigensolve_s"],
                "ours": r["ours_s"] / prev["ours_s"],
                "peak_rss": r["peak_rss_mib"] / prev["peak_rss_mib"],
            }
        rows.append(r)
        g = r.get("growth")
        print(
            f"{r['n_dof']:7d} DOF: eigsh {r['eigensolve_s']:8.3f} s   S (ours) {r['ours_s']:8.3f} s   "
            f"ratio {r['ratio']:5.2f}   peak RSS {r['peak_rss_mib']:7.0f} MiB"
            + (f"   growth: DOF x{g['dof']:.1f}, eigsh x{g['eigensolve']:.1f}, ours x{g['ours']:.1f}, "
               f"RSS x{g['peak_rss']:.2f}" if g else ""),
            flush=True,
        )
    out = {
        "sizes": rows,
        "openblas_num_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "load_average": os.getloadavg()[0],
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
    }
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
    return out


if __name__ == "__main__":
    main()
