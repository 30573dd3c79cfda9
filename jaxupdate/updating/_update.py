"""The main job: localize, correct, measure the gain, on used and held-out modes.

`update` chains the steps of the engine:

1. correlate the nominal model with every measured mode, and check every
   channel for a reversed, scaled or swapped sensor (`check_channels`); one
   the data say is wired wrongly is held out of everything that follows
   (`keep_sensors` keeps it, still named), and the correlation is taken again
   without it;
2. hold back some paired test modes from the fit (default: the highest
   quarter of the paired modes, at least one when five or more pair), so that
   the gain can be judged on data the fit never saw;
3. localize on the used modes (`localize`, default method `stepwise`), or take
   every candidate (`select="all"`);
4. correct the selected parameters by nonlinear least squares (`correct`;
   the stepwise localization already ends with that fit);
5. correlate the updated model with every measured mode again;
6. leave each used mode out of the final fit in turn and predict it
   (`_cross_validation`): the gain on modes the fit never saw.

A test mode given to the fit that the nominal model cannot pair joins the
fit once a fitted model pairs it (`_stepwise`, `correct`: the rows of each
fit fixed, the selection refitted with the new ones between steps); `joined`
names those modes, `not_in_fit` the ones no fitted model paired.

Data that state no uncertainty (`MeasuredModes.uncertainty_stated` false)
are fitted with one estimated from the residual of a first selection made
with the defaults (`_estimated`; `localize` does it, and for `select="all"`
the first correction); `uncertainty_used` says which.
"""

from __future__ import annotations

import dataclasses
import functools
import time
import warnings

import numpy as np

from ..base._arguments import count, fraction, open_fraction
from ..base._constants import MAC_THRESHOLD, MPC_HOLD_OUT
from ._correction import CorrectionResult, correct, modes_of
from ._cross_validation import CrossValidation, leave_one_mode_out, prefer_predicting
from ._extension import Extension, try_extensions
from ..modal._pairing import FREQ_WINDOW
from ..base._errors import InputError
from ._estimated import estimated_uncertainty, stated_uncertainty, with_uncertainty
from ._localization import DEFAULT_METHOD, LocalizationResult, _variance_of_selection, candidate_model, localize
from ..correlation._channels import ChannelCheck, check_channels
from ..correlation._correlate import Correlation, correlate
from ..model._loaded import LoadedModel
from ..base._output import is_finite_number
from ..base._units import unit_of, units_of_model
from ..data._measured import MeasuredModes


@dataclasses.dataclass(frozen=True)
class UpdateResult:
    """Everything an update run found, JSON-ready through `to_json`.

    `model` is the candidate model the parameters belong to, `p` its full
    parameter vector after correction; `used` (the modes the fit saw),
    `joined` (those of `used` unpaired at the initial model, which joined once
    a fitted model paired them), `not_in_fit` (given to the fit but paired by
    no fitted model, so never used), `held_out` and `far_from_real` (the
    held-out modes identified far from real: `complex_test_modes`) are 1-based
    test mode numbers.
    """

    model: LoadedModel
    p: np.ndarray
    localization: LocalizationResult | None
    correction: CorrectionResult
    before: Correlation
    after: Correlation
    used: list[int]
    held_out: list[int]
    not_in_fit: list[int]
    method: str
    time_s: float
    far_from_real: list[int] = dataclasses.field(default_factory=list)
    cross_validation: CrossValidation | None = None
    uncertainty: dict | None = None
    channels: ChannelCheck | None = None
    extension: Extension | None = None
    posterior: object | None = None  # a `_posterior.Posterior` (with `posterior=`)
    sensors_held_out: bool = True
    measured: MeasuredModes | None = None
    joined: list[int] = dataclasses.field(default_factory=list)

    def held_out_sensors(self) -> list[dict]:
        """The channels named by the channel check and held out of the run (empty when `keep_sensors`)."""
        if self.channels is None or not self.sensors_held_out:
            return []
        return [f.to_json() for f in self.channels.faults]

    def selected(self) -> list[dict]:
        """The corrected parameters; `alternatives`: the candidates the data cannot tell from each
        (the stepwise localization's, refitted in its place; empty otherwise)."""
        alts = {}
        loc = self.localization
        if loc is not None:
            alts = {n: [a.to_json() for a in loc.alternatives_of(k)] for k, n in enumerate(loc.selected)}
        units = units_of_model(self.model)
        return [{**r, "unit": unit_of(r["name"], units), "alternatives": alts.get(r["name"], [])}
                for r in self.correction.selected()]

    def gain(self) -> dict:
        """Largest |frequency error| and smallest MAC, before and after, on used and held-out modes."""
        out = {}
        for when, corr in (("before", self.before), ("after", self.after)):
            for group, modes in (("used", self.used), ("held_out", self.held_out)):
                rows = [r for r in corr.pairs if r["test"] in modes]
                errs = [abs(r["frequency_error_pct"]) for r in rows]
                macs = [r["mac"] for r in rows]
                # A NaN in max/min would depend on its place in the list: any
                # non-finite entry makes the summary not determined.
                out[f"{when}_{group}"] = {
                    "n_pairs": len(rows),
                    "max_abs_frequency_error_pct": max(errs) if errs and all(map(is_finite_number, errs)) else None,
                    "min_mac": min(macs) if macs and all(map(is_finite_number, macs)) else None,
                }
        return out

    def to_json(self, sensors=None) -> dict:
        """The JSON result; `sensors` default to the ones the run used (`measured`: faulty channels held out)."""
        if self.measured is not None:
            sensors = self.measured.sensors
        # a standard deviation that is not determined is already null with its note (`CorrectionResult.selected`)
        sel = self.selected()
        out = {
            "selected": sel,
            "before": self.before.to_json(sensors),
            "after": self.after.to_json(sensors),
            "method": self.method,
            "units": units_of_model(self.model).name,
            "used_test_modes": self.used,
            "held_out_test_modes": self.held_out,
            "not_in_fit_test_modes": self.not_in_fit,
            "joined_test_modes": self.joined,
            "far_from_real_test_modes": self.far_from_real,
            "gain": self.gain(),
            "correction": {
                k: v for k, v in self.correction.to_json().items() if k != "selected"
            },
            "time_s": self.time_s,
        }
        if self.uncertainty is not None:
            out["uncertainty_used"] = self.uncertainty
        if self.channels is not None:
            out["held_out_sensors"] = self.held_out_sensors()
            out["channel_check"] = {**self.channels.to_json(), "held_out": self.sensors_held_out}
        if self.localization is not None:
            out["localization"] = self.localization.to_json()
        if self.extension is not None:
            out["extension"] = self.extension.to_json()
        if self.posterior is not None:
            out["posterior"] = self.posterior.to_json()
        if self.cross_validation is not None:
            out["cross_validation"] = self.cross_validation.to_json()
            out["cross_validation_summary"] = self.cross_validation.summary()
            if self.cross_validation.choice is not None:
                out["cross_validation_choice"] = {k: v for k, v in self.cross_validation.choice.items() if k != "words"}
        return out


