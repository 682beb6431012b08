"""Host-side metric writers: ``metrics.csv``, TensorBoard event files and a console line.

Metrics leave the device once per season shaped ``[S]`` (one value per seed; DESIGN §7) and
each writer emits one row or scalar per seed. Nothing here is called inside jit.
"""

from __future__ import annotations

import csv
import io
import math
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, TextIO

import numpy as np

SeasonMetrics = Mapping[str, Any]  # name -> [S] array (or a scalar shared by all seeds)


def per_seed_rows(season: int, metrics: SeasonMetrics) -> list[dict[str, Any]]:
    """One ``{'seed': i, 'season': season, name: metrics[name][i], ...}`` per seed.

    Args:
        season: the season the metrics belong to.
        metrics: name -> ``[S]`` array-like; scalars are repeated for every seed.

    Raises:
        ValueError: the ``[S]`` values disagree on ``S``.
    """
    arrays = {name: np.asarray(value) for name, value in metrics.items()}
    sizes = {a.shape[0] for a in arrays.values() if a.ndim == 1}
    if len(sizes) > 1 or any(a.ndim > 1 for a in arrays.values()):
        shapes = {name: a.shape for name, a in arrays.items()}
        raise ValueError(f"metrics must be [S] or scalars with one S; got shapes {shapes}")
    num_seeds = sizes.pop() if sizes else 1
    return [
        {
            "seed": seed,
            "season": season,
            **{n: (a[seed] if a.ndim else a).item() for n, a in arrays.items()},
        }
        for seed in range(num_seeds)
    ]


def _format_cell(value: Any) -> str:
    """``repr`` of floats, so a CSV round trip gives the same float back."""
    return repr(float(value)) if isinstance(value, float) else str(value)


class MetricsCSV:
    """``metrics.csv`` with a fixed header; every row is flushed as soon as it is written.

    Opening an existing file appends to it (its header must equal ``columns``). On resume,
    :meth:`truncate_after` drops the rows of seasons after the restored checkpoint, which
    the resumed run writes again, so no row is lost or duplicated.
    """

    def __init__(self, path: str | Path, columns: Sequence[str]) -> None:
        self.path = Path(path)
        self.columns = tuple(columns)
        if "season" not in self.columns:
            raise ValueError(f"MetricsCSV columns {self.columns} need a 'season' column")
        if self.path.exists() and self.path.stat().st_size > 0:
            header = _read_header(self.path)
            if header != self.columns:
                raise ValueError(f"{self.path} has columns {header}; expected {self.columns}")
            self._file = self.path.open("a", newline="")
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = self.path.open("w", newline="")
            self._writer().writerow(self.columns)
            self._file.flush()

    def _writer(self) -> Any:
        return csv.writer(self._file, lineterminator="\n")

    def write_row(self, row: Mapping[str, Any]) -> None:
        """Writes one row holding exactly ``columns`` and flushes it."""
        if set(row) != set(self.columns):
            missing, extra = set(self.columns) - set(row), set(row) - set(self.columns)
            raise ValueError(f"metrics row: missing {sorted(missing)}, unknown {sorted(extra)}")
        self._writer().writerow([_format_cell(row[name]) for name in self.columns])
        self._file.flush()

    def write_season(self, season: int, metrics: SeasonMetrics) -> None:
        """One row per seed of ``metrics`` (name -> ``[S]``; see :func:`per_seed_rows`)."""
        for row in per_seed_rows(season, metrics):
            self.write_row(row)

    def truncate_after(self, season: int) -> int:
        """Keeps the rows with ``season <= season`` (and drops a half-written last line);
        returns how many rows remain. The file is replaced atomically."""
        self._file.close()
        lines = self.path.read_text().splitlines(keepends=True)
        # A kill during a write can leave a last line without its newline: never a full row.
        complete = [line for line in lines[1:] if line.endswith("\n")]
        rows = list(csv.reader(complete))
        index = self.columns.index("season")
        kept = [r for r in rows if len(r) == len(self.columns) and int(r[index]) <= season]
        buffer = io.StringIO()
        csv.writer(buffer, lineterminator="\n").writerows([self.columns, *kept])
        temporary = self.path.with_name(self.path.name + ".tmp")
        temporary.write_text(buffer.getvalue())
        os.replace(temporary, self.path)
        self._file = self.path.open("a", newline="")
        return len(kept)

    def close(self) -> None:
        self._file.close()


