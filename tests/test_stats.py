"""jaxvis.stats against hand-worked values, scipy references, bootstrap properties and coverage."""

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


# --- Small-n estimators: Student-t / bootstrap-t means, Welch, MDD, Holm. ---

T_2_975 = 4.302652729749464  # t_{2, 0.975}
T_4_975 = 2.7764451051977987  # t_{4, 0.975}
T_8_975, T_8_80 = 2.306004135204166, 0.8888895177670202  # t_{8, 0.975}, t_{8, 0.8}


def test_mean_interval_of_one_two_three_is_the_student_t_interval():
    # mean 2, s = 1, n = 3: 2 +- t_{2,0.975} / sqrt(3).
    interval = stats.mean_interval([3, 1, 2])
    assert interval.method == "t"
    assert interval.low == pytest.approx(2 - T_2_975 / np.sqrt(3), rel=1e-12)
    assert interval.high == pytest.approx(2 + T_2_975 / np.sqrt(3), rel=1e-12)
    assert type(interval.low) is float and type(interval.high) is float
    # A 50 % interval of [0, 4] (mean 2, s = 2 sqrt(2)) by scipy's quantile, and NaNs dropped.
    low, high, method = stats.mean_interval([0, np.nan, 4], confidence=0.5)
    half = scipy.stats.t.ppf(0.75, 1) * 2 * np.sqrt(2) / np.sqrt(2)
    assert (low, high, method) == (pytest.approx(2 - half), pytest.approx(2 + half), "t")


def test_mean_interval_switches_to_the_bootstrap_at_t_below_seeds():
    below = stats.mean_interval(SAMPLE[: stats.T_BELOW_SEEDS - 1])
    assert below.method == "t"
    at = stats.mean_interval(SAMPLE[: stats.T_BELOW_SEEDS])
    assert at.method == "bootstrap" and at.low < SAMPLE[:10].mean() < at.high


def test_mean_interval_bootstrap_is_the_bootstrap_t_over_the_stratified_resamples():
    # Record the stratified bootstrap's resamples (one task) with the same seed and invert the
    # studentized pivot by hand: the interval must be exactly that bootstrap-t.
    resamples = []

    def record(resampled: np.ndarray) -> float:
        resamples.append(resampled[:, 0])
        return 0.0

    stats.stratified_bootstrap_ci(SAMPLE[:, None], record, reps=300, seed=4)
    resamples = np.array(resamples)  # [300, 12]
    n, mean = SAMPLE.size, SAMPLE.mean()
    se = SAMPLE.std(ddof=1) / np.sqrt(n)
    pivots = (resamples.mean(axis=1) - mean) / (resamples.std(axis=1, ddof=1) / np.sqrt(n))
    low_pivot, high_pivot = np.percentile(pivots, [2.5, 97.5])
    interval = stats.mean_interval(SAMPLE, reps=300, seed=4)
    assert interval == (
        pytest.approx(mean - high_pivot * se),
        pytest.approx(mean - low_pivot * se),
        "bootstrap",
    )
    # Not the percentile bootstrap, whose interval is narrower at 12 seeds.
    percentile = stats.bootstrap_ci(SAMPLE, np.mean, reps=300, seed=4)
    assert interval.high - interval.low > 1.1 * (percentile[1] - percentile[0])
    assert stats.mean_interval(SAMPLE, reps=300, seed=4) == interval
    assert stats.mean_interval(SAMPLE, reps=300, seed=5) != interval


def test_mean_interval_edge_cases():
    nan = stats.mean_interval([np.nan, 0.5])
    assert nan.method == "none" and np.isnan(nan.low) and np.isnan(nan.high)
    assert stats.mean_interval([0.3]).method == "none"
    assert stats.mean_interval(np.full(4, 0.7)) == (pytest.approx(0.7), pytest.approx(0.7), "t")
    assert stats.mean_interval(np.full(12, 0.7)) == (0.7, 0.7, "bootstrap")
    # 9 of 10 seeds at the cap 1.0: 0.9^10 = 35 % of the resamples are constant, the pivot's
    # upper quantile is infinite, and the interval falls back to Student-t (9 df).
    tied = np.array([1.0] * 9 + [0.8])
    half = scipy.stats.t.ppf(0.975, 9) * tied.std(ddof=1) / np.sqrt(10)
    assert stats.mean_interval(tied) == (
        pytest.approx(0.98 - half),
        pytest.approx(0.98 + half),
        "t",
    )


