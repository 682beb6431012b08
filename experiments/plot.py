"""Paper-style learning curves and a results table with confidence intervals for run directories.

    python experiments/plot.py runs/ipg-none-* runs/ipg-luong-* --out plots/ \
        --labels ipg,ipg+luong-1 --last 5 --reps 2000

Writes ``curves.png`` (mean training and validation score per season with a 95 % bootstrap band
across seeds, one colour per run) and ``table.md`` (printed too): per run the final validation
score (mean of the last K seasons per seed), the last season's cumulative training success
``mean_season_score`` (what the paper reported), each as mean, IQM and 95 % stratified-bootstrap
CI across seeds, and the probability of improvement of every run over every other run of the
same env. Estimators: ``jaxvis/stats.py``. Needs the ``plot`` extra (matplotlib).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import NamedTuple

import numpy as np

from jaxvis import stats
from jaxvis.training.config import CONFIG_FILENAME, RunConfig, read_config
from jaxvis.training.curves import read_curves as curves_of_run

PANELS = (("season_score", "training (season score)"), ("val_score", "validation"))
COLUMNS = ("season_score", "mean_season_score", "val_score")
CONFIDENCE = 0.95


class Run(NamedTuple):
    """One run directory's label, env and ``{column: [seeds, seasons]}`` curves."""

    label: str
    env: str
    curves: dict[str, np.ndarray]


def read_curves(run_dir: Path) -> dict[str, np.ndarray]:
    """``{column: [seeds, seasons]}`` of ``run_dir/metrics.csv`` for COLUMNS
    (``jaxvis.training.curves.read_curves``)."""
    return curves_of_run(run_dir, COLUMNS)[1]


def default_label(config: RunConfig) -> str:
    """``algo[+her MODE][+ATTENTION-ARCH][+stackN][+lstm]``, e.g. ``ipg+her future+luong-1``."""
    network = config.agent.network
    parts = [config.algo]
    if config.her != "none":
        parts.append(f"her {config.her}")
    if network.attention != "none":
        parts.append(f"{network.attention}-{network.arch}")
    if network.frame_stack > 1:
        parts.append(f"stack{network.frame_stack}")
    if network.use_lstm:
        parts.append("lstm")
    return "+".join(parts)


def run_labels(run_dirs: list[Path], configs: list[RunConfig]) -> list[str]:
    """Default labels; runs whose config labels coincide are told apart by directory name."""
    labels = [default_label(config) for config in configs]
    return [
        label if labels.count(label) == 1 else f"{label} ({run_dir.name})"
        for label, run_dir in zip(labels, run_dirs, strict=True)
    ]


def finite_seeds(values: np.ndarray) -> np.ndarray:
    """``[seeds, seasons]`` -> ``[seeds']``: each seed's mean over its finite seasons, keeping
    only seeds with at least one finite season."""
    finite = np.isfinite(values)
    keep = finite.any(axis=1)
    totals = np.where(finite, values, 0.0).sum(axis=1)
    return totals[keep] / finite.sum(axis=1)[keep]


def final_val_scores(run: Run, last: int) -> np.ndarray:
    """``[seeds']``: the mean validation score of the last ``last`` seasons per seed."""
    return finite_seeds(run.curves["val_score"][:, -last:])


def final_train_success(run: Run) -> np.ndarray:
    """``[seeds']``: the last season's cumulative training success ``mean_season_score``."""
    return finite_seeds(run.curves["mean_season_score"][:, -1:])


def summary_cells(scores: np.ndarray, reps: int) -> list[str]:
    """``[mean, IQM, 95 % CI]`` Markdown cells of per-seed ``scores`` ``[seeds]``."""
    if scores.size == 0:
        return ["n/a"] * 3
    low, high = stats.stratified_bootstrap_ci(scores[:, None], np.mean, reps, CONFIDENCE)
    return [f"{scores.mean():.3f}", f"{stats.iqm(scores):.3f}", f"[{low:.3f}, {high:.3f}]"]


