"""The `jaxupdate` command: `modes`, `correlate`, `example`.

Runs outside `jit`, enables float64, and turns every refusal into one line on
stderr (`jaxupdate: error: file: field: what is wrong`) with exit code 2 (3 for
a model the numerics cannot treat); outputs are written atomically and only
after the whole command has succeeded.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

import numpy as np

from ._errors import InputError, NumericalError
from ._tables import table


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {text!r}") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {text!r}")
    return value


def _write_json(path, data, inputs) -> None:
    from .io._atomic import atomic_write_text

    atomic_write_text(path, json.dumps(data, indent=1, allow_nan=False) + "\n", inputs)


def _check_output(path, inputs) -> None:
    """Refuse a bad output path before any work is done."""
    if path is None:
        return
    from .io._atomic import check_not_input

    check_not_input(path, inputs)
    folder = Path(path).parent
    if str(folder) and not folder.is_dir():
        raise InputError("folder does not exist", source=str(path), field="--json")


def cmd_modes(args) -> int:
    from ._modal import modal_analysis
    from .io._load import load_model

    _check_output(args.json, [args.model])
    model = load_model(args.model, params=[])
    modes = modal_analysis(model.affine, count=args.count)
    f = modes.elastic_frequencies_hz
    print(f"{args.model}: {model.affine.n_dof} DOF, {modes.n_rigid} rigid-body mode(s)")
    print(table(["mode", "frequency Hz"], [[k + 1, f"{x:.4f}"] for k, x in enumerate(f)]))
    if len(f) < args.count:
        print(f"(the model has only {len(f)} elastic modes)")
    if args.json:
        shapes = modes.elastic_shapes
        _write_json(
            args.json,
            {
                "modes": [{"frequency_hz": float(x), "shape": shapes[:, k].tolist()} for k, x in enumerate(f)],
                "dof_labels": list(model.affine.dof_labels),
                "rigid_body_modes": modes.n_rigid,
            },
            [args.model],
        )
    return 0


def _print_correlation(corr, measured) -> None:
    rows = [
        [
            f"{r['test']}-{r['model']}",
            f"{r['f_test_hz']:.2f}",
            f"{r['f_model_hz']:.2f}",
            f"{r['frequency_error_pct']:+.2f}",
            f"{r['mac']:.4f}",
            f"{r['shape_error_pct']:.2f}",
            f"{r['shape_norm_error_pct']:.2f}",
        ]
        for r in corr.pairs
    ]
    print(
        table(
            ["test-model", "f test Hz", "f model Hz", "freq err %", "MAC", "Err_ev %", "Errn_ev %"],
            rows,
            title=f"{len(corr.pairs)} of {measured.n_modes} test modes paired",
        )
    )
    for t in corr.unpaired_test:
        print(f"test mode {t} ({measured.frequencies_hz[t - 1]:.2f} Hz): no model partner with MAC >= threshold")
    if corr.pairs:
        worst = max(corr.pairs, key=lambda r: abs(r["frequency_error_pct"]))
        print(
            f"largest frequency error {abs(worst['frequency_error_pct']):.2f} % (pair {worst['test']}-{worst['model']}), "
            f"smallest MAC {min(r['mac'] for r in corr.pairs):.4f}"
        )


def cmd_correlate(args) -> int:
    from ._workflow import correlate
    from .io._load import load_model
    from .io._measured import read_modes

    inputs = [args.model, args.measured]
    _check_output(args.json, inputs)
    model = load_model(args.model, params=[])
    measured = read_modes(args.measured)
    corr = correlate(model, measured, mac_threshold=args.mac_threshold, n_model_modes=args.model_modes)
    _print_correlation(corr, measured)
    if args.json:
        _write_json(args.json, corr.to_json(measured.sensors), inputs)
    return 0


def cmd_example(args) -> int:
    from .examples.garteur import garteur_measured, garteur_nominal
    from .io._measured import write_modes_json, write_modes_uff
    from .io._model_file import write_model_file

    out = Path(args.dir)
    if out.exists() and not out.is_dir():
        raise InputError("exists and is not a folder", source=str(out), field="DIR")
    measured = garteur_measured(seed=args.seed)
    spec = garteur_nominal()
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "model": out / "garteur_model.toml",
        "measured": out / "garteur_measured.json",
        "uff": out / "garteur_measured.uff",
    }
    write_model_file(spec, paths["model"])
    write_modes_json(measured, paths["measured"])
    write_modes_uff(measured, paths["uff"])
    print("reconstruction of the reference paper's test frame (see shared/reference/garteur-frame.md)")
    for key, p in paths.items():
        print(f"wrote {p}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="jaxupdate", description="Finite-element model updating in JAX.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of internal errors")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("modes", help="natural frequencies and mode shapes of a model")
    p.add_argument("model", help="model file (.toml/.json) or matrix model (.npz/.mat)")
    p.add_argument("--count", type=_positive_int, default=10, help="number of elastic modes (default 10)")
    p.add_argument("--json", metavar="FILE", help="write machine output here")
    p.set_defaults(func=cmd_modes)

    p = sub.add_parser("correlate", help="pair model and measured modes: frequency error and MAC per pair")
    p.add_argument("model")
    p.add_argument("measured", help="modes file (.json) or Universal File (.uff/.unv, dataset 55)")
    p.add_argument("--mac-threshold", type=_fraction, default=0.5, help="smallest MAC of a pair (default 0.5)")
    p.add_argument("--model-modes", type=_positive_int, default=None, help="model modes to pair from (default: test modes + 6)")
    p.add_argument("--json", metavar="FILE")
    p.set_defaults(func=cmd_correlate)

    p = sub.add_parser("example", help="write a bundled example's model and measured files")
    p.add_argument("name", choices=["garteur"])
    p.add_argument("dir")
    p.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    p.set_defaults(func=cmd_example)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from ._config import enable_x64

    enable_x64()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            code = args.func(args)
        except InputError as exc:
            code = _fail(exc.one_line(), 2)
        except NumericalError as exc:
            code = _fail(str(exc), 3)
        except KeyboardInterrupt:
            code = _fail("interrupted", 130)
        except Exception as exc:  # noqa: BLE001 - the CLI never shows a traceback unless asked
            if args.debug:
                raise
            code = _fail(f"internal error ({type(exc).__name__}): {' '.join(str(exc).split())} (rerun with --debug)", 1)
    for w in caught:
        print(f"jaxupdate: warning: {' '.join(str(w.message).split())}", file=sys.stderr)
    return code


def _fail(message: str, code: int) -> int:
    print(f"jaxupdate: error: {message}", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
