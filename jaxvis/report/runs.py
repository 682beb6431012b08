"""Run directories and their pooling into methods: a run directory (or a sweep point's seed
blocks) read into per-seed curves, and the runs of one ``method_key`` pooled into one method
whose seeds are numbered globally (``config.seed + local seed index``).
"""

from __future__ import annotations

import re
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import NamedTuple

import numpy as np

from jaxvis.report.metrics import METRICS_FILENAME, VALIDATION, read_curves, read_metrics
from jaxvis.training.config import (
    CHANCE_ALGOS,
    CONFIG_FILENAME,
    RunConfig,
    method_key,
    read_config,
)

WARNING = "jaxvis report: warning:"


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
            f"{WARNING} the {what} have different season counts ({listed}); using the"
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
    if config.her is not None:
        scale = config.her.threshold_scale
        parts.append(f"her {config.her_name}" + ("" if scale == "absolute" else f" {scale}"))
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
    directory of the point store, ``jaxvis.sweeps``) its seed blocks with a ``metrics.csv``,
    in name order (blocks still pending are skipped)."""
    if (path / CONFIG_FILENAME).is_file() or not path.is_dir():
        return [path]
    blocks = sorted(p.parent for p in path.glob(f"*/{CONFIG_FILENAME}"))
    return [b for b in blocks if (b / METRICS_FILENAME).is_file()] or [path]


def run_dirs(paths: list[Path]) -> list[Path]:
    """The run directories of ``paths`` (:func:`run_dirs_in`).

    Raises:
        ValueError: one lacks its ``metrics.csv`` or ``config.json``.
    """
    dirs = [block for path in paths for block in run_dirs_in(path)]
    for run_dir in dirs:
        for filename in (METRICS_FILENAME, CONFIG_FILENAME):
            if not (run_dir / filename).is_file():
                raise ValueError(f"{str(run_dir)!r} is not a run directory: no {filename}")
    return dirs


def read_runs(dirs: list[Path], columns: tuple[str, ...], optional: tuple[str, ...]) -> list:
    """Each of ``dirs`` read (:func:`read_run`) with ``columns`` and the ``optional`` columns
    it logs (NaN where it does not).

    Raises:
        ValueError: an ``optional`` column no run logs, or what :func:`read_run` raises.
    """
    headers = [set(read_metrics(run_dir)[0]) for run_dir in dirs]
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
    return runs


def load_methods(
    paths: list[Path],
    columns: tuple[str, ...],
    labels: list[str] | None,
    what: str,
    optional: tuple[str, ...] = (),
) -> list[Method]:
    """The methods of ``paths`` (run directories or sweep points; pooled, cut to a common
    prefix), labelled ``labels`` (one per method) or by default, with ``columns`` from every
    run and ``optional`` ones where a run has them (NaN elsewhere).

    Raises:
        ValueError: a directory that is no run directory, duplicate global seeds within a
            method, a wrong number of ``labels``, or an ``optional`` column no run has.
    """
    dirs = run_dirs(paths)
    if not dirs:
        return []
    groups = group_by_method(common_prefix(read_runs(dirs, columns, optional), what))
    labels = labels or method_labels(groups)
    if len(labels) != len(groups):
        raise ValueError(
            f"--labels has {len(labels)} labels for {len(groups)} methods (the run directories"
            " pooled by method_key, in first-appearance order)"
        )
    return [pool(label, group) for label, group in zip(labels, groups, strict=True)]
