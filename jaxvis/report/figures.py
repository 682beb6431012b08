"""The report's figures: ``curves.png`` (training and validation per season, one curve and
band per method) and ``final.png`` (each method's two final scores with their intervals).
The ``draw_*`` functions take precomputed bands, levels and scores and an ``ax`` (as
rliable's ``plot_utils``); ``plot_curves`` and ``plot_final`` compute them and lay out the
figure. Needs the ``plot`` extra (matplotlib).
"""

from __future__ import annotations

import sys
import textwrap
from pathlib import Path

import numpy as np

from jaxvis.report.metrics import CUMULATIVE, SEASON, VALIDATION
from jaxvis.report.runs import WARNING, Method
from jaxvis.report.scores import (
    TRAIN,
    Band,
    Reported,
    Summary,
    binomial_band,
    chance_level,
    season_band,
)
from jaxvis.report.tables import distinct, validation_modes

SCORES = (CUMULATIVE, SEASON, VALIDATION, "mean_val_score")  # the panels a chance line is on
SUCCESS_ENVS = ("jaxvis/KukaDiverseObject", "jaxvis/ImageReach")  # score = success rate
MAX_CURVES = 5  # more methods in one figure make the bands unreadable
MAX_TICKS = 12  # up to this many season ends get a tick each
PANEL_TITLES = {CUMULATIVE: "training: cumulative mean season score (mean_season_score)"}
SEEDS_BAND = "95 % CI across seeds"  # a curve's band, unless binomial
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
LINESTYLES = ("-", "-.", ":")  # dashed is the chance lines'
REPORTED_STYLE = {"linestyle": "none", "markersize": 10, "markerfacecolor": "none",
                  "markeredgewidth": 1.8, "zorder": 4}  # fmt: skip

ChanceLine = tuple[str, float, int]  # (label, level, episodes)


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


def chance_lines(chance: list[Method]) -> list[ChanceLine]:
    """Each chance method's label, :func:`~jaxvis.report.scores.chance_level` and episodes."""
    return [(method.label, *chance_level(method)) for method in chance]


def draw_chance(ax, lines: list[ChanceLine], vertical: bool = False) -> None:
    """Each chance level as a dashed grey line."""
    line = ax.axvline if vertical else ax.axhline
    for i, (label, level, episodes) in enumerate(lines):
        grey = f"{0.3 + 0.2 * (i % 3):.1f}"
        line(
            level,
            color=grey,
            linestyle="--",
            linewidth=1.4,
            zorder=1,
            label=f"{label} (chance, {level:.2f} over {episodes} episodes)",
        )


def draw_curve(ax, index: int, steps: np.ndarray, band: Band, label: str) -> None:
    """The ``index``-th method's ``band`` (mean, low, high; each ``[seasons]``) against
    ``steps`` ``[seasons]``: its mean line in the method's style over its shaded interval."""
    mean, low, high = band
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
        label=label,
    )


def curve_band(method: Method, column: str, reps: int, binomial: bool) -> Band:
    """The band of ``method``'s ``column``: :func:`~jaxvis.report.scores.binomial_band`, or
    else the seeds' interval per season."""
    return binomial_band(method) if binomial else season_band(method.curves[column], reps)


def season_ends(method: Method, seasons: int) -> np.ndarray:
    """``[seasons]``: the env steps per seed at each season's end (season k ends at k N)."""
    return method.config.season_steps * np.arange(1, seasons + 1)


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
    modes = validation_modes(methods)
    title = f"validation (descriptive): {episodes} {modes} episodes per seed a season"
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


def draw_panel(ax, curves: list[Method], column: str, reps: int, binomial: bool) -> set[int]:
    """One panel's curves, a curve and band per method; returns the season ends drawn."""
    ends: set[int] = set()
    for i, method in enumerate(curves):
        band = curve_band(method, column, reps, binomial)
        steps = season_ends(method, band[0].size)
        draw_curve(ax, i, steps, band, f"{method.label} ({len(method.seeds)} seeds)")
        ends |= {int(x) for x in steps}
    return ends


def draw_reported_curves(ax, curves: list[Method], reported: dict[str, Reported]) -> None:
    """Each ``reported`` score on the training panel, at its season's end."""
    for i, method in enumerate(curves):
        if (mark := reported.get(method.label)) is not None:
            label = f"{method.label}: reported {mark.value:.2f} (season {mark.season})"
            draw_reported(ax, method.config.season_steps * mark.season, mark.value, i, label)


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
            f"{WARNING} {len(curves)} methods in one figure (more than {MAX_CURVES}):"
            " the bands overlap; plot fewer at a time",
            file=sys.stderr,
        )
    figure, axes = new_figure((11, 4.8), text)
    season = distinct(method.config.season_steps for method in methods)
    for ax, (column, title, binomial) in zip(axes, curve_panels(curves, metric), strict=True):
        ends = draw_panel(ax, curves, column, reps, binomial)
        if column in SCORES:
            draw_chance(ax, chance_lines(chance))
        ax.set_title(title, fontsize=9)
        ax.set_xlabel(f"env steps per seed (season = {season} steps)")
        if len(ends) <= MAX_TICKS:
            ax.set_xticks(sorted(ends))
        ax.grid(alpha=0.3)
    draw_reported_curves(axes[0], curves, reported)
    axes[0].set_ylabel(score_name(methods))
    style_score_axis(axes[0], methods, "y")
    handles, labels = axes[0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 3),
                  fontsize=8, frameon=False)  # fmt: skip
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


def draw_reported_finals(
    ax, methods: list[Method], rows: list[int], reported: dict[str, Reported]
) -> None:
    """The ``reported`` training scores as hollow markers on their methods' rows."""
    marks = [(row, reported[methods[i].label]) for row, i in enumerate(rows)
             if methods[i].label in reported]  # fmt: skip
    for n, (row, mark) in enumerate(marks):
        draw_reported(ax, mark.value, row, row, None if n else "reported (hollow)")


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
            draw_reported_finals(ax, methods, rows, reported)
        draw_chance(ax, chance_lines(chance), vertical=True)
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
