"""A sweep from its file to its exit status: plan the blocks into the store, run the
unfinished ones with a runner (or print their commands for another scheduler), record each
ending in ``sweep.json`` and say how the sweep ended (``jaxvis/sweeps/__init__.py``).
"""

from __future__ import annotations

import dataclasses
import datetime
import os
import shlex
import signal
import time
from pathlib import Path

from jaxvis.sweeps.runners import run_local, run_ray, stop_requests
from jaxvis.sweeps.spec import Sweep
from jaxvis.sweeps.store import SweepBook, Task, prepare

STOP_FILENAME = ".stop"


@dataclasses.dataclass
class Outcomes:
    """The endings of a sweep's blocks as they come: each recorded in the ``book``, the
    failed ones' names, and the sweep's stop status (0: not stopped)."""

    sweep_name: str
    book: SweepBook
    stop: Path
    failed: list[str] = dataclasses.field(default_factory=list)
    stopped: int = 0

    def on_done(self, task: Task, code: int | None, wall: float, signum: int) -> bool:
        """Records one block's ending; whether the sweep goes on to the next block."""
        if code is None:  # never started: stopped or out of time before its turn
            self.stopped = self.stopped or _stop_code(self.stop)
            return False
        status = block_outcome(code)
        self.book.record(task.name, status=status)
        self.book.attempt(task.name, started=_iso(time.time() - wall), exit_code=code,
                          wall_s=round(wall, 1), **_killed_by(code))  # fmt: skip
        print(f"sweep {self.sweep_name}: {task.name} {status} (exit {code}) in {wall:.0f} s",
              flush=True)  # fmt: skip
        if status == "failed" or status.startswith("killed"):
            self.failed.append(task.name)
            return True
        if status in ("interrupted", "out of time") or signum:
            self.stopped = self.stopped or (128 + signum if signum else code)
            return False
        return True

    def exit_status(self) -> int:
        """0 all finished, 1 some run failed, else the stop status (:func:`run_sweep`)."""
        if self.stopped:
            return self.stopped
        return 1 if self.failed else 0


def run_sweep(
    sweep: Sweep,
    directory: Path,
    ray_address: str | None = None,
    max_hours: float | None = None,
    store: Path | None = None,
) -> int:
    """Runs the unfinished blocks of ``sweep``; returns the exit status: 0 all finished, 1
    some run failed (the others still ran), 75 (EX_TEMPFAIL) the deadline came first (a
    re-run continues), 128 + signal when SIGINT/SIGTERM stopped it."""
    stop = directory / STOP_FILENAME
    book, tasks = prepare(sweep, directory, store or directory.parent / "store")
    stop.unlink(missing_ok=True)
    deadline = None if max_hours is None else time.time() + 3600.0 * max_hours
    outcomes = Outcomes(sweep.name, book, stop)
    with stop_requests(stop):
        if ray_address is None:
            run_local(tasks, outcomes.on_done, stop, deadline)
        else:
            run_ray(tasks, outcomes.on_done, stop, deadline, ray_address)
    return outcomes.exit_status()


def block_commands(
    sweep: Sweep, directory: Path, store: Path, max_hours: float | None = None
) -> list[str]:
    """One shell command per unfinished block, for a scheduler that runs them apart (a
    Slurm array's task ``i`` runs line ``i``): the command :func:`run_sweep` would start,
    with absolute paths, its output appended to the block's log and, with ``max_hours``,
    that time box for each block. Plans the sweep as :func:`run_sweep` does (links the
    points, writes each pending block's ``config.json``), so every command can resume its
    block on any node that shares the directories; re-planning later lists what is still
    unfinished."""
    _, tasks = prepare(sweep, directory.resolve(), store.resolve())
    box = () if max_hours is None else ("--max-hours", str(max_hours))
    return [
        f"{shlex.join((*task.argv, *box))} >> {shlex.quote(str(task.log))} 2>&1" for task in tasks
    ]


def block_outcome(code: int) -> str:
    """A block's status from its run's exit status: ``Popen``'s ``-N`` is a run that signal
    N ended without a word (SIGKILL: the OOM killer, or a person), recorded as such."""
    if code < 0:
        return f"killed by {_signal_name(-code)}"
    return ("finished" if code == 0 else "out of time" if code == os.EX_TEMPFAIL
            else "interrupted" if code >= 128 else "failed")  # fmt: skip


def _killed_by(code: int) -> dict[str, str]:
    return {"killed_by": _signal_name(-code)} if code < 0 else {}


def _signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def _stop_code(stop: Path) -> int:
    """128 + the signal in the stop file, or EX_TEMPFAIL when there is none (the deadline)."""
    try:
        return 128 + int(stop.read_text())
    except (OSError, ValueError):
        return os.EX_TEMPFAIL


def _iso(seconds: float) -> str:
    return datetime.datetime.fromtimestamp(seconds, datetime.UTC).isoformat(timespec="seconds")
