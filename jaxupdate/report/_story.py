"""What an update run found, in words: the report's summary, its flags and its grouped warnings.

The report opens with three or four sentences a reader can act on: what the
initial model gets wrong (the largest errors), the cause the data point to
(with the alternatives they cannot rule out), what was extended or corrected,
and the gain on used and held-out modes. The evidence follows. This module
builds those sentences and the checks on identified values from plain result
data (lists of dicts, numbers), so any workflow can feed it.
"""

from __future__ import annotations

import math
import re

from ..updating._correction import THETA_RANGE
from ..correlation._distance import JOINT, POSITIVE, RELATIVE
from ..model._assembly import SUBDOMAIN_KINDS

#: A stiffness found this much above the model is flagged (a model is rarely that soft).
STIFFNESS_INCREASE_FLAG = 0.5
#: Causes named in the summary (in the order selected); the rest are in the table below it.
MAX_CAUSES = 4
#: Distance to a bound of the fit's reparameterization, in the fitted variable, that counts as "at the bound".
BOUND_TOL = 0.05

_KIND_WORDS = {
    "EA": "axial stiffness",
    "EI": "bending stiffness",
    "EIy": "bending stiffness about y",
    "EIz": "bending stiffness about z",
    "GJ": "torsional stiffness",
    "rhoA": "mass",
    "A": "section area (axial stiffness and mass)",
}
#: The subdomain kinds that scale a stiffness (all but the mass alone).
_STIFFNESS_KINDS = tuple(k for k in SUBDOMAIN_KINDS if k != "rhoA")


def describe_parameter(row: dict) -> str:
    """One parameter's identified value in words, e.g. `bending stiffness of C1 31 % lower (+/- 2 %)`."""
    name, value, std = row["name"], _num(row.get("value")), _num(row.get("std"))
    parts = name.split(".")
    unit = row.get("unit", "")
    if parts[0] == "mass":
        return f"a mass of {value:.3g} {unit} added at node {parts[1]}" + _pm(std, unit)
    if parts[0] == "spring":
        return f"a spring of {value:.3g} {unit} at node {parts[1]} ({parts[2]})" + _pm(std, unit)
    if parts[0] == "joint":
        return f"a flexible joint ({value:.3g} {unit}) at element {parts[1]}, end {parts[2]} ({parts[3]})" + _pm(std, unit)
    if len(parts) == 2:
        what = _KIND_WORDS.get(parts[1], parts[1])
        sense = "lower" if value < 0 else "higher"
        pm = f" (+/- {100 * std:.1f} %)" if math.isfinite(std) else ""
        return f"{what} of {parts[0]} {100 * abs(value):.1f} % {sense}{pm}"
    return f"{name} = {value:.4g}" + _pm(std, unit)


def _num(x) -> float:
    """A float of a table value; `None` (not determined, with a note beside it) is NaN."""
    return math.nan if x is None else float(x)


def _pm(std: float, unit: str) -> str:
    return f" (+/- {std:.2g} {unit})".replace("  ", " ") if math.isfinite(std) else ""


def alternatives_of(row: dict, localization=None) -> list[str]:
    """Names the data cannot tell from `row`'s parameter, wherever the result keeps them.

    Read with defaults, so that results with and without an `alternatives`
    field work: a `row["alternatives"]` list (of names or of dicts with a
    `name`), else a `localization.alternatives` mapping, else the
    localization's collinear group holding the parameter.
    """
    alts = row.get("alternatives")
    if alts is None and localization is not None:
        table = getattr(localization, "alternatives", None)
        if isinstance(table, dict):
            alts = table.get(row["name"])
    if alts is None and localization is not None:
        for group in getattr(localization, "collinear_groups", ()) or ():
            if row["name"] in group:
                alts = [g for g in group if g != row["name"]]
                break
    out = []
    for a in alts or ():
        name = a.get("name") if isinstance(a, dict) else a
        if name and name != row["name"] and name not in out:
            out.append(str(name))
    return out


