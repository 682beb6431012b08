"""Multi-seed statistics for run comparisons (host-side NumPy, no JAX).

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

Every function validates its inputs and raises a ``ValueError`` naming the bad value.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

# A statistic maps a resampled array (same shape as the input) to a scalar.
Statistic = Callable[[np.ndarray], float]


def _nonempty(name: str, values: np.ndarray | list | float, ndim: int | None = None) -> np.ndarray:
    """``values`` as a float array, or ValueError when it is empty or has the wrong rank."""
    array = np.asarray(values, dtype=float)
    if ndim is not None and array.ndim != ndim:
        raise ValueError(f"{name} has shape {array.shape}; allowed: an array with {ndim} axes")
    if array.size == 0:
        raise ValueError(f"{name} has shape {array.shape}; allowed: a non-empty array")
    return array


def _check_bootstrap(reps: int, confidence: float) -> None:
    if isinstance(reps, bool) or not isinstance(reps, int | np.integer) or reps < 1:
        raise ValueError(f"reps={reps!r} is not allowed; allowed: int >= 1")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence={confidence!r} is not allowed; allowed: a float in (0, 1)")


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
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-season mean across seeds with a percentile-bootstrap band (learning curves).

    A NaN (a season in which a seed finished no episode) is left out of that season only, so
    the season uses its finite seeds; a season with no finite seed gives NaN in all outputs.

    Args:
        values: ``[seeds, seasons]``.
        reps: bootstrap replicates per season.
        confidence: band coverage in (0, 1).
        seed: seeds ``np.random.default_rng``; every season uses the same seed.

    Returns:
        ``(mean, low, high)``, each ``[seasons]``.

    Raises:
        ValueError: ``values`` empty or not 2-D, ``reps < 1`` or ``confidence`` outside (0, 1).
    """
    matrix = _nonempty("values", values, ndim=2)
    _check_bootstrap(reps, confidence)
    band = np.full((3, matrix.shape[1]), np.nan)
    for season, column in enumerate(matrix.T):
        finite = column[np.isfinite(column)]
        if finite.size:
            band[0, season] = finite.mean()
            band[1:, season] = bootstrap_ci(finite, np.mean, reps, confidence, seed)
    return band[0], band[1], band[2]
