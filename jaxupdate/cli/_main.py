"""The `jaxupdate` command: `modes`, `identify`, `correlate`, `localize`, `update`, `convert`, `example`.

Runs outside `jit`, enables float64, and turns every refusal into one line on
stderr (`jaxupdate: error: file: field: what is wrong`) with exit code 2 (3 for
a model the numerics cannot treat); outputs are written atomically and only
after the whole command has succeeded.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

from ..base._constants import EXTRA_MODES, MAC_THRESHOLD
from ._common import QUIET, check_output, fraction_arg, open_fraction_arg, positive_int, progress, seed_arg, write_json
from ._print import print_correlation, print_update
from ._threads import choose_threads
from ..base._errors import InputError, NumericalError
from ..model._assembly import DEFAULT_KINDS as _DEFAULT_KINDS
from ..base._tables import table


def cmd_modes(args) -> int:
    from ..modal._analysis import modal_analysis
    from ..io._load import load_model

    check_output(args.json, [args.model])
    model = load_model(args.model, params=[], ignore_cards=args.ignore_cards, groups=args.groups)
    modes = modal_analysis(model.affine, count=args.count)
    f = modes.elastic_frequencies_hz
    n_mass = model.affine.n_dof - len(model.affine.massless)
    extra = f" ({n_mass} with mass)" if n_mass != model.affine.n_dof else ""
    fs = modes.suspension_frequencies_hz
    susp = f", {len(fs)} suspension mode(s)" if len(fs) else ""
    print(f"{args.model}: {model.affine.n_dof} DOF{extra}, {modes.n_rigid} rigid-body mode(s){susp}")
    rows = [[f"S{k + 1}", f"{x:.4f}", "suspension"] for k, x in enumerate(fs)]
    rows += [[k + 1, f"{x:.4f}", "elastic"] for k, x in enumerate(f)]
    print(table(["mode", "frequency Hz", "kind"], rows) if len(fs) else
          table(["mode", "frequency Hz"], [r[:2] for r in rows]))
    if len(fs):
        print("(S: suspension modes, the structure moving as a rigid body on its springs; left out of the pairing)")
    if len(f) < args.count:
        print(f"(the model has only {len(f)} elastic modes)")
    if args.json:
        shapes, s_shapes = modes.elastic_shapes, modes.suspension_shapes
        write_json(
            args.json,
            {
                "modes": [{"frequency_hz": float(x), "shape": shapes[:, k].tolist()} for k, x in enumerate(f)],
                "dof_labels": list(model.affine.dof_labels),
                "rigid_body_modes": modes.n_rigid,
                "suspension_modes": [{"frequency_hz": float(x), "shape": s_shapes[:, k].tolist()}
                                     for k, x in enumerate(fs)],
            },
            [args.model],
        )
    return 0


def _frequencies(text: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a comma list of frequencies in Hz, got {text!r}") from None
    if not values or any(not np.isfinite(v) or v <= 0 for v in values):
        raise argparse.ArgumentTypeError(f"expected positive frequencies in Hz, got {text!r}")
    return values


def _read_measured(args):
    """MEASURED as modes: a modes file, or FRFs identified first (`io._frf.read_measured`)."""
    from ..report._frf_report import identification_table
    from ..io._frf import read_measured

    loaded = read_measured(args.measured, band=getattr(args, "band", None), pick=getattr(args, "pick", None))
    if loaded.identified is not None:
        print(identification_table(loaded.identified))
        for line in loaded.identified.warnings:
            warnings.warn(line, UserWarning, stacklevel=2)
        print()
    return loaded


def cmd_identify(args) -> int:
    from ..report._frf_report import draw_stabilization
    from ..io._atomic import atomic_path
    from ..io._modes_json import write_modes_json

    inputs = [args.frf]
    if Path(args.out).suffix.lower() != ".json":
        raise InputError("the modes file must end in .json", source=str(args.out), field="--out")
    check_output(args.out, inputs)
    png = Path(args.out).with_suffix(".stabilization.png")
    check_output(png, inputs)
    args.measured = args.frf
    loaded = _read_measured(args)
    if loaded.identified is None:
        raise InputError("holds modes, not FRFs (dataset 58 or a jaxupdate.frf/1 .npz)", source=str(args.frf))
    with atomic_path(png, inputs) as tmp:
        draw_stabilization(tmp.with_suffix(".png"), loaded.identified, loaded.frf)
        tmp.with_suffix(".png").replace(tmp)
    try:
        write_modes_json(loaded.modes, args.out, loaded.identified.identification_json(png.name), inputs)
    except BaseException:
        png.unlink(missing_ok=True)
        raise
    print(f"modes: {args.out}")
    print(f"stabilization diagram: {png}")
    return 0


def cmd_correlate(args) -> int:
    from ..correlation._correlate import correlate
    from ..io._load import load_model

    inputs = [args.model, args.measured]
    check_output(args.json, inputs)
    model = load_model(args.model, params=[], ignore_cards=args.ignore_cards, groups=args.groups)
    measured = _read_measured(args).modes
    corr = correlate(model, measured, mac_threshold=args.mac_threshold, n_model_modes=args.model_modes,
                     freq_window=args.freq_window)
    print_correlation(corr, measured)
    if args.json:
        write_json(args.json, corr.to_json(measured.sensors), inputs)
    return 0


def _window(text: str):
    """`--freq-window PCT`: the relative frequency window of a pair in percent, or `off`."""
    if text.strip().lower() == "off":
        return None
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not v > 0.0:
        raise argparse.ArgumentTypeError(f"expected a positive percentage or 'off', got {text!r}")
    return v / 100.0


def _kinds(text):
    if text is None:
        return None
    kinds = [k.strip() for k in text.split(",") if k.strip()]
    if not kinds:
        # An empty list is no request for the defaults: say so instead of guessing.
        raise InputError(f"expected a comma list of parameter kinds, got {text[:60]!r}", source="argument",
                         field="--params")
    return kinds


def _rules(text: str, form: str, numbers: str, parse, check) -> tuple:
    """A comma list of `KEY=VALUE` (`form`, e.g. `KEY=LO:HI`) as the rules `check(key, *parse(value), fail)`
    gives; `parse` returns `None` for a value not of the form and raises `ValueError` for `numbers` that are not."""

    def fail(message):
        raise argparse.ArgumentTypeError(message)

    rules = []
    for item in (x.strip() for x in text.split(",")):
        if not item:
            continue
        key, eq, value = item.partition("=")
        try:
            args = parse(value) if eq else None
        except ValueError:
            fail(f"expected {numbers} in {form}, got {item!r}")
        if args is None:
            fail(f"expected {form}, got {item!r}")
        rules.append(check(key.strip(), *args, fail))
    return tuple(rules)


def _bounds(text):
    """`--bounds KEY=LO:HI,...` as bound rules (`model/_limits.py`); an empty end is open."""
    import math

    from ..model._limits import check_bound

    def parse(value):
        lo, colon, hi = value.partition(":")
        if not colon:
            return None
        return (float(lo) if lo.strip() else -math.inf, float(hi) if hi.strip() else math.inf)

    rules = _rules(text, "KEY=LO:HI", "numbers", parse, check_bound)
    if not rules:
        raise argparse.ArgumentTypeError(f"expected KEY=LO:HI,..., got {text!r}")
    return rules


def _priors(text):
    """`--prior KEY=STD,...` as prior rules (`model/_limits.py`), or `None` for `none`."""
    from ..model._limits import check_prior

    if text.strip().lower() == "none":
        return None
    rules = _rules(text, "KEY=STD", "a number", lambda value: (float(value),), check_prior)
    if not rules:
        raise argparse.ArgumentTypeError(f"expected KEY=STD,... or 'none', got {text!r}")
    return rules


def _warn_unmatched_bounds(model) -> None:
    from ..correlation._distance import param_kind

    names = model.affine.param_names
    for key in model.limits.unmatched(names, [param_kind(n) for n in names]):
        warnings.warn(f"bounds/priors: {key!r} matches no candidate parameter (its rule is not used)", stacklevel=2)


def _hold_out(text):
    if text is None:
        return None
    if text.strip().lower() == "none":
        return []
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a comma list of test mode numbers or 'none', got {text!r}") from None


def cmd_localize(args) -> int:
    from ..updating._localization import localize
    from ..updating._update import checked_channels, localize_hold_out
    from ..io._load import load_model

    inputs = [args.model, args.measured]
    check_output(args.json, inputs)
    model = load_model(args.model, kinds=_kinds(args.params) or _DEFAULT_KINDS, ignore_cards=args.ignore_cards,
                       groups=args.groups, bounds=args.bounds, priors=args.prior)
    _warn_unmatched_bounds(model)
    measured = _read_measured(args).modes
    measured, channels, _ = checked_channels(model, measured, args.keep_sensors, args.mac_threshold, args.freq_window)
    held = localize_hold_out(args.hold_out, measured)
    data = measured.select([k for k in range(measured.n_modes) if k + 1 not in held]) if held else measured
    progress(f"localizing ({args.method}) among {model.affine.n_params} candidates")
    result = localize(model, data, args.method, tol=args.tol, max_params=args.max_params, mac_threshold=args.mac_threshold,
                      freq_window=args.freq_window)
    print(result.format_table())
    for f in channels.faults:
        print(f"channel check: {f.reason()}: {'kept' if args.keep_sensors else 'held out of the ranking'}")
    if held:
        print(f"held out test modes: {', '.join(str(k) for k in held)}")
    if args.json:
        held_sensors = [] if args.keep_sensors else [f.to_json() for f in channels.faults]
        write_json(args.json, {**result.to_json(), "held_out_test_modes": held, "held_out_sensors": held_sensors,
                               "channel_check": {**channels.to_json(), "held_out": not args.keep_sensors}}, inputs)
    return 0


def _check_updated_path(path, model_path, inputs) -> None:
    from ..io._nastran import DECK_SUFFIXES

    check_output(path, inputs, "--out")
    deck = Path(model_path).suffix.lower() in DECK_SUFFIXES
    frame = deck or Path(model_path).suffix.lower() in (".toml", ".json")
    ok = (".toml", ".json") + (DECK_SUFFIXES if deck else ()) if frame else (".npz", ".mat")
    if Path(path).suffix.lower() not in ok:
        raise InputError(
            f"the updated {'model file' if frame else 'matrix model'} must end in {' or '.join(ok)}",
            source=str(path),
            field="--out",
        )


def _write_updated(result, path, inputs, ignore_cards=(), groups=None) -> None:
    from ..model._updated import updated_matrices, updated_spec
    from ..io._matrix_model import write_matrix_model
    from ..io._model_file import write_model_file
    from ..io._nastran import DECK_SUFFIXES

    c = result.correction
    if Path(path).suffix.lower() in DECK_SUFFIXES:
        from ..io._nastran_write import write_updated_deck

        write_updated_deck(result.model.source, c.names, c.values, path, inputs, ignore_cards, groups)
        return
    if result.model.spec is not None:
        write_model_file(updated_spec(result.model.spec, c.names, c.values), path, inputs)
        return
    affine = result.model.affine
    K, M, Kj, Mj = updated_matrices(affine, result.p, parts=result.model.limits.parts)
    write_matrix_model(path, K, M, Kj, Mj, affine.param_names, affine.dof_labels, inputs)


def _deck_notes(args) -> list[str] | None:
    from ..io._nastran import DECK_SUFFIXES, deck_summary, read_deck

    if Path(args.model).suffix.lower() not in DECK_SUFFIXES:
        return None
    return deck_summary(read_deck(args.model, args.ignore_cards, args.groups), str(args.model))


def _posterior_options(args) -> dict | None:
    """`update`'s `posterior` argument from `--posterior` and its options (`None` without it)."""
    if not (args.posterior or args.posterior_npz):
        return None
    return {"draws": args.posterior_draws, "chains": args.posterior_chains, "warmup": args.posterior_warmup,
            "seed": args.posterior_seed}


