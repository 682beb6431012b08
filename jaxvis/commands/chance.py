"""``jaxvis chance``: the chance-level table of the README: per finished run directory of the
chance sweep (``jaxvis sweep chance``), its validation mean over every seed and season with a
95 % :func:`~jaxvis.report.intervals.mean_interval` over those seed-seasons (each the mean of
``eval_episodes`` deterministic episodes of a fixed policy).

    jaxvis chance docs/runs/chance
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from jaxvis.report.intervals import mean_interval
from jaxvis.report.metrics import VALIDATION, read_curves
from jaxvis.training.config import CONFIG_FILENAME, read_config

PROG = "jaxvis chance"


def row(run_dir: Path) -> str | None:
    """The table row of ``run_dir``, or None while it has not finished its seasons."""
    config = read_config(run_dir)
    _, curves = read_curves(run_dir, (VALIDATION,))
    values = curves[VALIDATION]
    if values.shape != (config.seeds, config.seasons) or np.isnan(values).any():
        return None
    interval = mean_interval(values.ravel())
    return (f"| {config.env} | {config.algo} | {values.size * config.eval_episodes} | "
            f"{values.mean():.3f} [{interval.low:.3f}, {interval.high:.3f}] |")  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    """``jaxvis chance RUN_DIR...``: prints the chance-level table; the exit status."""
    parser = argparse.ArgumentParser(prog=PROG, description="The chance-level table of runs.")
    parser.add_argument("root", type=Path, help="a directory holding run directories")
    args = parser.parse_args(argv)
    runs = sorted(p.parent for p in args.root.glob(f"**/{CONFIG_FILENAME}"))
    if not runs:
        parser.error(f"{str(args.root)!r} holds no run directory")
    print("| env | policy | validation episodes | validation mean [95 % CI] |")
    print("|---|---|---|---|")
    for run_dir in runs:
        line = row(run_dir)
        if line is not None:
            print(line)
    return 0
