"""Studies: many independent updates of one model, one task per realization.

A study runs `update` over realizations: noise draws, draws of hidden effects,
or variations of the options of `update`, against measured data or against
synthetic data made from the model with hidden effects and noise. Everything
here is a pure function of the `Study` and the realization: the data of a
realization come from `numpy.random.default_rng(seed)` alone, so that a task
gives the same record wherever it runs (in the calling process, or on any
worker of a Dask cluster: `_run.py`). The study file's reader is
`_file.py`; the summary's figures are `_report.py`.

Synthetic data follow the reference paper's noise model (its eqs. 11-12, as
in `jaxupdate.examples.garteur`): each eigenvalue times `1 + r p_lambda / 100`
and each shape component plus `r_i max|z| p_z / 100`, `r` uniform in
`[-1, 1]` (or standard normal, `noise.distribution = "normal"`).
"""

from __future__ import annotations

import dataclasses
import os
import socket
import time
import traceback

import numpy as np

from ..base._errors import InputError, NumericalError
from ..data._measured import MeasuredModes
from ..model._loaded import LoadedModel, sensor_rows

#: Options of `update` a study may set (the study file's `[update]` table).
UPDATE_OPTIONS = ("params", "method", "select", "hold_out", "tol", "max_params", "mac_threshold")
EXTENSION_PREFIXES = ("mass", "spring", "joint")


@dataclasses.dataclass(frozen=True)
class Draw:
    """Hidden effects drawn per realization: `count` names among `among`, each value uniform in `[low, high]`."""

    among: tuple[str, ...]
    count: int
    low: float
    high: float


@dataclasses.dataclass(frozen=True)
class Synthetic:
    """How a realization's measured data are made from the model.

    **Fields:**

    - `generator`: `"hidden"` (the model with `hidden` and `draw` effects,
      `K(p) = K0 + sum p_i K_i` in the model's own parameterization) or
      `"garteur"` (the bundled frame's sub-beam perturbation of
      `garteur_perturbation(seed)`: a model-form error, the truth names
      the perturbed `<subdomain>.A|EI`).
    - `hidden`: fixed effects `(name, value)`; `draw`: random ones.
    - `n_modes`: elastic modes measured; `sensors`: `(node, dof)` pairs.
    - `eigenvalue_pct`, `shape_pct`, `distribution`: the noise applied.
    - `frequency_pct`, `stated_shape_pct`: the uncertainty the data *state*
      (default: half the eigenvalue noise, the shape noise; stating another
      one makes the data unkind).
    """

    generator: str = "hidden"
    hidden: tuple[tuple[str, float], ...] = ()
    draw: Draw | None = None
    n_modes: int = 6
    sensors: tuple[tuple[int, str], ...] = ()
    eigenvalue_pct: float = 1.0
    shape_pct: float = 10.0
    distribution: str = "uniform"
    frequency_pct: float | None = None
    stated_shape_pct: float | None = None


@dataclasses.dataclass(frozen=True)
class Realization:
    """One task of a study: an id (unique, used as a file name), a seed, overrides of the `update` options."""

    id: str
    seed: int
    options: tuple[tuple[str, object], ...] = ()

    def to_json(self) -> dict:
        return {"id": self.id, "seed": self.seed, "update": dict(self.options)}


@dataclasses.dataclass(frozen=True)
class Study:
    """A study ready to run: the model, measured or synthetic data, the realizations, the options of `update`.

    `digest` identifies everything but the list of realizations (the study
    file's content and that of the files it names): a study folder is resumed
    only by a study of the same digest, and new realizations may be added.
    `noise` on measured data (`measured` given and `synthetic.eigenvalue_pct`
    or `shape_pct` non-zero) draws extra noise on them per realization.
    """

    name: str
    model: LoadedModel
    realizations: tuple[Realization, ...]
    options: tuple[tuple[str, object], ...] = ()
    measured: MeasuredModes | None = None
    synthetic: Synthetic | None = None
    digest: str = ""
    source: str | None = None

    def __post_init__(self):
        if self.measured is None and self.synthetic is None:
            raise InputError("a study needs measured data or a synthetic generator", source=self.source, field="measured")
        ids = [r.id for r in self.realizations]
        if len(set(ids)) != len(ids):
            dup = next(i for i in ids if ids.count(i) > 1)
            raise InputError(f"realization id {dup!r} appears twice", source=self.source, field="realizations")
        if not ids:
            raise InputError("no realizations (seeds) given", source=self.source, field="seeds")