def cmd_update(args) -> int:
    from ..updating._update import update
    from ..io._load import load_model
    from ..io._matrix_model import check_matrix_output

    inputs = [args.model, args.measured]
    _check_updated_path(args.out, args.model, inputs)
    if args.posterior_npz:
        check_output(args.posterior_npz, inputs + [args.out], "--posterior-npz")
    if args.report:
        from ..report._report import check_report_folder

        check_report_folder(args.report)  # before any work: a user's own folder is refused at once
    check_output(args.json, inputs + [args.out])
    model = load_model(args.model, kinds=_kinds(args.params) or _DEFAULT_KINDS, ignore_cards=args.ignore_cards,
                       groups=args.groups, bounds=args.bounds, priors=args.prior)
    _warn_unmatched_bounds(model)
    if model.spec is None and Path(args.out).suffix.lower() == ".npz":
        check_matrix_output(args.out, model.affine.n_dof, model.affine.n_params)
    loaded = _read_measured(args)
    measured = loaded.modes
    result = update(
        model, measured, method=args.method, select=args.select, hold_out=args.hold_out, tol=args.tol,
        max_params=args.max_params, mac_threshold=args.mac_threshold, progress=progress, freq_window=args.freq_window,
        keep_sensors=args.keep_sensors, extend=not args.no_extend, posterior=_posterior_options(args),
    )
    measured = result.measured  # without the channels held out, with the uncertainty used
    print_update(result, measured)
    return _write_update_outputs(args, result, measured, loaded, inputs)


