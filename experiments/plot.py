"""Paper-style figures, a results table and tests of the paper's claims for run directories.

    python experiments/plot.py RUN_DIR... --out plots/ [--labels A,B,...] [--last 5] \
        [--metric mean_season_score] [--chance RANDOM_RUN_DIR] \
        [--claims experiments/claims.yaml] [--reps 2000] [--reported LABEL=VALUE@SEASON ...] \
        [--diagnostics COLUMN,COLUMN,...]

Run directories whose configs have equal ``method_key`` s (they differ only in ``seed``,
``seeds``, ``seasons``, ``workers``, ``checkpoint_every`` or ``seed_path``) are pooled into one
method: their seeds are concatenated as global seeds ``config.seed + local seed index``, and two
pooled directories holding the same global seed are refused. When the runs compared have
different season counts, a warning goes to stderr and every run is cut to the smallest (the
common prefix). ``--labels`` names the methods, one label each, in first-appearance order.

Writes into ``--out``:

- ``curves.png``: the training panel (``--metric``, by default the cumulative mean season score
  ``mean_season_score``, the paper's quantity) and the validation panel (``val_score``) against
  env steps per seed, one line per method (the mean over seeds) with its 95 % band, on one
  shared y-axis: "success rate" on the success envs (Kuka, ImageReach), else "return". The
  training band is the interval across seeds; on the success envs the validation band is the
  95 % Wilson interval of the season's episodes of all seeds pooled (binomial at that count:
  one seed's few validation episodes a season make the curve descriptive), else the interval
  across seeds; the panel titles say which. Runs of
  algo ``random`` or ``zero`` and the ``--chance`` runs are dashed grey horizontal lines at their
  chance level, their score over all their episodes, training and validation pooled (on the
  score panels only: not on a ``--metric`` that is no score).
- ``final.png``: per method the two final scores, point and 95 % interval: the last season's
  ``mean_season_score`` (training) and the mean ``val_score`` of the last ``--last`` seasons.
- ``table.md`` (printed too): a caption (env, seeds per method, season length, seasons,
  validation episodes, interval method), then per method n, seasons and both final scores as
  mean and 95 % interval.
- ``seeds.md`` (printed too): the same caption, then a row per method and seed: its training
  cumulative and final validation score and, for each ``--diagnostics`` column of
  ``metrics.csv`` (e.g. ``actor/entropy,actor/approx_kl,her/relabel_reward_rate``), the
  column's mean over the first ``--last`` seasons and over the last ``--last`` seasons,
  ``first -> last`` (a season without a value is left out; a blank cell: that run does not
  log the column). Differences between seeds of a method, and how each seed's update
  changed as it learned, read from this table.
- ``claims.md`` (with ``--claims FILE``, printed too): for each claim of the file (an ordered
  pair of methods, e.g. ``experiments/claims.yaml``) and each of its metrics (the primary and
  the secondary) the difference of means ``better - worse`` with its 95 % Welch interval,
  P(better > worse) with a stratified-bootstrap interval, the seeds per side, the minimum
  detectable difference at 80 % power at those seeds, the paper's gap (the claim's
  ``reported_gap``) and the seeds a side that would detect it at the pooled seed SD, the Welch
  p-value of no difference and the TOST p-value of ``|better - worse| < gap``, all
  Holm-adjusted in one family over the claims with data, and a verdict: *supported* /
  *contradicted* (difference Holm p < 0.05 and a positive / negative difference), *paper's gap
  excluded (< X)* (TOST Holm p < 0.05; X: the 90 % Welch interval's largest |bound|; it can
  join either of the two before), *not resolved (better - worse < X at 95 %)* (neither; X: the
  95 % interval's upper bound) or *no data* (a side without a run or with < 2 seeds).

``--reported LABEL=VALUE@SEASON`` (repeatable) sets a figure a paper reported for a method
beside its runs, on the training metric: a hollow marker in the method's colour at that
season's end in ``curves.png``'s training panel and on its row of ``final.png``, and a
"reported" column in ``table.md``. The paper's Kuka numbers, for example, are cumulative
training success at season 35: ``--reported ipg=0.49@35``.

Interval rule (``jaxvis.stats.mean_interval``): below ``stats.T_BELOW_SEEDS`` (10) seeds a 95 %
Student-t interval of the mean across seeds, from 10 seeds on a 95 % bootstrap-t (studentized
bootstrap) interval; the curves' bands apply it per season to the seeds with a score in that
season. The probability of improvement is reported only per claim, beside its corrected test.
Needs the ``plot`` extra (matplotlib).
"""

from __future__ import annotations

import argparse
import csv
import re
import sys
import textwrap
from collections.abc import Iterable
from pathlib import Path
from typing import NamedTuple

import numpy as np
import yaml

from jaxvis import stats
from jaxvis.training.config import (
    CHANCE_ALGOS,
    CONFIG_FILENAME,
    ENV_ALIASES,
    RunConfig,
    method_key,
    read_config,
)
from jaxvis.training.curves import read_curves

TRAIN = "train_cumulative"  # the last season's mean_season_score, per seed
CUMULATIVE = "mean_season_score"
VALIDATION = "val_score"
SEASON, EPISODES = "season_score", "episodes"  # a chance line pools its episodes from these
SCORES = (CUMULATIVE, SEASON, VALIDATION, "mean_val_score")  # the panels a chance line is on
COLUMNS = (CUMULATIVE, VALIDATION, SEASON, EPISODES)  # read from every run, beside --metric
SUCCESS_ENVS = ("jaxvis/KukaDiverseObject", "jaxvis/ImageReach")  # score = success rate
CONFIDENCE = 0.95
POWER = 0.8
SEEDS_LIMIT = 1000  # seeds a side for the paper's gap beyond this read "> 1000"
ALPHA = 0.05  # a claim's Holm-adjusted p-value must be below it
TOST_CONFIDENCE = 1.0 - 2.0 * ALPHA  # the Welch interval a TOST at ALPHA inverts: 90 %
LAST_COLUMNS = {"val_last": VALIDATION, "season_last": SEASON}  # metric prefix -> its column
MAX_CURVES = 5  # more methods in one figure make the bands unreadable
MAX_TICKS = 12  # up to this many season ends get a tick each
PANEL_TITLES = {"mean_season_score": "training: cumulative mean season score (mean_season_score)"}
SEEDS_BAND = "95 % CI across seeds"  # a curve's band, unless binomial
INTERVAL_NAMES = {
    "t": "95 % Student-t CI across seeds",
    "bootstrap": "95 % bootstrap-t CI across seeds",
    "none": "no interval (fewer than 2 seeds)",
}
INTERVAL_SHORT = {"t": "Student-t", "bootstrap": "bootstrap", "none": "none (n < 2)"}
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
LINESTYLES = ("-", "-.", ":")  # dashed is the chance lines'
REPORTED_STYLE = {"linestyle": "none", "markersize": 10, "markerfacecolor": "none",
                  "markeredgewidth": 1.8, "zorder": 4}  # fmt: skip
