"""Host-side metric writers: ``metrics.csv``, TensorBoard event files and a console line.

Metrics leave the device once per season shaped ``[S]`` (one value per seed) and each writer
emits one row or scalar per seed (the columns: docs/protocol.md §5). Nothing here is called
inside jit.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import os
import resource
import sys
import threading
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

    Events are written synchronously, each season's on disk (flushed and fsynced) before
    ``write_season`` returns, so that a checkpoint saved after it never has scalars still in
    memory: tensorboardX's ``SummaryWriter`` queues events for a thread that writes them
    later, and its ``flush`` does not wait for that queue, so a process killed after the
    checkpoint lost scalars that the resumed run (purging from the next season) never wrote
    again (found by ``benchmarks/soak.py``).

    Args:
        logdir: the parent of the per-seed directories.
        purge_step: on resume, the first season the resumed run writes again; TensorBoard
            hides the events of that season and later from the interrupted run (a
            ``SessionLog`` START at that step, as tensorboardX writes it).
    """

    def __init__(self, logdir: str | Path, purge_step: int | None = None) -> None:
        self.logdir = Path(logdir)
        self.purge_step = purge_step
        self._writers: dict[int, Any] = {}

    def _writer(self, seed: int) -> Any:
        if seed not in self._writers:
            # Imported here: tensorboardX pulls in protobuf, which only the run needs.
            from tensorboardX.event_file_writer import EventsWriter
            from tensorboardX.proto.event_pb2 import Event, SessionLog

            directory = self.logdir / f"seed_{seed}"
            directory.mkdir(parents=True, exist_ok=True)
            # The pid keeps a resumed run started within the same second from reopening
            # (and truncating) the interrupted run's file, whose name has the time in s.
            writer = EventsWriter(str(directory / "events"), f".{os.getpid()}")
            if self.purge_step is not None:
                start = SessionLog(status=SessionLog.START)
                writer.write_event(Event(step=self.purge_step, wall_time=time.time(),
                                         session_log=start))  # fmt: skip
            self._writers[seed] = writer
        return self._writers[seed]

    def write_season(self, season: int, metrics: SeasonMetrics) -> None:
        """A scalar ``(name, value, season)`` for every seed and finite metric (a NaN means
        "nothing this season", e.g. no gradient step yet), on disk when this returns."""
        from tensorboardX.proto.event_pb2 import Event
        from tensorboardX.summary import scalar

        for row in per_seed_rows(season, metrics):
            writer = self._writer(row.pop("seed"))
            row.pop("season")
            for name, value in row.items():
                if math.isfinite(float(value)):
                    summary = scalar(name, float(value))
                    writer.write_event(Event(step=season, wall_time=time.time(), summary=summary))
            writer.flush()

    def close(self) -> None:
        for writer in self._writers.values():
            writer.close()
        self._writers.clear()


def format_duration(seconds: float | None) -> str:
    """``'1:02:03'`` (h:mm:ss), ``'2:07'`` (m:ss) or ``'--'`` when unknown."""
    if seconds is None or not math.isfinite(seconds):
        return "--"
    minutes, secs = divmod(int(round(max(seconds, 0.0))), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes}:{secs:02d}"


def _score(value: float) -> str:
    return "nan" if not math.isfinite(value) else f"{value:.2f}"


def resident_mb() -> float:
    """This process's resident memory now, in MB (``/proc/self/statm``; the peak elsewhere)."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
    except (OSError, IndexError, ValueError):
        return peak_resident_mb()
    return pages * os.sysconf("SC_PAGE_SIZE") / 1e6


def peak_resident_mb() -> float:
    """This process's peak resident memory so far, in MB (``getrusage``; kB on Linux)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 1e6 if sys.platform == "darwin" else peak / 1e3


