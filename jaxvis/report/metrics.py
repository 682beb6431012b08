"""The one reader of a run's ``metrics.csv`` (``jaxvis.logging.MetricsCSV`` writes it: a row
per seed and season, docs/protocol.md §5), for the report, the run's own curves and
summary, the chance table and the benchmarks.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

import numpy as np

METRICS_FILENAME = "metrics.csv"
# The columns of every run that the report reads (docs/protocol.md §5).
CUMULATIVE = "mean_season_score"  # the cumulative mean season score, the paper's quantity
VALIDATION = "val_score"  # the deterministic validation after each season
SEASON = "season_score"  # the episodes finished during the season
EPISODES = "episodes"  # episodes finished so far


def read_metrics(run_dir: str | Path) -> tuple[list[str], list[dict[str, str]]]:
    """The header and the rows of ``run_dir/metrics.csv`` as written: cells are strings (an
    empty one: the run does not log that column for this row) and a repeated (seed, season)
    row, a season written again on resume, is kept.

    Raises:
        OSError: the file cannot be read.
    """
    with open(Path(run_dir) / METRICS_FILENAME, newline="") as handle:
        reader = csv.DictReader(handle)
        rows = list(reader)
    return list(reader.fieldnames or ()), rows


def read_curves(
    run_dir: str | Path, columns: Sequence[str]
) -> tuple[list[int], dict[str, np.ndarray]]:
    """Sorted seeds and ``{column: [seeds, seasons]}`` of ``run_dir/metrics.csv``.

    A (seed, season) cell missing from the file (a seed that stopped early) is NaN, so it
    ends in a gap, and a repeated row (a resumed season) keeps its last value.

    Raises:
        ValueError: the file has no rows or lacks one of ``seed``, ``season`` and ``columns``.
    """
    header, rows = read_metrics(run_dir)
    missing = sorted({"seed", "season", *columns} - set(header))
    if missing or not rows:
        path = Path(run_dir) / METRICS_FILENAME
        raise ValueError(f"{str(path)!r} has no rows or lacks the columns {missing}")
    seeds = sorted({int(row["seed"]) for row in rows})
    seasons = 1 + max(int(row["season"]) for row in rows)
    curves = {column: np.full((len(seeds), seasons), np.nan) for column in columns}
    for row in rows:
        seed, season = seeds.index(int(row["seed"])), int(row["season"])
        for column in columns:
            curves[column][seed, season] = float(row[column])
    return seeds, curves