CLAIM_KEYS = ("claim", "env", "better", "worse", "source")
GAP_KEY = "reported_gap"  # optional: the paper's better - worse, the TOST's margin
SPEC_KEYS = ("metric", "secondary", "claims")
CLAIM_COLUMNS = ["claim", "env", "better", "worse", "metric", "better - worse [95 % CI]",
                 "P(better > worse) [95 % CI]", "MDD (80 % power)", "paper's gap",
                 "seeds a side for the paper's gap", "Holm p (difference)", "Holm p (TOST)",
                 "verdict", "source"]  # fmt: skip


class RunDir(NamedTuple):
    """One run directory: its config, global seeds ``[s]`` and ``{column: [s, seasons]}``."""

    path: Path
    config: RunConfig
    seeds: list[int]
    curves: dict[str, np.ndarray]


class Method(NamedTuple):
    """Pooled run directories of one ``method_key``: seeds sorted, ``{column: [n, seasons]}``."""

    label: str
    config: RunConfig  # the first directory's
    seeds: list[int]
    curves: dict[str, np.ndarray]

    @property
    def chance(self) -> bool:
        return self.config.algo in CHANCE_ALGOS


class Summary(NamedTuple):
    """A final score's mean over the seeds and its 95 % interval."""

    mean: float
    interval: stats.Interval


class Claim(NamedTuple):
    text: str
    env: str
    better: tuple[str, ...]  # accepted method labels
    worse: tuple[str, ...]
    source: str
    gap: float | None  # the paper's reported better - worse (> 0), None when it gives none


class Reported(NamedTuple):
    """A score a paper reported for the method labelled ``label``, at the end of ``season``."""

    label: str
    value: float
    season: int


class ClaimsSpec(NamedTuple):
    metric: str
    secondary: str | None
    claims: list[Claim]


class Comparison(NamedTuple):
    """``better - worse`` on one metric: per-seed scores ``[n_x]``, ``[n_y]`` and the tests."""

    x: np.ndarray
    y: np.ndarray
    difference: float
    interval: stats.Interval
    p_value: float
    improvement: float
    improvement_ci: tuple[float, float]
    mdd: float
    gap: float | None  # the TOST margin: the paper's reported better - worse
    tost_p: float  # nan without a gap
    bound: float  # X: the largest |bound| of the TOST's 90 % Welch interval
    seeds_for_gap: int | None  # seeds a side to detect the paper's gap (None: none, or > limit)


# ---------------------------------------------------------------------------- reading, pooling


def header_columns(run_dir: Path) -> list[str]:
    """The column names of ``run_dir/metrics.csv`` (none for an empty file)."""
    with open(run_dir / "metrics.csv", newline="") as handle:
        return next(csv.reader(handle), [])


def read_run(run_dir: Path, columns: Iterable[str], unlogged: Iterable[str] = ()) -> RunDir:
    """``run_dir``'s config and ``metrics.csv`` columns, seeds numbered globally, and each
    ``unlogged`` column (a diagnostic the file lacks: its algorithm does not log it) all NaN.

    Raises:
        ValueError: an unreadable config or a ``metrics.csv`` without rows or ``columns``.
    """
    config = read_config(run_dir)
    local, curves = read_curves(run_dir, tuple(dict.fromkeys(columns)))
    shape = next(iter(curves.values())).shape
    curves |= {column: np.full(shape, np.nan) for column in unlogged}
    return RunDir(run_dir, config, [config.seed + seed for seed in local], curves)


def common_prefix(runs: list[RunDir], what: str) -> list[RunDir]:
    """``runs`` cut to the smallest season count, with a warning on stderr when they differ."""
    counts = [run.curves[VALIDATION].shape[1] for run in runs]
    if len(set(counts)) > 1:
        listed = ", ".join(f"{run.path}: {n}" for run, n in zip(runs, counts, strict=True))
        print(
            f"plot.py: warning: the {what} have different season counts ({listed}); using the"
            f" first {min(counts)} seasons of each",
            file=sys.stderr,
        )
    cut = min(counts)
    return [run._replace(curves={k: v[:, :cut] for k, v in run.curves.items()}) for run in runs]


def group_by_method(runs: list[RunDir]) -> list[list[RunDir]]:
    """``runs`` grouped by ``method_key``, groups in first-appearance order."""
    groups: dict[str, list[RunDir]] = {}
    for run in runs:
        groups.setdefault(method_key(run.config), []).append(run)
    return list(groups.values())


def pool(label: str, group: list[RunDir]) -> Method:
    """One method from a group of same-method runs, rows sorted by global seed.

    Raises:
        ValueError: two runs of the group hold the same global seed.
    """
    owner: dict[int, Path] = {}
    for run in group:
        for seed in run.seeds:
            if seed in owner:
                raise ValueError(
                    f"{str(owner[seed])!r} and {str(run.path)!r} are the same method and both"
                    f" hold global seed {seed} (config.seed + local seed); pool only disjoint"
                    " seed blocks"
                )
            owner[seed] = run.path
    seeds = [seed for run in group for seed in run.seeds]
    order = np.argsort(seeds, kind="stable")
    curves = {
        column: np.concatenate([run.curves[column] for run in group])[order]
        for column in group[0].curves
    }
    return Method(label, group[0].config, sorted(seeds), curves)


