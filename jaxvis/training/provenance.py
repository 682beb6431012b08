"""What made a run: ``run.json`` in its directory, one entry per invocation (the start and
each ``--resume``).

``config.json`` and ``metrics.csv`` say what was trained and what came of it, but not by which
code, on which machine, with which libraries, or how each invocation ended; a run directory
outlives the checkout and the terminal that made it, so it says so itself. An entry holds
the jaxvis version and the git commit of its source tree (and whether the tree had changes;
both null where jaxvis is not a git checkout, e.g. installed from a wheel), the command line,
the versions of Python and of the libraries that shape the results, JAX's devices (and their
kinds: the GPU model), the host, the start and end times (ISO 8601, UTC), the exit status
with its meaning (``lifecycle.exit_meaning``) and the wall seconds.

An entry is written when the invocation starts (``end`` and ``exit_status`` null) and
completed when it ends, by the main thread or, once the trainer is built, by the watchdog's
hard stop (``training/lifecycle.py``); each write replaces the whole file atomically, so it
is never half written. A process killed by SIGKILL (a person, the OOM killer) never reaches
its end, so its entry keeps ``end`` null: that is how such an invocation shows. The run never
fails because git is missing or slow.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import socket
import subprocess
import sys
import threading
import time
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

import jax

import jaxvis
from jaxvis.training.lifecycle import HardStop, exit_meaning

RUN_FILENAME = "run.json"
# The distributions whose versions can change a run's numbers (or its env dynamics).
LIBRARIES = ("jax", "jaxlib", "flax", "optax", "orbax-checkpoint", "gymnasium", "pybullet")
GIT_TIMEOUT_S = 10.0


def _git(directory: Path, *args: str) -> str | None:
    """``git -C directory ARGS``'s output, or None when git is missing, fails or hangs."""
    try:
        done = subprocess.run(["git", "-C", str(directory), *args], capture_output=True,
                              text=True, timeout=GIT_TIMEOUT_S, check=False)  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def source_revision(package_dir: Path | None = None) -> dict[str, Any]:
    """``{"git_commit", "git_dirty"}`` of the checkout that holds ``package_dir`` (default:
    the imported jaxvis package), both None unless its ``__init__.py`` is tracked there: a
    wheel installed into a virtual environment inside some other repository is not that
    repository's code. Dirty counts uncommitted and untracked, not ignored, files."""
    directory = Path(package_dir or Path(jaxvis.__file__).parent)
    commit = _git(directory, "rev-parse", "HEAD")
    tracked = _git(directory, "ls-files", "--error-unmatch", "__init__.py") is not None
    if commit is None or not tracked:
        return {"git_commit": None, "git_dirty": None}
    status = _git(directory, "--no-optional-locks", "status", "--porcelain")
    return {"git_commit": commit, "git_dirty": None if status is None else status != ""}


def library_versions() -> dict[str, str | None]:
    """The installed version of each of :data:`LIBRARIES`, None for one that is missing."""
    versions: dict[str, str | None] = {}
    for name in LIBRARIES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def start_entry() -> dict[str, Any]:
    """This process's invocation entry, not yet ended."""
    devices = jax.devices()
    return {
        "jaxvis_version": jaxvis.__version__,
        **source_revision(),
        "argv": list(sys.argv),
        "python": platform.python_version(),
        "libraries": library_versions(),
        "devices": [str(device) for device in devices],
        # "cuda:0" does not say which card: timings need the model too.
        "device_kinds": sorted({device.device_kind for device in devices}),
        "hostname": socket.gethostname(),
        "start": _now(),
        "end": None,
        "exit_status": None,
        "exit_meaning": None,
        "wall_s": None,
    }


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


@dataclasses.dataclass
class Invocation:
    """This process's entry in ``run_dir/run.json`` (all entries kept, to rewrite the file)."""

    path: Path
    record: dict[str, Any]
    started: float  # time.monotonic() at the start
    _lock: threading.Lock = dataclasses.field(default_factory=threading.Lock, init=False)

    def end(self, status: int) -> None:
        """Completes the entry with exit status ``status``. A failed write is reported, not
        raised: the run's own ending (its status, its message) matters more than its record."""
        with self._lock:  # the main thread and the watchdog's hard stop may both end it
            self.record["invocations"][-1].update(
                end=_now(),
                exit_status=status,
                exit_meaning=exit_meaning(status),
                wall_s=round(time.monotonic() - self.started, 3),
            )
            try:
                _write(self.path, self.record)
            except OSError as error:
                print(f"run.py: warning: cannot complete {self.path}: {error}", file=sys.stderr)

    def ending(self, hard_stop: HardStop) -> HardStop:
        """``hard_stop`` (the trainer's last word to the watchdog), ending this entry with
        the status it returns before the watchdog exits the process."""

        def recorded(reason: BaseException, locked: bool) -> tuple[int, str]:
            code, message = hard_stop(reason, locked)
            self.end(code)
            return code, message

        return recorded


def begin(run_dir: Path) -> Invocation:
    """Appends this process's entry to ``run_dir/run.json`` (creating it) and writes it.

    Raises:
        OSError: the file cannot be written.
    """
    started, path = time.monotonic(), Path(run_dir) / RUN_FILENAME
    record = read_record(run_dir)
    record["invocations"].append(start_entry())
    _write(path, record)
    return Invocation(path, record, started)


def read_record(run_dir: Path) -> dict[str, Any]:
    """``run_dir/run.json``, ``{"invocations": []}`` where there is none yet (a new run, or
    one started before jaxvis wrote it). One that cannot be read is moved aside to
    ``run.json.unreadable`` with a warning, not fatal: a resume must not fail on its record.
    """
    path = Path(run_dir) / RUN_FILENAME
    try:
        record = json.loads(path.read_text())
        if isinstance(record, dict) and isinstance(record.get("invocations"), list):
            return record
    except FileNotFoundError:
        return {"invocations": []}
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        pass
    os.replace(path, path.with_name(RUN_FILENAME + ".unreadable"))
    print(f"run.py: warning: {path} could not be read; kept as {RUN_FILENAME}.unreadable",
          file=sys.stderr)  # fmt: skip
    return {"invocations": []}


def _write(path: Path, record: dict[str, Any]) -> None:
    temporary = path.with_name(path.name + ".tmp")
    temporary.write_text(json.dumps(record, indent=1) + "\n")
    os.replace(temporary, path)
