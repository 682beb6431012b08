"""Tests of a difference between two methods' per-seed scores, the seeds such a test needs,
and the multiplicity correction over a family of tests (host-side NumPy, no JAX); the
intervals of one method's scores are in :mod:`jaxvis.report.intervals`.

- **Welch's t** (Welch 1947; Satterthwaite 1946): the interval and two-sided test of
  ``mean(x) - mean(y)`` with ``se^2 = s_x^2/n_x + s_y^2/n_y`` and
  ``df = se^4 / ((s_x^2/n_x)^2/(n_x-1) + (s_y^2/n_y)^2/(n_y-1))``; no equal-variance
  assumption, which two algorithms' seeds rarely meet (Colas et al. 2018).
- **Minimum detectable difference** (MDD): the true difference that a two-sided test at level
  ``1 - c`` detects with probability ``power``, ``(t_{df,(1+c)/2} + t_{df,power}) sd
  sqrt(1/n_x + 1/n_y)`` with ``df = n_x + n_y - 2`` (the standard two-sample approximation),
  so a non-significant result reads "no difference larger than the MDD", not "no difference"
  (Colas et al. 2018). 5 vs 5 seeds of SD 0.04 give an MDD of 0.081.
- **TOST** (two one-sided tests; Schuirmann 1987, with Welch's ``se`` and ``df``): whether the
  data exclude a difference as large as a margin ``delta > 0`` (e.g. a gap a paper reports).
  ``p_- = P(T_df >= (d + delta) / se)`` tests ``H0: d <= -delta``, ``p_+ = P(T_df <= (d -
  delta) / se)`` tests ``H0: d >= delta``, and ``p = max(p_-, p_+)``; ``p < alpha`` exactly
  when the ``1 - 2 alpha`` Welch interval lies inside ``(-delta, delta)``. A non-significant
  difference test says only "no difference larger than the MDD"; a significant TOST says the
  margin itself is excluded.
- **Holm-Bonferroni** (Holm 1979, "A simple sequentially rejective multiple test procedure"):
  adjusted p-values ``max_{j<=i} min(1, (m - j + 1) p_(j))`` over the sorted ``p_(j)``; they
  control the family-wise error of ``m`` comparisons (several envs or baselines) at any
  dependence, and reject at least what Bonferroni rejects.


Every function validates its inputs and raises a ``ValueError`` naming the bad value.
"""

from __future__ import annotations

import numpy as np
import scipy.stats

from jaxvis.report.intervals import (
    NO_INTERVAL,
    Interval,
    check_probability,
    seed_scores,
    student_t_interval,
)