def default_label(config: RunConfig) -> str:
    """``algo[+her MODE[ median]][+ATTENTION-ARCH][+stackN][+lstm]``, e.g.
    ``ipg+her future+luong-1`` (``median``: the scale-free HER threshold); the chance
    baselines (algo ``random``, ``zero``) are their algo's name."""
    if config.algo in CHANCE_ALGOS:
        return config.algo
    network = config.agent.network
    parts = [config.algo]
    if config.her != "none":
        scale = "" if config.her_threshold_scale == "absolute" else f" {config.her_threshold_scale}"
        parts.append(f"her {config.her}{scale}")
    if network.attention != "none":
        parts.append(f"{network.attention}-{network.arch}")
    if network.frame_stack > 1:
        parts.append(f"stack{network.frame_stack}")
    if network.use_lstm:
        parts.append("lstm")
    return "+".join(parts)


def method_labels(groups: list[list[RunDir]]) -> list[str]:
    """Default labels; methods whose labels coincide are told apart by their first dir's name
    (a sweep's point name for a seed block ``<point>/seeds-A-Z``)."""
    labels = [default_label(group[0].config) for group in groups]
    return [
        label if labels.count(label) == 1 else f"{label} ({_dir_name(group[0].path)})"
        for label, group in zip(labels, groups, strict=True)
    ]


def _dir_name(path: Path) -> str:
    return path.parent.name if re.fullmatch(r"seeds-\d+-\d+", path.name) else path.name


def run_dirs_in(path: Path) -> list[Path]:
    """``[path]`` for a run directory; for a sweep point (``<sweep>/<point>``, a method
    directory of the point store, ``jaxvis.training.sweep``) its seed blocks with a
    ``metrics.csv``, in name order (blocks still pending are skipped)."""
    if (path / CONFIG_FILENAME).is_file() or not path.is_dir():
        return [path]
    blocks = sorted(p.parent for p in path.glob(f"*/{CONFIG_FILENAME}"))
    return [b for b in blocks if (b / "metrics.csv").is_file()] or [path]


def load_methods(
    dirs: list[Path],
    columns: tuple[str, ...],
    labels: list[str] | None,
    what: str,
    optional: tuple[str, ...] = (),
) -> list[Method]:
    """The methods of ``dirs`` (pooled, cut to a common prefix), labelled ``labels`` (one per
    method) or by default, with ``columns`` from every run and ``optional`` ones where a run
    has them (NaN elsewhere).

    Raises:
        ValueError: a directory that is no run directory, duplicate global seeds within a
            method, a wrong number of ``labels``, or an ``optional`` column no run has.
    """
    dirs = [block for run_dir in dirs for block in run_dirs_in(run_dir)]
    for run_dir in dirs:
        for filename in ("metrics.csv", CONFIG_FILENAME):
            if not (run_dir / filename).is_file():
                raise ValueError(f"{str(run_dir)!r} is not a run directory: no {filename}")
    if not dirs:
        return []
    headers = [set(header_columns(run_dir)) for run_dir in dirs]
    available = set().union(*headers)
    for column in optional:
        if column not in available:
            raise ValueError(
                f"--diagnostics column {column!r} is in no run's metrics.csv; allowed:"
                f" {', '.join(sorted(available - {'seed', 'season'}))}"
            )
    runs = []
    for run_dir, header in zip(dirs, headers, strict=True):
        logged = tuple(column for column in optional if column in header)
        unlogged = [column for column in optional if column not in header]
        runs.append(read_run(run_dir, columns + logged, unlogged))
    groups = group_by_method(common_prefix(runs, what))
    labels = labels or method_labels(groups)
    if len(labels) != len(groups):
        raise ValueError(
            f"--labels has {len(labels)} labels for {len(groups)} methods (the run directories"
            " pooled by method_key, in first-appearance order)"
        )
    return [pool(label, group) for label, group in zip(labels, groups, strict=True)]


# --------------------------------------------------------------------------------- statistics


def finite_seeds(values: np.ndarray) -> np.ndarray:
    """``[seeds, seasons]`` -> ``[seeds']``: each seed's mean over its finite seasons, keeping
    only seeds with at least one finite season."""
    finite = np.isfinite(values)
    keep = finite.any(axis=1)
    totals = np.where(finite, values, 0.0).sum(axis=1)
    return totals[keep] / finite.sum(axis=1)[keep]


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


def interval(scores: np.ndarray, reps: int) -> stats.Interval:
    """The rule's 95 % interval of the mean of ``scores`` ``[n]`` (nan bounds below 2)."""
    if scores.size == 0:
        return stats.Interval(np.nan, np.nan, "none")
    return stats.mean_interval(scores, CONFIDENCE, reps)


def summarize(scores: np.ndarray, reps: int) -> Summary:
    """Mean and interval of per-seed ``scores`` ``[n]`` (nan mean when empty)."""
    mean = float(scores.mean()) if scores.size else np.nan
    return Summary(mean, interval(scores, reps))