def implausible(rows: list[dict], refs: dict[str, float] | None = None) -> list[dict]:
    """Identified values that deserve a second look: `{"name", "value", "why"}` per flag.

    Flagged: a stiffness increase above `STIFFNESS_INCREASE_FLAG` (+50 %), a
    value at a bound of the correction's reparameterization (`_correction`:
    `p = expm1(theta)` for relative changes, `p = ref exp(theta)` for masses
    and springs, `theta` clipped to `THETA_RANGE`) or at a user bound (the
    row's `at_bound`, contract v1.2), a standard deviation larger
    than the value itself (the data do not determine it). `refs` are the
    natural units of masses and springs (`_distance.parameter_references`);
    without them their bounds are not checked.
    """
    out = []
    for r in rows:
        name, value, std = r["name"], _num(r.get("value")), _num(r.get("std"))
        parts = name.split(".")
        why = []
        relative = len(parts) == 2 and parts[0] not in ("mass",)
        if relative and parts[1] in _STIFFNESS_KINDS and value > STIFFNESS_INCREASE_FLAG:
            why.append(f"stiffness {100 * value:+.0f} %: more than +{100 * STIFFNESS_INCREASE_FLAG:.0f} % above the model")
        theta, code = None, None
        if relative and value > -1.0:
            theta, code = math.log1p(value), RELATIVE
        elif parts[0] in ("mass", "spring", "joint") and refs and refs.get(name, 0.0) > 0.0 and value > 0.0:
            theta, code = math.log(value / refs[name]), JOINT if parts[0] == "joint" else POSITIVE
        if r.get("at_bound"):
            why.append(f"at its {r['at_bound']} bound (the data want more than the bound allows)")
        elif theta is not None:
            lo, hi = THETA_RANGE[code]
            if theta <= lo + BOUND_TOL or theta >= hi - BOUND_TOL:
                why.append("at a bound of the correction (the fit wanted to go further)")
        if math.isfinite(std) and std > abs(value):
            why.append(f"standard deviation {std:.3g} larger than the value: not determined by the data")
        if why:
            out.append({"name": name, "value": value, "why": "; ".join(why)})
    return out


def largest_errors(pairs: list[dict], count: int = 3) -> str:
    """The largest frequency errors and the poorest MAC of a correlation, in words."""
    if not pairs:
        return "no test mode pairs with a model mode"
    worst = sorted(pairs, key=lambda r: -abs(r["frequency_error_pct"]))[:count]
    words = ", ".join(
        f"mode {r['test']} {abs(r['frequency_error_pct']):.1f} % {'too high' if r['frequency_error_pct'] > 0 else 'too low'}"
        for r in worst
    )
    poor = min(pairs, key=lambda r: r["mac"])
    return f"frequencies: {words}; the poorest shape is mode {poor['test']} (MAC {poor['mac']:.2f})"


def summary(
    *, before_pairs, gain: dict, selected: list[dict], localization=None, used=(), held_out=(), flags=()
) -> list[tuple[str, str]]:
    """The report's opening: `(heading, sentence)` for the errors, the cause, the change and the gain."""
    out = [("What the model gets wrong", f"The initial model's {largest_errors(before_pairs)}.")]
    if selected:
        causes = []
        for r in selected[:MAX_CAUSES]:
            text = describe_parameter(r)
            alts = alternatives_of(r, localization)
            if alts:
                text += f" (or, equally well, {', '.join(alts[:4])}{' ...' if len(alts) > 4 else ''})"
            causes.append(text)
        if len(selected) > MAX_CAUSES:
            causes.append(f"and {len(selected) - MAX_CAUSES} more, in the order selected (Identified parameters, below)")
        out.append(("The cause the data point to", "; ".join(causes) + "."))
        ext = [r["name"] for r in selected if r["name"].split(".")[0] in ("mass", "spring", "joint")]
        cor = [r["name"] for r in selected if r["name"] not in ext]
        words = []
        if cor:
            words.append(f"corrected {', '.join(cor)}")
        if ext:
            words.append(f"extended the model by {', '.join(ext)}")
        if flags:
            words.append(f"{len(flags)} identified value(s) flagged as implausible (below)")
        out.append(("What was changed", "The update " + "; ".join(words) + "."))
    else:
        out.append(("The cause the data point to", "No parameter was selected: the nominal model already fits within the stated uncertainty, or no candidate explains the errors."))
    gains = []
    for group, modes in (("used", used), ("held_out", held_out)):
        b, a = gain.get(f"before_{group}", {}), gain.get(f"after_{group}", {})
        if b.get("n_pairs") and a.get("n_pairs"):
            gains.append(
                f"{'held-out' if group == 'held_out' else 'used'} modes ({a['n_pairs']}): largest frequency error "
                f"{b['max_abs_frequency_error_pct']:.2f} % -> {a['max_abs_frequency_error_pct']:.2f} %, "
                f"smallest MAC {b['min_mac']:.3f} -> {a['min_mac']:.3f}"
            )
    if not held_out:
        gains.append("no mode was held out, so the gain is judged on the fitted modes only")
    out.append(("Gain", "; ".join(gains) + "."))
    return out


_COLLINEAR = re.compile(r"candidates (.+?) have \(nearly\) collinear sensitivities")


def group_warnings(warnings: list[str]) -> list[tuple[str, list[str]]]:
    """Warnings grouped by kind, in first-seen order: `(kind, messages)`.

    Collinearity warnings (`_localization`) become one group whose messages
    are the groups of names alone (the report shows them as one table).
    """
    groups: dict[str, list[str]] = {}
    for w in warnings:
        m = _COLLINEAR.match(w)
        if m:
            groups.setdefault("collinear candidates", []).append(m.group(1))
            continue
        low = w.lower()
        if "no effect" in low:
            kind = "candidates without effect"
        elif "converge" in low:
            kind = "convergence"
        elif "pair" in low or "mac" in low:
            kind = "pairing"
        elif "uncertain" in low or "noise" in low or "chi" in low:
            kind = "uncertainty"
        else:
            kind = "other"
        groups.setdefault(kind, []).append(w)
    return list(groups.items())