@dataclasses.dataclass
class RunProgress:
    """The run's progress for a person: a live line during each season and one line per
    finished season, kept in the scrollback.

    On a terminal the live line is drawn by ``rich`` and redrawn in place; in logs and pipes
    it is a plain line every ``interval_s`` seconds and at each change of phase. Both name the
    season, the phase it is in (collecting, updating, validating, checkpointing;
    ``training/lifecycle.py``) with the phase's elapsed time; while collecting, its env steps
    (all seeds and envs) and steps/s and the episodes finished in the season with their mean
    score (over all seeds); then the last validation score, the run's ETA and this process's
    resident memory. The run's watchdog calls :meth:`refresh` every second, so a long update
    or compile still shows a line every ``interval_s``.

    The ETA comes from the measured wall time of whole seasons (collection, update and
    validation; the mean of the last three finished in this process), prorated for the
    running season. Before the first season has finished it extrapolates the collection rate
    alone, so it is low by the update and validation time until then.

    Attributes:
        seasons: the run's total seasons.
        season_steps: env steps of one season over all seeds and envs.
        stream: where to write (stdout by default).
        interval_s: seconds between plain lines (not on a terminal).
        clock: seconds, monotonic (injected by tests).
        memory: resident MB now (injected by tests).
    """

    seasons: int
    season_steps: int
    stream: TextIO = dataclasses.field(default_factory=lambda: sys.stdout)
    interval_s: float = 30.0
    clock: Callable[[], float] = time.monotonic
    memory: Callable[[], float] = resident_mb

    def __post_init__(self) -> None:
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.season = 0
        self._running = 0  # the season whose phases the line shows (its checkpoint is after)
        self.val = math.nan
        self._season_start = self._phase_start = self.clock()
        self._phase = "starting"  # building the run, compiling its first programs
        self._collected = (0, 0, math.nan)  # env steps, episodes, mean score so far
        self._season_times: list[float] = []
        self._last_shown = -math.inf
        self._lock = threading.Lock()  # the watchdog thread refreshes the line too
        self._live = None
        if self.tty:
            from rich.console import Console
            from rich.live import Live

            console = Console(file=self.stream, highlight=False)
            self._live = Live("", console=console, refresh_per_second=4, transient=True)
            self._live.start()

    def start_season(self, season: int) -> None:
        """Season ``season`` (0-based) starts now, collecting: shown at once, as every phase."""
        with self._lock:
            self.season = self._running = season
            self._season_start = self.clock()
            self._phase, self._phase_start = "collecting", self._season_start
            self._last_shown = -math.inf
        self.update(0, 0, math.nan)

    def set_phase(self, phase: str) -> None:
        """The running season is now in ``phase``: shown at once, so a log says when each
        phase began (collection's start is shown by :meth:`start_season`)."""
        with self._lock:
            if phase == self._phase:
                return
            self._phase, self._phase_start = phase, self.clock()
            self._last_shown = -math.inf
        self.refresh()

    def eta_seconds(self, steps_done: int) -> float | None:
        """Seconds left in the run with ``steps_done`` of the running season's env steps."""
        after = self.seasons - self.season - 1
        elapsed = self.clock() - self._season_start
        if self._season_times:
            per_season = float(np.mean(self._season_times[-3:]))
            return after * per_season + max(per_season - elapsed, 0.0)
        if steps_done <= 0 or elapsed <= 0:
            return None
        per_season = self.season_steps * elapsed / steps_done
        return after * per_season + per_season - elapsed

    def update(self, steps_done: int, episodes: int, score: float) -> None:
        """During collection: ``steps_done`` env steps of the season, ``episodes`` finished
        with mean ``score``; shown when the interval has passed (every call feeds the live
        line)."""
        self._collected = (steps_done, episodes, score)
        self.refresh()

    def refresh(self) -> None:
        """Shows the line if the interval has passed since the last (on a terminal: always)."""
        with self._lock:
            now = self.clock()
            if not self.tty and now - self._last_shown < self.interval_s:
                return
            self._last_shown = now
            self._show(self._line(now))

    def _line(self, now: float) -> str:
        steps_done, episodes, score = self._collected
        parts = [f"season {self._running + 1}/{self.seasons}",
                 f"{self._phase} {format_duration(now - self._phase_start)}"]  # fmt: skip
        if self._phase == "collecting":
            elapsed = max(now - self._season_start, 1e-9)
            parts += [
                f"{steps_done:,}/{self.season_steps:,} steps",
                f"{steps_done / elapsed:,.1f} steps/s",
                f"{episodes} episodes, score {_score(score)}",
            ]
        parts += [
            f"last val {_score(self.val)}",
            f"ETA {format_duration(self.eta_seconds(steps_done))}",
            f"{self.memory():,.0f} MB",
        ]
        return " | ".join(parts)

    def finish_season(self, score: float, val: float, episodes: int) -> None:
        """The running season has finished (update and validation included): one line for
        the scrollback with its wall time, mean training and validation scores."""
        self._season_times.append(self.clock() - self._season_start)
        self.val = val
        self.season += 1
        eta = (self.seasons - self.season) * float(np.mean(self._season_times[-3:]))
        line = (
            f"season {self.season}/{self.seasons} done in "
            f"{format_duration(self._season_times[-1])} | {episodes} episodes, score "
            f"{_score(score)} | val {_score(val)} | ETA {format_duration(eta)}"
        )
        with self._lock:
            if self._live is not None:
                self._live.console.print(line)
            else:
                self.stream.write(line + "\n")
                self.stream.flush()

    def _show(self, line: str) -> None:
        if self._live is not None:
            self._live.update(line)
        else:
            self.stream.write(line + "\n")
            self.stream.flush()

    def close(self) -> None:
        """Removes the live line on a terminal."""
        with self._lock:
            if self._live is not None:
                self._live.stop()
                self._live = None