#: Exit code of `update` when the fit ended but an output could not be written
#: (the others were, the JSON first: what was computed is kept).
OUTPUT_FAILED = 4


def _write_update_outputs(args, result, measured, loaded, inputs) -> int:
    """The JSON first, then the updated model, then the report; a failure of one keeps the others and is said."""
    from ..report._data import report_data
    from ..report._report import write_report

    if args.json:
        out = result.to_json(measured.sensors)
        notes = _deck_notes(args)
        if notes is not None:
            out["model_notes"] = notes  # what reading the deck dropped (--ignore-cards) or did on its own
        write_json(args.json, out, inputs)

    def updated_model():
        _write_updated(result, args.out, inputs, args.ignore_cards, args.groups)
        return Path(args.out)

    def report():
        progress("writing the report")
        data = report_data(result, measured)
        if loaded.frf is not None:
            from ..report._frf_report import with_frf_report

            data = with_frf_report(data, result, loaded.frf, loaded.identified)
        return write_report(args.report, data, inputs)

    def draws():
        from ..io._atomic import atomic_write_bytes

        atomic_write_bytes(args.posterior_npz, result.posterior.npz_bytes(), inputs)
        return Path(args.posterior_npz)

    failed = []
    outputs = (("posterior draws", draws if args.posterior_npz and result.posterior is not None else None),
               ("updated model", updated_model), ("report", report if args.report else None))
    for what, write in outputs:
        if write is None:
            continue
        try:
            written = write()
        except (KeyboardInterrupt, SystemExit):
            raise
        except Exception as exc:  # noqa: BLE001 - one output failing must not lose the others
            if getattr(args, "debug", False):
                raise
            failed.append(what)
            kind = "" if isinstance(exc, (InputError, NumericalError)) else f"{type(exc).__name__}: "
            print(f"jaxupdate: error: the {what} was not written ({kind}{' '.join(str(exc).split())})", file=sys.stderr)
            continue
        print(f"{what}: {written}")
    if failed:
        kept = "the JSON result" if args.json else "the printed tables"
        print(f"jaxupdate: error: the fit finished; {' and '.join(failed)} failed, {kept} kept "
              f"(exit {OUTPUT_FAILED})", file=sys.stderr)
        return OUTPUT_FAILED
    return 0