def _welch(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """``(mean(x) - mean(y), se, df)`` of Welch's t for ``>= 2`` values in each."""
    var_x, var_y = x.var(ddof=1) / x.size, y.var(ddof=1) / y.size
    standard_error = float(np.sqrt(var_x + var_y))
    with np.errstate(invalid="ignore"):  # both variances 0: df = 0/0, unused
        df = float((var_x + var_y) ** 2 / (var_x**2 / (x.size - 1) + var_y**2 / (y.size - 1)))
    return float(x.mean() - y.mean()), standard_error, df


def difference_interval(
    x: np.ndarray | list, y: np.ndarray | list, confidence: float = 0.95
) -> tuple[float, Interval]:
    """``mean(x) - mean(y)`` with its Welch (unequal variance) t interval.

    ``d +- t_{df,(1+c)/2} se`` with ``se = sqrt(s_x^2/n_x + s_y^2/n_y)`` and the
    Welch-Satterthwaite ``df = se^4 / ((s_x^2/n_x)^2/(n_x-1) + (s_y^2/n_y)^2/(n_y-1))``.

    Args:
        x: ``[n_x]`` per-seed scores of algorithm X; NaNs are dropped.
        y: ``[n_y]`` per-seed scores of algorithm Y; NaNs are dropped.
        confidence: interval coverage in (0, 1).

    Returns:
        ``(d, Interval(low, high, 't'))``; ``(d, Interval(nan, nan, 'none'))`` when either has
        fewer than 2 finite scores (``d`` is nan when either has none). Both SDs 0:
        ``Interval(d, d, 't')``.

    Raises:
        ValueError: ``x`` or ``y`` empty, not 1-D or with an inf, or ``confidence`` outside
            (0, 1).
    """
    x_values, y_values = seed_scores("x", x), seed_scores("y", y)
    check_probability("confidence", confidence)
    if x_values.size == 0 or y_values.size == 0:
        return float("nan"), NO_INTERVAL
    if x_values.size < 2 or y_values.size < 2:
        return float(x_values.mean() - y_values.mean()), NO_INTERVAL
    difference, standard_error, df = _welch(x_values, y_values)
    return difference, student_t_interval(difference, standard_error, df, confidence)


def welch_p_value(x: np.ndarray | list, y: np.ndarray | list) -> float:
    """Two-sided p-value of Welch's t test of ``mean(x) == mean(y)``.

    ``p = 2 P(T_df > |d| / se)`` with ``d``, ``se`` and ``df`` as in
    :func:`difference_interval` (``scipy.stats.ttest_ind(x, y, equal_var=False).pvalue``).

    Args:
        x: ``[n_x]`` per-seed scores; NaNs are dropped.
        y: ``[n_y]`` per-seed scores; NaNs are dropped.

    Returns:
        ``p`` in [0, 1]; nan when either has fewer than 2 finite scores. Both SDs 0: 1.0 when
        the means are equal, else 0.0.

    Raises:
        ValueError: ``x`` or ``y`` empty, not 1-D or with an inf.
    """
    x_values, y_values = seed_scores("x", x), seed_scores("y", y)
    if x_values.size < 2 or y_values.size < 2:
        return float("nan")
    difference, standard_error, df = _welch(x_values, y_values)
    if standard_error == 0.0:
        return 1.0 if difference == 0.0 else 0.0
    return float(2.0 * scipy.stats.t.sf(abs(difference) / standard_error, df))


def tost_p_value(x: np.ndarray | list, y: np.ndarray | list, margin: float) -> float:
    """The TOST p-value that ``|mean(x) - mean(y)| < margin``, from Welch's t.

    ``p = max(P(T_df >= (d + margin) / se), P(T_df <= (d - margin) / se))`` with ``d``,
    ``se`` and ``df`` as in :func:`difference_interval`: each one-sided p-value is
    ``scipy.stats.ttest_ind(x -+ margin, y, equal_var=False, alternative=...)``'s. ``p <
    alpha`` exactly when the ``1 - 2 alpha`` Welch interval of ``d`` lies inside ``(-margin,
    margin)``.

    Args:
        x: ``[n_x]`` per-seed scores; NaNs are dropped.
        y: ``[n_y]`` per-seed scores; NaNs are dropped.
        margin: the equivalence margin ``> 0``, e.g. the gap a paper reports.

    Returns:
        ``p`` in [0, 1]; nan when either has fewer than 2 finite scores. Both SDs 0: 0.0 when
        ``|d| < margin``, else 1.0.

    Raises:
        ValueError: ``x`` or ``y`` empty, not 1-D or with an inf, or ``margin`` not a finite
            float ``> 0``.
    """
    number = not isinstance(margin, bool) and isinstance(margin, float | int | np.number)
    if not (number and 0 < margin < np.inf):  # also False for NaN
        raise ValueError(f"margin={margin!r} is not allowed; allowed: a finite float > 0")
    x_values, y_values = seed_scores("x", x), seed_scores("y", y)
    if x_values.size < 2 or y_values.size < 2:
        return float("nan")
    difference, standard_error, df = _welch(x_values, y_values)
    if standard_error == 0.0:
        return 0.0 if abs(difference) < margin else 1.0
    below = scipy.stats.t.sf((difference + margin) / standard_error, df)  # H0: d <= -margin
    above = scipy.stats.t.cdf((difference - margin) / standard_error, df)  # H0: d >= margin
    return float(max(below, above))


def _check_seed_count(name: str, count: int) -> None:
    if isinstance(count, bool) or not isinstance(count, int | np.integer) or count < 2:
        raise ValueError(f"{name}={count!r} is not allowed; allowed: int >= 2")


def minimum_detectable_difference(
    sd: float, n_x: int, n_y: int, confidence: float = 0.95, power: float = 0.8
) -> float:
    """The smallest true difference of means a two-sided t test detects with ``power``.

    ``MDD = (t_{df,(1+c)/2} + t_{df,power}) sd sqrt(1/n_x + 1/n_y)``, ``df = n_x + n_y - 2``,
    for a test at level ``1 - c`` and a common seed SD ``sd``. This is the standard two-sample
    approximation (Colas et al. 2018): it uses the pooled test's df and leaves out the far
    rejection tail and the noncentral t. At that difference the pooled t test has about the
    asked power; Welch's test, whose df is at most ``n_x + n_y - 2``, a little less (about
    0.78 for 0.8 at 5 vs 5 seeds).

    Args:
        sd: the per-seed standard deviation of each algorithm's score, ``>= 0``.
        n_x: seeds of algorithm X, ``>= 2``.
        n_y: seeds of algorithm Y, ``>= 2``.
        confidence: ``1 -`` the test's level, in (0, 1).
        power: the chance to detect the difference, in (0, 1).

    Returns:
        The MDD, in the units of ``sd``.

    Raises:
        ValueError: ``sd`` negative or not finite, a seed count below 2, or ``confidence`` or
            ``power`` outside (0, 1).
    """
    if isinstance(sd, bool) or not isinstance(sd, float | int | np.number) or not 0 <= sd < np.inf:
        raise ValueError(f"sd={sd!r} is not allowed; allowed: a finite float >= 0")
    _check_seed_count("n_x", n_x)
    _check_seed_count("n_y", n_y)
    check_probability("confidence", confidence)
    check_probability("power", power)
    df = n_x + n_y - 2
    quantiles = scipy.stats.t.ppf((1.0 + confidence) / 2.0, df) + scipy.stats.t.ppf(power, df)
    return float(quantiles * sd * np.sqrt(1.0 / n_x + 1.0 / n_y))


def seeds_to_detect(
    difference: float, sd: float, confidence: float = 0.95, power: float = 0.8, limit: int = 1000
) -> int | None:
    """The fewest seeds per side ``n`` whose :func:`minimum_detectable_difference` with ``n``
    seeds on both sides is at most ``|difference|``: how many seeds a comparison needs to
    detect a true difference of this size with ``power``. ``None`` past ``limit`` seeds (or
    for a zero difference); 2 where ``sd`` is 0.

    Raises:
        ValueError: ``difference`` not finite, or what :func:`minimum_detectable_difference`
            refuses.
    """
    if isinstance(difference, bool) or not np.isfinite(difference):
        raise ValueError(f"difference={difference!r} is not allowed; allowed: a finite float")
    target = abs(float(difference))

    def detects(n: int) -> bool:
        return minimum_detectable_difference(sd, n, n, confidence, power) <= target

    if target == 0 or not detects(limit):
        return None
    if detects(2):
        return 2
    low, high = 2, limit  # MDD falls as n grows: not detects(low), detects(high)
    while high - low > 1:
        middle = (low + high) // 2
        if detects(middle):
            high = middle
        else:
            low = middle
    return high


def holm(p_values: np.ndarray | list) -> np.ndarray:
    """Holm-Bonferroni step-down adjusted p-values, in the input order.

    Over the ``m`` non-NaN p-values sorted ascending, ``p~_(i) = max_{j<=i} min(1, (m - j + 1)
    p_(j))`` (``i, j = 1..m``): monotone in the sorted order and capped at 1. Rejecting where
    ``p~ <= alpha`` controls the family-wise error rate at ``alpha``. A NaN (a comparison that
    could not be made) stays NaN and does not count in ``m``.

    Args:
        p_values: ``[k]`` p-values in [0, 1] or NaN; ``k = 0`` gives an empty array.

    Returns:
        ``[k]`` adjusted p-values.

    Raises:
        ValueError: ``p_values`` not 1-D, or a value outside [0, 1].
    """
    array = np.asarray(p_values, dtype=float)
    if array.ndim != 1:
        raise ValueError(f"p_values has shape {array.shape}; allowed: an array with 1 axes")
    bad = ~np.isnan(array) & ~((array >= 0.0) & (array <= 1.0))
    if bad.any():
        raise ValueError(f"p_values contains {array[bad][0]}; allowed: p-values in [0, 1] or NaN")
    adjusted = np.full(array.shape, np.nan)
    finite = np.flatnonzero(~np.isnan(array))
    order = finite[np.argsort(array[finite], kind="stable")]
    m = order.size
    steps = np.minimum(1.0, (m - np.arange(m)) * array[order])
    adjusted[order] = np.maximum.accumulate(steps)
    return adjusted