def _read_header(path: Path) -> tuple[str, ...]:
    with path.open(newline="") as file:
        return tuple(next(csv.reader(file), ()))


class TensorBoardWriter:
    """TensorBoard scalars, one event-file subdirectory ``seed_<i>`` per seed, step = season.

    Args:
        logdir: the parent of the per-seed directories.
        purge_step: on resume, the first season the resumed run writes again; TensorBoard
            hides the events of that season and later from the interrupted run.
    """

    def __init__(self, logdir: str | Path, purge_step: int | None = None) -> None:
        self.logdir = Path(logdir)
        self.purge_step = purge_step
        self._writers: dict[int, Any] = {}

    def _writer(self, seed: int) -> Any:
        if seed not in self._writers:
            # Imported here: tensorboardX pulls in protobuf, which only the run needs.
            from tensorboardX import SummaryWriter

            logdir = str(self.logdir / f"seed_{seed}")
            self._writers[seed] = SummaryWriter(logdir, purge_step=self.purge_step)
        return self._writers[seed]

    def write_season(self, season: int, metrics: SeasonMetrics) -> None:
        """``add_scalar(name, value, season)`` for every seed and finite metric (a NaN means
        "nothing this season", e.g. no gradient step yet), then flushes."""
        for row in per_seed_rows(season, metrics):
            writer = self._writer(row.pop("seed"))
            row.pop("season")
            for name, value in row.items():
                if math.isfinite(float(value)):
                    writer.add_scalar(name, float(value), global_step=season)
            writer.flush()

    def close(self) -> None:
        for writer in self._writers.values():
            writer.close()
        self._writers.clear()


def format_progress(
    season: int,
    seasons: int,
    env_steps: int,
    steps_per_s: float,
    scores: Mapping[str, Sequence[float]],
) -> str:
    """``'season 3/35 | 6,144 steps | 412 steps/s | score 0.10 0.35 | val 0.20 0.40'``."""
    parts = [f"season {season}/{seasons}", f"{env_steps:,} steps", f"{steps_per_s:,.0f} steps/s"]
    for name, values in scores.items():
        cells = " ".join("nan" if not math.isfinite(v) else f"{v:.2f}" for v in map(float, values))
        parts.append(f"{name} {cells}")
    return " | ".join(parts)


class ConsoleProgress:
    """A compact progress line: redrawn in place (``\\r``) on a terminal, at most every
    ``redraw_s``; otherwise (logs, pipes) a plain line every ``interval_s`` seconds.

    Steps/s counts env steps (all seeds and envs) since the first :meth:`update`.
    """

    def __init__(
        self,
        seasons: int,
        stream: TextIO | None = None,
        interval_s: float = 30.0,
        redraw_s: float = 0.2,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.seasons = seasons
        self.stream = sys.stdout if stream is None else stream
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.interval_s = redraw_s if self.tty else interval_s
        self._clock = clock
        self._start: tuple[float, int] | None = None
        self._last_shown = -math.inf
        self._width = 0

    def update(
        self,
        season: int,
        env_steps: int,
        scores: Mapping[str, Sequence[float]] | None = None,
        force: bool = False,
    ) -> None:
        """Shows the line if ``force`` or the interval has passed since the last one."""
        now = self._clock()
        if self._start is None:
            self._start = (now, env_steps)
        if not force and now - self._last_shown < self.interval_s:
            return
        self._last_shown = now
        start_time, start_steps = self._start
        rate = (env_steps - start_steps) / max(now - start_time, 1e-9)
        line = format_progress(season, self.seasons, env_steps, rate, scores or {})
        if self.tty:
            # Pad with spaces so a shorter line fully covers the previous one.
            self.stream.write("\r" + line.ljust(self._width))
            self._width = len(line)
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        """Ends the in-place line on a terminal."""
        if self.tty and self._width:
            self.stream.write("\n")
            self.stream.flush()