@pytest.mark.parametrize(("n", "reps"), [(3, 2000), (5, 2000), (10, 500)])
def test_mean_interval_covers_the_true_mean_95_percent_of_the_time(n, reps):
    # 4000 normal samples, each through the public function (t below 10 seeds, bootstrap-t at
    # 10). The percentile bootstrap covered 74 / 84 / 90 % here; see the module docstring.
    rng = np.random.default_rng(n)
    samples = rng.normal(loc=0.3, scale=2.0, size=(4000, n))
    intervals = [stats.mean_interval(s, reps=reps, seed=i) for i, s in enumerate(samples)]
    assert {interval.method for interval in intervals} == {"t" if n < 10 else "bootstrap"}
    coverage = np.mean([low <= 0.3 <= high for low, high, _ in intervals])
    assert 0.935 <= coverage <= 0.965, coverage


def test_difference_interval_hand_cases():
    # Equal n and SDs: s^2 = 1 each, se^2 = 1/3 + 1/3, Welch df = (2/3)^2 / (2 (1/3)^2 / 2) = 4.
    difference, interval = stats.difference_interval([1, 2, 3], [5, 6, 7])
    assert difference == -4.0
    half = T_4_975 * np.sqrt(2 / 3)
    assert interval == (pytest.approx(-4 - half), pytest.approx(-4 + half), "t")
    # Unequal: x = 1..4 (s^2 = 5/3), y = (2, 4, 9) (s^2 = 13): se^2 = 5/12 + 13/3 = 57/12,
    # df = (57/12)^2 / ((5/12)^2 / 3 + (13/3)^2 / 2) = 2.3884
    difference, interval = stats.difference_interval([1, 2, 3, 4, np.nan], [2, 4, 9])
    df = (57 / 12) ** 2 / ((5 / 12) ** 2 / 3 + (13 / 3) ** 2 / 2)
    assert df == pytest.approx(2.388385, abs=1e-6)
    half = scipy.stats.t.ppf(0.975, df) * np.sqrt(57 / 12)
    assert difference == -2.5
    assert interval == (pytest.approx(-2.5 - half), pytest.approx(-2.5 + half), "t")
    # Constant x, df = n_y - 1 = 2: the y side's quantile alone.
    difference, interval = stats.difference_interval([1, 1, 1], [1, 2, 3])
    half = T_2_975 * np.sqrt(1 / 3)
    assert interval == (pytest.approx(-1 - half), pytest.approx(-1 + half), "t")


def test_difference_interval_edge_cases():
    difference, interval = stats.difference_interval([1.0, np.nan], [0.0, 2.0])
    assert difference == 0.0 and interval.method == "none" and np.isnan(interval.low)
    difference, interval = stats.difference_interval([np.nan], [0.0, 2.0])
    assert np.isnan(difference) and interval.method == "none"
    assert stats.difference_interval([2, 2], [1, 1, 1]) == (1.0, (1.0, 1.0, "t"))


def test_difference_interval_covers_the_true_difference_95_percent_of_the_time():
    # n = 5 vs 5 with SDs 0.5 and 2 (unequal variances, where a pooled interval is off).
    rng = np.random.default_rng(11)
    x = rng.normal(1.0, 0.5, size=(4000, 5))
    y = rng.normal(0.25, 2.0, size=(4000, 5))
    covered = [low <= 0.75 <= high for _, (low, high, _) in map(stats.difference_interval, x, y)]
    assert 0.935 <= np.mean(covered) <= 0.965, np.mean(covered)


@pytest.mark.parametrize(
    ("x", "y"),
    [
        ([1, 2, 3, 4], [2, 4, 9]),
        (SAMPLE[:5], SAMPLE[5:] + 0.2),
        ([0.1, 0.3], [0.2, 0.25, 0.4, 0.3, 0.35, 0.1]),
    ],
)
def test_welch_p_value_matches_scipy(x, y):
    expected = scipy.stats.ttest_ind(x, y, equal_var=False).pvalue
    assert stats.welch_p_value(x, y) == pytest.approx(expected, rel=1e-12)
    assert stats.welch_p_value(y, x) == pytest.approx(expected, rel=1e-12)


def test_welch_p_value_edge_cases():
    assert np.isnan(stats.welch_p_value([1.0], [1.0, 2.0]))
    assert np.isnan(stats.welch_p_value([1.0, 2.0], [np.nan, 3.0]))
    assert stats.welch_p_value([2, 2, 2], [2, 2]) == 1.0
    assert stats.welch_p_value([2, 2, 2], [3, 3]) == 0.0
    expected = scipy.stats.ttest_ind([1, 2, 3], [2, 5], equal_var=False).pvalue
    assert stats.welch_p_value([1, np.nan, 2, 3], [2, 5, np.nan]) == pytest.approx(expected)


