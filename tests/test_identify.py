"""Modal identification from FRFs (`jaxupdate.data._identify`) against known answers.

FRFs are synthesized by modal superposition from models whose modes are known
(`scipy`-independent: the model's own eigensolution, or modes written down
here), with noise; the identification must give the frequencies back within
the interval it states, the shapes with MAC > 0.99, separate close modes, and
not invent a mode that the driving point cannot see.
"""

import math

import numpy as np
import pytest

from jaxupdate.base._errors import InputError
from jaxupdate.correlation._frac import frac
from jaxupdate.data._frf_data import MeasuredFRF
from jaxupdate.data._identify import INTERVAL_COVERAGE, identify, real_mode
from jaxupdate.examples.three_modes import FREQUENCIES_HZ, three_mode_frf

from _frames import beam, portal
from _frf_sim import simulated_frf


def mac_np(a, b):
    """MAC by its definition (independent of `jaxupdate.modal._pairing`)."""
    return np.abs(a @ b) ** 2 / ((a @ a) * (b @ b))


def _paired(ident, f_true, tol=0.03):
    """Index of the identified mode nearest each true frequency, or None beyond `tol`."""
    out = []
    for f in f_true:
        k = int(np.argmin(np.abs(ident.frequencies_hz - f)))
        out.append(k if abs(ident.frequencies_hz[k] - f) <= tol * f else None)
    return out


@pytest.fixture(scope="module")
def portal_case():
    spec = portal(4, pinned=True)
    sensors = [(n, d) for n in (2, 4, 6, 7, 8, 10, 12) for d in ("ux", "uy")]
    damping = np.array([0.01, 0.02, 0.03, 0.04, 0.05, 0.02, 0.02, 0.02, 0.02, 0.02])
    frf, md = simulated_frf(spec, [], [], sensors, [(4, "ux"), (7, "uy")], 80.0, damping=np.resize(damping, 20)[:20],
                            n_lines=801, noise=1e-3, seed=3, n_modes=20)
    ident = identify(frf, (1.0, 70.0))
    return spec, frf, md, ident, damping


def test_frequencies_within_stated_interval_and_shapes_mac(portal_case):
    spec, frf, md, ident, damping = portal_case
    f_true = md.elastic_frequencies_hz[:4]  # 5.8, 22.7, 43.3, 49.6 Hz in 1-70 Hz; the next is 94 Hz
    assert ident.frequencies_hz.size == 4, ident.frequencies_hz
    rows = [spec_index(spec, s) for s in frf.sensors]
    for j, k in enumerate(_paired(ident, f_true)):
        assert k is not None
        half = ident.frequencies_hz[k] * ident.frequency_pct[k] / 100
        # Twice the stated half-width (3.5 standard deviations): a 1-in-2000 event per mode.
        assert abs(ident.frequencies_hz[k] - f_true[j]) <= 2 * half
        assert abs(ident.damping[k] - damping[j]) <= 5 * ident.damping_std[k] + 1e-4
        assert mac_np(ident.shapes[:, k], md.elastic_shapes[rows, j]) > 0.99
        assert ident.mpc[k] > 0.99
    assert np.allclose(np.max(np.abs(ident.shapes), axis=0), 1.0)


def spec_index(spec, sensor):
    from jaxupdate import frame_affine_model

    return frame_affine_model(spec, params=[]).dof_index(f"{sensor[0]}:{sensor[1]}")


def test_to_measured_carries_per_mode_uncertainty(portal_case):
    *_, ident, _ = portal_case
    m = ident.to_measured()
    assert np.allclose(m.frequency_pct_per_mode, 100 * math.sqrt(3) * ident.frequency_std_hz / ident.frequencies_hz)
    assert m.frequency_pct == pytest.approx(float(np.sqrt(np.mean(m.frequency_pct_per_mode**2))))
    assert m.select([1]).frequency_pct_per_mode.tolist() == [m.frequency_pct_per_mode[1]]
    assert np.all(m.shape_pct_per_mode > 0)


def test_close_modes_one_percent_apart_are_separated():
    # Modes written down: 60 and 60.6 Hz (1 % apart), both 1 % damped, seen by two excitations.
    fr = np.array([30.0, 60.0, 60.6, 130.0])
    zeta = np.array([0.02, 0.01, 0.01, 0.03])
    rng = np.random.default_rng(99)
    phi = rng.normal(size=(8, 4))
    phi[0] = 1.0
    phi[1] = [1.0, -1.0, 1.0, -1.0]
    f = np.linspace(0.0, 200.0, 2001)
    w, wr = 2 * np.pi * f[:, None], 2 * np.pi * fr
    h = np.einsum("or,ir,fr->oif", phi, phi[:2], 1.0 / (wr**2 - w**2 + 2j * zeta * wr * w))
    noise = np.random.default_rng(1)
    h = h + 1e-3 * np.abs(h).max(axis=2, keepdims=True) * (noise.normal(size=h.shape) + 1j * noise.normal(size=h.shape)) / np.sqrt(2)
    data = MeasuredFRF(f, h, [(k + 1, "uy") for k in range(8)], [(1, "uy"), (2, "uy")])
    ident = identify(data, (10.0, 190.0))
    assert ident.frequencies_hz.size == 4
    for j, k in enumerate(_paired(ident, fr, tol=0.003)):
        assert k is not None, f"{fr[j]} Hz not found in {ident.frequencies_hz}"
        assert mac_np(ident.shapes[:, k], phi[:, j]) > 0.99


