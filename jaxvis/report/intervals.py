"""Estimates of multi-seed scores and their confidence intervals (host-side NumPy, no JAX).

Few seeds give noisy point estimates, so results are reported as interval estimates, following
Agarwal et al. 2021, "Deep Reinforcement Learning at the Edge of the Statistical Precipice"
(NeurIPS; the ``rliable`` library). A *score matrix* is ``[runs, tasks]``: one score per seed
(run) and env (task).


- **IQM** (interquartile mean): the mean of the middle 50 % of all ``runs x tasks`` scores,
  ``IQM(x) = mean(x_(i) : floor(n/4) <= i < n - floor(n/4))`` over the sorted scores ``x_(i)``
  (``scipy.stats.trim_mean(x, 0.25)``, as rliable). Unlike the median it uses half the data;
  unlike the mean one outlier seed cannot dominate it.
- **Percentile bootstrap**: resample the runs with replacement ``reps`` times, recompute the
  statistic, and take the ``(1 - c)/2`` and ``(1 + c)/2`` quantiles of the replicates as the
  ``c``-confidence interval (Efron & Tibshirani 1993, ch. 13).
- **Stratified bootstrap** (rliable ``StratifiedBootstrap``): the runs of every task are
  resampled independently, so each task keeps its run count and no task's scores leak into
  another's.
- **Probability of improvement**: ``P(X > Y) = 1/K sum_k 1/(N M) sum_{i,j} S(x_ik, y_jk)``
  with ``S = 1`` if ``x > y``, ``1/2`` on a tie and ``0`` otherwise: the Mann-Whitney
  ``U / (N M)`` of each task, averaged over the ``K`` tasks (rliable
  ``probability_of_improvement``). Its interval resamples ``X`` and ``Y`` stratified.

Few seeds (3-10) need more care than a percentile bootstrap gives them. Its interval of a mean
is in effect ``mean +- z s sqrt((n-1)/n) / sqrt(n)``, too narrow twice over (a normal quantile
for a t one, the plug-in SD). Simulated on 4000 normal samples per ``n``, a nominal 95 %
percentile interval covered the true mean only 74 / 84 / 90 % of the time at 3 / 5 / 10 seeds
(92 % at 20, 93.5 % at 50); BCa corrects bias and skew, not width, and measured the same
(70 / 84 / 90 %). So :func:`mean_interval` switches on ``n`` (``T_BELOW_SEEDS = 10``):

- **Student-t interval** (Student 1908), ``n < T_BELOW_SEEDS``:
  ``mean +- t_{n-1,(1+c)/2} s / sqrt(n)`` with the sample SD ``s`` (``ddof=1``); exact for
  normal scores (measured 94-95.5 % at 3, 5 and 10 seeds), and the t test on seeds of Colas et
  al. 2018, "How Many Random Seeds? Statistical Power Analysis in Deep Reinforcement Learning
  Experiments" (arXiv:1806.08295). Below 10 seeds a resample has too few distinct values for
  any bootstrap to estimate a tail.
- **Bootstrap-t** (studentized bootstrap; Efron & Tibshirani 1993, ch. 12.5; Hall 1988), from
  ``T_BELOW_SEEDS`` seeds on: resample the seeds (the stratified bootstrap's draws, one task:
  stratified == plain), studentize each replicate, ``t*_b = (mean*_b - mean) / (s*_b /
  sqrt(n))``, and invert the pivot's quantiles, ``[mean - t*_{(1+c)/2} s / sqrt(n), mean -
  t*_{(1-c)/2} s / sqrt(n)]``. Unlike the percentile bootstrap it carries the t interval's
  width (measured 94.5-95 % on normal scores at 10 seeds, 94.5 % at 20), and unlike the t
  interval it follows skew: on exponential scores it covered 94.5-95.5 % at 10-50 seeds where
  the t interval covered 91-93 % (on beta(8, 1), scores piled up below a cap, 95 % against
  92 %). It is weaker on heavy symmetric tails (92.5 % against the t interval's 96 % on t_3
  scores). Scores so tied that many resamples are constant (``s*_b = 0``) fall back to the t
  interval.
- **Wilson interval** (Wilson 1927) of a binomial proportion, ``k`` successes in ``n`` trials:
  ``(p + z^2/(2n) +- z sqrt(p (1-p)/n + z^2/(4 n^2))) / (1 + z^2/n)`` with ``p = k/n`` and
  ``z = z_{(1+c)/2}``; unlike ``p +- z sqrt(p (1-p)/n)`` it stays inside [0, 1] and near its
  nominal coverage at the few episodes of one validation season. It is the sampling noise of
  the episode count alone: seeds whose success rates differ spread wider.

Differences between two methods and their tests are in :mod:`jaxvis.report.significance`.
Every function validates its inputs and raises a ``ValueError`` naming the bad value.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import scipy.stats

# A statistic maps a resampled array (same shape as the input) to a scalar.
Statistic = Callable[[np.ndarray], float]

# Below this many seeds intervals of a mean are Student-t; from it on, the bootstrap(-t).
T_BELOW_SEEDS = 10


class Interval(NamedTuple):
    """A confidence interval and how it was computed."""

    low: float
    high: float
    method: str  # 't' or 'bootstrap' (or 'none' when n < 2: low = high = nan)


NO_INTERVAL = Interval(float("nan"), float("nan"), "none")


def _nonempty(name: str, values: np.ndarray | list | float, ndim: int | None = None) -> np.ndarray:
    """``values`` as a float array, or ValueError when it is empty or has the wrong rank."""
    array = np.asarray(values, dtype=float)
    if ndim is not None and array.ndim != ndim:
        raise ValueError(f"{name} has shape {array.shape}; allowed: an array with {ndim} axes")
    if array.size == 0:
        raise ValueError(f"{name} has shape {array.shape}; allowed: a non-empty array")
    return array


def check_probability(name: str, value: float) -> None:
    """Raises ValueError naming ``name`` unless ``value`` is a real number in (0, 1)."""
    if isinstance(value, bool) or not isinstance(value, float | int | np.number):
        raise ValueError(f"{name}={value!r} is not allowed; allowed: a float in (0, 1)")
    if not 0.0 < value < 1.0:  # also False for NaN
        raise ValueError(f"{name}={value!r} is not allowed; allowed: a float in (0, 1)")


def _check_bootstrap(reps: int, confidence: float) -> None:
    if isinstance(reps, bool) or not isinstance(reps, int | np.integer) or reps < 1:
        raise ValueError(f"reps={reps!r} is not allowed; allowed: int >= 1")
    check_probability("confidence", confidence)


def seed_scores(name: str, scores: np.ndarray | list) -> np.ndarray:
    """Per-seed ``scores`` ``[n]`` as floats with the NaNs dropped; ValueError on inf."""
    array = _nonempty(name, scores, ndim=1)
    if np.isinf(array).any():
        raise ValueError(
            f"{name} contains {array[np.isinf(array)][0]}; allowed: finite scores, NaN (dropped)"
        )
    return array[~np.isnan(array)]


def student_t_interval(
    mean: float, standard_error: float, df: float, confidence: float
) -> Interval:
    """``mean +- t_{df,(1+c)/2} standard_error``."""
    if standard_error == 0.0:  # no spread: the t quantile is moot (and df may be 0/0)
        return Interval(mean, mean, "t")
    half = float(scipy.stats.t.ppf((1.0 + confidence) / 2.0, df)) * standard_error
    return Interval(float(mean - half), float(mean + half), "t")


def _percentile_interval(replicates: np.ndarray, confidence: float) -> tuple[float, float]:
    """The central ``confidence`` interval of the bootstrap ``replicates`` ``[reps]``."""
    tail = 100.0 * (1.0 - confidence) / 2.0
    low, high = np.percentile(replicates, [tail, 100.0 - tail])
    return float(low), float(high)


def iqm(scores: np.ndarray | list, axis: int | None = None) -> float | np.ndarray:
    """Interquartile mean: the mean after cutting ``floor(n/4)`` scores off each end.

    Args:
        scores: any shape, e.g. a ``[runs, tasks]`` score matrix.
        axis: the axis to reduce; None (rliable's choice) flattens all runs and tasks.

    Returns:
        A float for ``axis=None``, else an array with ``axis`` removed.

    Raises:
        ValueError: ``scores`` is empty.
    """
    array = _nonempty("scores", scores)
    if axis is None:
        array, axis = array.ravel(), 0
    n = array.shape[axis]
    cut = int(0.25 * n)  # scipy.stats.trim_mean's floor(proportion * n)
    middle = np.take(np.sort(array, axis=axis), np.arange(cut, n - cut), axis=axis)
    result = np.mean(middle, axis=axis)
    return float(result) if np.ndim(result) == 0 else result


def bootstrap_ci(
    samples: np.ndarray | list,
    statistic: Statistic,
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile bootstrap interval of ``statistic`` over the first axis (runs/seeds).

    Args:
        samples: ``[runs, ...]``; whole rows are resampled with replacement.
        statistic: maps a resampled ``[runs, ...]`` array to a scalar (e.g. ``np.mean``).
        reps: bootstrap replicates.
        confidence: interval coverage in (0, 1).
        seed: seeds ``np.random.default_rng``, so the interval is reproducible.

    Returns:
        ``(low, high)``.

    Raises:
        ValueError: empty ``samples``, ``reps < 1`` or ``confidence`` outside (0, 1).
    """
    array = _nonempty("samples", samples)
    if array.ndim == 0:
        raise ValueError("samples has shape (); allowed: an array with a runs axis")
    _check_bootstrap(reps, confidence)
    rng = np.random.default_rng(seed)
    rows = rng.integers(0, array.shape[0], size=(reps, array.shape[0]))
    replicates = np.array([statistic(array[index]) for index in rows], dtype=float)
    return _percentile_interval(replicates, confidence)


def _stratified_resample(matrix: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``[runs, tasks]`` -> ``[runs, tasks]``, each task's runs drawn with replacement."""
    rows = rng.integers(0, matrix.shape[0], size=matrix.shape)
    return np.take_along_axis(matrix, rows, axis=0)


def stratified_bootstrap_ci(
    score_matrix: np.ndarray | list,
    statistic: Statistic,
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile interval of ``statistic`` with the runs resampled within each task.

    Args:
        score_matrix: ``[runs, tasks]``.
        statistic: maps a resampled ``[runs, tasks]`` matrix to a scalar (``np.mean``, ``iqm``).
        reps: bootstrap replicates.
        confidence: interval coverage in (0, 1).
        seed: seeds ``np.random.default_rng``.

    Returns:
        ``(low, high)``.

    Raises:
        ValueError: a matrix that is empty or not 2-D, ``reps < 1`` or ``confidence`` outside
            (0, 1).
    """
    matrix = _nonempty("score_matrix", score_matrix, ndim=2)
    _check_bootstrap(reps, confidence)
    rng = np.random.default_rng(seed)
    replicates = np.array(
        [statistic(_stratified_resample(matrix, rng)) for _ in range(reps)], dtype=float
    )
    return _percentile_interval(replicates, confidence)


def _score_pair(x: np.ndarray | list, y: np.ndarray | list) -> tuple[np.ndarray, np.ndarray]:
    """Validated ``[runs_x, tasks]`` and ``[runs_y, tasks]`` score matrices."""
    x_matrix = _nonempty("x", x, ndim=2)
    y_matrix = _nonempty("y", y, ndim=2)
    if x_matrix.shape[1] != y_matrix.shape[1]:
        raise ValueError(
            f"x has {x_matrix.shape[1]} tasks but y has {y_matrix.shape[1]}; allowed: the same"
            " number of tasks (columns)"
        )
    return x_matrix, y_matrix


def _improvement(x: np.ndarray, y: np.ndarray) -> float:
    """Unvalidated ``P(X > Y)``: pairwise ``[runs_x, runs_y, tasks]`` comparisons."""
    pairs = x[:, None, :] - y[None, :, :]
    wins = (pairs > 0) + 0.5 * (pairs == 0)  # Mann-Whitney: a tie counts one half
    return float(np.mean(wins.mean(axis=(0, 1))))


def probability_of_improvement(x: np.ndarray | list, y: np.ndarray | list) -> float:
    """``P(X > Y)``: the chance a random run of X beats one of Y, averaged over tasks.

    Args:
        x: ``[runs_x, tasks]`` scores of algorithm X.
        y: ``[runs_y, tasks]`` scores of algorithm Y (the same tasks, any run count).

    Returns:
        ``1/K sum_k U_k / (N M)`` in [0, 1]; 0.5 means no difference.

    Raises:
        ValueError: an empty or non-2-D matrix, or different task counts.
    """
    return _improvement(*_score_pair(x, y))


def probability_of_improvement_ci(
    x: np.ndarray | list,
    y: np.ndarray | list,
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """Stratified-bootstrap interval of :func:`probability_of_improvement`.

    X and Y are resampled independently, each within every task (rliable's
    ``StratifiedIndependentBootstrap``).

    Returns:
        ``(low, high)``.

    Raises:
        ValueError: as :func:`probability_of_improvement`, or bad ``reps``/``confidence``.
    """
    x_matrix, y_matrix = _score_pair(x, y)
    _check_bootstrap(reps, confidence)
    rng = np.random.default_rng(seed)
    replicates = np.array(
        [
            _improvement(_stratified_resample(x_matrix, rng), _stratified_resample(y_matrix, rng))
            for _ in range(reps)
        ]
    )
    return _percentile_interval(replicates, confidence)


def season_band(
    values: np.ndarray | list,
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
    rule: str = "percentile",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-season mean across seeds with a band (learning curves): the percentile bootstrap
    (``rule='percentile'``) or :func:`mean_interval`'s rule (``rule='mean_interval'``, NaN
    bounds for a season with one finite seed).

    A NaN (a season in which a seed finished no episode) is left out of that season only, so
    the season uses its finite seeds; a season with no finite seed gives NaN in all outputs.

    Args:
        values: ``[seeds, seasons]``.
        reps: bootstrap replicates per season.
        confidence: band coverage in (0, 1).
        seed: seeds ``np.random.default_rng``; every season uses the same seed.
        rule: ``'percentile'`` or ``'mean_interval'``.

    Returns:
        ``(mean, low, high)``, each ``[seasons]``.

    Raises:
        ValueError: ``values`` empty or not 2-D, ``reps < 1``, ``confidence`` outside (0, 1)
            or another ``rule``.
    """
    matrix = _nonempty("values", values, ndim=2)
    _check_bootstrap(reps, confidence)
    if rule not in ("percentile", "mean_interval"):
        raise ValueError(f"rule={rule!r} is not allowed; allowed: 'percentile', 'mean_interval'")
    band = np.full((3, matrix.shape[1]), np.nan)
    for season, column in enumerate(matrix.T):
        finite = column[np.isfinite(column)]
        if finite.size:
            band[0, season] = finite.mean()
            band[1:, season] = (
                bootstrap_ci(finite, np.mean, reps, confidence, seed)
                if rule == "percentile"
                else mean_interval(finite, confidence, reps, seed)[:2]
            )
    return band[0], band[1], band[2]


def _bootstrap_t_interval(
    values: np.ndarray, confidence: float, reps: int, rng: np.random.Generator
) -> Interval:
    """Bootstrap-t interval of the mean of the finite, non-constant ``values`` ``[n]``.

    ``t*_b = (mean*_b - mean) / (s*_b / sqrt(n))`` over ``reps`` resamples drawn as
    :func:`stratified_bootstrap_ci` draws one task's (``rng.integers(0, n, (reps, n))``); the
    interval is ``[mean - t*_{(1+c)/2} se, mean - t*_{(1-c)/2} se]`` with ``se = s / sqrt(n)``.
    A constant resample (``s*_b = 0``) has ``t*_b = +-inf`` (0 at the mean); when so many are
    constant that an endpoint is not finite (scores mostly tied), the Student-t interval is
    returned instead, with method ``'t'``.
    """
    n = values.size
    mean = float(values.mean())
    standard_error = float(values.std(ddof=1)) / np.sqrt(n)
    resamples = values[rng.integers(0, n, size=(reps, n))]  # [reps, n]
    deviation = resamples.mean(axis=1) - mean
    constant = resamples.min(axis=1) == resamples.max(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        pivots = deviation / (resamples.std(axis=1, ddof=1) / np.sqrt(n))
        pivots[constant] = np.sign(resamples[constant, 0] - mean) * np.inf
        pivots[constant & (resamples[:, 0] == mean)] = 0.0
        low_pivot, high_pivot = _percentile_interval(pivots, confidence)
    if not (np.isfinite(low_pivot) and np.isfinite(high_pivot)):
        return student_t_interval(mean, standard_error, n - 1, confidence)
    low, high = mean - high_pivot * standard_error, mean - low_pivot * standard_error
    return Interval(float(low), float(high), "bootstrap")


def mean_interval(
    scores: np.ndarray | list, confidence: float = 0.95, reps: int = 2000, seed: int = 0
) -> Interval:
    """Confidence interval of the mean of per-seed scores: Student-t, or bootstrap-t.

    With ``n`` finite scores (NaNs dropped), mean ``m`` and sample SD ``s`` (``ddof=1``):

    - ``2 <= n < T_BELOW_SEEDS``: Student-t, ``m +- t_{n-1,(1+c)/2} s / sqrt(n)``.
    - ``n >= T_BELOW_SEEDS``: the bootstrap-t over the stratified bootstrap's resamples (one
      task: stratified == plain), ``[m - t*_{(1+c)/2} s/sqrt(n), m - t*_{(1-c)/2} s/sqrt(n)]``
      with ``t*`` the quantiles of ``(m*_b - m) / (s*_b / sqrt(n))``. The percentile bootstrap
      is not used: it covers about 90 % for a nominal 95 % at 10 seeds (module docstring).
      Scores so tied that the pivot's quantiles are infinite get the Student-t interval.
    - ``n < 2``: ``Interval(nan, nan, 'none')``.
    - All scores equal: ``Interval(m, m, method)``.

    Args:
        scores: ``[n]`` one score per seed; NaN marks a missing seed.
        confidence: interval coverage in (0, 1).
        reps: bootstrap replicates (used from ``T_BELOW_SEEDS`` seeds on).
        seed: seeds ``np.random.default_rng`` for the bootstrap.

    Returns:
        ``Interval(low, high, method)`` with method ``'t'``, ``'bootstrap'`` or ``'none'``.

    Raises:
        ValueError: ``scores`` empty, not 1-D or with an inf, ``reps < 1`` or ``confidence``
            outside (0, 1).
    """
    values = seed_scores("scores", scores)
    _check_bootstrap(reps, confidence)
    n = values.size
    if n < 2:
        return NO_INTERVAL
    if n < T_BELOW_SEEDS:
        standard_error = float(values.std(ddof=1)) / np.sqrt(n)
        return student_t_interval(float(values.mean()), standard_error, n - 1, confidence)
    if values.min() == values.max():
        return Interval(float(values[0]), float(values[0]), "bootstrap")
    return _bootstrap_t_interval(values, confidence, reps, np.random.default_rng(seed))


def binomial_interval(
    successes: np.ndarray | list | float,
    trials: np.ndarray | list | float,
    confidence: float = 0.95,
) -> tuple[np.ndarray, np.ndarray]:
    """Wilson interval of the success rate ``k / n``, elementwise.

    ``(p + z^2/(2n) +- z sqrt(p (1-p)/n + z^2/(4 n^2))) / (1 + z^2/n)`` with ``p = k/n`` and
    ``z = Phi^-1((1+c)/2)`` (``scipy.stats.binomtest(k, n).proportion_ci(c, 'wilson')`` for
    integer ``k``). A fractional ``k`` (a mean score times its episodes) is taken as is.

    Args:
        successes: ``k``, any shape, ``0 <= k <= n``.
        trials: ``n``, broadcastable against ``successes``; ``n = 0`` gives NaN bounds.
        confidence: interval coverage in (0, 1).

    Returns:
        ``(low, high)``, arrays of the broadcast shape.

    Raises:
        ValueError: ``confidence`` outside (0, 1), a negative or non-finite ``n``, or a ``k``
            outside ``[0, n]``.
    """
    check_probability("confidence", confidence)
    k, n = np.broadcast_arrays(np.asarray(successes, float), np.asarray(trials, float))
    if not (np.isfinite(n) & (n >= 0)).all():
        raise ValueError(f"trials={trials!r} is not allowed; allowed: finite counts >= 0")
    if not ((k >= 0) & (k <= n)).all():  # also False for NaN
        raise ValueError(f"successes={successes!r} is not allowed; allowed: 0 <= k <= trials")
    z = float(scipy.stats.norm.ppf((1.0 + confidence) / 2.0))
    with np.errstate(divide="ignore", invalid="ignore"):  # n = 0: NaN bounds
        rate = k / n
        centre = (rate + z**2 / (2 * n)) / (1 + z**2 / n)
        half = z * np.sqrt(rate * (1 - rate) / n + z**2 / (4 * n**2)) / (1 + z**2 / n)
    return centre - half, centre + half