def default_hold_out(paired_tests: list[int]) -> list[int]:
    """The highest quarter of the paired test modes (1-based), at least one when five or more pair."""
    n = len(paired_tests)
    if n < 5:
        return []
    k = max(1, n // 4)
    return sorted(paired_tests)[-k:]


def complex_test_modes(measured: MeasuredModes) -> list[int]:
    """The test modes (1-based) identified far from real: MPC below `MPC_HOLD_OUT` (none without MPCs)."""
    if measured.mpc_per_mode is None:
        return []
    return [int(k) + 1 for k in np.flatnonzero(measured.mpc_per_mode < MPC_HOLD_OUT)]


def _hold_far_from_real(held: list[int], candidates: list[int], measured: MeasuredModes, what: str) -> list[int]:
    """`held` with the `candidates` identified far from real (`complex_test_modes`) added, said in a warning;
    unchanged when nothing else would be left."""
    far = [k for k in complex_test_modes(measured) if k in candidates and k not in held]
    if not (far and set(candidates) - set(held) - set(far)):
        return held
    mpc = measured.mpc_per_mode
    warnings.warn(
        "test mode(s) " + ", ".join(f"{k} (MPC {mpc[k - 1]:.2f})" for k in far)
        + f" identified far from real (MPC < {MPC_HOLD_OUT:g}: close modes merged, or a complex mode) "
        f"are held out of the {what}; --hold-out takes them in",
        UserWarning, stacklevel=4,
    )
    return sorted(held + far)


def checked_hold_out(hold_out, candidates: list[int], measured: MeasuredModes, what: str = "paired test mode",
                     use: str = "fit") -> list[int]:
    """The 1-based test modes `hold_out` checked (each exists, some of `candidates`, each a `what`, is left
    for the `use`), sorted."""
    n_test = measured.n_modes
    out = sorted(set(int(h) for h in hold_out))
    for h in out:
        if not 1 <= h <= n_test:
            raise InputError(f"test mode {h} does not exist (1..{n_test})", source="argument", field="--hold-out")
    if len(set(candidates) - set(out)) == 0:
        raise InputError(f"no {what} is left for the {use}", source="argument", field="--hold-out")
    return out


def localize_hold_out(hold_out, measured: MeasuredModes) -> list[int]:
    """The test modes (1-based) `localize` leaves out: `hold_out` checked, or by default (`None`) those
    identified far from real (`complex_test_modes`, said in a warning), as `update` does."""
    every = list(range(1, measured.n_modes + 1))
    if hold_out is None:
        return _hold_far_from_real([], every, measured, "ranking")
    return checked_hold_out(hold_out, every, measured, "test mode", "ranking")


def _resolve_hold_out(hold_out, before: Correlation, measured: MeasuredModes) -> list[int]:
    paired = [r["test"] for r in before.pairs]
    if hold_out is None:
        return _hold_far_from_real(default_hold_out(paired), paired, measured, "fit")
    return checked_hold_out(hold_out, paired, measured)


def update(
    model: LoadedModel,
    measured: MeasuredModes,
    *,
    method: str = DEFAULT_METHOD,
    kinds=None,
    select: str = "auto",
    hold_out=None,
    tol: float | None = None,
    max_params: int | None = None,
    mac_threshold: float = MAC_THRESHOLD,
    progress=None,
    freq_window: float | None = FREQ_WINDOW,
    cross_validate: bool = True,
    keep_sensors: bool = False,
    extend: bool = True,
    posterior: dict | None = None,
) -> UpdateResult:
    """Localize and correct `model` against `measured`; correlate before and after.

    **Arguments:**

    - `method`: localization method (`stepwise`, `subspace`, `fuzzy`).
    - `kinds`: candidate kinds (as `--params`); `None` keeps the parameters
      the model was loaded with (`load_model`'s default kinds for a frame,
      every named parameter of a matrix model).
    - `select`: `"auto"` (localize, then correct what it selected) or `"all"`
      (correct every candidate, no localization).
    - `hold_out`: 1-based test modes kept out of the fit; `None` for the
      default rule (`default_hold_out`, and the modes identified far from
      real: `complex_test_modes`), `[]` for none.
    - `progress`: optional callable taking a one-line message per stage.
    - `freq_window`: the pairing's relative frequency window (`pair_modes`), in every pairing.
    - `cross_validate`: leave each used mode out of the final fit in turn (`_cross_validation`).
    - `keep_sensors`: keep the channels the channel check names (`check_channels`) in the run; by
      default they are held out (`held_out_sensors` in the JSON), each said in a warning.
    - `extend`: when the selection leaves the data unexplained or sits at a bound, try the extension
      families the candidates lack and go on with the one that explains the data (`_extension`;
      `select="auto"` only).
    - `posterior`: draw from the posterior of the final fit's parameters with NUTS (`_posterior`); a
      dict of `sample_posterior`'s options (`draws`, `chains`, `warmup`, `seed`), `{}` for its defaults,
      `None` (default) for none.
    """
    t0 = time.perf_counter()
    say = progress or (lambda msg: None)
    mac_threshold = fraction(mac_threshold, "mac_threshold")
    tol = None if tol is None else open_fraction(tol, "tol")
    max_params = None if max_params is None else count(max_params, "max_params")
    if select not in ("auto", "all"):
        raise InputError(f"expected 'auto' or 'all', got {select!r}", source="argument", field="--select")
    affine, _ = candidate_model(model, kinds)
    cand = LoadedModel(affine, model.spec, model.source, model.limits)
    extension, extended = None, False
    say("correlating the initial model")
    measured, channels, before = checked_channels(cand, measured, keep_sensors, mac_threshold, freq_window, say)
    held = _resolve_hold_out(hold_out, before, measured)
    used0 = [k for k in range(measured.n_modes) if k + 1 not in held]
    data = measured.select(used0)
    loc = None
    if select == "all":
        say(f"correcting all {affine.n_params} candidates")
        fit = correct(cand, data, "all", mac_threshold=mac_threshold, freq_window=freq_window)
        unc = stated_uncertainty(data)
        if not data.uncertainty_stated:
            names = list(affine.param_names)
            variance = _variance_of_selection(cand, None, data, names, mac_threshold, freq_window, fit=fit)
            unc = estimated_uncertainty(data, variance, len(names), names)
            say("correcting again with the uncertainty estimated from the residual")
            fit = correct(cand, with_uncertainty(data, unc), "all", mac_threshold=mac_threshold, freq_window=freq_window)
    else:
        say(f"localizing ({method}) among {affine.n_params} candidates on {len(used0)} test modes")
        loc = localize(cand, data, method, tol=tol, max_params=max_params, mac_threshold=mac_threshold, freq_window=freq_window)
        unc = loc.uncertainty
        fit = _selection_fit(cand, data, loc, unc, mac_threshold, freq_window, say)
        if extend:
            fixed = dataclasses.replace(with_uncertainty(data, unc), uncertainty_stated=True)
            alpha = tol if method == "stepwise" and tol is not None else 0.01
            extension, adopted = try_extensions(cand, fixed, fit, alpha=alpha, mac_threshold=mac_threshold,
                                                freq_window=freq_window, estimated=unc["source"] != "stated", say=say)
            if adopted is not None:
                (cand, fit), extended = adopted, True
                before = correlate(cand, measured, np.zeros(cand.affine.n_params), mac_threshold=mac_threshold,
                                   freq_window=freq_window)
    measured = with_uncertainty(measured, unc)

    def used_by(f):
        """The test modes (1-based, of `measured`) in the rows of the fit `f`."""
        return [used0[k] + 1 for k in modes_of(f)]

    used = used_by(fit)
    cv = None
    if cross_validate:
        say(f"leaving each of {len(used)} used modes out in turn")
        validate = functools.partial(leave_one_mode_out, cand, measured, before=before, mac_threshold=mac_threshold,
                                     freq_window=freq_window, fit_modes=[k + 1 for k in used0])
        cv = validate(used, fit=fit)
        # the stepwise selection only; an extension adopted is kept as it explains the data (`_extension`)
        if loc is not None and method == "stepwise" and not extended:
            fitted = with_uncertainty(data, unc)

            def refit(names):
                say(f"a selection predicts a left-out mode worse than nominal: fitting its first {len(names)} picks")
                return correct(cand, fitted, names, mac_threshold=mac_threshold, freq_window=freq_window)

            fit, cv = prefer_predicting(fit, cv, refit, lambda f: validate(used_by(f), fit=f))
    used = used_by(fit)
    paired0 = {r["test"] for r in before.pairs}
    joined = [t for t in used if t not in paired0]
    not_in_fit = [k + 1 for k in used0 if k + 1 not in used]
    if joined:
        say(f"test mode(s) {', '.join(map(str, joined))}, unpaired at the initial model, joined the fit once the "
            "fitted model paired them")
    p = np.asarray(fit.p, dtype=np.float64)
    say("correlating the updated model")
    after = correlate(cand, measured, p, mac_threshold=mac_threshold, freq_window=freq_window)
    post = None
    if posterior is not None and fit.names:
        from ..correlation._distance import ModalProblem
        from ._posterior import predict_frequencies, sample_posterior

        say(f"sampling the posterior of {len(fit.names)} parameters (NUTS)")
        problem = ModalProblem(cand.affine, with_uncertainty(data, unc), mac_threshold=mac_threshold,
                               model_source=cand.source, freq_window=freq_window, limits=cand.limits,
                               join=modes_of(fit))
        post = sample_posterior(problem, fit, progress=say, **posterior)
        say("the posterior predictive of the test modes' frequencies")
        roles = {**{t: "used" for t in used}, **{t: "held out" for t in held}, **{t: "not in fit" for t in not_in_fit}}
        post = dataclasses.replace(post, predicted=predict_frequencies(cand, measured, post, after, roles,
                                                                       seed=post.seed))
    return UpdateResult(
        model=cand, p=p, localization=loc, correction=fit, before=before, after=after,
        used=used, held_out=held, not_in_fit=not_in_fit, method="all" if select == "all" else method, time_s=time.perf_counter() - t0,
        far_from_real=[k for k in complex_test_modes(measured) if k in held], cross_validation=cv, uncertainty=unc,
        channels=channels, sensors_held_out=not keep_sensors, measured=measured, extension=extension,
        posterior=post, joined=joined,
    )


def _selection_fit(cand, data, loc, unc, mac_threshold, freq_window, say) -> CorrectionResult:
    """The final fit of a localization's selection: its own (stepwise), or a correction of it."""
    if loc.correction is not None:
        return loc.correction
    say(f"correcting the {len(loc.selected)} selected parameters")
    return correct(cand, with_uncertainty(data, unc), list(loc.selected), mac_threshold=mac_threshold,
                   freq_window=freq_window)


def checked_channels(model: LoadedModel, measured: MeasuredModes, keep: bool = False,
                     mac_threshold: float = MAC_THRESHOLD, freq_window: float | None = FREQ_WINDOW, say=None):
    """The channel check at the nominal model (`check_channels`): `(measured, check, correlation)`, the
    data without the channels it names (unless `keep`; each said in a warning) and their correlation."""
    before = correlate(model, measured, np.zeros(model.affine.n_params), mac_threshold=mac_threshold,
                       freq_window=freq_window)
    channels = check_channels(measured, before.pairs, before.model_shapes)
    for f in channels.faults:
        then = "kept in the fit (--keep-sensors)" if keep else "held out of the fit (--keep-sensors keeps it)"
        warnings.warn(f"{f.reason()}; {then}", UserWarning, stacklevel=3)
    if keep or not channels.faults:
        return measured, channels, before
    bad = set(channels.sensors())
    measured = measured.select_sensors([s for s in measured.sensors if s not in bad])
    if say is not None:
        say(f"correlating again without {len(bad)} channel(s) wired wrongly")
    before = correlate(model, measured, np.zeros(model.affine.n_params), mac_threshold=mac_threshold,
                       freq_window=freq_window)
    return measured, channels, before