def cmd_convert(args) -> int:
    from ..io._load import load_model
    from ..io._model_file import read_model_file, write_model_file
    from ..io._nastran import DECK_SUFFIXES

    inputs = [args.model]
    check_output(args.out, inputs, "OUT")
    src, dst = Path(args.model).suffix.lower(), Path(args.out).suffix.lower()
    if src in DECK_SUFFIXES:
        # checks and notes in full
        spec = load_model(args.model, params=[], ignore_cards=args.ignore_cards, groups=args.groups).spec
    elif src in (".toml", ".json"):
        spec = read_model_file(args.model)
    else:
        raise InputError(f"cannot convert a {src or '(none)'!r} file (expected a deck .bdf/.dat/.nas or a model "
                         "file .toml/.json)", source=str(args.model), field="MODEL")
    if dst in (".toml", ".json"):
        write_model_file(spec, args.out, inputs)
    elif dst in DECK_SUFFIXES:
        from ..io._nastran_deck import write_spec_deck

        write_spec_deck(spec, args.out, inputs)
    else:
        raise InputError(f"unknown output type {dst or '(none)'!r} (expected .toml, .json, .bdf, .dat or .nas)",
                         source=str(args.out), field="OUT")
    print(f"{args.model} -> {args.out}: {len(spec.nodes)} nodes, {len(spec.elements)} elements, "
          f"{len(spec.subdomains)} subdomains")
    return 0