def results_table(runs: list[Run], last: int, reps: int) -> list[str]:
    """Markdown lines: one row per run with the final validation and training scores."""
    lines = [
        f"Final validation = mean `val_score` of the last {last} seasons per seed; training"
        " cumulative = the last season's `mean_season_score` (the mean season score over all"
        " seasons: on Kuka the training success rate the paper reports); CIs: 95 % stratified"
        f" bootstrap of the mean across seeds ({reps} resamples).",
        "",
        "| run | env | seeds | seasons | final val mean | final val IQM | final val 95 % CI"
        " | train cumulative mean | train cumulative IQM | train cumulative 95 % CI |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for run in runs:
        seeds, seasons = run.curves["val_score"].shape
        cells = [run.label, run.env, str(seeds), str(seasons)]
        cells += summary_cells(final_val_scores(run, last), reps)
        cells += summary_cells(final_train_success(run), reps)
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def improvement_table(runs: list[Run], last: int, reps: int) -> list[str]:
    """Markdown lines: P(X > Y) on the final validation score for every same-env pair."""
    lines = [
        "## Probability of improvement (final validation score)",
        "",
        "| env | X | Y | P(X > Y) | 95 % CI |",
        "|---|---|---|---|---|",
    ]
    for x in runs:
        for y in runs:
            x_scores, y_scores = final_val_scores(x, last), final_val_scores(y, last)
            if x is y or x.env != y.env or not x_scores.size or not y_scores.size:
                continue
            point = stats.probability_of_improvement(x_scores[:, None], y_scores[:, None])
            low, high = stats.probability_of_improvement_ci(
                x_scores[:, None], y_scores[:, None], reps, CONFIDENCE
            )
            lines.append(
                f"| {x.env} | {x.label} | {y.label} | {point:.3f} | [{low:.3f}, {high:.3f}] |"
            )
    if len(lines) == 4:
        lines.append("| (no two runs of the same env) | | | | |")
    return lines


def plot_curves(runs: list[Run], out: Path, reps: int) -> None:
    """Write the two-panel mean-and-band learning curves to ``out`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    fig, axes = plt.subplots(1, len(PANELS), figsize=(10, 3.6), constrained_layout=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, run in enumerate(runs):
        colour = colours[i % len(colours)]
        for ax, (column, title) in zip(axes, PANELS, strict=True):
            mean, low, high = stats.season_band(run.curves[column], reps, CONFIDENCE)
            seasons = np.arange(1, mean.size + 1)  # season k = k seasons finished
            ax.fill_between(seasons, low, high, color=colour, alpha=0.25, linewidth=0)
            seeds = run.curves[column].shape[0]
            ax.plot(seasons, mean, color=colour, linewidth=2, label=f"{run.label} ({seeds} seeds)")
            ax.set(title=title, xlabel="season")
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    axes[0].set_ylabel(f"mean score ({CONFIDENCE:.0%} bootstrap CI)")
    axes[-1].legend(fontsize=7)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def parse_args(argv: list[str] | None) -> tuple[argparse.Namespace, list[Run]]:
    """Parsed options and the loaded runs; bad input exits 2 via ``parser.error``."""
    parser = argparse.ArgumentParser(prog="plot.py", description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run directories")
    parser.add_argument("--out", type=Path, default=Path("plots"), help="output directory")
    parser.add_argument("--labels", help="comma-separated labels, one per run")
    parser.add_argument("--last", type=int, default=5, help="seasons in the final score (K)")
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap resamples")
    args = parser.parse_args(argv)
    for name in ("last", "reps"):
        if getattr(args, name) < 1:
            parser.error(f"--{name}={getattr(args, name)} is not allowed; allowed: int >= 1")
    for run_dir in args.runs:
        for filename in ("metrics.csv", CONFIG_FILENAME):
            if not (run_dir / filename).is_file():
                parser.error(f"{str(run_dir)!r} is not a run directory: no {filename}")
    try:
        configs = [read_config(run_dir) for run_dir in args.runs]
        curves = [read_curves(run_dir) for run_dir in args.runs]
    except ValueError as error:
        parser.error(str(error))
    labels = args.labels.split(",") if args.labels else run_labels(args.runs, configs)
    if len(labels) != len(args.runs):
        parser.error(f"--labels has {len(labels)} labels for {len(args.runs)} run directories")
    runs = [
        Run(label, config.env, run_curves)
        for label, config, run_curves in zip(labels, configs, curves, strict=True)
    ]
    return args, runs


def main(argv: list[str] | None = None) -> int:
    args, runs = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    plot_curves(runs, args.out / "curves.png", args.reps)
    lines = ["# Results", ""] + results_table(runs, args.last, args.reps)
    lines += [""] + improvement_table(runs, args.last, args.reps)
    table = "\n".join(lines) + "\n"
    (args.out / "table.md").write_text(table)
    print(table, end="")
    print(f"wrote {args.out / 'curves.png'} and {args.out / 'table.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
