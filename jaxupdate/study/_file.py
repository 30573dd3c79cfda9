"""Study files `jaxupdate.study/1` (TOML or JSON, same keys): read and validate into a core `Study`.

Paths in the file are relative to the file's folder. Every problem is an
`InputError` naming the file and the field (`update.method`,
`synthetic.hidden[1].name`, ...); unknown keys are refused, since a misspelt
option would otherwise change a whole study without a word. The keys are in
the README ("Many studies, one or several machines").
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from pathlib import Path

from ..base._errors import InputError
from ..updating._localization import METHODS
from ..model._loaded import LoadedModel
from ..model._assembly import DEFAULT_KINDS
from ._study import Draw, Realization, Study, Synthetic
from ..io._model_fields import load_document

FORMAT = "jaxupdate.study/1"
EXAMPLES = ("example:garteur",)
_TOP = {"format", "name", "description", "model", "measured", "seeds", "realizations", "update", "synthetic", "noise"}
_UPDATE = {"params", "method", "select", "hold_out", "tol", "max_params", "mac_threshold"}
_SYNTHETIC = {"generator", "hidden", "draw", "n_modes", "sensors", "stated"}
_NOISE = {"eigenvalue_pct", "shape_pct", "distribution"}
_ID = re.compile(r"[A-Za-z0-9_.-]+\Z")
MAX_REALIZATIONS = 1_000_000


class _Fields:
    """Typed getters that name the file and the field of every refusal."""

    def __init__(self, src: str):
        self.src = src

    def fail(self, msg, field):
        raise InputError(msg, source=self.src, field=field)

    def table(self, data, key, known, field=None) -> dict:
        field = field or key
        t = data.get(key, {})
        if not isinstance(t, dict):
            self.fail("expected a table", field)
        for k in t:
            if k not in known:
                self.fail(f"unknown key {k!r} (expected one of {', '.join(sorted(known))})", f"{field}.{k}")
        return t

    def number(self, value, field, lo=None, hi=None, positive=False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
            self.fail(f"expected a finite number, got {value!r}", field)
        x = float(value)
        if positive and x <= 0.0:
            self.fail(f"must be positive, got {x:g}", field)
        if (lo is not None and x < lo) or (hi is not None and x > hi):
            self.fail(f"must be in [{lo:g}, {hi:g}], got {x:g}", field)
        return x

    def integer(self, value, field, lo=1) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or value < lo:
            self.fail(f"expected an integer >= {lo}, got {value!r}", field)
        return int(value)

    def string(self, value, field) -> str:
        if not isinstance(value, str) or not value.strip():
            self.fail(f"expected a non-empty string, got {value!r}", field)
        return value.strip()


def parse_seeds(value, f: _Fields, field="seeds") -> list[int]:
    """`[1, 2, 5]`, or a string of ranges `"1-20,31"`."""
    if isinstance(value, str):
        out = []
        for part in value.split(","):
            a, dash, b = part.strip().partition("-")
            try:
                lo, hi = int(a), int(b) if dash else int(a)
            except ValueError:
                f.fail(f"expected ranges like '1-20,31', got {value!r}", field)
            if lo < 0 or hi < lo:
                f.fail(f"bad range {part.strip()!r}", field)
            if hi - lo >= MAX_REALIZATIONS:
                f.fail(f"more than {MAX_REALIZATIONS} seeds", field)
            out += range(lo, hi + 1)
        return out
    if isinstance(value, list):
        return [f.integer(s, f"{field}[{k}]", lo=0) for k, s in enumerate(value)]
    f.fail(f"expected a list of integers or a string of ranges, got {value!r}", field)


def parse_update(t: dict, f: _Fields, field="update") -> dict:
    """The options of `update`, checked; `params` as a list of kinds."""
    out = {}
    for k, v in t.items():
        fld = f"{field}.{k}"
        if k not in _UPDATE:
            f.fail(f"unknown option {k!r} (expected one of {', '.join(sorted(_UPDATE))})", fld)
        if k == "params":
            kinds = v.split(",") if isinstance(v, str) else v
            if not isinstance(kinds, list) or not all(isinstance(x, str) for x in kinds):
                f.fail(f"expected a comma list or a list of kinds, got {v!r}", fld)
            out[k] = [x.strip() for x in kinds if x.strip()]
        elif k == "method":
            if v not in METHODS:
                f.fail(f"unknown method {v!r} (expected {', '.join(METHODS)})", fld)
            out[k] = v
        elif k == "select":
            if v not in ("auto", "all"):
                f.fail(f"expected 'auto' or 'all', got {v!r}", fld)
            out[k] = v
        elif k == "hold_out":
            if v == "default":
                out[k] = None
            elif v == "none":
                out[k] = []
            elif isinstance(v, list):
                out[k] = [f.integer(x, f"{fld}[{j}]") for j, x in enumerate(v)]
            else:
                f.fail(f"expected a list of test mode numbers, 'none' or 'default', got {v!r}", fld)
        elif k == "tol":
            out[k] = f.number(v, fld, positive=True)
        elif k == "max_params":
            out[k] = f.integer(v, fld)
        elif k == "mac_threshold":
            out[k] = f.number(v, fld, 0.0, 1.0)
    return out


def _sensors(value, f: _Fields, field) -> tuple[tuple[int, str], ...]:
    if not isinstance(value, list) or not value:
        f.fail("expected a non-empty list of [node, dof] pairs", field)
    out = []
    for k, s in enumerate(value):
        if not isinstance(s, list) or len(s) != 2 or isinstance(s[0], bool) or not isinstance(s[0], int) or not isinstance(s[1], str):
            f.fail(f"a sensor is a [node, dof] pair, got {s!r}", f"{field}[{k}]")
        out.append((int(s[0]), s[1]))
    return tuple(out)


def _hidden(value, f: _Fields, field) -> tuple[tuple[str, float], ...]:
    if not isinstance(value, list):
        f.fail("expected a list of {name, value} tables", field)
    out = []
    for k, h in enumerate(value):
        fld = f"{field}[{k}]"
        if isinstance(h, list) and len(h) == 2:
            h = {"name": h[0], "value": h[1]}
        if not isinstance(h, dict) or set(h) != {"name", "value"}:
            f.fail(f"expected {{name = ..., value = ...}}, got {h!r}", fld)
        out.append((f.string(h["name"], f"{fld}.name"), f.number(h["value"], f"{fld}.value")))
    names = [n for n, _ in out]
    if len(set(names)) != len(names):
        f.fail("a hidden effect is named twice", field)
    return tuple(out)


def _draw(t, f: _Fields, field) -> Draw:
    if not isinstance(t, dict) or set(t) - {"among", "count", "range"} or not {"among", "range"} <= set(t):
        f.fail("expected {among = [names], count = k, range = [low, high]}", field)
    among = t["among"]
    if not isinstance(among, list) or not among or not all(isinstance(x, str) for x in among) or len(set(among)) != len(among):
        f.fail("expected a non-empty list of distinct parameter names", f"{field}.among")
    count = f.integer(t.get("count", 1), f"{field}.count")
    if count > len(among):
        f.fail(f"{count} effects cannot be drawn among {len(among)} names", f"{field}.count")
    r = t["range"]
    if not isinstance(r, list) or len(r) != 2:
        f.fail("expected [low, high]", f"{field}.range")
    lo, hi = (f.number(x, f"{field}.range[{k}]") for k, x in enumerate(r))
    if hi < lo:
        f.fail("high is below low", f"{field}.range")
    return Draw(tuple(among), count, lo, hi)


def parse_synthetic(data: dict, f: _Fields, has_measured: bool) -> Synthetic | None:
    noise = f.table(data, "noise", _NOISE)
    kw = {}
    for k in ("eigenvalue_pct", "shape_pct"):
        if k in noise:
            kw[k] = f.number(noise[k], f"noise.{k}", lo=0.0, hi=100.0)
    if "distribution" in noise:
        if noise["distribution"] not in ("uniform", "normal"):
            f.fail(f"expected 'uniform' or 'normal', got {noise['distribution']!r}", "noise.distribution")
        kw["distribution"] = noise["distribution"]
    if "synthetic" not in data:
        if has_measured:
            # Measured data with a [noise] table: extra noise per realization; without one, none.
            kw.setdefault("eigenvalue_pct", 0.0)
            kw.setdefault("shape_pct", 0.0)
            return Synthetic(**kw)
        f.fail("give measured data or a [synthetic] table", "measured")
    if has_measured:
        f.fail("give measured data or a [synthetic] table, not both", "synthetic")
    t = f.table(data, "synthetic", _SYNTHETIC)
    gen = t.get("generator", "hidden")
    if gen not in ("hidden", "garteur"):
        f.fail(f"expected 'hidden' or 'garteur', got {gen!r}", "synthetic.generator")
    kw["generator"] = gen
    if "hidden" in t:
        kw["hidden"] = _hidden(t["hidden"], f, "synthetic.hidden")
    if "draw" in t:
        kw["draw"] = _draw(t["draw"], f, "synthetic.draw")
    if gen == "hidden" and not kw.get("hidden") and "draw" not in kw:
        f.fail("no hidden effect: give synthetic.hidden or synthetic.draw", "synthetic")
    if gen == "garteur" and ("hidden" in kw or "draw" in kw):
        f.fail("the garteur generator draws its own perturbation; leave hidden and draw out", "synthetic.generator")
    if "n_modes" in t:
        kw["n_modes"] = f.integer(t["n_modes"], "synthetic.n_modes")
    elif gen == "garteur":
        kw["n_modes"] = 9
    if "sensors" in t:
        if gen == "garteur":
            f.fail("the garteur generator measures at the bundled 40 sensors", "synthetic.sensors")
        kw["sensors"] = _sensors(t["sensors"], f, "synthetic.sensors")
    stated = f.table(t, "stated", {"frequency_pct", "shape_pct"}, "synthetic.stated")
    if "frequency_pct" in stated:
        kw["frequency_pct"] = f.number(stated["frequency_pct"], "synthetic.stated.frequency_pct", positive=True)
    if "shape_pct" in stated:
        kw["stated_shape_pct"] = f.number(stated["shape_pct"], "synthetic.stated.shape_pct", positive=True)
    return Synthetic(**kw)


def _realizations(data: dict, f: _Fields) -> tuple[Realization, ...]:
    out = [Realization(f"seed-{s}", s) for s in (parse_seeds(data["seeds"], f) if "seeds" in data else [])]
    extra = data.get("realizations", [])
    if not isinstance(extra, list):
        f.fail("expected a list of tables", "realizations")
    for k, r in enumerate(extra):
        fld = f"realizations[{k}]"
        if not isinstance(r, dict) or set(r) - {"id", "seed", "update"} or "seed" not in r:
            f.fail("expected {seed = ..., id = ..., update = {...}} (id and update optional)", fld)
        seed = f.integer(r["seed"], f"{fld}.seed", lo=0)
        rid = f.string(r.get("id", f"seed-{seed}"), f"{fld}.id")
        if not _ID.match(rid):
            f.fail(f"an id is letters, digits, '_', '.', '-' (it names a file), got {rid!r}", f"{fld}.id")
        opts = parse_update(r.get("update", {}), f, f"{fld}.update") if isinstance(r.get("update", {}), dict) else f.fail(
            "expected a table", f"{fld}.update")
        out.append(Realization(rid, seed, tuple(sorted(opts.items()))))
    return tuple(out)


def _file_digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def spec_digest(data: dict, files: dict[str, str]) -> str:
    """SHA-256 of the study file's keys (the list of realizations left out) and of the files it names."""
    keep = {k: v for k, v in data.items() if k not in ("seeds", "realizations", "name", "description")}
    text = json.dumps({"study": keep, "files": files}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _load_model(ref: str, base: Path, kinds, f: _Fields) -> tuple[LoadedModel, str | None]:
    from ..model._frames import select_model
    from ..io._load import load_model

    try:
        if ref == "example:garteur":
            from ..examples.garteur import garteur_nominal

            spec = garteur_nominal()
            return LoadedModel(select_model(spec, kinds=tuple(kinds), source=ref), spec, ref), None
        path = base / ref
        if not path.is_file():
            f.fail(f"model file {str(path)!r} not found (paths are relative to the study file)", "model")
        return load_model(path, kinds=tuple(kinds)), str(path)
    except InputError as exc:
        if exc.field == "--params":
            raise InputError(exc.message, source=f.src, field="update.params") from None
        raise


def _check_effects(model: LoadedModel, syn: Synthetic, f: _Fields) -> None:
    """Refuse unknown hidden-effect names and sensors now, not in every task."""
    from ..model._loaded import sensor_rows
    from ._study import default_sensors, truth_model

    for field, names in (("synthetic.hidden", [n for n, _ in syn.hidden]), ("synthetic.draw.among", syn.draw.among if syn.draw else [])):
        for k, name in enumerate(names):
            try:
                truth_model(model, [name])
            except (InputError, KeyError, ValueError) as exc:
                msg = exc.message if isinstance(exc, InputError) else str(exc)
                f.fail(f"{name!r} is not a parameter of the model: {msg}", f"{field}[{k}]")
    try:
        sensor_rows(model.affine, syn.sensors or default_sensors(model), f.src, model.source)
    except InputError as exc:
        raise InputError(exc.message, source=f.src, field=exc.field.replace("sensors", "synthetic.sensors", 1)) from None


def read_study(path) -> Study:
    """Read a `jaxupdate.study/1` file: the model and the measured data it names are loaded here.

    **Returns:** a `Study` whose `digest` covers the file (but its list of
    realizations) and the content of the model and measured files.
    """
    path = Path(path)
    f = _Fields(str(path))
    data = load_document(path)
    if data.get("format") != FORMAT:
        f.fail(f"expected format = {FORMAT!r}, got {data.get('format')!r}", "format")
    for k in data:
        if k not in _TOP:
            f.fail(f"unknown key {k!r} (expected one of {', '.join(sorted(_TOP))})", k)
    if "model" not in data:
        f.fail("missing (a model file, a matrix model or 'example:garteur')", "model")
    if "seeds" not in data and "realizations" not in data:
        f.fail("missing: give seeds (a list or '1-20') or [[realizations]]", "seeds")
    name = f.string(data.get("name", path.stem), "name")
    options = parse_update(f.table(data, "update", _UPDATE), f)
    kinds = options.pop("params", None) or list(DEFAULT_KINDS)
    base = path.parent
    model, model_path = _load_model(f.string(data["model"], "model"), base, kinds, f)
    files = {"model": _file_digest(Path(model_path)) if model_path else data["model"]}
    measured = None
    if "measured" in data:
        from ..io._modes import read_modes

        mpath = base / f.string(data["measured"], "measured")
        if not mpath.is_file():
            f.fail(f"measured file {str(mpath)!r} not found (paths are relative to the study file)", "measured")
        measured = read_modes(mpath)
        files["measured"] = _file_digest(mpath)
    synthetic = parse_synthetic(data, f, measured is not None)
    if synthetic.generator == "garteur" and data["model"] != "example:garteur":
        f.fail("the garteur generator needs model = 'example:garteur'", "synthetic.generator")
    if synthetic.generator == "hidden" and measured is None:
        _check_effects(model, synthetic, f)
    realizations = _realizations(data, f)
    return Study(
        name=name, model=model, realizations=realizations, options=tuple(sorted(options.items())), measured=measured,
        synthetic=synthetic, digest=spec_digest(data, files), source=str(path),
    )