def season_band(values: np.ndarray, reps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``[seeds, seasons]`` -> ``(mean, low, high)``, each ``[seasons]``: the mean over the
    seeds with a score that season and its rule's interval (NaN without one / two seeds)."""
    return stats.season_band(values, reps, CONFIDENCE, rule="mean_interval")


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


def pooled_sd(x: np.ndarray, y: np.ndarray) -> float:
    """The pooled seed standard deviation of ``x`` ``[n_x]`` and ``y`` ``[n_y]`` (each >= 2)."""
    squares = (x.size - 1) * x.var(ddof=1) + (y.size - 1) * y.var(ddof=1)
    return float(np.sqrt(squares / (x.size + y.size - 2)))


def compare(x: np.ndarray, y: np.ndarray, reps: int, gap: float | None) -> Comparison:
    """Tests of ``mean(x) - mean(y)`` for per-seed scores ``x`` ``[n_x]``, ``y`` ``[n_y]``:
    the difference test, and with the paper's ``gap`` the TOST at that margin and the seeds a
    side that detect a true difference of ``gap`` at the pooled seed SD."""
    difference, diff_interval = stats.difference_interval(x, y, CONFIDENCE)
    improvement = stats.probability_of_improvement(x[:, None], y[:, None])
    improvement_ci = stats.probability_of_improvement_ci(x[:, None], y[:, None], reps, CONFIDENCE)
    sd = pooled_sd(x, y)
    mdd = stats.minimum_detectable_difference(sd, x.size, y.size, CONFIDENCE, POWER)
    low, high, _ = stats.difference_interval(x, y, TOST_CONFIDENCE)[1]
    tost_p, needed = np.nan, None
    if gap is not None:
        tost_p = stats.tost_p_value(x, y, gap)
        needed = stats.seeds_to_detect(gap, sd, CONFIDENCE, POWER, SEEDS_LIMIT)
    return Comparison(x, y, difference, diff_interval, stats.welch_p_value(x, y), improvement,
                      improvement_ci, mdd, gap, tost_p, max(abs(low), abs(high)),
                      needed)  # fmt: skip


# ------------------------------------------------------------------------------- text, tables


def distinct(values: Iterable[object]) -> str:
    """The distinct ``values`` in order, joined by `` / ``."""
    return " / ".join(str(value) for value in dict.fromkeys(values))


def interval_rule(methods: list[Method], summaries: list[Summary]) -> str:
    """The interval method in use, e.g. ``95 % Student-t CI across seeds``, with the methods
    of each when they differ."""
    names: dict[str, list[str]] = {}
    for method, summary in zip(methods, summaries, strict=True):
        names.setdefault(INTERVAL_NAMES[summary.interval.method], []).append(method.label)
    if len(names) == 1:
        return next(iter(names))
    return "; ".join(f"{name} ({', '.join(labels)})" for name, labels in names.items())


def caption(methods: list[Method], summaries: list[Summary]) -> str:
    """Env, seeds per method, season length, seasons, validation episodes, interval method."""
    counts = [len(method.seeds) for method in methods]
    seeds = (
        f"{counts[0]} seeds per method"
        if len(set(counts)) == 1
        else "seeds per method: " + ", ".join(f"{m.label} {len(m.seeds)}" for m in methods)
    )
    seasons = methods[0].curves[VALIDATION].shape[1]
    steps = distinct(method.config.season_steps for method in methods)
    episodes = distinct(method.config.eval_episodes for method in methods)
    return (
        f"{distinct(method.config.env for method in methods)}; {seeds}; {seasons} seasons of"
        f" {steps} env steps per seed; {episodes} deterministic validation episodes per seed"
        f" after each season; mean over seeds with {interval_rule(methods, summaries)}."
    )


def interval_cell(summary: Summary) -> str:
    low, high, _ = summary.interval
    return "n/a" if np.isnan(low) else f"[{low:.3f}, {high:.3f}]"


def mean_cell(summary: Summary) -> str:
    return "n/a" if np.isnan(summary.mean) else f"{summary.mean:.3f}"


def reported_cell(reported: Reported | None) -> str:
    return "" if reported is None else f"{reported.value:.2f} (season {reported.season})"


def results_table(
    methods: list[Method],
    finals: dict[str, list[Summary]],
    val_metric: str,
    reported: dict[str, Reported],
) -> list[str]:
    """Markdown lines: per method n, seasons and both final scores (mean, 95 % interval), and
    the ``reported`` score when any is given."""
    seasons = methods[0].curves[VALIDATION].shape[1]
    extra = " reported |" if reported else ""
    lines = [
        f"Final validation = {describe_metric(val_metric, seasons)}; training cumulative ="
        f" {describe_metric(TRAIN, seasons)}, on Kuka the training success rate the paper"
        " reports. n = seeds pooled per method; interval = the 95 % interval of the mean"
        f" across seeds (Student-t below {stats.T_BELOW_SEEDS} seeds, bootstrap-t"
        " from there on).",
        "",
        "| method | env | n | seasons | final val mean | final val 95 % interval"
        " | train cumulative mean | train cumulative 95 % interval | interval |" + extra,
        "|---|---|---|---|---|---|---|---|---|" + ("---|" if reported else ""),
    ]
    for i, method in enumerate(methods):
        val, train = finals[val_metric][i], finals[TRAIN][i]
        cells = [method.label, method.config.env, str(len(method.seeds)), str(seasons)]
        cells += [mean_cell(val), interval_cell(val), mean_cell(train), interval_cell(train)]
        cells.append(INTERVAL_SHORT[train.interval.method])
        if reported:
            cells.append(reported_cell(reported.get(method.label)))
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def finite_mean(values: np.ndarray) -> float:
    """The mean of the finite entries of ``values`` (NaN when there are none)."""
    kept = values[np.isfinite(values)]
    return float(kept.mean()) if kept.size else np.nan


def diagnostic_text(value: float) -> str:
    """3 decimals below 10 (KL, entropy, rates), 1 from there on (seconds); nan as n/a."""
    if np.isnan(value):
        return "n/a"
    return f"{value:.3f}" if abs(value) < 10 else f"{value:.1f}"


def trend_cell(values: np.ndarray, last: int) -> str:
    """``[seasons]`` -> ``"a -> b"``: the mean over the first ``last`` seasons and over the
    last ``last``; blank without a value in either."""
    first, final = finite_mean(values[:last]), finite_mean(values[-last:])
    if np.isnan(first) and np.isnan(final):
        return ""
    return f"{diagnostic_text(first)} -> {diagnostic_text(final)}"


def seeds_table(methods: list[Method], diagnostics: tuple[str, ...], last: int) -> list[str]:
    """Markdown lines: a row per method and seed with its training cumulative (the last
    season's ``mean_season_score``), its final validation (the mean ``val_score`` of the last
    ``last`` seasons) and a ``trend_cell`` per ``diagnostics`` column."""
    lines = [
        f"Per seed: train cumulative = the last season's `{CUMULATIVE}`; final val = the mean"
        f" `{VALIDATION}` of the last {last} seasons; a diagnostic column reads `a -> b`: its"
        f" mean over the first {last} seasons -> over the last {last} (seasons without a value"
        " left out; blank: the run does not log it).",
        "",
        "| method | seed | train cumulative | final val |"
        + "".join(f" {column} |" for column in diagnostics),
        "|---|---|---|---|" + "---|" * len(diagnostics),
    ]
    for method in methods:
        for row, seed in enumerate(method.seeds):
            train = finite_mean(method.curves[CUMULATIVE][row, -1:])
            val = finite_mean(method.curves[VALIDATION][row, -last:])
            cells = [method.label, str(seed)]
            cells += ["n/a" if np.isnan(x) else f"{x:.3f}" for x in (train, val)]
            cells += [trend_cell(method.curves[column][row], last) for column in diagnostics]
            lines.append("| " + " | ".join(cells) + " |")
    return lines


def matching(methods: list[Method], env: str, labels: tuple[str, ...]) -> list[Method]:
    """The methods of ``env`` (an id or alias) whose label or default label is in ``labels``."""
    env = ENV_ALIASES.get(env, env)
    return [
        method
        for method in methods
        if method.config.env == env
        and (method.label in labels or default_label(method.config) in labels)
    ]


def claim_sides(claim: Claim, methods: list[Method]) -> tuple[list[Method], list[Method]]:
    return matching(methods, claim.env, claim.better), matching(methods, claim.env, claim.worse)


def claim_comparison(
    claim: Claim, methods: list[Method], metric: str, reps: int
) -> Comparison | str:
    """The comparison on ``metric``, or why there is none (``no data``, ``ambiguous ...``)."""
    sides = claim_sides(claim, methods)
    if any(len(side) > 1 for side in sides):
        labels = ", ".join(method.label for side in sides if len(side) > 1 for method in side)
        return f"ambiguous: {labels} all match; list one label per side"
    if not all(sides):
        return "no data"
    x, y = (metric_scores(side[0], metric) for side in sides)
    return compare(x, y, reps, claim.gap) if min(x.size, y.size) >= 2 else "no data"


def verdict(comparison: Comparison, p_difference: float, p_tost: float) -> str:
    """The Holm-adjusted tests' verdicts, joined: supported / contradicted (the difference
    test, by the difference's sign) and paper's gap excluded (the TOST, X its interval's
    largest |bound|); both can hold. Not resolved, with the 95 % upper bound, when neither
    rejects at ALPHA."""
    verdicts = []
    if p_difference < ALPHA:
        verdicts.append("supported" if comparison.difference > 0 else "contradicted")
    if p_tost < ALPHA:  # nan (no reported gap) never is
        verdicts.append(f"paper's gap excluded (< {comparison.bound:.3f})")
    if verdicts:
        return "; ".join(verdicts)
    return f"not resolved (better - worse < {comparison.interval.high:.3f} at 95 %)"


def difference_cell(comparison: Comparison) -> str:
    low, high, _ = comparison.interval
    return f"{comparison.difference:+.3f} [{low:+.3f}, {high:+.3f}]"


def p_cell(p: float) -> str:
    """A p-value to 3 decimals, ``< 0.001`` below that, ``n/a`` for nan."""
    if np.isnan(p):
        return "n/a"
    return "< 0.001" if p < 0.001 else f"{p:.3f}"


def tested_cells(comparison: Comparison, p_difference: float, p_tost: float) -> list[str]:
    """The cells of a comparison, from its difference to its verdict (Holm-adjusted ``p``)."""
    low, high = comparison.improvement_ci
    if comparison.gap is None:
        gap = ["n/a", "n/a"]
    else:
        needed = comparison.seeds_for_gap
        gap = [f"{comparison.gap:+.3f}", f"> {SEEDS_LIMIT}" if needed is None else str(needed)]
    return [
        difference_cell(comparison),
        f"{comparison.improvement:.2f} [{low:.2f}, {high:.2f}]",
        f"{comparison.mdd:.3f}",
        *gap,
        p_cell(p_difference),
        p_cell(p_tost),
        verdict(comparison, p_difference, p_tost),
    ]


def side_cell(side: list[Method], scores: np.ndarray | None) -> str:
    """``label (n=N)`` of the matched method, ``(no run)``, or the labels of several."""
    if len(side) != 1:
        return "(no run)" if not side else " / ".join(method.label for method in side)
    return f"{side[0].label} (n={len(side[0].seeds) if scores is None else scores.size})"


def claims_header(spec: ClaimsSpec, seasons: int, reps: int, tests: int) -> list[str]:
    """Markdown lines: what the metrics, columns and verdicts mean, and the table's head."""
    metrics = f"Primary metric `{spec.metric}`: {describe_metric(spec.metric, seasons)}."
    if spec.secondary:
        metrics += (
            f" Secondary `{spec.secondary}`: {describe_metric(spec.secondary, seasons)}"
            " (registered in the claims file; tested as the primary is, in the same Holm"
            " family)."
        )
    return [
        metrics,
        "",
        "better - worse: the difference of the means over seeds with its 95 % Welch t interval"
        " (not adjusted for multiplicity); P(better > worse): the probability of improvement"
        f" with its 95 % stratified-bootstrap interval ({reps} resamples; descriptive,"
        " uncorrected); n: seeds per side; MDD: the minimum detectable difference of the"
        " two-sided 5 % test at 80 % power at these seeds, from the pooled seed SD; paper's"
        f" gap: the better - worse the paper reports (the claims file's `{GAP_KEY}`), the"
        " TOST's margin on every metric; seeds a side for the paper's gap: the fewest seeds"
        " per side whose MDD at the pooled seed SD is at most the paper's gap; Holm p"
        " (difference): the two-sided Welch test of better - worse = 0; Holm p (TOST): the two"
        " one-sided Welch tests of |better - worse| < the paper's gap; both Holm-adjusted"
        f" together, over the {tests} tests of this table. Verdict: *supported* /"
        " *contradicted* = Holm p (difference) < 0.05 and a positive / negative difference;"
        " *paper's gap excluded (< X)* = Holm p (TOST) < 0.05, X the largest absolute bound of"
        " the 90 % Welch interval (the one the TOST inverts, unadjusted), so |better - worse| <"
        " X; both can hold; *not resolved (better - worse < X at 95 %)* = neither, X the 95 %"
        " interval's upper bound; *no data* = a side has no run or fewer than 2 seeds.",
        "",
        "| " + " | ".join(CLAIM_COLUMNS) + " |",
        "|" + "---|" * len(CLAIM_COLUMNS),
    ]


def claim_rows(
    claim: Claim, methods: list[Method], metrics: list[str], results: list, adjusted: Iterable
) -> list[str]:
    """Markdown lines of one claim: a row per metric of ``results`` (its comparisons), one
    when no metric has data; ``adjusted`` yields each comparison's Holm p-values in turn."""
    better, worse = claim_sides(claim, methods)
    if all(isinstance(result, str) for result in results):
        metrics, results = [" / ".join(metrics)], results[:1]
    lines = []
    for metric, result in zip(metrics, results, strict=True):
        x, y = (None, None) if isinstance(result, str) else (result.x, result.y)
        cells = [claim.text, claim.env, side_cell(better, x), side_cell(worse, y), metric]
        if isinstance(result, str):
            cells += ["n/a"] * 7 + [result]
        else:
            cells += tested_cells(result, *next(adjusted))
        lines.append("| " + " | ".join([*cells, claim.source]) + " |")
    return lines


def claims_table(spec: ClaimsSpec, methods: list[Method], reps: int) -> list[str]:
    """Markdown lines: every claim of ``spec`` tested on ``methods`` on the primary and the
    secondary metric, and Holm over every test of the claims with data: the difference tests
    and the TOSTs of both metrics form one family, so its family-wise error holds for every
    verdict together."""
    metrics = [spec.metric] + ([spec.secondary] if spec.secondary else [])
    results = [[claim_comparison(c, methods, m, reps) for m in metrics] for c in spec.claims]
    tested = [result for row in results for result in row if not isinstance(result, str)]
    adjusted = stats.holm([c.p_value for c in tested] + [c.tost_p for c in tested])
    pairs = iter(zip(adjusted[: len(tested)], adjusted[len(tested) :], strict=True))
    seasons = methods[0].curves[VALIDATION].shape[1]
    lines = claims_header(spec, seasons, reps, int(np.isfinite(adjusted).sum()))
    for claim, row in zip(spec.claims, results, strict=True):
        lines += claim_rows(claim, methods, metrics, row, pairs)
    return lines


def label_list(value: object, where: str) -> tuple[str, ...]:
    """A claim side: one label or a non-empty list of labels."""
    labels = [value] if isinstance(value, str) else value
    if not isinstance(labels, list) or not labels or not all(isinstance(v, str) for v in labels):
        raise ValueError(f"{where} is {value!r}; allowed: a method label or a list of labels")
    return tuple(labels)


def parse_claim(entry: object, where: str) -> Claim:
    """One ``claims:`` entry, a mapping with CLAIM_KEYS and, optionally, GAP_KEY."""
    if not isinstance(entry, dict):
        raise ValueError(f"{where} is {entry!r}; allowed: a mapping with keys {CLAIM_KEYS}")
    for key in CLAIM_KEYS:
        if key not in entry:
            raise ValueError(f"{where} lacks the key {key!r} (needed: {', '.join(CLAIM_KEYS)})")
    allowed = (*CLAIM_KEYS, GAP_KEY)
    unknown = sorted(set(entry) - set(allowed))
    if unknown:
        raise ValueError(f"{where} has unknown keys {unknown}; allowed: {', '.join(allowed)}")
    better = label_list(entry["better"], f"{where}.better")
    worse = label_list(entry["worse"], f"{where}.worse")
    gap = reported_gap(entry.get(GAP_KEY), f"{where}.{GAP_KEY}")
    return Claim(str(entry["claim"]), str(entry["env"]), better, worse, str(entry["source"]), gap)


def reported_gap(value: object, where: str) -> float | None:
    """A claim's optional paper's gap: None, or a number > 0 (a TOST margin must be)."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0 < value < np.inf:
        raise ValueError(
            f"{where} is {value!r}; allowed: a number > 0, the paper's better - worse on the"
            " primary metric"
        )
    return float(value)


def read_claims(path: Path) -> ClaimsSpec:
    """The claims file: ``metric``, optional ``secondary``, a non-empty ``claims`` list.

    Raises:
        ValueError: unreadable YAML, a missing or unknown key or an unknown metric, naming it
            and the file.
    """
    try:
        data = yaml.safe_load(path.read_text())
        if not isinstance(data, dict):
            raise ValueError(f"the file holds {type(data).__name__}; allowed: a mapping")
        for key in ("metric", "claims"):
            if key not in data:
                raise ValueError(f"the key {key!r} is missing")
        unknown = sorted(set(data) - set(SPEC_KEYS))
        if unknown:
            raise ValueError(f"unknown keys {unknown}; allowed: {', '.join(SPEC_KEYS)}")
        secondary = data.get("secondary")
        if not isinstance(data["claims"], list) or not data["claims"]:
            raise ValueError("'claims' must be a non-empty list")
        return ClaimsSpec(
            check_metric(data["metric"]),
            None if secondary is None else check_metric(secondary),
            [parse_claim(entry, f"claims[{i}]") for i, entry in enumerate(data["claims"])],
        )
    except (OSError, yaml.YAMLError, ValueError) as error:
        raise ValueError(f"--claims {str(path)!r}: {error}") from None


# ------------------------------------------------------------------------------------ figures


def score_name(methods: list[Method]) -> str:
    """``success rate`` when every env is a success env, ``return`` when none is."""
    success = {method.config.env.startswith(SUCCESS_ENVS) for method in methods}
    if len(success) > 1:
        return "success rate / return"
    return "success rate" if success == {True} else "return"


def new_figure(size: tuple[float, float], text: str, sharex: bool = False):
    """A constrained-layout Agg figure with two side-by-side axes sharing y, and ``text``
    wrapped as its suptitle."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=size, dpi=120, layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(1, 2, sharey=True, sharex=sharex)
    figure.suptitle(textwrap.fill(text, 130), fontsize=8.5)
    return figure, axes


def draw_chance(ax, chance: list[Method], vertical: bool = False) -> None:
    """Each chance method as a dashed grey line at its ``chance_level``."""
    line = ax.axvline if vertical else ax.axhline
    for i, method in enumerate(chance):
        grey = f"{0.3 + 0.2 * (i % 3):.1f}"
        level, episodes = chance_level(method)
        line(
            level,
            color=grey,
            linestyle="--",
            linewidth=1.4,
            zorder=1,
            label=f"{method.label} (chance, {level:.2f} over {episodes} episodes)",
        )


def binomial_band(method: Method) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
    low, high = stats.binomial_interval(successes, trials, CONFIDENCE)
    with np.errstate(invalid="ignore"):  # a season no seed scored: NaN
        return successes / trials, low, high


def draw_curve(
    ax, index: int, method: Method, column: str, reps: int, binomial: bool = False
) -> np.ndarray:
    """``method``'s mean of ``column`` per season with its band, ``binomial_band`` or else the
    seeds' interval (``season_band``); returns the x values ``[seasons]``, the env steps per
    seed at each season's end."""
    band = binomial_band(method) if binomial else season_band(method.curves[column], reps)
    mean, low, high = band  # each [seasons]
    steps = method.config.season_steps * np.arange(1, mean.size + 1)  # season k ends at k * N
    colour = f"C{index % 10}"
    ax.fill_between(steps, low, high, color=colour, alpha=0.15, linewidth=0, zorder=2)
    ax.plot(
        steps,
        mean,
        color=colour,
        linewidth=1.8,
        zorder=3,
        linestyle=LINESTYLES[index % len(LINESTYLES)],
        marker=MARKERS[index % len(MARKERS)],
        markersize=5,
        label=f"{method.label} ({len(method.seeds)} seeds)",
    )
    return steps


def draw_reported(ax, x: float, y: float, index: int, label: str | None) -> None:
    """A reported score at ``(x, y)``: the hollow marker of the ``index``-th method's style."""
    marker, colour = MARKERS[index % len(MARKERS)], f"C{index % 10}"
    ax.plot(x, y, marker=marker, color=colour, label=label, **REPORTED_STYLE)


def style_score_axis(ax, methods: list[Method], axis: str) -> None:
    """Success rates get the range [0, 1] on ``axis`` ('x' or 'y'), with a small margin."""
    if score_name(methods) == "success rate":
        getattr(ax, f"set_{axis}lim")(-0.03, 1.03)


def validation_title(methods: list[Method], binomial: bool) -> str:
    """The validation panel's title: its episodes, and which band it draws."""
    episodes = distinct(method.config.eval_episodes for method in methods)
    title = f"validation (descriptive): {episodes} deterministic episodes per seed a season"
    if not binomial:
        return f"{title}\nband: {SEEDS_BAND}"
    pooled = distinct(len(m.seeds) * m.config.eval_episodes for m in methods)
    return f"{title}\nband: binomial 95 % (Wilson) at the seeds' {pooled} episodes pooled"


def curve_panels(curves: list[Method], metric: str) -> list[tuple[str, str, bool]]:
    """The curves figure's panels, ``(column, title, binomial band)``: training, validation."""
    # Success envs score each episode 0 or 1, so a validation season is binomial.
    binomial = all(method.config.env.startswith(SUCCESS_ENVS) for method in curves)
    training = PANEL_TITLES.get(metric, f"training: {metric}") + "\nband: " + SEEDS_BAND
    return [(metric, training, False), (VALIDATION, validation_title(curves, binomial), binomial)]


def plot_curves(
    methods: list[Method],
    chance: list[Method],
    metric: str,
    text: str,
    out: Path,
    reps: int,
    reported: dict[str, Reported],
) -> None:
    """``out`` (PNG): training (``metric``) and validation panels, one curve per method, a
    dashed line per ``chance`` method and the ``reported`` scores on the training panel."""
    curves = [method for method in methods if not method.chance]
    if len(curves) > MAX_CURVES:
        print(
            f"plot.py: warning: {len(curves)} methods in one figure (more than {MAX_CURVES}):"
            " the bands overlap; plot fewer at a time",
            file=sys.stderr,
        )
    figure, axes = new_figure((11, 4.8), text)
    season = distinct(method.config.season_steps for method in methods)
    for ax, (column, title, binomial) in zip(axes, curve_panels(curves, metric), strict=True):
        ends = {int(x) for i, m in enumerate(curves)
                for x in draw_curve(ax, i, m, column, reps, binomial)}  # fmt: skip
        if column in SCORES:
            draw_chance(ax, chance)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel(f"env steps per seed (season = {season} steps)")
        if len(ends) <= MAX_TICKS:
            ax.set_xticks(sorted(ends))
        ax.grid(alpha=0.3)
    for i, method in enumerate(curves):
        if (mark := reported.get(method.label)) is not None:
            label = f"{method.label}: reported {mark.value:.2f} (season {mark.season})"
            draw_reported(axes[0], method.config.season_steps * mark.season, mark.value, i, label)
    axes[0].set_ylabel(score_name(methods))
    style_score_axis(axes[0], methods, "y")
    handles, labels = axes[0].get_legend_handles_labels()
    figure.legend(
        handles,
        labels,
        loc="outside lower center",
        ncol=min(len(labels), 3),
        fontsize=8,
        frameon=False,
    )
    figure.savefig(out)


def draw_final(ax, row: int, summary: Summary) -> None:
    """One final score on ``row``: its mean with the 95 % interval as error bars."""
    low, high, _ = summary.interval
    error = [[summary.mean - low], [high - summary.mean]] if np.isfinite(low) else None
    ax.errorbar(
        summary.mean,
        row,
        xerr=error,
        fmt=MARKERS[row % len(MARKERS)],
        color=f"C{row % 10}",
        capsize=4,
        markersize=6,
        zorder=3,
    )


def plot_final(
    methods: list[Method],
    chance: list[Method],
    finals: dict[str, list[Summary]],
    val_metric: str,
    text: str,
    out: Path,
    reported: dict[str, Reported],
) -> None:
    """``out`` (PNG): per method the two final scores, point and 95 % interval, one row
    each, a dashed line per ``chance`` method and the ``reported`` training scores (hollow)."""
    rows = [i for i, method in enumerate(methods) if not method.chance]
    figure, axes = new_figure((10, 2.0 + 0.42 * max(len(rows), 1)), text, sharex=True)
    seasons = methods[0].curves[VALIDATION].shape[1]
    last = min(int(val_metric.removeprefix("val_last")), seasons)
    panels = (
        (TRAIN, "training: last season's mean_season_score"),
        (val_metric, f"validation: mean of the last {last} seasons"),
    )
    for ax, (metric, title) in zip(axes, panels, strict=True):
        for row, i in enumerate(rows):
            draw_final(ax, row, finals[metric][i])
        if metric == TRAIN:
            marks = [(row, reported[methods[i].label]) for row, i in enumerate(rows)
                     if methods[i].label in reported]  # fmt: skip
            for n, (row, mark) in enumerate(marks):
                draw_reported(ax, mark.value, row, row, None if n else "reported (hollow)")
        draw_chance(ax, chance, vertical=True)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel(score_name(methods))
        ax.grid(alpha=0.3, axis="x")
        if ax.get_legend_handles_labels()[1]:
            ax.legend(fontsize=7, loc="best")
    style_score_axis(axes[0], methods, "x")
    labels = [f"{methods[i].label} (n={len(methods[i].seeds)})" for i in rows]
    axes[0].set_yticks(range(len(rows)), labels)
    axes[0].set_ylim(len(rows) - 0.5, -0.5)  # the first method on top
    figure.savefig(out)


# ---------------------------------------------------------------------------------------- CLI


def parse_args(argv: list[str] | None) -> tuple[argparse.Namespace, list[Method], list[Method]]:
    """Parsed options, the methods and the ``--chance`` methods; bad input exits 2."""
    parser = argparse.ArgumentParser(prog="plot.py", description=__doc__.splitlines()[0])
    parser.add_argument(
        "runs", nargs="+", type=Path, help="run directories, or sweep points (their seed blocks)"
    )
    parser.add_argument("--out", type=Path, default=Path("plots"), help="output directory")
    parser.add_argument("--labels", help="comma-separated labels, one per method (pooled)")
    parser.add_argument("--last", type=int, default=5, help="seasons in the final validation")
    parser.add_argument(
        "--metric",
        default=CUMULATIVE,
        help="metrics.csv column of the training panel (default: mean_season_score)",
    )
    parser.add_argument(
        "--chance",
        type=Path,
        action="append",
        default=[],
        help="a run drawn as a chance line (repeatable)",
    )
    parser.add_argument("--claims", type=Path, help="claims YAML file: writes claims.md")
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap resamples")
    parser.add_argument(
        "--reported",
        action="append",
        default=[],
        metavar="LABEL=VALUE@SEASON",
        help="a paper's score of a method at a season's end, e.g. ipg=0.49@35 (repeatable)",
    )
    parser.add_argument(
        "--diagnostics",
        default="",
        metavar="COLUMN,...",
        help="metrics.csv columns whose first and last seasons seeds.md gives per seed",
    )
    args = parser.parse_args(argv)
    for name in ("last", "reps"):
        if getattr(args, name) < 1:
            parser.error(f"--{name}={getattr(args, name)} is not allowed; allowed: int >= 1")
    columns = (args.metric, *COLUMNS)
    labels = args.labels.split(",") if args.labels else None
    args.diagnostics = tuple(args.diagnostics.split(",")) if args.diagnostics else ()
    if "" in args.diagnostics:
        parser.error(f"--diagnostics={','.join(args.diagnostics)} is not allowed; allowed:"
                     " comma-separated metrics.csv columns without empty names")  # fmt: skip
    try:
        args.claims = read_claims(args.claims) if args.claims else None
        methods = load_methods(args.runs, columns, labels, "runs", args.diagnostics)
        chance = load_methods(args.chance, columns, None, "--chance runs")
        args.reported = read_reported(args.reported, methods)
    except ValueError as error:
        parser.error(str(error))
    return args, methods, chance


def read_reported(texts: list[str], methods: list[Method]) -> dict[str, Reported]:
    """``--reported`` values by method label; a bad value or an unknown label raises
    ValueError naming it and what is allowed."""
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


def write_and_print(path: Path, lines: list[str]) -> None:
    text = "\n".join(lines) + "\n"
    path.write_text(text)
    print(text)


def main(argv: list[str] | None = None) -> int:
    args, methods, chance = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    val_metric = f"val_last{args.last}"
    finals = {
        metric: [summarize(metric_scores(method, metric), args.reps) for method in methods]
        for metric in (TRAIN, val_metric)
    }
    text = caption(methods, finals[TRAIN])
    chance += [method for method in methods if method.chance]  # positional random/zero runs
    curves, final = args.out / "curves.png", args.out / "final.png"
    plot_curves(methods, chance, args.metric, text, curves, args.reps, args.reported)
    plot_final(methods, chance, finals, val_metric, text, final, args.reported)
    written = ["curves.png", "final.png", "table.md", "seeds.md"]
    write_and_print(
        args.out / "table.md",
        ["# Results", "", text, ""] + results_table(methods, finals, val_metric, args.reported),
    )
    per_seed = seeds_table(methods, args.diagnostics, args.last)
    write_and_print(args.out / "seeds.md", ["# Per seed", "", text, ""] + per_seed)
    if args.claims:
        lines = ["# Claims", "", text, ""] + claims_table(args.claims, methods, args.reps)
        write_and_print(args.out / "claims.md", lines)
        written.append("claims.md")
    print(f"wrote {', '.join(str(args.out / name) for name in written)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
