"""The chance-level table of the README: per finished run directory of the chance sweep
(``experiments/configs/chance.yaml``), its validation mean over every seed and season with a
95 % ``jaxvis.stats.mean_interval`` over those seed-seasons (each the mean of
``eval_episodes`` deterministic episodes of a fixed policy).

    python experiments/chance_levels.py docs/runs/chance
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from jaxvis import stats
from jaxvis.training.config import CONFIG_FILENAME, read_config
from jaxvis.training.curves import read_curves


def row(run_dir: Path) -> str | None:
    """The table row of ``run_dir``, or None while it has not finished its seasons."""
    config = read_config(run_dir)
    _, curves = read_curves(run_dir, ("val_score",))
    values = curves["val_score"]
    if values.shape != (config.seeds, config.seasons) or np.isnan(values).any():
        return None
    interval = stats.mean_interval(values.ravel())
    return (f"| {config.env} | {config.algo} | {values.size * config.eval_episodes} | "
            f"{values.mean():.3f} [{interval.low:.3f}, {interval.high:.3f}] |")  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="chance_levels.py", description=__doc__.splitlines()[0])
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


if __name__ == "__main__":
    sys.exit(main())