def _ignore_cards(text: str) -> tuple[str, ...]:
    names = tuple(t.strip().upper() for t in text.split(",") if t.strip())
    if not names or any(not n.isalnum() for n in names):
        raise argparse.ArgumentTypeError(f"expected a comma list of Nastran card names (CQUAD4,RBE3), got {text!r}")
    return names


def cmd_example(args) -> int:
    from ..io import write_modes_json, write_modes_uff
    from ..io._model_file import write_model_file

    out = Path(args.dir)
    if out.exists() and not out.is_dir():
        raise InputError("exists and is not a folder", source=str(out), field="DIR")
    if args.name == "tower":
        from ..examples.tower import tower_measured, tower_nominal, tower_note

        measured, spec = tower_measured(seed=args.seed), tower_nominal()
        note = tower_note(measured)
    else:
        from ..examples.garteur import garteur_measured, garteur_nominal

        measured, spec = garteur_measured(seed=args.seed), garteur_nominal()
        note = "reconstruction of the reference paper's test frame (see shared/reference/garteur-frame.md)"
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"{args.name}_model.toml", out / f"{args.name}_measured.json", out / f"{args.name}_measured.uff"]
    write_model_file(spec, paths[0])
    write_modes_json(measured, paths[1])
    write_modes_uff(measured, paths[2])
    print(note)
    for p in paths:
        print(f"wrote {p}")
    return 0


_FREQ_WINDOW_HELP = ("a pair's model frequency within PCT %% of the test's unless MAC >= 0.9 within a factor 2 "
                     "(default 30; 'off': MAC alone)")


def _deck_options(p) -> None:
    p.add_argument("--ignore-cards", type=_ignore_cards, default=(), metavar="CARDS",
                   help="Nastran deck: drop these card types knowingly (comma list, e.g. CQUAD4,RBE3)")
    p.add_argument("--groups", default=None, metavar="FILE|deck",
                   help="Nastran deck: subdomains from a groups file (TOML [subdomains] name = [element ids]) "
                        "or, with 'deck', from the deck's SET1 / case-control SET element sets (default PID<n>)")


def _frf_options(p) -> None:
    p.add_argument("--band", nargs=2, type=float, metavar=("FMIN", "FMAX"),
                   help="FRF input: identify in this band, Hz (default: all lines)")
    p.add_argument("--pick", type=_frequencies, metavar="F1,F2,..",
                   help="FRF input: take the poles nearest these frequencies (default: the automatic rule)")