def report_fields(result, measured, max_panels: int = 9) -> dict:
    """The story parts of an update run's `ReportData` (`_data.report_data` adds them).

    **Arguments:** `result`: an `UpdateResult`; `measured`: its `MeasuredModes`.

    **Returns:** a dict of `ReportData` fields: `story`, `flags`,
    `warning_groups`, `changes`, `extensions`, `alternatives`, `mode_panels`,
    `sensor_labels`, `frf_unit`.
    """
    import numpy as np

    from ..correlation._distance import parameter_references
    from ..base._units import units_of_model

    loc = result.localization
    selected = result.selected()
    affine = result.model.affine
    refs = dict(zip(affine.param_names, parameter_references(affine)))
    flags = implausible(selected, refs)
    story = summary(
        before_pairs=result.before.pairs, gain=result.gain(), selected=selected, localization=loc,
        used=result.used, held_out=result.held_out, flags=flags,
    )
    channels = getattr(result, "channels", None)
    if channels is not None and channels.faults:
        then = "held out of the fit" if result.sensors_held_out else "kept in the fit (--keep-sensors)"
        story.insert(0, ("Channels the test got wrong",
                         "; ".join(f.reason() for f in channels.faults) + f". Each is {then}: the structure is "
                         "not blamed for what the wiring did."))
    ext = getattr(result, "extension", None)
    if ext is not None and not ext.before.explained:
        story.append(("What the model lacked", ext.summary()[0].upper() + ext.summary()[1:] + "."))
    cv = getattr(result, "cross_validation", None)
    if cv is not None:
        story.append(("Modes the fit never saw", cv.summary()[0].upper() + cv.summary()[1:] + "."))
    spec = result.model.spec
    changes, extensions, alternatives = {}, {}, set()
    if spec is not None:
        for r in selected:
            parts = r["name"].split(".")
            if parts[0] in ("mass", "spring"):
                extensions.setdefault(int(parts[1]), []).append((parts[0], f"{r['name']} = {r['value']:.3g} {r['unit']}"))
            elif parts[0] == "joint":
                _, ni, nj, *_ = next((e for e in spec.elements if e[0] == int(parts[1])), (0, 0, 0))
                node = ni if parts[2] == "i" else nj
                extensions.setdefault(int(node), []).append(("joint", f"{r['name']} = {r['value']:.3g} {r['unit']}"))
            elif parts[0] in spec.subdomains:
                value, label = changes.get(parts[0], (0.0, ""))
                text = f"{parts[1]} {100 * r['value']:+.0f} %"
                changes[parts[0]] = (r["value"] if abs(r["value"]) > abs(value) else value, f"{label}, {text}" if label else f"{parts[0]} {text}")
            for a in alternatives_of(r, loc):
                head = a.split(".")
                if head[0] in spec.subdomains:
                    alternatives.add(head[0])
                elif head[0] in ("mass", "spring") and head[1].isdigit():
                    extensions.setdefault(int(head[1]), []).append((f"{head[0]}-alternative", f"{a}?"))
        alternatives -= set(changes)
    units = units_of_model(result.model)
    # paired shapes at the sensors, each model shape scaled to the test's (modal scale factor)
    rows = result.after.rows
    before = {r["test"]: r for r in result.before.pairs}
    panels = []

    def scaled(phi, z):
        den = float(phi @ phi)
        return phi * (float(phi @ z) / den) if den > 0 else phi

    for r in sorted(result.after.pairs, key=lambda r: r["test"])[:max_panels]:
        z = np.asarray(measured.shapes[:, r["test"] - 1])
        after = scaled(np.asarray(result.after.modes.elastic_shapes)[rows, r["model"] - 1], z)
        b = before.get(r["test"])
        phi_b = scaled(np.asarray(result.before.modes.elastic_shapes)[rows, b["model"] - 1], z) if b else None
        mac_b = f"{b['mac']:.2f}" if b else "-"
        panels.append((f"test {r['test']} ({r['f_test_hz']:.1f} Hz): MAC {mac_b} -> {r['mac']:.2f}", z, phi_b, after))
    return {
        "story": story,
        "flags": flags,
        "warning_groups": group_warnings(_all_warnings(result)),
        "changes": changes if spec is not None else None,
        "extensions": extensions,
        "alternatives": alternatives,
        "mode_panels": panels,
        "sensor_labels": [f"{n}:{d}" for n, d in measured.sensors],
        "frf_unit": f"{units.length}/{units.force}",
    }


def _all_warnings(result) -> list[str]:
    """The localization's warnings, then the correction's (identifiability) that it did not already give."""
    loc = result.localization
    first = list(loc.warnings) if loc is not None else []
    return first + [w for w in getattr(result.correction, "warnings", ()) if w not in first]
