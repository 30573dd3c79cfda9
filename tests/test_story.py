"""The report's story: summary sentences, implausible values flagged, warnings grouped."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from jaxupdate.updating._correction import THETA_RANGE
from jaxupdate.correlation._distance import POSITIVE, RELATIVE
from jaxupdate.report._story import alternatives_of, describe_parameter, group_warnings, implausible, largest_errors, summary


def test_flags_a_large_stiffness_increase_a_bound_and_an_undetermined_value():
    at_bound = math.expm1(THETA_RANGE[RELATIVE][1])
    mass_bound = 2.0 * math.exp(THETA_RANGE[POSITIVE][0])
    rows = [
        {"name": "C1.EI", "value": 0.76, "std": 0.05},  # +76 % stiffness
        {"name": "C2.EI", "value": 0.45, "std": 0.05},  # plausible
        {"name": "B1.rhoA", "value": 0.8, "std": 0.05},  # a mass increase is not a stiffness
        {"name": "C3.EA", "value": -0.2, "std": 0.3},  # std > |value|
        {"name": "B2.A", "value": at_bound, "std": 1.0},  # at the upper bound
        {"name": "mass.4", "value": mass_bound, "std": 1e-12},  # at the lower bound of a mass
        {"name": "mass.5", "value": 3.0, "std": 0.1},
    ]
    flags = {f["name"]: f["why"] for f in implausible(rows, refs={"mass.4": 2.0, "mass.5": 2.0})}
    assert set(flags) == {"C1.EI", "C3.EA", "B2.A", "mass.4"}
    assert "+76 %" in flags["C1.EI"] and "bound" in flags["B2.A"] and "bound" in flags["mass.4"]
    assert "standard deviation" in flags["C3.EA"]


def test_alternatives_are_read_wherever_the_result_keeps_them():
    row = {"name": "C1.EI", "value": -0.3}
    assert alternatives_of(row) == []
    assert alternatives_of({**row, "alternatives": ["C2.EI", {"name": "B1.EI"}]}) == ["C2.EI", "B1.EI"]
    loc = SimpleNamespace(alternatives={"C1.EI": ["C3.EI"]}, collinear_groups=())
    assert alternatives_of(row, loc) == ["C3.EI"]
    loc = SimpleNamespace(collinear_groups=(("mass.5", "mass.9"), ("C1.EI", "C1.EA")))
    assert alternatives_of(row, loc) == ["C1.EA"]


def test_summary_names_errors_cause_change_and_gain():
    pairs = [{"test": 1, "frequency_error_pct": 12.0, "mac": 0.99}, {"test": 2, "frequency_error_pct": -3.0, "mac": 0.7}]
    assert largest_errors(pairs) == "frequencies: mode 1 12.0 % too high, mode 2 3.0 % too low; the poorest shape is mode 2 (MAC 0.70)"
    gain = {
        "before_used": {"n_pairs": 2, "max_abs_frequency_error_pct": 12.0, "min_mac": 0.7},
        "after_used": {"n_pairs": 2, "max_abs_frequency_error_pct": 0.1, "min_mac": 0.99},
        "before_held_out": {"n_pairs": 0}, "after_held_out": {"n_pairs": 0},
    }
    sel = [{"name": "C1.EI", "value": -0.31, "std": 0.02, "unit": "relative change", "alternatives": ["C2.EI"]},
           {"name": "spring.1.rz", "value": 2e6, "std": 1e5, "unit": "N m/rad"}]
    lines = dict(summary(before_pairs=pairs, gain=gain, selected=sel, used=[1, 2], held_out=[]))
    assert "mode 1 12.0 % too high" in lines["What the model gets wrong"]
    assert "bending stiffness of C1 31.0 % lower" in lines["The cause the data point to"]
    assert "or, equally well, C2.EI" in lines["The cause the data point to"]
    assert "corrected C1.EI" in lines["What was changed"] and "extended the model by spring.1.rz" in lines["What was changed"]
    assert "12.00 % -> 0.10 %" in lines["Gain"] and "no mode was held out" in lines["Gain"]
    assert describe_parameter(sel[1]) == "a spring of 2e+06 N m/rad at node 1 (rz) (+/- 1e+05 N m/rad)"


def test_collinearity_warnings_become_one_group():
    ws = [
        "candidates mass.5, mass.9 have (nearly) collinear sensitivities (|cos| >= 0.995): the data cannot tell them apart; x",
        "candidates C1.EA, C2.EA have (nearly) collinear sensitivities (|cos| >= 0.995): the data cannot tell them apart; x",
        "candidates with no effect on the measured data (never selected): mass.3",
    ]
    groups = dict(group_warnings(ws))
    assert groups["collinear candidates"] == ["mass.5, mass.9", "C1.EA, C2.EA"]
    assert groups["candidates without effect"] == [ws[2]]


def test_summary_names_at_most_four_causes():
    sel = [{"name": f"C{k}.EI", "value": -0.1 * k, "std": 0.01, "unit": "relative change"} for k in range(1, 8)]
    gain = {"before_used": {"n_pairs": 0}, "after_used": {"n_pairs": 0}}
    cause = dict(summary(before_pairs=[], gain=gain, selected=sel))["The cause the data point to"]
    assert "C4" in cause and "C5" not in cause and "and 3 more" in cause