def add_noise(frequencies_hz, shapes, eig_pct: float, shape_pct: float, rng, distribution: str = "uniform"):
    """The reference paper's noise (eqs. 11-12) on frequencies and shapes; `distribution` of `r`."""
    draw = (lambda shape: rng.uniform(-1.0, 1.0, shape)) if distribution == "uniform" else rng.standard_normal
    lam = (2 * np.pi * np.asarray(frequencies_hz, dtype=np.float64)) ** 2
    lam = lam * (1.0 + draw(lam.shape) * eig_pct / 100.0)
    if np.any(lam <= 0.0):
        raise NumericalError("the eigenvalue noise drew a non-positive eigenvalue (noise level too high)")
    shapes = np.asarray(shapes, dtype=np.float64)
    scale = np.max(np.abs(shapes), axis=0, keepdims=True)
    noisy = shapes + draw(shapes.shape) * scale * shape_pct / 100.0
    return np.sqrt(lam) / (2 * np.pi), noisy


def hidden_effects(syn: Synthetic, rng) -> list[tuple[str, float]]:
    """The fixed effects, then `draw.count` names drawn without replacement, values uniform in the range."""
    out = list(syn.hidden)
    if syn.draw is not None:
        d = syn.draw
        picks = rng.choice(len(d.among), size=d.count, replace=False)
        out += [(d.among[int(k)], float(rng.uniform(d.low, d.high))) for k in picks]
    return out


def truth_model(model: LoadedModel, names):
    """An `AffineModel` of `model` whose parameters are exactly `names` (the hidden effects)."""
    from ..updating._localization import _subset_model
    from ..model._frames import frame_affine_model

    if model.spec is not None:
        return frame_affine_model(model.spec, params=list(names), source=model.source)
    missing = [n for n in names if n not in model.affine.param_names]
    if missing:
        raise InputError(f"hidden effect {missing[0]!r} is not a parameter of the matrix model", field="synthetic.hidden")
    return _subset_model(model.affine, list(names))


def default_sensors(model: LoadedModel) -> tuple[tuple[int, str], ...]:
    """Every free translational DOF of a frame that carries mass (not a rigid link's observer: it repeats
    its master's motion); every DOF of a matrix model."""
    from ..model._dofs import parse_dof_label

    labels = [parse_dof_label(lab) for lab in model.affine.dof_labels]
    if model.spec is None:
        return tuple(labels)
    massless = set(model.affine.massless)
    return tuple((n, d) for k, (n, d) in enumerate(labels) if d.startswith("u") and k not in massless)


def realization_data(study: Study, seed: int) -> tuple[MeasuredModes, list[tuple[str, float | None]] | None]:
    """The measured data of one realization and the truth where it is known (`(name, value)`; value `None`
    where the truth is not in the model's parameterization)."""
    rng = np.random.default_rng(seed)
    syn = study.synthetic
    if study.measured is not None:
        meas = study.measured
        if syn is not None and (syn.eigenvalue_pct or syn.shape_pct):
            f, z = add_noise(meas.frequencies_hz, meas.shapes, syn.eigenvalue_pct, syn.shape_pct, rng, syn.distribution)
            meas = dataclasses.replace(meas, frequencies_hz=f, shapes=z)
        return meas, None
    stated_f = syn.eigenvalue_pct / 2.0 if syn.frequency_pct is None else syn.frequency_pct
    stated_z = syn.shape_pct if syn.stated_shape_pct is None else syn.stated_shape_pct
    if syn.generator == "garteur":
        from ..examples.garteur import (
            garteur_measured,
            garteur_perturbation,
            perturbed_parameters,
        )

        pert = garteur_perturbation(seed)
        meas = garteur_measured(seed, syn.n_modes, perturbation=pert, eig_pct=syn.eigenvalue_pct, shape_pct=syn.shape_pct)
        meas = dataclasses.replace(meas, frequency_pct=stated_f, shape_pct=stated_z)
        return meas, [(n, None) for n in perturbed_parameters(pert)]
    from ..modal._analysis import modal_analysis

    truth = hidden_effects(syn, rng)
    names = [n for n, _ in truth]
    tm = truth_model(study.model, names)
    modes = modal_analysis(tm, np.array([v for _, v in truth], dtype=np.float64), count=syn.n_modes)
    if len(modes.elastic_frequencies_hz) < syn.n_modes:
        raise InputError(f"the model has only {len(modes.elastic_frequencies_hz)} elastic modes", field="synthetic.n_modes")
    sensors = syn.sensors or default_sensors(study.model)
    rows = sensor_rows(tm, sensors, "study", study.model.source)
    f, z = add_noise(modes.elastic_frequencies_hz, modes.elastic_shapes[rows], syn.eigenvalue_pct, syn.shape_pct, rng,
                     syn.distribution)
    meas = MeasuredModes(sensors=tuple(sensors), frequencies_hz=f, shapes=z, frequency_pct=stated_f, shape_pct=stated_z,
                         source=f"{study.name}: synthetic seed {seed}")
    return meas, truth


