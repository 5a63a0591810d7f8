"""The shared robust statistics (stages/robust.py) and run finder (stages/spans.py)."""
import numpy as np

from stages import robust
from stages.spans import true_runs


def test_true_runs_are_half_open_and_reach_both_ends():
    assert true_runs(np.array([], bool)) == []
    assert true_runs(np.zeros(4, bool)) == []
    assert true_runs(np.ones(3, bool)) == [(0, 3)]
    assert true_runs(np.array([1, 1, 0, 1, 0, 0, 1], bool)) == [(0, 2), (3, 4), (6, 7)]


def test_mad_sigma_is_the_normal_sigma_and_ignores_missing_residuals():
    r = np.random.default_rng(0).normal(0.0, 2.0, 20_000)
    assert abs(robust.mad_sigma(r) - 2.0) < 0.05
    assert robust.mad_sigma(np.append(r, [np.nan, 1e9])) == robust.mad_sigma(np.append(r, 1e9))
    rows = np.array([[1.0, -2.0, np.nan], [3.0, 3.0, -3.0]])
    np.testing.assert_array_equal(robust.mad_sigma(rows, axis=1), robust.MAD_TO_SIGMA * np.array([1.5, 3.0]))


def test_white_noise_sigma_cancels_a_slope():
    rng = np.random.default_rng(1)
    series = 5.0 * np.arange(20_000) + rng.normal(0.0, 0.1, 20_000)
    assert abs(robust.white_noise_sigma(series) - 0.1) < 0.005
    assert np.isnan(robust.white_noise_sigma(np.array([1.0, np.nan])))


def test_huber_and_tukey_follow_squares_near_zero_and_cap_outliers():
    np.testing.assert_array_equal(robust.huber_weights(np.array([0.5, -2.0, 4.0]), 1.0), [1.0, 0.5, 0.25])
    cost = robust.tukey_cost(np.array([0.01, 100.0]))
    assert abs(cost[0] - 0.01**2) < 1e-6
    assert cost[1] == robust.TUKEY_C**2 / 3