def _fit_options(p) -> None:
    """The arguments `localize` and `update` share."""
    p.add_argument("model")
    p.add_argument("measured")
    p.add_argument("--method", choices=["stepwise", "subspace", "fuzzy"], default="stepwise",
                   help="stepwise (default: nonlinear refits, chi-square stop), subspace (the paper's traditional), "
                        "fuzzy (the paper's)")
    p.add_argument("--params", metavar="KINDS",
                   help="candidate kinds: comma list of EA, EI, rhoA, A, mass, spring (default EA,EI,rhoA,mass,spring)")
    p.add_argument("--tol", type=open_fraction_arg, default=None,
                   help="the method's tolerance (subspace 0.01, fuzzy 0.25, stepwise significance 0.01)")
    p.add_argument("--max-params", type=positive_int, default=None)
    p.add_argument("--keep-sensors", action="store_true",
                   help="keep the channels the channel check finds reversed, scaled or swapped (default: held "
                        "out, each named)")
    p.add_argument("--bounds", type=_bounds, default=(), metavar="KEY=LO:HI,...",
                   help="bounds of the fitted values: KEY a kind (EI, mass, ...), a parameter name or a name pattern "
                        "(slab*); an empty end is open (EI=-0.5:, mass=:20); over the model file's [bounds]")
    p.add_argument("--prior", type=_priors, default=(), metavar="KEY=STD,...|none",
                   help="prior standard deviations (of the relative change; of log k for springs and joints; kg for "
                        "masses): the fit becomes the maximum a posteriori estimate; over the model file's [priors]; "
                        "'none' drops every prior")
    p.add_argument("--mac-threshold", type=fraction_arg, default=MAC_THRESHOLD)
    p.add_argument("--freq-window", type=_window, default=_window("30"), metavar="PCT", help=_FREQ_WINDOW_HELP)
    p.add_argument("--json", metavar="FILE")
    _frf_options(p)
    _deck_options(p)


def _add_modes_identify_correlate(sub) -> None:
    p = sub.add_parser("modes", help="natural frequencies and mode shapes of a model")
    p.add_argument("model", help="model file (.toml/.json), matrix model (.npz/.mat) or Nastran deck (.bdf/.dat/.nas)")
    _deck_options(p)
    p.add_argument("--count", type=positive_int, default=10, help="number of elastic modes (default 10)")
    p.add_argument("--json", metavar="FILE", help="write machine output here")
    p.set_defaults(func=cmd_modes)

    p = sub.add_parser("identify", help="identify modes from FRFs (LSCF/LSFD) with their uncertainty")
    p.add_argument("frf", help="FRFs: Universal File dataset 58 (.uff/.unv) or jaxupdate.frf/1 (.npz)")
    _frf_options(p)
    p.add_argument("--out", required=True, metavar="MODES",
                   help="the modes file (.json); the stabilization diagram goes beside it")
    p.set_defaults(func=cmd_identify)

    p = sub.add_parser("correlate", help="pair model and measured modes: frequency error and MAC per pair")
    p.add_argument("model")
    p.add_argument("measured",
                   help="modes file (.json), Universal File (.uff/.unv, dataset 55 modes or 58 FRFs) or FRFs (.npz)")
    _frf_options(p)
    p.add_argument("--mac-threshold", type=fraction_arg, default=MAC_THRESHOLD,
                   help=f"smallest MAC of a pair (default {MAC_THRESHOLD:g})")
    p.add_argument("--model-modes", type=positive_int, default=None,
                   help=f"model modes to pair from (default: test modes + {EXTRA_MODES})")
    p.add_argument("--freq-window", type=_window, default=_window("30"), metavar="PCT", help=_FREQ_WINDOW_HELP)
    p.add_argument("--json", metavar="FILE")
    _deck_options(p)
    p.set_defaults(func=cmd_correlate)


