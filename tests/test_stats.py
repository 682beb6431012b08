"""jaxvis.stats against hand-worked values, scipy references and bootstrap properties."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats

from jaxvis import stats

# A fixed, unsorted sample (no random inputs): 12 seeds of one task.
SAMPLE = np.array([0.2, 0.9, 0.4, 0.75, 0.1, 0.6, 0.55, 0.3, 0.95, 0.05, 0.7, 0.45])


def test_iqm_of_one_to_eight_is_the_mean_of_the_middle_four():
    # n = 8, cut floor(8 / 4) = 2 from each end: mean(3, 4, 5, 6) = 18 / 4 = 4.5.
    assert stats.iqm([8, 1, 7, 2, 6, 3, 5, 4]) == 4.5


def test_iqm_hand_cases():
    # n = 3: floor(3 / 4) = 0 cut, the plain mean (1 + 2 + 9) / 3 = 4.
    assert stats.iqm([1, 2, 9]) == 4.0
    # n = 5: floor(5 / 4) = 1 cut, the outlier 100 goes: mean(1, 2, 3) = 2.
    assert stats.iqm([100, 1, 2, 3, 0]) == 2.0
    # A [runs=2, tasks=3] matrix flattens to 6 scores 0..5, cut floor(6 / 4) = 1 per end:
    # mean(1, 2, 3, 4) = 2.5.
    assert stats.iqm([[0, 5, 2], [3, 1, 4]]) == 2.5


def test_iqm_matches_scipy_trim_mean_along_an_axis():
    matrix = SAMPLE.reshape(4, 3)
    np.testing.assert_allclose(stats.iqm(matrix, axis=0), scipy.stats.trim_mean(matrix, 0.25))
    assert stats.iqm(matrix) == pytest.approx(scipy.stats.trim_mean(SAMPLE, 0.25))


def test_probability_of_improvement_matches_mann_whitney_u():
    x, y = SAMPLE[:7, None], np.array([0.5, 0.5, 0.8, 0.1, 0.33])[:, None]
    u = scipy.stats.mannwhitneyu(x[:, 0], y[:, 0]).statistic  # U of x, ties counted 1/2
    assert stats.probability_of_improvement(x, y) == pytest.approx(u / (7 * 5))


def test_probability_of_improvement_hand_cases_with_ties():
    # x = {1, 2}, y = {2}: 1 < 2 scores 0, the tie 2 = 2 scores 1/2: (0 + 0.5) / 2 = 0.25.
    assert stats.probability_of_improvement([[1], [2]], [[2]]) == 0.25
    # Identical samples tie on average: P = 0.5.
    assert stats.probability_of_improvement([[1], [3]], [[1], [3]]) == 0.5
    # Two tasks: task 0 always wins (1), task 1 is all ties (1/2): mean = 0.75.
    assert stats.probability_of_improvement([[5, 0], [6, 0]], [[1, 0]]) == 0.75


def test_probability_of_improvement_ci_brackets_the_point_and_is_deterministic():
    x, y = SAMPLE[:6, None] + 0.2, SAMPLE[6:, None]
    point = stats.probability_of_improvement(x, y)
    low, high = stats.probability_of_improvement_ci(x, y, reps=500, seed=3)
    assert 0.0 <= low <= point <= high <= 1.0
    assert stats.probability_of_improvement_ci(x, y, reps=500, seed=3) == (low, high)


def test_bootstrap_ci_of_a_constant_sample_is_degenerate():
    assert stats.bootstrap_ci(np.full(5, 0.7), np.mean, reps=100) == pytest.approx((0.7, 0.7))


def test_bootstrap_ci_orders_and_nests_by_confidence():
    narrow = stats.bootstrap_ci(SAMPLE, np.mean, reps=1000, confidence=0.5)
    wide = stats.bootstrap_ci(SAMPLE, np.mean, reps=1000, confidence=0.99)
    assert wide[0] <= narrow[0] <= SAMPLE.mean() <= narrow[1] <= wide[1]
    assert wide[0] < narrow[0] and narrow[1] < wide[1]


def test_bootstrap_ci_covers_the_true_mean_about_as_often_as_claimed():
    rng = np.random.default_rng(0)  # fixed, so the coverage count is reproducible
    samples = rng.normal(size=(200, 20))
    intervals = [stats.bootstrap_ci(s, np.mean, reps=400, seed=i) for i, s in enumerate(samples)]
    covered = [low <= 0.0 <= high for low, high in intervals]
    # Percentile intervals under-cover slightly for n = 20; 95 % nominal gives about 0.93.
    assert 0.88 <= np.mean(covered) <= 0.99


def test_bootstrap_ci_agrees_with_scipy_percentile_bootstrap():
    reference = scipy.stats.bootstrap(
        (SAMPLE,), np.mean, n_resamples=20000, method="percentile", rng=np.random.default_rng(1)
    ).confidence_interval
    low, high = stats.bootstrap_ci(SAMPLE, np.mean, reps=20000)
    # Both estimate the same quantiles; Monte Carlo error is far below 0.02 for this sample.
    assert low == pytest.approx(reference.low, abs=0.02)
    assert high == pytest.approx(reference.high, abs=0.02)


def test_bootstrap_is_seed_deterministic():
    first = stats.bootstrap_ci(SAMPLE, np.median, reps=300, seed=7)
    assert stats.bootstrap_ci(SAMPLE, np.median, reps=300, seed=7) == first
    assert stats.bootstrap_ci(SAMPLE, np.median, reps=300, seed=8) != first


def test_stratified_bootstrap_keeps_each_tasks_runs():
    # Task columns hold disjoint values, so a leak between tasks would show up.
    matrix = np.stack([SAMPLE[:4], SAMPLE[4:8] + 10, SAMPLE[8:] + 20], axis=1)  # [4, 3]
    seen = []

    def record(resampled: np.ndarray) -> float:
        seen.append(resampled)
        return float(resampled.mean())

    low, high = stats.stratified_bootstrap_ci(matrix, record, reps=50, seed=0)
    assert len(seen) == 50 and low <= matrix.mean() <= high
    for resampled in seen:
        assert resampled.shape == (4, 3)
        for task in range(3):
            assert set(resampled[:, task]) <= set(matrix[:, task])


def test_stratified_bootstrap_with_iqm_is_deterministic():
    matrix = SAMPLE.reshape(6, 2)
    first = stats.stratified_bootstrap_ci(matrix, stats.iqm, reps=200, seed=2)
    assert stats.stratified_bootstrap_ci(matrix, stats.iqm, reps=200, seed=2) == first
    assert first[0] <= stats.iqm(matrix) <= first[1]


def test_season_band_uses_finite_seeds_and_gives_nan_for_an_empty_season():
    values = np.array([[0.0, 1.0, np.nan], [2.0, np.nan, np.nan], [4.0, 3.0, np.nan]])
    mean, low, high = stats.season_band(values, reps=200)
    # Season 0: mean(0, 2, 4) = 2; season 1: the finite seeds 1 and 3 give 2; season 2: NaN.
    np.testing.assert_allclose(mean, [2.0, 2.0, np.nan])
    assert low[0] <= 2.0 <= high[0] and 1.0 <= low[1] <= high[1] <= 3.0
    assert np.isnan(low[2]) and np.isnan(high[2])


def test_season_band_of_one_seed_is_the_curve_itself():
    mean, low, high = stats.season_band([[0.1, 0.5, 0.9]], reps=10)
    np.testing.assert_allclose(mean, [0.1, 0.5, 0.9])
    np.testing.assert_allclose(low, mean)
    np.testing.assert_allclose(high, mean)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: stats.iqm([]), "scores has shape"),
        (lambda: stats.bootstrap_ci([], np.mean), "samples has shape"),
        (lambda: stats.bootstrap_ci(SAMPLE, np.mean, confidence=1.0), "confidence=1.0"),
        (lambda: stats.bootstrap_ci(SAMPLE, np.mean, confidence=0), "confidence=0"),
        (lambda: stats.bootstrap_ci(SAMPLE, np.mean, reps=0), "reps=0"),
        (lambda: stats.stratified_bootstrap_ci(SAMPLE, np.mean), r"score_matrix has shape \(12,\)"),
        (lambda: stats.probability_of_improvement([[1, 2]], [[1]]), "x has 2 tasks but y has 1"),
        (lambda: stats.probability_of_improvement_ci([[1]], [[1]], reps=-1), "reps=-1"),
        (lambda: stats.season_band(np.zeros((0, 3))), "values has shape"),
        (lambda: stats.season_band([[1.0]], confidence=1.5), "confidence=1.5"),
    ],
)
def test_bad_inputs_raise_value_errors_naming_the_value(call, message):
    with pytest.raises(ValueError, match=message):
        call()
