"""Interval and fuzzy linear algebra against published values and brute force."""

import itertools

import numpy as np
import pytest

from jaxupdate.updating._interval import (
    TriangularFuzzy,
    alpha_cuts,
    alpha_levels,
    fmk_embedding,
    fmk_lstsq,
    fmk_solve,
    fuzzy_area,
    fuzzy_lstsq,
    interval_lstsq,
    residual_hull,
)

S_FMK = np.array([[1.0, -1.0], [1.0, 3.0]])


def test_fmk_example_1_published_solution():
    # Friedman, Ming & Kandel (1998), Example 1: x1 - x2 = (r, 2 - r), x1 + 3 x2 = (4 + r, 7 - 2 r).
    for r in np.linspace(0.0, 1.0, 11):
        lo = np.array([r, 4.0 + r])
        hi = np.array([2.0 - r, 7.0 - 2.0 * r])
        x_lo, x_hi = (np.asarray(a) for a in fmk_solve(S_FMK, lo, hi))
        np.testing.assert_allclose(x_lo, [1.375 + 0.625 * r, 0.875 + 0.125 * r], atol=1e-12)
        np.testing.assert_allclose(x_hi, [2.875 - 0.875 * r, 1.375 - 0.375 * r], atol=1e-12)


def test_fmk_embedding_blocks_and_decoupling():
    E = np.asarray(fmk_embedding(S_FMK))
    np.testing.assert_array_equal(E, [[1, 0, 0, 1], [1, 3, 0, 0], [0, 1, 1, 0], [0, 0, 1, 3]])
    c, r = np.array([1.0, 5.5]), np.array([1.0, 1.5])
    x_c, x_r = (np.asarray(a) for a in fmk_lstsq(S_FMK, c, r))
    np.testing.assert_allclose(x_c, np.linalg.solve(S_FMK, c), atol=1e-12)
    np.testing.assert_allclose(x_r, np.linalg.solve(np.abs(S_FMK), r), atol=1e-12)


def test_exact_hull_wider_than_fmk_at_r0():
    # The notes: at r = 0 the exact hull of x1 is [1.0, 3.25], wider than FMK's [1.375, 2.875].
    c, r = np.array([1.0, 5.5]), np.array([1.0, 1.5])
    x_c, x_r = (np.asarray(a) for a in interval_lstsq(S_FMK, c, r))
    np.testing.assert_allclose([x_c[0] - x_r[0], x_c[0] + x_r[0]], [1.0, 3.25], atol=1e-12)


def _vertices(b_c, b_r):
    for signs in itertools.product((-1.0, 1.0), repeat=b_c.size):
        yield b_c + np.array(signs) * b_r


def test_hull_is_exact_against_vertex_enumeration():
    rng = np.random.default_rng(0)
    S = rng.normal(size=(7, 3))
    b_c, b_r = rng.normal(size=7), rng.uniform(0.1, 0.5, 7)
    x_c, x_r = (np.asarray(a) for a in interval_lstsq(S, b_c, b_r))
    e_c, e_r = (np.asarray(a) for a in residual_hull(S, b_c, b_r))
    X = np.array([np.linalg.lstsq(S, b, rcond=None)[0] for b in _vertices(b_c, b_r)])
    E = np.array([b - S @ np.linalg.lstsq(S, b, rcond=None)[0] for b in _vertices(b_c, b_r)])
    np.testing.assert_allclose(X.min(0), x_c - x_r, atol=1e-12)
    np.testing.assert_allclose(X.max(0), x_c + x_r, atol=1e-12)
    np.testing.assert_allclose(E.min(0), e_c - e_r, atol=1e-12)
    np.testing.assert_allclose(E.max(0), e_c + e_r, atol=1e-12)
    # Interval arithmetic b~ - S dp~ over-counts the spread.
    naive = b_r + np.abs(S) @ x_r
    assert np.all(naive >= e_r - 1e-12) and np.any(naive > e_r + 1e-6)


def test_triangular_cuts_and_area():
    t = TriangularFuzzy(np.array([0.0, -1.0]), np.array([1.0, 0.0]), np.array([4.0, 0.5]))
    alphas = alpha_levels()
    assert alphas.shape == (11,) and alphas[0] == 0.0 and alphas[-1] == 1.0
    lo, hi = t.cuts(alphas)
    assert lo.shape == (11, 2)
    np.testing.assert_allclose(lo[0], t.lower)
    np.testing.assert_allclose(hi[0], t.upper)
    np.testing.assert_allclose(lo[-1], t.peak)
    np.testing.assert_allclose(hi[-1], t.peak)
    np.testing.assert_allclose(lo[5], [0.5, -0.5])
    np.testing.assert_allclose(np.asarray(fuzzy_area(alphas, lo, hi)), t.area)
    np.testing.assert_allclose(t.area, [2.0, 0.75])
    s = TriangularFuzzy.symmetric([1.0], [0.2]) - np.array([0.5])
    np.testing.assert_allclose([s.lower[0], s.peak[0], s.upper[0]], [0.3, 0.5, 0.7])


def test_fuzzy_lstsq_cuts_are_hulls_per_level():
    rng = np.random.default_rng(1)
    S = rng.normal(size=(6, 2))
    t = TriangularFuzzy.symmetric(rng.normal(size=6), rng.uniform(0.1, 0.3, 6))
    alphas = alpha_levels(11)
    lo, hi = alpha_cuts(t.lower, t.peak, t.upper, alphas)
    x_lo, x_hi, e_lo, e_hi = (np.asarray(a) for a in fuzzy_lstsq(S, lo, hi, alphas))
    for k, a in enumerate(alphas):
        c, r = interval_lstsq(S, t.peak, (1.0 - a) * (t.upper - t.peak))
        np.testing.assert_allclose(x_lo[k], np.asarray(c - r), atol=1e-12)
        np.testing.assert_allclose(x_hi[k], np.asarray(c + r), atol=1e-12)
    # The area of dp~ is |S^+| b_r: the centre (the discrepancy) does not enter.
    area = np.asarray(fuzzy_area(alphas, x_lo, x_hi))
    np.testing.assert_allclose(area, np.abs(np.linalg.pinv(S)) @ (t.upper - t.peak), rtol=1e-12)
    assert np.all(e_hi >= e_lo)
    f_lo, f_hi, _, _ = (np.asarray(a) for a in fuzzy_lstsq(S, lo, hi, alphas, solver="fmk"))
    np.testing.assert_allclose(0.5 * (f_lo + f_hi), 0.5 * (x_lo + x_hi), atol=1e-12)
    with pytest.raises(ValueError, match="solver"):
        fuzzy_lstsq(S, lo, hi, alphas, solver="nope")
