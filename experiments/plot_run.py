"""Training curves of run directories: season score and validation score per season, one thin
line per seed and the mean over seeds in bold, one colour per run (needs the ``plot`` extra:
``pip install -e '.[plot]'``).

    python experiments/plot_run.py runs/sac-none-20261213-190000 --out curves.png

This is a quick look at single runs; it draws no confidence bands.
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

PANELS = (("season_score", "training (season score)"), ("val_score", "validation"))


def read_curves(run_dir: Path) -> dict[str, np.ndarray]:
    """``{column: [seeds, seasons]}`` for the plotted columns of ``run_dir/metrics.csv``."""
    per_seed: dict[str, dict[int, dict[int, float]]] = defaultdict(lambda: defaultdict(dict))
    with open(run_dir / "metrics.csv", newline="") as handle:
        for row in csv.DictReader(handle):
            for column, _ in PANELS:
                per_seed[column][int(row["seed"])][int(row["season"])] = float(row[column])
    return {
        column: np.array([[s[k] for k in sorted(s)] for _, s in sorted(seeds.items())])
        for column, seeds in per_seed.items()
    }


def plot(run_dirs: list[Path], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(PANELS), figsize=(10, 3.6), constrained_layout=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, run_dir in enumerate(run_dirs):
        colour = colours[i % len(colours)]
        curves = read_curves(run_dir)
        for ax, (column, title) in zip(axes, PANELS, strict=True):
            values = curves[column]
            seasons = np.arange(1, values.shape[1] + 1)
            ax.plot(seasons, values.T, color=colour, alpha=0.3, linewidth=0.8)
            ax.plot(seasons, np.nanmean(values, axis=0), color=colour, linewidth=2,
                    label=f"{run_dir.name} ({values.shape[0]} seeds)")  # fmt: skip
            ax.set(title=title, xlabel="season")
    axes[0].set_ylabel("mean episode return")
    axes[-1].legend(fontsize=7)
    fig.savefig(out, dpi=110)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run directories (with metrics.csv)")
    parser.add_argument("--out", type=Path, default=Path("curves.png"), help="PNG to write")
    args = parser.parse_args(argv)
    missing = [str(d) for d in args.runs if not (d / "metrics.csv").is_file()]
    if missing:
        print(f"plot_run.py: error: no metrics.csv in {missing}", file=sys.stderr)
        return 2
    plot(args.runs, args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
