"""A method's scores: the per-seed final scores a table or claim compares (``metric``), their
mean and interval, the per-season bands of its curves, a chance policy's level, and the
scores a paper reported beside them.
"""

from __future__ import annotations

import re
from typing import NamedTuple

import numpy as np

from jaxvis.report import intervals
from jaxvis.report.metrics import CUMULATIVE, EPISODES, SEASON, VALIDATION
from jaxvis.report.runs import Method

TRAIN = "train_cumulative"  # the last season's mean_season_score, per seed
CONFIDENCE = 0.95
LAST_COLUMNS = {"val_last": VALIDATION, "season_last": SEASON}  # metric prefix -> its column

Band = tuple[np.ndarray, np.ndarray, np.ndarray]  # (mean, low, high), each [seasons]


class Summary(NamedTuple):
    """A final score's mean over the seeds and its 95 % interval."""

    mean: float
    interval: intervals.Interval


class Reported(NamedTuple):
    """A score a paper reported for the method labelled ``label``, at the end of ``season``."""

    label: str
    value: float
    season: int


def finite_seeds(values: np.ndarray) -> np.ndarray:
    """``[seeds, seasons]`` -> ``[seeds']``: each seed's mean over its finite seasons, keeping
    only seeds with at least one finite season."""
    finite = np.isfinite(values)
    keep = finite.any(axis=1)
    totals = np.where(finite, values, 0.0).sum(axis=1)
    return totals[keep] / finite.sum(axis=1)[keep]


def finite_mean(values: np.ndarray) -> float:
    """The mean of the finite entries of ``values`` (NaN when there are none)."""
    kept = values[np.isfinite(values)]
    return float(kept.mean()) if kept.size else np.nan


def check_metric(name: str) -> str:
    """``name`` if it is a claims metric, else ValueError naming the allowed ones."""
    if name == TRAIN or re.fullmatch(r"(val|season)_last[1-9]\d*", str(name)):
        return name
    raise ValueError(
        f"unknown metric {name!r}; allowed: {TRAIN!r} (the last season's {CUMULATIVE}),"
        f" 'val_lastK' or 'season_lastK' (the mean {VALIDATION} or {SEASON} of the last"
        " K >= 1 seasons)"
    )


def last_seasons(metric: str) -> tuple[str, int]:
    """``val_lastK`` / ``season_lastK`` -> ``(column, K)``: the column averaged, and K."""
    prefix, last = re.fullmatch(r"(\w+_last)(\d+)", metric).groups()
    return LAST_COLUMNS[prefix], int(last)


def metric_scores(method: Method, metric: str) -> np.ndarray:
    """``[seeds']`` per-seed final scores: ``train_cumulative`` = the last season's
    ``mean_season_score``; ``val_lastK`` / ``season_lastK`` = the mean ``val_score`` /
    ``season_score`` of the last K seasons (a season without a value left out)."""
    if metric == TRAIN:
        return finite_seeds(method.curves[CUMULATIVE][:, -1:])
    column, last = last_seasons(metric)
    return finite_seeds(method.curves[column][:, -last:])


def describe_metric(metric: str, seasons: int) -> str:
    """What ``metric`` measures, for ``seasons`` recorded seasons."""
    if metric == TRAIN:
        return f"the last season's `{CUMULATIVE}` (cumulative training success) per seed"
    column, last = last_seasons(metric)
    if last > seasons:
        return f"the mean `{column}` of the last {last} seasons per seed; all {seasons} here"
    span = f"season {seasons - 1}" if last == 1 else f"seasons {seasons - last}-{seasons - 1}"
    return f"the mean `{column}` of the last {last} seasons per seed ({span})"


def interval(scores: np.ndarray, reps: int) -> intervals.Interval:
    """The rule's 95 % interval of the mean of ``scores`` ``[n]`` (nan bounds below 2)."""
    if scores.size == 0:
        return intervals.Interval(np.nan, np.nan, "none")
    return intervals.mean_interval(scores, CONFIDENCE, reps)


