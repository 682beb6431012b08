"""``curves.png``: a run directory's training and validation score per season, per seed."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from jaxvis.report.metrics import read_curves
from jaxvis.training.config import CONFIG_FILENAME

CURVES_FILENAME = "curves.png"
PANELS = ("season_score", "val_score")


def write_curves(run_dir: Path) -> Path | None:
    """Draws ``run_dir/metrics.csv`` into ``run_dir/curves.png`` and returns that path.

    Two panels side by side, training (``season_score``: the episodes finished during each
    season) and validation (``val_score``: the deterministic evaluation after each season),
    each with a thin line per seed and a thick mean-over-seeds line against the season. A NaN
    score (a season in which no episode finished) leaves a gap in its seed's line and is left
    out of the mean. The title names the algorithm, HER mode, env and number of seeds from
    ``run_dir/config.json`` when it is there (missing keys are left out).

    It runs at the end of a run and of a resumed run and redraws from the whole of
    ``metrics.csv``, so the figure always shows every season in the file. The PNG is written
    to a temporary file in ``run_dir`` and renamed over ``curves.png``, so a reader never
    sees half a figure.

    Returns:
        The path of ``curves.png``, or ``None`` (and nothing is written) when matplotlib is
        not installed (it is the optional ``plot`` extra) or ``metrics.csv`` has no rows.
    """
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        return None
    run_dir = Path(run_dir)
    try:
        seeds, scores = read_curves(run_dir, PANELS)
    except ValueError:  # no finished season yet
        return None
    config = _read_config(run_dir / CONFIG_FILENAME)

    # Figure + FigureCanvasAgg instead of pyplot: no global backend switch and no figure
    # registry, so this is safe inside a process that uses matplotlib for something else.
    figure = Figure(figsize=(11, 4.2), dpi=110, layout="constrained")
    FigureCanvasAgg(figure)
    # One y scale for both panels, so the gap between training and validation reads directly.
    axes = figure.subplots(1, 2, sharey=True)
    for ax, column in zip(axes, PANELS, strict=True):
        _draw_panel(ax, column, seeds, scores[column], config)
    axes[0].set_ylabel("score (success rate or return)")
    # Outside the panels, so no seed count makes it cover a curve.
    figure.legend(
        *axes[1].get_legend_handles_labels(), loc="outside right center", fontsize="small"
    )
    figure.suptitle(_title(config, len(seeds)))
    path = run_dir / CURVES_FILENAME
    _save_png(figure, path)
    return path


def _draw_panel(ax, column: str, seeds: list[int], curves: np.ndarray, config: dict) -> None:
    """One panel: a thin line per seed of ``curves`` ``[seeds, seasons]`` and their mean."""
    from matplotlib.ticker import MaxNLocator

    seasons = np.arange(curves.shape[1])
    for index, seed in enumerate(seeds):
        # Markers keep an isolated season (a one-season run, or one between two NaN
        # gaps) visible; a line alone needs two neighbouring points.
        ax.plot(
            seasons,
            curves[index],
            color=f"C{index % 10}",
            linewidth=0.9,
            alpha=0.55,
            marker="o",
            markersize=2.5,
            label=f"seed {seed}",
        )
    ax.plot(
        seasons,
        _nanmean_over_seeds(curves),
        color="black",
        linewidth=2.4,
        marker="o",
        markersize=4,
        label=f"mean over {_count(len(seeds), 'seed')}",
    )
    steps = config.get("season_steps")
    ax.set_title(_subtitle(column, config.get("eval_episodes")))
    ax.set_xlabel(f"season ({steps} env steps per seed)" if steps else "season")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.grid(alpha=0.3)


def _subtitle(column: str, episodes: int | None) -> str:
    if column == "season_score":
        return "training (episodes finished during the season)"
    return "validation" + (f" ({episodes} deterministic episodes per seed)" if episodes else "")


def _save_png(figure, path: Path) -> None:
    """Writes ``figure`` to a temporary file beside ``path`` and renames it over ``path``."""
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=".curves-", suffix=".png")
    try:
        with os.fdopen(handle, "wb") as file:
            figure.savefig(file, format="png")
        os.replace(temporary, path)
    except BaseException:
        os.unlink(temporary)
        raise


def _nanmean_over_seeds(curves: np.ndarray) -> np.ndarray:
    """Mean over the seeds that have a score; NaN where none has. Unlike ``np.nanmean`` it
    does not warn about an all-NaN season, which is an expected gap here."""
    finite = np.isfinite(curves)
    count = finite.sum(axis=0)
    total = np.where(finite, curves, 0.0).sum(axis=0)
    return np.divide(total, count, out=np.full(total.shape, np.nan), where=count > 0)


def _read_config(path: Path) -> dict[str, Any]:
    """``config.json`` as a dict, or ``{}`` when there is none: the figure does without it."""
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        return {}


def _title(config: dict[str, Any], num_seeds: int) -> str:
    """E.g. ``ipg, HER future, jaxvis/KukaDiverseObject-v0, 3 seeds``."""
    parts = []
    if "algo" in config:
        parts.append(str(config["algo"]))
    if "her" in config:
        parts.append(f"HER {config['her']}")
    if "env" in config:
        parts.append(str(config["env"]))
    parts.append(_count(num_seeds, "seed"))
    return ", ".join(parts)


def _count(number: int, noun: str) -> str:
    return f"{number} {noun}" + ("" if number == 1 else "s")