@pytest.mark.parametrize(
    ("x", "y", "margin"),
    [
        ([1, 2, 3, 4], [2, 4, 9], 3.0),
        (SAMPLE[:5], SAMPLE[5:] + 0.2, 0.25),
        ([0.1, 0.3], [0.2, 0.25, 0.4, 0.3, 0.35, 0.1], 0.5),
    ],
)
def test_tost_p_value_is_the_larger_of_scipys_two_one_sided_welch_tests(x, y, margin):
    # Shifting x by -+ margin moves d by -+ margin and leaves se and df alone.
    x = np.asarray(x, dtype=float)
    below = scipy.stats.ttest_ind(x + margin, y, equal_var=False, alternative="greater").pvalue
    above = scipy.stats.ttest_ind(x - margin, y, equal_var=False, alternative="less").pvalue
    assert stats.tost_p_value(x, y, margin) == pytest.approx(max(below, above), rel=1e-12)
    assert stats.tost_p_value(y, x, margin) == pytest.approx(max(below, above), rel=1e-12)


def test_tost_p_value_hand_case_and_its_interval():
    # x = 1, 2, 3 and y = 5, 6, 7: d = -4, se = sqrt(2/3), df = 4 (difference_interval's hand
    # case). Margin 5: p_- = P(T_4 >= 1 / sqrt(2/3)) and t_4's CDF is 1/2 + t (t^2 + 6) /
    # (2 (t^2 + 4)^(3/2)): t = 1.2247, p_- = 1/2 - 9.1856 / 25.7973 = 0.14393; p_+ = P(T_4 <=
    # -9 / sqrt(2/3)) is far smaller, so p = 0.14393.
    t = 1 / np.sqrt(2 / 3)
    expected = 0.5 - t * (t**2 + 6) / (2 * (t**2 + 4) ** 1.5)
    assert expected == pytest.approx(0.143932, abs=1e-6)
    assert stats.tost_p_value([1, 2, 3], [5, 6, 7], 5) == pytest.approx(expected, rel=1e-12)
    # p = alpha exactly at the margin of the 1 - 2 alpha interval's largest |bound|.
    for x, y in (([1, 2, 3, 4], [2, 4, 9]), (SAMPLE[:6], SAMPLE[6:])):
        low, high, _ = stats.difference_interval(x, y, 0.90)[1]
        bound = max(abs(low), abs(high))
        assert stats.tost_p_value(x, y, bound) == pytest.approx(0.05, rel=1e-9)
        assert (
            stats.tost_p_value(x, y, bound * 1.01) < 0.05 < stats.tost_p_value(x, y, bound * 0.99)
        )


def test_tost_p_value_edge_cases():
    assert np.isnan(stats.tost_p_value([1.0], [1.0, 2.0], 0.5))
    assert np.isnan(stats.tost_p_value([1.0, np.nan], [1.0, 2.0], 0.5))
    assert stats.tost_p_value([2, 2, 2], [2.5, 2.5], 1) == 0.0  # no spread, |d| < margin
    assert stats.tost_p_value([2, 2, 2], [3, 3], 1) == 1.0  # no spread, |d| = margin
    expected = stats.tost_p_value([1, 2, 3], [2, 5], 4)
    assert stats.tost_p_value([1, np.nan, 2, 3], [2, 5, np.nan], 4) == pytest.approx(expected)


def test_binomial_interval_is_wilsons():
    # 4 of 10, z = 1.959964: centre (0.4 + z^2/20) / (1 + z^2/10) = 0.427768, half-width
    # z sqrt(0.024 + z^2/400) / (1 + z^2/10) = 0.259588: [0.168180, 0.687326].
    low, high = stats.binomial_interval(4, 10)
    assert (low, high) == (pytest.approx(0.168180, abs=1e-6), pytest.approx(0.687326, abs=1e-6))
    for k, n, confidence in ((0, 10, 0.95), (10, 10, 0.95), (17, 50, 0.9), (3, 7, 0.99)):
        expected = scipy.stats.binomtest(k, n).proportion_ci(confidence, method="wilson")
        np.testing.assert_allclose(
            stats.binomial_interval(k, n, confidence), (expected.low, expected.high), rtol=1e-12
        )
    low, high = stats.binomial_interval([4, 0], [10, 0])  # elementwise; no trials: NaN
    assert low[0] == pytest.approx(0.168180, abs=1e-6) and np.isnan(low[1]) and np.isnan(high[1])


