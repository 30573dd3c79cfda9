import jax

jax.config.update("jax_enable_x64", True)

import json  # noqa: E402

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import scipy.linalg  # noqa: E402

from jaxupdate.modal._pairing import Pairing, pair_modes
from jaxupdate.correlation._table import correlation_table  # noqa: E402
from jaxupdate.modal._mac import (  # noqa: E402
    auto_mac,
    comac,
    frequency_error_pct,
    mac,
    modal_scale_factor,
    shape_error_pct,
    shape_norm_error_pct,
)


def _orthonormal_modes(n=10, m=6, seed=0):
    """Eigenvectors of a random SPD matrix (M = I): exactly orthogonal shapes."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(n, n))
    _, vecs = scipy.linalg.eigh(a @ a.T + n * np.eye(n))
    return vecs[:, :m]


# ---------------------------------------------------------------- MAC


def test_mac_by_hand():
    assert float(mac(np.array([1.0, 0.0]), np.array([1.0, 1.0]))) == pytest.approx(0.5)
    a, x = np.array([1.0, 2.0, 3.0]), np.array([3.0, 2.0, 1.0])
    assert float(mac(a, x)) == pytest.approx(100.0 / 196.0, rel=1e-14)
    phi_a = np.array([[1.0, 0.0], [0.0, 1.0]])
    phi_x = np.array([[1.0, 1.0, 0.0], [1.0, -2.0, 1.0]])
    expected = np.array([[0.5, 1.0 / 5.0, 0.0], [0.5, 4.0 / 5.0, 1.0]])
    out = mac(phi_a, phi_x)
    assert out.shape == (2, 3)
    np.testing.assert_allclose(out, expected, rtol=1e-14, atol=1e-15)


def test_mac_identical_scaled_and_sign_flipped_is_one():
    phi = np.random.default_rng(1).normal(size=(7, 4))
    scaled = phi * np.array([3.0, -0.01, 250.0, -1.0])
    np.testing.assert_allclose(np.diag(mac(phi, scaled)), 1.0, rtol=1e-13)
    np.testing.assert_allclose(np.diag(auto_mac(phi)), 1.0, rtol=1e-13)
    # Huge and tiny magnitudes do not under/overflow.
    np.testing.assert_allclose(np.diag(mac(phi * 1e-200, phi * 1e200)), 1.0, rtol=1e-13)


def test_mac_of_orthogonal_modes_is_identity():
    phi = _orthonormal_modes()
    np.testing.assert_allclose(auto_mac(phi), np.eye(phi.shape[1]), atol=1e-14)


def test_mass_weighted_mac_of_m_orthogonal_modes_is_identity():
    rng = np.random.default_rng(2)
    a, b = rng.normal(size=(6, 6)), rng.normal(size=(6, 6))
    k, m = a @ a.T + 6 * np.eye(6), b @ b.T + 6 * np.eye(6)
    _, phi = scipy.linalg.eigh(k, m)
    l_factor = np.linalg.cholesky(m)  # M = L L^T, so phi^T M phi = (L^T phi)^T (L^T phi)
    np.testing.assert_allclose(auto_mac(l_factor.T @ phi), np.eye(6), atol=1e-12)
    # Without the mass weighting, M-orthogonal modes are not orthogonal.
    assert np.max(np.abs(auto_mac(phi) - np.eye(6))) > 1e-3


def test_mac_zero_vector_gives_zero_not_nan():
    phi = np.array([[1.0, 0.0], [2.0, 0.0]])
    out = np.asarray(mac(phi, phi))
    assert np.all(np.isfinite(out))
    np.testing.assert_allclose(out, [[1.0, 0.0], [0.0, 0.0]])
    grad = jax.grad(lambda a: mac(a, jnp.array([1.0, 2.0])))(jnp.zeros(2))
    assert np.all(np.isfinite(np.asarray(grad)))


def test_mac_under_jit_and_shape_checks():
    phi = np.random.default_rng(3).normal(size=(5, 3))
    np.testing.assert_allclose(jax.jit(mac)(phi, phi[:, :2]), mac(phi, phi[:, :2]), rtol=1e-14)
    with pytest.raises(ValueError, match="sensors"):
        mac(phi, phi[:4])


# ---------------------------------------------------------------- MSF, COMAC


def test_modal_scale_factor_recovers_known_scale():
    phi = np.random.default_rng(4).normal(size=(6, 3))
    scale = np.array([2.5, -0.3, 1e-6])
    # MSF(a, x) scales x to a: a = scale * x  ->  MSF = scale.
    np.testing.assert_allclose(modal_scale_factor(scale * phi, phi), scale, rtol=1e-13)
    np.testing.assert_allclose(modal_scale_factor(phi, scale * phi), 1.0 / scale, rtol=1e-13)
    assert float(modal_scale_factor(np.array([1.0, 1.0]), np.array([2.0, 0.0]))) == pytest.approx(0.5)
    assert float(modal_scale_factor(np.array([1.0, 1.0]), np.zeros(2))) == 0.0


def test_comac_identical_shapes_is_one():
    phi = np.random.default_rng(5).normal(size=(8, 4))
    np.testing.assert_allclose(comac(phi, phi), 1.0, rtol=1e-13)
    # Any scale and sign per mode.
    np.testing.assert_allclose(comac(phi, phi * np.array([-2.0, 0.5, 7.0, -1e-3])), 1.0, rtol=1e-13)


def test_comac_against_loop_reference_and_localizes_a_bad_sensor():
    rng = np.random.default_rng(6)
    a = rng.normal(size=(6, 3))
    a = a / np.max(np.abs(a), axis=0)  # the function brings columns of phi_a to a unit max
    x = a * np.array([-3.0, 0.2, 5.0]) * (1.0 + 0.01 * rng.normal(size=a.shape))
    x[4, :] *= np.array([1.0, 5.0, 0.1])  # sensor 4 is wrong in two modes
    ref = np.empty(6)
    msf = [a[:, r] @ x[:, r] / (x[:, r] @ x[:, r]) for r in range(3)]
    xs = np.column_stack([msf[r] * x[:, r] for r in range(3)])
    for i in range(6):
        num = sum(abs(a[i, r] * xs[i, r]) for r in range(3)) ** 2
        den = sum(a[i, r] ** 2 for r in range(3)) * sum(xs[i, r] ** 2 for r in range(3))
        ref[i] = num / den
    out = np.asarray(comac(a, x))
    np.testing.assert_allclose(out, ref, rtol=1e-12)
    assert np.argmin(out) == 4
    assert np.all((out >= 0) & (out <= 1 + 1e-12))


# ---------------------------------------------------------------- errors


def test_frequency_error():
    np.testing.assert_allclose(frequency_error_pct([100.0, 50.0], [110.0, 45.0]), [10.0, -10.0])
    np.testing.assert_allclose(frequency_error_pct([100.0, 50.0], [110.0, 45.0], absolute=True), [10.0, 10.0])
    # The paper's Table 2, first pair: 24.17 Hz test, 45.15 Hz model, Err_f = 86.80 %.
    assert float(frequency_error_pct(24.17, 45.15, absolute=True)) == pytest.approx(86.80, abs=0.005)


def test_shape_errors_by_hand():
    z_m, z_t = np.array([1.0, 0.0]), np.array([1.0, 1.0])
    # MSF = z_t.z_m / z_t.z_t = 1/2, z_s = [0.5, 0.5]; ||z_s - z_m|| = ||z_s|| = sqrt(0.5).
    assert float(shape_error_pct(z_t, z_m)) == pytest.approx(100.0, rel=1e-13)
    assert float(shape_norm_error_pct(z_t, z_m)) == pytest.approx(100.0 * (1.0 - np.sqrt(2.0)), rel=1e-13)


def test_shape_errors_zero_for_same_shape_any_scale_and_closed_forms():
    rng = np.random.default_rng(7)
    z_m = rng.normal(size=(9, 3))
    np.testing.assert_allclose(shape_error_pct(-40.0 * z_m, z_m), 0.0, atol=1e-12)
    np.testing.assert_allclose(shape_norm_error_pct(0.01 * z_m, z_m), 0.0, atol=1e-12)
    z_t = z_m + 0.3 * rng.normal(size=z_m.shape)
    c = np.diag(np.asarray(mac(z_t, z_m)))
    np.testing.assert_allclose(shape_error_pct(7.0 * z_t, z_m), 100 * np.sqrt((1 - c) / c), rtol=1e-12)
    np.testing.assert_allclose(shape_norm_error_pct(z_t, z_m), 100 * (1 - 1 / np.sqrt(c)), rtol=1e-12)


# ---------------------------------------------------------------- pairing


def test_pairing_recovers_shuffled_rescaled_flipped_noisy_modes():
    rng = np.random.default_rng(8)
    model = _orthonormal_modes(n=12, m=8, seed=8)
    perm = rng.permutation(8)
    scale = rng.uniform(0.1, 10.0, size=8) * rng.choice([-1.0, 1.0], size=8)
    test = model[:, perm] * scale + 0.03 * np.abs(scale) * rng.normal(size=(12, 8))
    p = pair_modes(test, model)
    assert isinstance(p, Pairing)
    np.testing.assert_array_equal(p.test, np.arange(8))
    np.testing.assert_array_equal(p.model, perm)
    assert p.unpaired_test.size == 0 and p.unpaired_model.size == 0
    assert np.all(p.mac > 0.9)
    np.testing.assert_allclose(p.mac, np.asarray(mac(test, model))[p.test, p.model])


def test_unpartnered_test_mode_stays_unpaired_and_more_test_than_model_modes():
    full = _orthonormal_modes(n=10, m=7, seed=9)
    model = full[:, :5]
    # Test modes: model modes 3, 0, 4, a mode the model lacks (full[:, 6]), 1, 2, and another (full[:, 5]).
    test = full[:, [3, 0, 4, 6, 1, 2, 5]] * np.array([2.0, -1.0, 0.5, 3.0, -4.0, 1.0, 1.0])
    p = pair_modes(test, model)
    np.testing.assert_array_equal(p.test, [0, 1, 2, 4, 5])
    np.testing.assert_array_equal(p.model, [3, 0, 4, 1, 2])
    np.testing.assert_array_equal(p.unpaired_test, [3, 6])
    assert p.n_pairs == 5 == len(p)


def test_more_model_than_test_modes():
    model = _orthonormal_modes(n=10, m=8, seed=10)
    test = model[:, [6, 2]] * np.array([-1.0, 5.0])
    p = pair_modes(test, model)
    np.testing.assert_array_equal(p.model, [6, 2])
    np.testing.assert_array_equal(p.unpaired_model, [0, 1, 3, 4, 5, 7])


def _at(deg):
    return np.array([np.cos(np.radians(deg)), np.sin(np.radians(deg))])


def test_pairing_is_optimal_not_greedy():
    # MAC = cos^2 of the angle. Greedy (largest MAC first) pairs t0-m0 (0.970)
    # then t1-m1 (0.067); the optimum is t0-m1 (0.413) + t1-m0 (0.933).
    model = np.column_stack([_at(0), _at(60)])
    test = np.column_stack([_at(10), _at(-15)])
    p = pair_modes(test, model, mac_threshold=0.3)
    np.testing.assert_array_equal(p.test, [0, 1])
    np.testing.assert_array_equal(p.model, [1, 0])
    np.testing.assert_allclose(p.mac, [np.cos(np.radians(50)) ** 2, np.cos(np.radians(15)) ** 2])
    # At the default threshold, the weak pair is dropped and reported.
    p = pair_modes(test, model)
    np.testing.assert_array_equal(p.test, [1])
    np.testing.assert_array_equal(p.unpaired_test, [0])


def test_frequency_breaks_mac_ties_only():
    shape = np.array([1.0, 2.0, -1.0])
    other = np.array([2.0, -1.0, 0.0])
    model = np.column_stack([shape, shape, other])
    p = pair_modes(shape[:, None], model, [19.5], [10.0, 20.0, 19.5])
    np.testing.assert_array_equal(p.model, [1])
    # A clear MAC difference wins over the frequency (1.8 x: within OVERRIDE_RATIO).
    p = pair_modes(shape[:, None], np.column_stack([other + 0.1 * shape, shape]), [10.0], [10.0, 18.0])
    np.testing.assert_array_equal(p.model, [1])


def test_pairing_edge_cases():
    model = _orthonormal_modes(n=5, m=3, seed=11)
    p = pair_modes(np.zeros((5, 0)), model)
    assert p.n_pairs == 0 and p.unpaired_model.tolist() == [0, 1, 2]
    with pytest.raises(ValueError, match="mac_threshold"):
        pair_modes(model, model, mac_threshold=1.5)
    with pytest.raises(ValueError, match="NaN"):
        pair_modes(np.full((5, 1), np.nan), model)


# ---------------------------------------------------------------- table


def test_correlation_table():
    model = _orthonormal_modes(n=8, m=4, seed=12)
    f_model = np.array([10.0, 20.0, 30.0, 40.0])
    test = model[:, [1, 0]] * np.array([-3.0, 0.5])
    f_test = np.array([21.0, 9.0])
    rows = correlation_table(test, model, f_test, f_model)
    assert [r["test"] for r in rows] == [1, 2]
    assert [r["model"] for r in rows] == [2, 1]
    assert set(rows[0]) == {
        "test", "model", "f_test_hz", "f_model_hz", "frequency_error_pct",
        "mac", "shape_error_pct", "shape_norm_error_pct", "msf",
    }
    assert rows[0]["frequency_error_pct"] == pytest.approx((20.0 - 21.0) / 21.0 * 100.0)
    assert rows[1]["frequency_error_pct"] == pytest.approx((10.0 - 9.0) / 9.0 * 100.0)
    assert rows[0]["mac"] == pytest.approx(1.0)
    assert rows[0]["msf"] == pytest.approx(-1.0 / 3.0)
    assert rows[1]["msf"] == pytest.approx(2.0)
    assert rows[0]["shape_error_pct"] == pytest.approx(0.0, abs=1e-10)
    for r in rows:
        assert all(type(v) in (int, float) for v in r.values())
    json.dumps(rows)
    # An explicit pairing is used as given.
    p = pair_modes(test, model)
    assert correlation_table(test, model, f_test, f_model, p) == rows


# ---------------------------------------------------------------- pairing with frequency sense, clusters


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_mac_plausible_but_frequency_absurd_partner_is_left_unpaired(seed):
    # Through few sensors a test mode at 34 Hz looks like the model's 272 Hz mode
    # (spatial aliasing, MAC ~ 0.6); the model's 34 Hz mode is not in the set.
    rng = np.random.default_rng(seed)
    q = _orthonormal_modes(n=6, m=4, seed=20 + seed)
    f_model = np.array([50.0, 120.0, 200.0, 272.0])
    w = rng.normal(size=6)
    w -= q @ (q.T @ w)  # a shape the four model modes do not contain
    alias = q[:, 3] + (0.7 + 0.05 * seed) * w / np.linalg.norm(w)  # MAC with q3: 1 / (1 + c^2), 0.61 to 0.67
    test = np.column_stack([q[:, 0] + 0.02 * rng.normal(size=6), alias])
    f_test = np.array([51.0, 34.0])
    m = np.asarray(mac(test, q))
    assert 0.5 <= m[1, 3] < 0.9  # MAC alone would pair it
    assert pair_modes(test, q, f_test, f_model, freq_window=None).model.tolist() == [0, 3]
    p = pair_modes(test, q, f_test, f_model)
    assert p.test.tolist() == [0] and p.model.tolist() == [0]
    assert p.unpaired_test.tolist() == [1] and p.out_of_window.tolist() == [1]
    # an overwhelming MAC pairs across the window (a mode the model has badly wrong, 1.7 x) ...
    clear = np.column_stack([test[:, 0], q[:, 3]])
    assert pair_modes(clear, q, [51.0, 160.0], f_model).model.tolist() == [0, 3]
    # ... but not eight times away, where even a MAC of 1 is aliasing (OVERRIDE_RATIO)
    p = pair_modes(clear, q, f_test, f_model)
    assert p.model.tolist() == [0] and p.out_of_window.tolist() == [1]
    # a narrower window refuses what a wider one accepts
    assert pair_modes(alias, q, [230.0], f_model, freq_window=0.1).n_pairs == 0  # 15 % off
    assert pair_modes(alias, q, [230.0], f_model, freq_window=0.3).model.tolist() == [3]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_shuffled_and_rotated_bases_inside_a_cluster_pair_correctly(seed):
    rng = np.random.default_rng(seed)
    q = _orthonormal_modes(n=14, m=7, seed=30 + seed)
    f_model = np.array([10.0, 20.0, 20.0, 20.0, 31.0, 45.0, 45.0])  # a triple and a double cluster
    r3, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    r2, _ = np.linalg.qr(rng.normal(size=(2, 2)))
    truth = q.copy()
    truth[:, 1:4] = q[:, 1:4] @ r3  # the test structure's modes: another basis of each eigenspace
    truth[:, 5:7] = q[:, 5:7] @ r2
    perm = rng.permutation(7)
    test = truth[:, perm] * rng.choice([-1.0, 1.0], 7) + 0.01 * rng.normal(size=(14, 7))
    f_test = np.array([10.0, 20.1, 19.9, 20.0, 31.0, 45.2, 44.8])[perm]
    raw = np.asarray(mac(test, q))
    p = pair_modes(test, q, f_test, f_model)
    assert p.n_pairs == 7 and p.unpaired_test.size == 0
    assert {tuple(idx) for idx, _ in p.clusters} == {(1, 2, 3), (5, 6)}
    for idx, Q in p.clusters:
        np.testing.assert_allclose(Q.T @ Q, np.eye(len(idx)), atol=1e-12)
    assert np.all(p.mac > 0.99), p.mac
    # each test mode pairs inside its own eigenspace, with the rotated model vector equal to its shape
    group = {0: 0, 1: 1, 2: 1, 3: 1, 4: 4, 5: 5, 6: 5}
    for t, m_ in zip(p.test, p.model):
        assert group[int(m_)] == group[int(perm[t])]
    rot = p.rotate(q)
    np.testing.assert_allclose(np.diag(np.asarray(mac(test[:, p.test], rot[:, p.model]))), p.mac, rtol=1e-12)
    # the raw basis pairs poorly where the rotation was large (the reason for rotating)
    assert min(raw[t, m_] for t, m_ in zip(p.test, p.model)) < p.mac.min()
    rows = correlation_table(test, q, f_test, f_model, p)
    assert all(r["mac"] > 0.99 for r in rows)


def test_freq_window_option_on_the_command_line(capsys):
    from jaxupdate.cli._main import build_parser

    parser = build_parser()
    for cmd in (["correlate", "m.toml", "d.json"], ["localize", "m.toml", "d.json"],
                ["update", "m.toml", "d.json", "--out", "u.toml"]):
        assert parser.parse_args(cmd).freq_window == pytest.approx(0.3)
        assert parser.parse_args(cmd + ["--freq-window", "12.5"]).freq_window == pytest.approx(0.125)
        assert parser.parse_args(cmd + ["--freq-window", "off"]).freq_window is None
        with pytest.raises(SystemExit) as e:
            parser.parse_args(cmd + ["--freq-window", "-5"])
        assert e.value.code == 2
    assert "positive percentage" in capsys.readouterr().err


def test_a_pair_beyond_the_window_wins_only_by_a_clear_margin_in_shape():
    # one test mode at 100 Hz; model modes at 110 Hz (in the window) and 150 Hz (beyond it, MAC >= 0.9)
    def shapes(mac_in, mac_beyond):
        t = np.array([[1.0], [0.0], [0.0]])
        a, b = np.arccos(np.sqrt(mac_in)), np.arccos(np.sqrt(mac_beyond))
        return t, np.array([[np.cos(a), np.cos(b)], [np.sin(a), 0.0], [0.0, np.sin(b)]])

    t, m = shapes(0.88, 0.94)  # through five sensors: the in-window mode, a little less alike
    p = pair_modes(t, m, [100.0], [110.0, 150.0])
    assert list(p.model) == [0] and p.mac[0] == pytest.approx(0.88)
    t, m = shapes(0.55, 0.97)  # the shape says it clearly: a large local error of the model
    p = pair_modes(t, m, [100.0], [110.0, 150.0])
    assert list(p.model) == [1] and p.mac[0] == pytest.approx(0.97)
