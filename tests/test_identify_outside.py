"""`identify`'s stated uncertainty on FRFs from a simulator written apart from it (`benchmarks/_outside_frf.py`).

The outside FRFs are the direct solution of $(K - \\omega^2 M + i\\omega C) H = F$
of a six-mass chain with Rayleigh damping, noise of 2 % of |H| plus 0.1 % of
the peak, driven at mass 2, with the band's top inside mode 5's half-power
band; the truth is `scipy.linalg.eigh(K, M)` and the Rayleigh damping ratios.
The stated intervals of the modes inside the band must cover as stated
(within the exact binomial 99 % band), the edge mode must be flagged, a
driving point near a node must flag that mode, and the project's own data
must raise no flag.
"""

import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.stats

from jaxupdate.data._identify import HALF_WIDTH_SIGMAS, INTERVAL_COVERAGE, identify
from jaxupdate.examples.three_modes import three_mode_frf

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import _outside_frf  # noqa: E402

SEEDS = 40


def _band(n, level=0.99):
    lo, hi = scipy.stats.binom.ppf([(1 - level) / 2, (1 + level) / 2], n, INTERVAL_COVERAGE)
    return lo / n, hi / n


@pytest.fixture(scope="module")
def outside_runs():
    f, zeta, _ = _outside_frf.normal_modes()
    runs = [identify(_outside_frf.outside_frf(1000 + s), _outside_frf.band_hz()) for s in range(SEEDS)]
    return f[:5], zeta[:5], runs


def test_outside_coverage_within_binomial_band_for_modes_inside_the_band(outside_runs):
    f, zeta, runs = outside_runs
    zf, zd = [], []
    for ident in runs:
        assert ident.frequencies_hz.size == 5, ident.frequencies_hz
        assert np.allclose(ident.frequencies_hz, f, rtol=2e-3)
        zf.append((ident.frequencies_hz - f) / ident.frequency_std_hz)
        zd.append((ident.damping - zeta) / ident.damping_std)
    zf, zd = np.array(zf)[:, :4], np.array(zd)[:, :4]  # mode 5 is the edge mode, flagged below
    # Eight per-mode checks at 99.9 % each (the family at about 99 %), the pooled ones at 99 %.
    lo, hi = _band(SEEDS, 0.999)
    for j in range(4):
        cf = np.mean(np.abs(zf[:, j]) <= HALF_WIDTH_SIGMAS)
        cd = np.mean(np.abs(zd[:, j]) <= HALF_WIDTH_SIGMAS)
        assert lo <= cf <= hi, (j, cf, (lo, hi))
        assert lo <= cd <= hi, (j, cd, (lo, hi))
    lo, hi = _band(4 * SEEDS)
    assert lo <= np.mean(np.abs(zf) <= HALF_WIDTH_SIGMAS) <= hi
    assert lo <= np.mean(np.abs(zd) <= HALF_WIDTH_SIGMAS) <= hi
    # Scatter over stated: 1 when honest; 40 seeds put its RMS within about +-0.25 of it.
    assert np.all(np.abs(np.sqrt(np.mean(zf**2, axis=0)) - 1) < 0.35), np.sqrt(np.mean(zf**2, axis=0))


def test_edge_mode_flagged_and_no_other(outside_runs):
    _, _, runs = outside_runs
    for ident in runs:
        assert ident.uncertainty_reliable.tolist() == [True, True, True, True, False], ident.unreliable_because
        assert len(ident.unreliable_because[4]) >= 1
        assert ident.unreliable_because[4][0].startswith("half-power band")
        assert any(w.startswith(f"mode at {ident.frequencies_hz[4]:.2f} Hz: stated uncertainty unreliable: half-power")
                   for w in ident.warnings)
    block = runs[0].identification_json()
    assert [m["uncertainty_reliable"] for m in block["modes"]] == [True, True, True, True, False]
    assert block["modes"][0]["unreliable_because"] == []
    assert 0.9 < block["modes"][0]["driving_point_ratio"] <= 1.0
    assert isinstance(block["modes"][4]["residual_correlation_z"], float)


def test_driving_point_near_a_node_flags_that_mode():
    f, _, phi = _outside_frf.normal_modes()
    # Mode 2's component at mass 3 is under 4 % of its largest (the independent eigensolution says so).
    assert abs(phi[2, 1]) < 0.04 * np.abs(phi[:, 1]).max()
    for seed in range(3):
        ident = identify(_outside_frf.outside_frf(seed, excitations=((3, "ux"),)), _outside_frf.band_hz())
        k = int(np.argmin(np.abs(ident.frequencies_hz - f[1])))
        assert abs(ident.frequencies_hz[k] - f[1]) < 0.01 * f[1]
        assert any(w.startswith("driving point near a node") for w in ident.unreliable_because[k])
        assert ident.driving_point_ratio[k] < 0.1
        j = int(np.argmin(np.abs(ident.frequencies_hz - f[0])))
        assert ident.uncertainty_reliable[j]  # mode 1 is largest at mass 3


def test_own_data_raise_no_flag():
    for seed in range(5):
        for ident in (identify(three_mode_frf(3e-3, seed), (5.0, 190.0), max_order=24),
                      identify(three_mode_frf(0.02, seed, multiplicative=True), (5.0, 190.0), max_order=24)):
            assert ident.uncertainty_reliable.all(), ident.unreliable_because
            assert not any("unreliable" in w for w in ident.warnings)


def test_outside_simulator_refuses_bad_arguments():
    with pytest.raises(ValueError, match="damping must be"):
        _outside_frf.exact_frf(damping="coulomb")
    with pytest.raises(ValueError, match="df_hz > 0"):
        _outside_frf.exact_frf(df_hz=0.0)


def test_a_flagged_mode_is_written_wider_and_then_covers():
    """At 0.25 Hz lines the edge mode's stated interval covers 0.73 over 100 seeds (`benchmarks/README.md`), below
    the band: the modes file widens a flagged mode's half-widths by `UNRELIABLE_INFLATION`, and those cover."""
    from jaxupdate.data._identify_checks import UNRELIABLE_INFLATION

    f = _outside_frf.normal_modes()[0][:5]
    hits, n = 0, 30
    for s in range(n):
        ident = identify(_outside_frf.outside_frf(2000 + s, df_hz=0.25), _outside_frf.band_hz())
        m = ident.to_measured()
        np.testing.assert_allclose(m.frequency_pct_per_mode, ident.frequency_pct * ident.inflation, rtol=1e-15)
        assert ident.inflation.tolist() == [1.0] * 4 + [UNRELIABLE_INFLATION]
        assert any(w.endswith(f"the modes file states it {UNRELIABLE_INFLATION:g}x wider") for w in ident.warnings)
        k = int(np.argmin(np.abs(ident.frequencies_hz - f[4])))
        hits += abs(ident.frequencies_hz[k] - f[4]) <= m.frequency_pct_per_mode[k] / 100 * ident.frequencies_hz[k]
    # as written it covers at least the nominal rate's lower binomial 99 % band (widened: it over-covers)
    assert hits / n >= _band(n)[0], hits