def test_minimum_detectable_difference_worked_value():
    # 5 vs 5 seeds, SD 0.04, df = 8: (t_{8,0.975} + t_{8,0.8}) * 0.04 * sqrt(2/5) = 0.0808.
    mdd = stats.minimum_detectable_difference(0.04, 5, 5)
    assert mdd == pytest.approx((T_8_975 + T_8_80) * 0.04 * np.sqrt(0.4), rel=1e-12)
    assert mdd == pytest.approx(0.0808, abs=1e-4)
    # Unbalanced, other level and power, quantiles from scipy: df = 3 + 9 - 2 = 10.
    expected = (
        (scipy.stats.t.ppf(0.995, 10) + scipy.stats.t.ppf(0.9, 10)) * 2 * np.sqrt(1 / 3 + 1 / 9)
    )
    assert stats.minimum_detectable_difference(2, 3, 9, 0.99, 0.9) == pytest.approx(expected)
    assert stats.minimum_detectable_difference(0.0, 5, 5) == 0.0
    # More seeds detect less.
    assert stats.minimum_detectable_difference(0.04, 10, 10) < mdd


def test_seeds_to_detect_is_the_fewest_seeds_whose_mdd_reaches_the_difference():
    # SD 0.04: 5 seeds per side detect 0.0808 (worked value above), 4 do not.
    mdd5 = stats.minimum_detectable_difference(0.04, 5, 5)
    assert stats.seeds_to_detect(mdd5, 0.04) == 5
    assert stats.seeds_to_detect(-mdd5, 0.04) == 5  # the sign does not matter
    assert stats.seeds_to_detect(mdd5 * 0.999, 0.04) == 6
    for difference in (0.01, 0.03, 0.2):
        n = stats.seeds_to_detect(difference, 0.04)
        assert stats.minimum_detectable_difference(0.04, n, n) <= difference
        assert n == 2 or stats.minimum_detectable_difference(0.04, n - 1, n - 1) > difference
    assert stats.seeds_to_detect(0.001, 1.0, limit=50) is None  # beyond the limit
    assert stats.seeds_to_detect(0.0, 0.04) is None
    assert stats.seeds_to_detect(0.1, 0.0) == 2
    with pytest.raises(ValueError, match=r"difference=nan is not allowed"):
        stats.seeds_to_detect(float("nan"), 0.04)


def test_seeds_and_mdd_worked_values_at_the_kuka_headlines_seed_sd():
    # SD 0.010, 5 vs 5 seeds: MDD = (t_{8,0.975} + t_{8,0.8}) 0.010 sqrt(2/5) = 0.0202.
    mdd = stats.minimum_detectable_difference(0.010, 5, 5)
    assert mdd == pytest.approx((T_8_975 + T_8_80) * 0.010 * np.sqrt(0.4), rel=1e-12)
    assert mdd == pytest.approx(0.0202, abs=1e-4)

    def fewest(gap: float, sd: float) -> int:  # the same rule, counted up with scipy
        n = 2
        while True:
            quantiles = scipy.stats.t.ppf(0.975, 2 * n - 2) + scipy.stats.t.ppf(0.8, 2 * n - 2)
            if quantiles * sd * np.sqrt(2 / n) <= gap:
                return n
            n += 1

    # A gap of 0.08 needs 2 seeds a side, 0.03 needs 4, 0.02 needs 6 and 0.01 needs 17.
    for gap, seeds in ((0.08, 2), (0.03, 4), (0.02, 6), (0.01, 17)):
        assert stats.seeds_to_detect(gap, 0.010) == fewest(gap, 0.010) == seeds
    # At those seeds the two-sided pooled t test has about the asked power: the exact
    # noncentral-t power, P(|T'| > t_{df,0.975}) with T' ~ t'(df, gap / (sd sqrt(2/n))), is
    # at least 0.8 there and below it with one seed fewer.
    for gap, seeds in ((0.02, 6), (0.01, 17)):
        powers = []
        for n in (seeds - 1, seeds):
            df, shift = 2 * n - 2, gap / (0.010 * np.sqrt(2 / n))
            critical = scipy.stats.t.ppf(0.975, df)
            powers.append(
                scipy.stats.nct.sf(critical, df, shift) + scipy.stats.nct.cdf(-critical, df, shift)
            )
        assert powers[0] < 0.8 <= powers[1], powers