def summarize(scores: np.ndarray, reps: int) -> Summary:
    """Mean and interval of per-seed ``scores`` ``[n]`` (nan mean when empty)."""
    mean = float(scores.mean()) if scores.size else np.nan
    return Summary(mean, interval(scores, reps))


def season_band(values: np.ndarray, reps: int) -> Band:
    """``[seeds, seasons]`` -> ``(mean, low, high)``, each ``[seasons]``: the mean over the
    seeds with a score that season and its rule's interval (NaN without one / two seeds)."""
    return intervals.season_band(values, reps, CONFIDENCE, rule="mean_interval")


def binomial_band(method: Method) -> Band:
    """``(mean, low, high)``, each ``[seasons]``: the validation success rate of each season,
    its seeds' episodes pooled, with the 95 % Wilson interval at that episode count.

    A validation season of a success env is ``E = eval_episodes`` Bernoulli episodes a seed,
    ``val_score * E`` of them successes; pooled over the ``n`` seeds with a score that season,
    ``k = E sum_i val_i`` of ``n E``, so the mean is the mean over the seeds. At 10 episodes one
    seed's season has a binomial SD of ``sqrt(p (1-p) / 10)``, about 0.16 near p = 0.4: the
    per-season curve is descriptive, and this band is the noise of its episode count alone.
    """
    values = method.curves[VALIDATION]
    episodes = float(method.config.eval_episodes)
    finite = np.isfinite(values)
    trials = episodes * finite.sum(axis=0)
    successes = episodes * np.where(finite, values, 0.0).sum(axis=0)
    low, high = intervals.binomial_interval(successes, trials, CONFIDENCE)
    with np.errstate(invalid="ignore"):  # a season no seed scored: NaN
        return successes / trials, low, high


def chance_level(method: Method) -> tuple[float, int]:
    """A chance method's score over all its episodes, training and validation pooled, and
    how many episodes that is: ``sum_e score_e / E``.

    A chance policy does not learn and validates on its training env, so every episode it
    runs is a draw from one distribution, and one level serves both panels. Each episode
    counts once: season ``s``'s ``season_score`` weighs the episodes it finished (the
    ``episodes`` column's increase), each ``val_score`` the run's ``eval_episodes``. A mean
    of the cumulative ``mean_season_score`` would instead weigh the first seasons' few
    episodes most, and either panel's episodes alone can be few (the Kuka chance runs
    under ``docs/runs/chance/`` finished 64 training episodes and 1000 validation ones).
    """
    finished = np.diff(method.curves[EPISODES], axis=1, prepend=0.0)  # [n, seasons]
    train_ok, val_ok = (np.isfinite(method.curves[c]) for c in (SEASON, VALIDATION))
    train_n = np.where(train_ok, finished, 0.0)
    val_n = np.where(val_ok, float(method.config.eval_episodes), 0.0)
    total = np.where(train_ok, method.curves[SEASON] * train_n, 0.0).sum()
    total += np.where(val_ok, method.curves[VALIDATION] * val_n, 0.0).sum()
    episodes = int(round(train_n.sum() + val_n.sum()))
    return (total / episodes if episodes else np.nan), episodes


def read_reported(texts: list[str], methods: list[Method]) -> dict[str, Reported]:
    """``--reported LABEL=VALUE@SEASON`` values by method label; a bad value or an unknown
    label raises ValueError naming it and what is allowed."""
    labels = [method.label for method in methods if not method.chance]
    reported = {}
    for text in texts:
        label, _, rest = text.rpartition("=")
        value, _, season = rest.partition("@")
        try:
            mark = Reported(label, float(value), int(season))
        except ValueError:
            mark = None
        if not label or mark is None or mark.season < 1:
            raise ValueError(f"--reported={text} is not allowed; allowed: LABEL=VALUE@SEASON"
                             " with SEASON >= 1, e.g. ipg=0.49@35")  # fmt: skip
        if label not in labels:
            raise ValueError(f"--reported={text}: no method is labelled {label!r};"
                             f" labels: {', '.join(labels)}")  # fmt: skip
        if label in reported:
            raise ValueError(f"--reported={text}: {label!r} is reported twice")
        reported[label] = mark
    return reported
