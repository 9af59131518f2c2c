"""Rates, intervals and two-sample tests (vimpc.stats) against closed forms."""

import math

import numpy as np
import pytest

from vimpc import stats

Z = 1.959963984540054


@pytest.mark.parametrize("k, n", [(0, 25), (3, 25), (12, 25), (25, 25), (96, 100)])
def test_wilson_interval_solves_the_score_equation(k, n):
    # The interval's ends are the p with (k/n - p)^2 = z^2 p (1 - p) / n.
    lo, hi = stats.wilson_interval(k, n)
    roots = np.sort(np.roots([1 + Z**2 / n, -(2 * k / n + Z**2 / n), (k / n) ** 2]))
    np.testing.assert_allclose([lo, hi], np.clip(roots.real, 0, 1), atol=1e-12)
    assert 0.0 <= lo <= k / n <= hi <= 1.0
    if k == 0:
        assert lo == 0.0
    if k == n:
        assert hi == 1.0


def test_wilson_interval_rejects_bad_counts():
    with pytest.raises(ValueError, match="got 5 of 4"):
        stats.wilson_interval(5, 4)
    with pytest.raises(ValueError, match="got 0 of 0"):
        stats.wilson_interval(0, 0)


def test_two_proportion_test_is_the_pooled_z_test():
    # 0.96 vs 0.64 on 25 trials each: pooled 0.8.
    z = 0.32 / math.sqrt(0.8 * 0.2 * (2 / 25))
    normal_tail = 0.5 * (1 - math.erf(z / math.sqrt(2)))
    assert stats.two_proportion_test(24, 25, 16, 25) == pytest.approx(2 * normal_tail)
    # Symmetric in the two samples, 1 for equal rates, 1 when nothing varies.
    assert stats.two_proportion_test(16, 25, 24, 25) == pytest.approx(2 * normal_tail)
    assert stats.two_proportion_test(10, 20, 5, 10) == pytest.approx(1.0)
    assert stats.two_proportion_test(25, 25, 100, 100) == 1.0
    # More trials at the same rates give a smaller p-value.
    assert stats.two_proportion_test(96, 100, 64, 100) < 2 * normal_tail


@pytest.mark.parametrize("t", [0.0, 0.5, 1.7, 4.0, -1.2])
def test_student_t_tail_matches_the_closed_forms_of_one_and_two_degrees(t):
    # df = 1 is Cauchy; df = 2 has P(T > t) = 1/2 - t / (2 sqrt(2 + t^2)).
    assert stats.student_t_sf(t, 1) == pytest.approx(
        0.5 - math.atan(t) / math.pi, abs=1e-6
    )
    assert stats.student_t_sf(t, 2) == pytest.approx(
        0.5 - t / (2 * math.sqrt(2 + t * t)), abs=1e-6
    )


def test_welch_test_against_a_direct_computation():
    a = np.array([1.0, 2.0, 3.0, 4.0])
    b = np.array([2.0, 4.0, 6.0, 8.0, 10.0])
    va, vb = a.var(ddof=1) / 4, b.var(ddof=1) / 5
    t = (a.mean() - b.mean()) / math.sqrt(va + vb)
    df = (va + vb) ** 2 / (va**2 / 3 + vb**2 / 4)
    # The two-sided tail by integrating the Student-t density numerically.
    x = np.linspace(abs(t), 2000.0, 2_000_001)
    log_c = (
        math.lgamma((df + 1) / 2) - math.lgamma(df / 2) - 0.5 * math.log(df * math.pi)
    )
    pdf = np.exp(log_c - (df + 1) / 2 * np.log1p(x**2 / df))
    tail = float(np.sum((pdf[1:] + pdf[:-1]) / 2 * np.diff(x)))
    got = stats.welch_test(a, b)
    assert got["t"] == pytest.approx(t, rel=1e-12)
    assert got["df"] == pytest.approx(df, rel=1e-12)
    assert got["p_value"] == pytest.approx(2 * tail, rel=1e-4)


def test_welch_test_degenerate_and_bad_samples():
    assert stats.welch_test([1.0, 1.0], [1.0, 1.0])["p_value"] == 1.0
    assert stats.welch_test([1.0, 1.0], [2.0, 2.0])["p_value"] == 0.0
    with pytest.raises(ValueError, match="at least 2 finite values in a"):
        stats.welch_test([1.0], [1.0, 2.0])
    with pytest.raises(ValueError, match="in b, got"):
        stats.welch_test([1.0, 2.0], [1.0, float("nan")])