def test_minimum_detectable_difference_is_detected_with_the_asked_power():
    # At the true difference MDD, a test at 0.05 on 5 vs 5 normal seeds (SD 0.04) rejects in
    # about 80 % of 4000 draws: Welch a little less (df <= 8, about 78 %), the pooled t test
    # closer (the approximation's own df; the exact noncentral-t power is 0.7985).
    mdd = stats.minimum_detectable_difference(0.04, 5, 5)
    rng = np.random.default_rng(5)
    x = rng.normal(mdd, 0.04, size=(4000, 5))
    y = rng.normal(0.0, 0.04, size=(4000, 5))
    welch = scipy.stats.ttest_ind(x, y, axis=1, equal_var=False).pvalue
    pooled = scipy.stats.ttest_ind(x, y, axis=1, equal_var=True).pvalue
    assert 0.75 <= np.mean(welch < 0.05) <= 0.85, np.mean(welch < 0.05)
    assert 0.77 <= np.mean(pooled < 0.05) <= 0.83, np.mean(pooled < 0.05)
    # Half the MDD is detected far less often.
    assert np.mean(scipy.stats.ttest_ind(x - mdd / 2, y, axis=1).pvalue < 0.05) < 0.4


def test_holm_worked_example():
    # Sorted: 0.005 * 4 = 0.02, 0.01 * 3 = 0.03, 0.03 * 2 = 0.06, 0.04 * 1 = 0.04 -> max 0.06.
    np.testing.assert_allclose(stats.holm([0.01, 0.04, 0.03, 0.005]), [0.03, 0.06, 0.06, 0.02])
    # Capped at 1, and NaNs pass through without counting in m (m = 2 here).
    np.testing.assert_allclose(stats.holm([0.6, np.nan, 0.01]), [0.6, np.nan, 0.02])
    np.testing.assert_allclose(stats.holm([0.3, 0.9, 0.5]), [0.9, 1.0, 1.0])
    assert stats.holm([]).shape == (0,)
    np.testing.assert_allclose(stats.holm([0.04]), [0.04])


def test_holm_properties_on_random_p_values():
    rng = np.random.default_rng(2)
    p = rng.uniform(size=50) ** 3
    adjusted = stats.holm(p)
    order = np.argsort(p)
    assert np.all(np.diff(adjusted[order]) >= 0)  # monotone in the sorted order
    assert np.all(adjusted >= p) and np.all(adjusted <= 1.0)
    assert np.all(adjusted <= np.minimum(1.0, 50 * p))  # never worse than Bonferroni
    assert adjusted[order[0]] == pytest.approx(50 * p[order[0]])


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
        (lambda: stats.mean_interval([]), "scores has shape"),
        (lambda: stats.mean_interval([[1, 2], [3, 4]]), r"scores has shape \(2, 2\)"),
        (lambda: stats.mean_interval([1, np.inf]), "scores contains inf"),
        (lambda: stats.mean_interval([1, 2], confidence=1.0), "confidence=1.0"),
        (lambda: stats.mean_interval([1, 2], reps=0), "reps=0"),
        (lambda: stats.difference_interval([], [1, 2]), "x has shape"),
        (lambda: stats.difference_interval([1, 2], [-np.inf, 1]), "y contains -inf"),
        (lambda: stats.difference_interval([1, 2], [1, 2], confidence=0), "confidence=0"),
        (lambda: stats.welch_p_value([1, 2], [[1, 2]]), "y has shape"),
        (lambda: stats.minimum_detectable_difference(-0.1, 5, 5), "sd=-0.1"),
        (lambda: stats.minimum_detectable_difference(np.nan, 5, 5), "sd=nan"),
        (lambda: stats.minimum_detectable_difference(0.1, 1, 5), "n_x=1"),
        (lambda: stats.minimum_detectable_difference(0.1, 5, 2.5), "n_y=2.5"),
        (lambda: stats.minimum_detectable_difference(0.1, 5, 5, confidence=2), "confidence=2"),
        (lambda: stats.minimum_detectable_difference(0.1, 5, 5, power=1.0), "power=1.0"),
        (lambda: stats.tost_p_value([1, 2], [1, 2], 0), "margin=0"),
        (lambda: stats.tost_p_value([1, 2], [1, 2], np.inf), "margin=inf"),
        (lambda: stats.tost_p_value([1, 2], [1, 2], True), "margin=True"),
        (lambda: stats.tost_p_value([1, 2], [np.inf, 2], 0.1), "y contains inf"),
        (lambda: stats.binomial_interval(11, 10), "successes=11"),
        (lambda: stats.binomial_interval(-1, 10), "successes=-1"),
        (lambda: stats.binomial_interval(1, -2), "trials=-2"),
        (lambda: stats.binomial_interval(1, 10, confidence=1.0), "confidence=1.0"),
        (lambda: stats.holm([0.5, 1.5]), "p_values contains 1.5"),
        (lambda: stats.holm([[0.5]]), "p_values has shape"),
    ],
)
def test_bad_inputs_raise_value_errors_naming_the_value(call, message):
    with pytest.raises(ValueError, match=message):
        call()