def site(name: str) -> str:
    """Where a parameter acts: its subdomain (`C1` of `C1.EI`), or the whole name of an extension."""
    head = name.split(".", 1)[0]
    return name if head in EXTENSION_PREFIXES else head


def localization_score(selected: list[str], truth_names: list[str]) -> dict:
    """How a selection names the truth: by parameter and by site (subdomain or extension)."""
    sel, tru = set(selected), set(truth_names)
    s_sel, s_tru = {site(n) for n in selected}, {site(n) for n in truth_names}
    return {
        "n_true": len(tru),
        "true_named": len(sel & tru),
        "false_named": len(sel - tru),
        "exact": sel == tru,
        "all_named": tru <= sel,
        "first_true": bool(selected) and selected[0] in tru,
        "sites_true": len(s_tru),
        "sites_named": len(s_sel & s_tru),
        "sites_exact": s_sel == s_tru,
    }


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().name)
    except (ImportError, ValueError):
        return f"serial:{socket.gethostname()}:{os.getpid()}"


def run_realization(study: Study, realization: Realization) -> dict:
    """One task: the realization's data, `update`, a JSON-ready record. Pure in `(study, realization)`
    but for `time_s` and `worker`.

    A realization that fails (the engine refuses it: an `InputError`, a
    `NumericalError`; or any other exception, with its traceback) gives a
    record with `status = "failed"` and the message, the same in the serial
    run and on any worker, so that a resumed study does not retry it; only
    `MemoryError` and `KeyboardInterrupt` propagate. A lost worker is not a
    failure of the realization: the scheduler reruns its task.
    """
    from ..base._config import check_x64
    from ..updating._update import update

    check_x64("jaxupdate.study")
    t0, c0 = time.perf_counter(), time.process_time()
    opts = dict(study.options)
    opts.update(dict(realization.options))
    rec = {"id": realization.id, "seed": realization.seed, "realization": realization.to_json()}
    try:
        meas, truth = realization_data(study, realization.seed)
        kinds = opts.pop("params", None)
        result = update(study.model, meas, kinds=kinds, **opts)
    except (InputError, NumericalError) as exc:
        rec.update(status="failed", error=f"{type(exc).__name__}: {exc}", truth=None, selected=[],
                   time_s=time.perf_counter() - t0, worker=_worker_name())
        return rec
    except MemoryError:
        raise
    except Exception as exc:  # noqa: BLE001 - a failure of one realization is its record, not the study's end
        # Deterministic failures are results too: record them, so that a resumed study does not retry them.
        rec.update(status="failed", error=f"{type(exc).__name__}: {' '.join(str(exc).split())}",
                   traceback=traceback.format_exc(limit=4), truth=None, selected=[], time_s=time.perf_counter() - t0,
                   worker=_worker_name())
        return rec
    sel = result.selected()
    loc = result.localization
    rec.update(
        status="done",
        truth=None if truth is None else [{"name": n, "value": v} for n, v in truth],
        selected=sel,
        method=result.method,
        stop_reason=None if loc is None else loc.stop_reason,
        chi2=float(result.correction.chi2),
        dof=int(result.correction.dof),
        converged=bool(result.correction.converged),
        used_test_modes=result.used,
        held_out_test_modes=result.held_out,
        gain=result.gain(),
        score=None if truth is None else localization_score([r["name"] for r in sel], [n for n, _ in truth]),
        time_s=time.perf_counter() - t0,
        cpu_s=time.process_time() - c0,
        worker=_worker_name(),
    )
    return rec
