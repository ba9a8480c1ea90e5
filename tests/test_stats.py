"""experiments.stats: the permutation test and the bootstrap interval, against hand counts."""

import numpy as np
import pytest

from experiments import stats


def test_permutation_test_by_hand():
    # 3 vs 3 seeds: 20 splits; the observed split is the most extreme one.
    assert stats.permutation_p(np.array([3.0, 4, 5]), np.array([0.0, 1, 2])) == pytest.approx(
        1 / 20
    )
    # Identical groups: every split is at least as extreme as a difference of 0.
    assert stats.permutation_p(np.ones(3), np.ones(3)) == 1.0
    # 2 vs 2, a = {1, 3}, b = {0, 2}: differences of the 6 splits are 2, 1, 0, 0, -1, -2 (mean of
    # the first pair minus the second); observed 1 -> 2 of 6 at least as large.
    assert stats.permutation_p(np.array([1.0, 3]), np.array([0.0, 2])) == pytest.approx(2 / 6)


def test_bootstrap_interval():
    # Constant groups: every resample has the same difference.
    assert stats.bootstrap_ci(np.full(5, 0.7), np.full(5, 0.2)) == pytest.approx((0.5, 0.5))
    # a = {0, 1}: a resample's mean is 0, 0.5 or 1 with probabilities 1/4, 1/2, 1/4, so the 95%
    # interval of mean(a) - 0 is [0, 1] and the 40% one is [0.5, 0.5].
    a, b = np.array([0.0, 1.0]), np.zeros(3)
    assert stats.bootstrap_ci(a, b) == pytest.approx((0.0, 1.0))
    assert stats.bootstrap_ci(a, b, level=0.4) == pytest.approx((0.5, 0.5))
    lo, hi = stats.bootstrap_ci(np.arange(5.0), np.arange(5.0) + 10)
    assert lo < -10 < hi < -8


def test_the_tail_is_the_last_tenth_at_least_five_episodes():
    # 10% rounded, never fewer than 5, never more than the run has.
    cases = {1: 1, 4: 4, 5: 5, 10: 5, 54: 5, 56: 6, 100: 10, 10_000: 1000}
    assert {n: stats.tail_length(n) for n in cases} == cases


def test_p_values_print_three_decimals_or_two_digits_below_a_thousandth():
    assert stats.format_p(0.4681) == "0.468" and stats.format_p(0.001) == "0.001"
    p = stats.permutation_p(np.arange(10.0) + 10, np.arange(10.0))  # every a above every b
    assert p == pytest.approx(1 / 184756) and stats.format_p(p) == "5.4e-06"