def _add_localize_update(sub) -> None:
    p = sub.add_parser("localize", help="rank correction parameters")
    _fit_options(p)
    p.add_argument("--hold-out", type=_hold_out, default=None, metavar="MODES",
                   help="test modes kept out of the ranking (comma list, or 'none'; default: modes identified with "
                        "MPC < 0.9)")
    p.set_defaults(func=cmd_localize)

    p = sub.add_parser("update", help="localize, correct, write the updated model and report the gain")
    _fit_options(p)
    p.add_argument("--out", required=True, metavar="UPDATED", help="the updated model file (never an input)")
    p.add_argument("--select", choices=["auto", "all"], default="auto",
                   help="all: correct every candidate without localizing")
    p.add_argument("--hold-out", type=_hold_out, default=None, metavar="MODES",
                   help="test modes kept out of the fit (comma list, or 'none'; default: the highest quarter of the "
                        "paired modes, and modes identified with MPC < 0.9)")
    p.add_argument("--no-extend", action="store_true",
                   help="when the selection leaves the data unexplained, do not try the extension families the "
                        "candidates lack (joint, spring, mass)")
    p.add_argument("--posterior", action="store_true",
                   help="after the fit, draw from the posterior of its parameters with NUTS (BlackJAX)")
    p.add_argument("--posterior-draws", type=positive_int, default=1000, metavar="N",
                   help="draws kept per chain (default 1000)")
    p.add_argument("--posterior-chains", type=positive_int, default=4, metavar="N", help="chains (default 4)")
    p.add_argument("--posterior-warmup", type=positive_int, default=500, metavar="N",
                   help="adaptation steps per chain (default 500)")
    p.add_argument("--posterior-seed", type=seed_arg, default=0, metavar="S", help="the sampler's seed (default 0)")
    p.add_argument("--posterior-npz", metavar="FILE",
                   help="write the draws as ArviZ-style arrays (posterior/<name>, (chain, draw)); implies --posterior")
    p.add_argument("--report", metavar="DIR", help="write an HTML report with figures into DIR")
    p.set_defaults(func=cmd_update)


def _add_convert_example(sub) -> None:
    p = sub.add_parser("convert", help="convert a model between a Nastran deck and jaxupdate.model/1")
    p.add_argument("model", metavar="MODEL", help="Nastran deck (.bdf/.dat/.nas) or model file (.toml/.json)")
    p.add_argument("out", metavar="OUT", help="model file (.toml/.json) or deck (.bdf/.dat/.nas); never an input")
    _deck_options(p)
    p.set_defaults(func=cmd_convert)

    p = sub.add_parser("example", help="write a bundled example's model and measured files")
    p.add_argument("name", choices=["garteur", "tower"])
    p.add_argument("dir")
    p.add_argument("--seed", type=seed_arg, default=0, help="noise seed (default 0)")
    p.set_defaults(func=cmd_example)


def build_parser() -> argparse.ArgumentParser:
    """The command line: the global flags, then each command's parser (in the order `--help` lists them)."""
    parser = argparse.ArgumentParser(prog="jaxupdate", description="Finite-element model updating in JAX.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of internal errors")
    parser.add_argument("--quiet", action="store_true", help="no stage lines and no progress bar on stderr")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_modes_identify_correlate(sub)
    _add_localize_update(sub)
    _add_convert_example(sub)
    from ._study import add_parser as add_study_parser

    add_study_parser(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from ..base._config import enable_x64
    from ..base._progress import show_progress

    enable_x64()
    choose_threads()
    QUIET["on"] = args.quiet
    with warnings.catch_warnings(record=True) as caught, show_progress(not args.quiet):
        warnings.simplefilter("always")
        try:
            code = args.func(args)
        except InputError as exc:
            code = _fail(exc.one_line(), 2)
        except NumericalError as exc:
            model = getattr(args, "model", None)  # the model the numerics could not treat
            code = _fail(f"{model}: {exc}" if model and not str(exc).startswith(str(model)) else str(exc), 3)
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