def test_mode_with_node_at_driving_point_is_missing_not_invented():
    # Pinned-roller beam driven at midspan: its second bending mode (288 Hz) has a node there.
    spec = beam(8, 2.0, supports=[(1, ("ux", "uy")), (9, ("uy",))])
    sensors = [(n, "uy") for n in range(2, 9)]
    frf, md = simulated_frf(spec, [], [], sensors, [(5, "uy")], 1000.0, damping=0.02, n_lines=1001, noise=1e-3, seed=0)
    ident = identify(frf, (20.0, 900.0), max_order=24)
    f = md.elastic_frequencies_hz  # 72.1, 288.5, 647.6 (bending), 649.7 (axial, not seen in uy) ...
    assert np.all(np.abs(ident.frequencies_hz - f[1]) > 0.05 * f[1]), ident.frequencies_hz
    found = _paired(ident, [f[0], f[2]], tol=0.01)
    assert None not in found
    assert ident.frequencies_hz.size == 2
    assert not ident.warnings
    # Asked for by name, the unseen mode is refused, not fitted to noise.
    with pytest.raises(InputError, match=r"--pick\[0\]: no stable pole within 2 % of 288"):
        identify(frf, (20.0, 900.0), max_order=24, pick_hz=[float(f[1])])


def test_pick_takes_the_named_poles_and_refuses_where_none_is(portal_case):
    _, frf, md, ident, _ = portal_case
    picked = identify(frf, (1.0, 70.0), pick_hz=[22.6, 49.7])
    assert picked.frequencies_hz.size == 2
    assert np.allclose(picked.frequencies_hz, md.elastic_frequencies_hz[[1, 3]], rtol=1e-3)
    assert "picked by the user" in picked.stabilization.rule
    # The unpicked 43 Hz mode stays in the fit: the picked ones keep their accuracy.
    k = [int(np.argmin(np.abs(ident.frequencies_hz - f))) for f in picked.frequencies_hz]
    assert np.allclose(picked.frequency_std_hz, ident.frequency_std_hz[k], rtol=0.05)
    with pytest.raises(InputError, match=r"--pick\[1\].*no stable pole"):
        identify(frf, (1.0, 70.0), pick_hz=[22.6, 33.0])


def test_no_stable_pole_in_band_is_refused(portal_case):
    _, frf, *_ = portal_case
    with pytest.raises(InputError, match="--band: no stable pole in the band"):
        identify(frf, (60.0, 75.0))


def test_real_mode_undoes_a_rotation_and_measures_complexity():
    phi = np.array([0.3, -1.0, 0.7, 0.1])
    real, mpc, mpd = real_mode(phi * np.exp(0.7j) * 2.5)
    assert np.allclose(real, phi / phi[1])
    assert mpc == pytest.approx(1.0) and mpd == pytest.approx(0.0, abs=1e-9)
    # Two equal components in quadrature: no line in the complex plane fits (MPC 0).
    _, mpc, mpd = real_mode(np.array([1.0, 1.0j]))
    assert mpc == pytest.approx(0.0, abs=1e-12) and mpd == pytest.approx(45.0)


def test_frac_is_one_for_a_scaled_frf_and_drops_for_a_shifted_peak():
    f = np.linspace(1, 100, 500)
    h = 1 / (50.0**2 - f**2 + 2j * 0.02 * 50 * f)
    g = 1 / (53.0**2 - f**2 + 2j * 0.02 * 53 * f)
    assert frac(h, -3.0 * h) == pytest.approx(1.0)
    assert frac(h, g) < 0.5


@pytest.mark.slow
def test_stated_interval_covers_as_stated():
    """Over 50 noise seeds the true frequency lies inside f (1 +- frequency_pct/100) about INTERVAL_COVERAGE of the time."""
    fr = np.asarray(FREQUENCIES_HZ)
    inside, z = [], []
    for seed in range(50):
        ident = identify(three_mode_frf(3e-3, seed), (5.0, 190.0), max_order=24)
        assert ident.frequencies_hz.size == 3
        err = ident.frequencies_hz - fr
        inside.append(np.abs(err) <= ident.frequencies_hz * ident.frequency_pct / 100)
        z.append(err / ident.frequency_std_hz)
    coverage = float(np.mean(inside))
    # 150 intervals: binomial standard deviation 0.023 around the nominal 0.917.
    assert abs(coverage - INTERVAL_COVERAGE) <= 0.09, coverage
    assert 0.7 <= float(np.std(z)) <= 1.3
    # Unkind: noise of 2 % of |H| on every line (largest at the peaks), no coherence to say so.
    z = []
    for seed in range(20):
        ident = identify(three_mode_frf(0.02, 100 + seed, multiplicative=True), (5.0, 190.0), max_order=24)
        z.append((ident.frequencies_hz - fr) / ident.frequency_std_hz)
    assert float(np.max(np.std(z, axis=0))) <= 1.6
