"""The main job end to end: `jaxupdate update` in a fresh process, split by stage.

Cases (each with one hidden column stiffness loss, whole members as
subdomains, the default candidates `EA,EI,rhoA,mass,spring` unless said):

- `demo`: the bundled GARTEUR frame with `make demo`'s options (`--params A,EI`, 66 candidates);
- `1e3`: a meshed 3-bay, 10-storey plane frame, about 1,000 DOF;
- `1e4`: a meshed 10-bay, 30-storey plane frame, about 10,000 DOF (the sparse path);
- `bridge`: the footbridge size of issue 31 as a commercial code exports it: a
  matrix model (`.mat`) of a three-span deck, 993 DOF with a lumped mass (its
  331 rotations massless), 17 candidates: 13 deck slabs (each slab's whole
  element stiffness, so `K0` is their sum plus the bearings) and 4 bearing
  springs (vertical, at the span ends); a hidden -30 % on `slab5.k`.

Each case runs `python -m jaxupdate update ...` as a child process through a
small driver (this file with `--child`) that counts, inside the child, the
eigensolves and pinned factorizations (`_host.DenseProblem`,
`_sparse.SparseProblem`) and the XLA compilation time (JAX's monitoring
events), and timestamps the stage lines on stderr. Wall time is split into
start-up and imports, compilation, correlation, localization, correction and
report. The baseline is one subset eigensolve of the same model (the lowest
`n_test + 6` modes), timed in the parent process; the ratio is whole / one
eigensolve. The check: the hidden member is the first one named, so that
speed is never bought with a wrong answer.

Each case runs twice (`--settings plain,tuned`): `plain` as users run the
command, with no thread variable in the environment (the command then
chooses its own BLAS threads, `cli/_threads.py`), and `tuned` with
`OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1`, the setting this benchmark was
once documented to need; the ratio plain / tuned is printed per case.

    python benchmarks/update.py --cases demo,1e3 --json out.json

Reports the peak resident memory of the child (`ru_maxrss`).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


# ---------------------------------------------------------------------------
# The child: run the CLI with counters
# ---------------------------------------------------------------------------


def child(stats_path: str, argv: list[str]) -> int:
    t_start = time.perf_counter()
    import jax

    compile_s = [0.0]

    def on_duration(event, duration, **kw):
        if event.endswith("backend_compile_duration") or event.endswith("compile_time_duration"):
            compile_s[0] += duration

    jax.monitoring.register_event_duration_secs_listener(on_duration)
    # Instrumentation, not use: the counts wrap the host solvers' private classes.
    from jaxupdate.linalg import _host
    from jaxupdate.model import _sparse
    from jaxupdate.cli import main

    counts = {"eigensolves": 0, "pinned_factorizations": 0}

    def counted(cls, name, key, per_call):
        fn = getattr(cls, name)

        def wrapper(self, *a, **k):
            counts[key] += per_call(a)
            return fn(self, *a, **k)

        setattr(cls, name, wrapper)

    for cls in (_host.DenseProblem, _sparse.SparseProblem):
        counted(cls, "eigs", "eigensolves", lambda a: 1)
        counted(cls, "solve_pinned", "pinned_factorizations", lambda a: len(a[0]))
    t_imported = time.perf_counter()
    code = main(argv)
    t_end = time.perf_counter()
    Path(stats_path).write_text(json.dumps({
        "code": code, "imports_s": t_imported - t_start, "run_s": t_end - t_imported, "compile_s": compile_s[0],
        **counts, "maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }))
    return code


# ---------------------------------------------------------------------------
# The cases
# ---------------------------------------------------------------------------


def storey_frame(bays: int, storeys: int, per_member: int, bay=6.0, height=3.5):
    """A meshed plane storey frame; each column and beam is one subdomain (`C<s>_<c>`, `B<s>_<b>`)."""
    from jaxupdate import FrameSpec, validate_frame

    nodes, elements, ids, subdomains = [], [], {}, {}

    def node(x, y):
        key = (round(x, 9), round(y, 9))
        if key not in ids:
            ids[key] = len(nodes) + 1
            nodes.append((ids[key], float(x), float(y)))
        return ids[key]

    def member(name, a, b, section):
        (xa, ya), (xb, yb) = a, b
        prev, els = node(xa, ya), []
        for k in range(1, per_member + 1):
            t = k / per_member
            cur = node(xa + t * (xb - xa), ya + t * (yb - ya))
            elements.append((len(elements) + 1, prev, cur, "steel", section))
            els.append(len(elements))
            prev = cur
        subdomains[name] = tuple(els)

    for s in range(storeys):
        for c in range(bays + 1):
            member(f"C{s + 1}_{c + 1}", (c * bay, s * height), (c * bay, (s + 1) * height), "column")
        for b in range(bays):
            member(f"B{s + 1}_{b + 1}", (b * bay, (s + 1) * height), ((b + 1) * bay, (s + 1) * height), "beam")
    base = [ids[(round(c * bay, 9), 0.0)] for c in range(bays + 1)]
    return validate_frame(FrameSpec(
        name=f"storey frame {bays}x{storeys}", mass="consistent",
        materials={"steel": {"E": 2.1e11, "rho": 7850.0}},
        sections={"column": {"A": 1.2e-2, "I": 2.5e-4}, "beam": {"A": 8e-3, "I": 1.5e-4}},
        nodes=tuple(nodes), elements=tuple(elements),
        supports=tuple((nid, ("ux", "uy", "rz")) for nid in base), subdomains=subdomains,
    ))


#: `loss` of the hidden column's EI, the noise half-widths `eig_pct` (frequencies) and `shape_pct` (shapes),
#: stated as they are. The 1e4 case's single column among 330 needs a larger loss and a better test to be
#: detectable at all (with -0.35 and 0.2 % the nominal model's chi-square was 270 on 720 dof: nothing to find).
CASES = {
    "demo": None,
    "1e3": dict(bays=3, storeys=10, per=5, hidden="C1_2.EI", n_modes=8, loss=-0.35, f_pct=0.2, z_pct=2.0),
    "1e4": dict(bays=10, storeys=30, per=6, hidden="C1_6.EI", n_modes=8, loss=-0.6, f_pct=0.02, z_pct=1.0),
    "bridge": None,
}


#: The bridge case: elements, span length (m), slabs, bearing stiffness (N/m), hidden change, modes, noise.
BRIDGE = dict(n_el=330, span=33.0, slabs=13, k_bearing=2e9, hidden="slab5.k", loss=-0.3, n_modes=6, f_pct=0.2,
              z_pct=2.0)


def write_bridge(folder: Path):
    """The bridge case's matrix model and measured modes (module notes): `(model, measured)`."""
    import numpy as np
    import scipy.sparse as sp

    from jaxupdate import FrameSpec, MeasuredModes, modal_analysis, validate_frame
    from jaxupdate.io import load_model, read_matrix_model, write_matrix_model, write_model_file, write_modes_json

    c = BRIDGE
    n_el, length = c["n_el"], 3 * c["span"]
    nodes = tuple((k + 1, length * k / n_el, 0.0) for k in range(n_el + 1))
    per = -(-n_el // c["slabs"])
    groups = [tuple(range(s * per + 1, min((s + 1) * per, n_el) + 1)) for s in range(c["slabs"])]
    spec = validate_frame(FrameSpec(
        name="bridge deck", mass="lumped", materials={"c": {"E": 3.5e10, "rho": 2500.0}},
        sections={"deck": {"A": 0.8, "I": 0.05}}, nodes=nodes,
        elements=tuple((k + 1, k + 1, k + 2, "c", "deck") for k in range(n_el)),
        supports=((1, ("ux",)),), subdomains={f"slab{s + 1}": g for s, g in enumerate(groups)}))
    write_model_file(spec, folder / "deck.toml")
    frame = load_model(folder / "deck.toml", kinds=("EA", "EI")).affine
    K_deck, M0 = frame.matrices_sparse()
    Kj = [frame.influence_sparse(frame.param_index(f"slab{s + 1}.EA"))[0]
          + frame.influence_sparse(frame.param_index(f"slab{s + 1}.EI"))[0] for s in range(c["slabs"])]
    bearings = [1, n_el // 3 + 1, 2 * n_el // 3 + 1, n_el + 1]
    for b in bearings:
        j = frame.dof_index(f"{b}:uy")
        Kj.append(sp.csr_matrix(([c["k_bearing"]], ([j], [j])), shape=K_deck.shape))
    K0 = K_deck + sum(Kj[c["slabs"]:])
    names = [f"slab{s + 1}.k" for s in range(c["slabs"])] + [f"bearing{b}.k" for b in range(1, 5)]
    model_path = folder / "bridge.mat"
    write_matrix_model(model_path, K0, M0, Kj, [sp.csr_matrix(K0.shape) for _ in names], names, frame.dof_labels)
    model = read_matrix_model(model_path)
    p = np.array([c["loss"] if n == c["hidden"] else 0.0 for n in names])
    modes = modal_analysis(model, p, count=c["n_modes"])
    sensors = [(n, "uy") for n in range(6, n_el, 11) if n not in bearings]
    rows = [frame.dof_index(f"{n}:{d}") for n, d in sensors]
    rng = np.random.default_rng(1)
    f = modes.elastic_frequencies_hz * (1.0 + c["f_pct"] / 100 * rng.uniform(-1, 1, c["n_modes"]))
    z = modes.elastic_shapes[rows]
    z = z + c["z_pct"] / 100 * np.max(np.abs(z), axis=0) * rng.uniform(-1, 1, z.shape)
    measured = folder / "measured.json"
    write_modes_json(MeasuredModes(sensors=tuple(sensors), frequencies_hz=f, shapes=z, frequency_pct=c["f_pct"],
                                   shape_pct=c["z_pct"]), measured)
    return model_path, measured


def write_case(name: str, folder: Path):
    """Model and measured files of a case; returns `(model, measured, extra CLI args, hidden parameter)`."""
    import numpy as np

    from jaxupdate import MeasuredModes, modal_analysis, sensor_indices
    from jaxupdate.examples import garteur_measured, garteur_nominal
    from jaxupdate.io import load_model, write_model_file, write_modes_json

    model, measured = folder / "model.toml", folder / "measured.json"
    if name == "demo":
        write_model_file(garteur_nominal(), model)
        write_modes_json(garteur_measured(seed=0), measured)
        return model, measured, ["--params", "A,EI"], None
    if name == "bridge":
        model, measured = write_bridge(folder)
        return model, measured, [], BRIDGE["hidden"]
    c = CASES[name]
    spec = storey_frame(c["bays"], c["storeys"], c["per"])
    write_model_file(spec, model)
    truth = load_model(model, params=[c["hidden"]])
    modes = modal_analysis(truth.affine, np.array([c["loss"]]), count=c["n_modes"])
    # three translational accelerometers per floor (both horizontal ends and the middle, ux) plus uy at mid-beams
    height, bay = 3.5, 6.0
    xs = {node[1] for node in spec.nodes}
    width = max(xs)
    at = {(round(x, 6), round(y, 6)): nid for nid, x, y in spec.nodes}
    sensors = []
    for s in range(1, c["storeys"] + 1):
        y = round(s * height, 6)
        for x in (0.0, round(width / 2 - (width / 2) % bay, 6), round(width, 6)):
            sensors.append((at[(x, y)], "ux"))
        sensors.append((at[(round(bay * (c["per"] // 2) / c["per"], 6), y)], "uy"))  # a node inside the first beam
    rows = list(sensor_indices(truth.affine, sensors))
    rng = np.random.default_rng(1)
    f = modes.elastic_frequencies_hz * (1.0 + c["f_pct"] / 100 * rng.uniform(-1, 1, modes.elastic_frequencies_hz.size))
    z = modes.elastic_shapes[rows]
    z = z + c["z_pct"] / 100 * np.max(np.abs(z), axis=0) * rng.uniform(-1, 1, z.shape)
    write_modes_json(MeasuredModes(sensors=tuple(sensors), frequencies_hz=f, shapes=z, frequency_pct=c["f_pct"],
                                   shape_pct=c["z_pct"]), measured)
    return model, measured, [], c["hidden"]


def eigensolve_time(model_path: Path, n_modes: int, extra=(), repeats: int = 5) -> tuple[float, int, int]:
    """Median time of one subset eigensolve of the nominal model (the baseline), its DOFs and candidates."""
    import numpy as np

    from jaxupdate import modal_analysis
    from jaxupdate.io import load_model

    loaded = load_model(model_path, kinds=tuple(extra[1].split(",")) if extra else ("EA", "EI", "rhoA", "mass", "spring"))
    p = np.zeros(loaded.affine.n_params)
    modal_analysis(loaded.affine, p, count=n_modes)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        modal_analysis(loaded.affine, p, count=n_modes)
        times.append(time.perf_counter() - t)
    return float(np.median(times)), loaded.affine.n_dof, loaded.affine.n_params


STAGES = (("correlating the initial", "correlation"), ("localizing", "localization"), ("correcting", "correction"),
          ("correlating the updated", "correlation"), ("writing the report", "report"))


#: The thread variables a user may set; `plain` removes them all, `tuned` sets BLAS and OpenMP to one thread.
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS", "XLA_FLAGS")
SETTINGS = {"plain": {}, "tuned": {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}}


def run_case(name: str, setting: str = "plain") -> dict:
    folder = Path(tempfile.mkdtemp(prefix=f"jaxupdate-bench-{name}-{setting}-"))
    model, measured, extra, hidden = write_case(name, folder)
    stats = folder / "stats.json"
    suffix = model.suffix if model.suffix in (".mat", ".npz") else ".toml"  # a matrix model is written as one
    argv = ["update", str(model), str(measured), *extra, "--out", str(folder / f"updated{suffix}"),
            "--json", str(folder / "update.json"), "--report", str(folder / "report")]
    env = {k: v for k, v in os.environ.items() if k not in THREAD_VARIABLES} | SETTINGS[setting]
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, __file__, "--child", str(stats), *argv], stderr=subprocess.PIPE,
                            stdout=subprocess.DEVNULL, text=True, env=env)
    marks = []
    for line in proc.stderr:
        marks.append((time.perf_counter() - t0, line.strip()))
    proc.wait()
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{name}: jaxupdate update failed:\n" + "\n".join(m for _, m in marks[-5:]))
    s = json.loads(stats.read_text())
    split = {"startup_imports": None, "correlation": 0.0, "localization": 0.0, "correction": 0.0, "report": 0.0}
    stage_marks = [(t, label) for t, line in marks for key, label in STAGES if line.startswith(f"jaxupdate: {key}")]
    if stage_marks:
        split["startup_imports"] = stage_marks[0][0]
        for (t, label), (t_next, _) in zip(stage_marks, stage_marks[1:] + [(wall, None)]):
            split[label] += t_next - t
    doc = json.loads((folder / "update.json").read_text())
    first = doc["selected"][0]["name"] if doc["selected"] else None
    n_test = len(json.loads(measured.read_text())["modes"])
    t_eig, n_dof, n_par = eigensolve_time(model, n_test + 6, extra)
    out = {
        "case": name, "setting": setting, "dof": n_dof, "candidates": n_par, "wall_s": wall, "compile_s": s["compile_s"],
        "stages_s": split, "eigensolves": s["eigensolves"], "pinned_factorizations": s["pinned_factorizations"],
        "one_eigensolve_s": t_eig, "ratio_to_one_eigensolve": wall / t_eig, "peak_memory_mb": s["maxrss_mb"],
        "first_named": first, "hidden": hidden, "selected": [r["name"] for r in doc["selected"]],
    }
    if hidden is not None:
        out["named_first"] = first == hidden
    return out


def _line(r: dict) -> str:
    st = r["stages_s"]
    return (f"{r['case']} [{r['setting']}]: {r['dof']} DOF, {r['candidates']} candidates: {r['wall_s']:.1f} s "
            f"(start-up {st['startup_imports'] or 0:.1f}, compile {r['compile_s']:.1f}, correlation "
            f"{st['correlation']:.1f}, localization {st['localization']:.1f}, correction {st['correction']:.1f}, "
            f"report {st['report']:.1f}); {r['eigensolves']} eigensolves, {r['pinned_factorizations']} "
            f"factorizations; one eigensolve {1e3 * r['one_eigensolve_s']:.1f} ms: ratio "
            f"{r['ratio_to_one_eigensolve']:.0f} x; peak {r['peak_memory_mb']:.0f} MB; first named "
            f"{r['first_named']}" + ("" if r["hidden"] is None else f" (hidden {r['hidden']}: "
                                       f"{'ok' if r['named_first'] else 'WRONG'})"))


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", default="demo,1e3,1e4")
    ap.add_argument("--settings", default="plain,tuned", help="plain (no thread variable set), tuned (one BLAS thread)")
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)
    from jaxupdate import enable_x64

    enable_x64()
    results = []
    for name in args.cases.split(","):
        walls = {}
        for setting in args.settings.split(","):
            r = run_case(name, setting)
            results.append(r)
            walls[setting] = r["wall_s"]
            print(_line(r), flush=True)
        if {"plain", "tuned"} <= set(walls):
            print(f"{name}: plain / tuned = {walls['plain'] / walls['tuned']:.2f}", flush=True)
    print(f"load average {os.getloadavg()[0]:.1f}; {os.cpu_count()} CPUs")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    return results


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[1] == "--child":
        sys.exit(child(sys.argv[2], sys.argv[3:]))
    main()
