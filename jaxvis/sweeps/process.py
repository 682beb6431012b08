"""One block's run as a child process: its log, its time box, the sweep's stop file passed on
as a signal, and the cores it is pinned to. What the local and the Ray runner both call.
"""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import json
import os
import signal
import subprocess
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

CLAIMS_FILENAME = "jaxvis-cpu-claims.json"
POLL_S = 0.5  # how often a running point looks for the stop file
PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _update_claims(path: Path, change: Callable[[dict[str, int]], Any]) -> Any:
    """Applies ``change`` to the live claims (cpu -> pid) in ``path`` under ``flock`` and
    writes them back; returns what ``change`` returns. The claims of dead processes lapse."""
    with open(path.with_suffix(".lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            claims = {k: v for k, v in json.loads(path.read_text()).items() if _alive(v)}
        except (OSError, ValueError):
            claims = {}
        result = change(claims)
        path.write_text(json.dumps(claims))
        return result


def _take(claims: dict[str, int], count: int) -> list[int] | None:
    """Claims ``count`` free allowed CPUs for this process; None (nothing claimed) when
    fewer are free."""
    free = [cpu for cpu in sorted(os.sched_getaffinity(0)) if str(cpu) not in claims]
    if len(free) < count:
        return None
    claims.update({str(cpu): os.getpid() for cpu in free[:count]})
    return free[:count]


def _give_back(claims: dict[str, int], cpus: list[int] | None) -> None:
    for cpu in cpus or ():
        claims.pop(str(cpu), None)


@contextlib.contextmanager
def claimed_cpus(count: int) -> Iterator[list[int] | None]:
    """Claims ``count`` of this node's allowed CPUs for the calling process, so points that
    share a node (Ray tasks) do not share cores; yields their ids, or None (no pinning) when
    fewer are free. Claims live in ``jaxvis-cpu-claims.json`` in the system's temporary
    directory, guarded by ``flock``; the claims of dead processes lapse."""
    path = Path(os.environ.get("TMPDIR", "/tmp")) / CLAIMS_FILENAME
    cpus = _update_claims(path, lambda claims: _take(claims, count))
    try:
        yield cpus
    finally:
        _update_claims(path, lambda claims: _give_back(claims, cpus))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)  # PermissionError: alive, another user's
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    return True


def run_point(
    argv: Sequence[str],
    log_path: str,
    stop_path: str,
    deadline: float | None = None,
    cpus: int | None = None,
    die_with_caller: bool = False,
) -> tuple[int | None, float, int]:
    """Runs one block's train command, its output appended to ``log_path``; returns
    ``(exit status, wall seconds, signal or 0)``, the status None when it did not start (the
    stop file was there, or the ``deadline``, a ``time.time()``, had passed).

    It passes the run the hours left until ``deadline`` (``--max-hours``) and, every
    ``POLL_S``, looks for the stop file that the sweep's SIGINT/SIGTERM handler writes (it
    holds the signal number) and passes that signal on: the run saves its last season and
    exits 128 + signal (``training/lifecycle.py``); waiting for it instead of killing it is what
    keeps the interrupted season's checkpoint. The signal is returned as well because a run
    signalled in its last season finishes it and exits 0, and the sweep must still stop
    there. With ``cpus``, the run and its env workers are pinned to that many claimed cores
    (:func:`claimed_cpus`), which XLA's thread pool also sizes itself to. With
    ``die_with_caller`` the kernel kills the run when the calling process dies (Linux's
    ``PR_SET_PDEATHSIG``): a retried Ray task then never finds its block's last run still
    writing. Module-level so that Ray can ship it to a worker."""
    start = time.time()
    if Path(stop_path).exists() or (deadline is not None and deadline <= start):
        return None, 0.0, 0
    command = list(argv)
    if deadline is not None:
        command += ["--max-hours", f"{(deadline - start) / 3600.0:.6f}"]
    with claimed_cpus(cpus) if cpus else contextlib.nullcontext() as pinned:
        with open(log_path, "a") as log:
            before_exec = _die_with_parent if die_with_caller else None
            child = subprocess.Popen(
                command, stdout=log, stderr=subprocess.STDOUT, preexec_fn=before_exec
            )
            if pinned:  # before the run starts its threads and env workers, which inherit it
                os.sched_setaffinity(child.pid, pinned)
            received = 0
            while (code := _wait(child)) is None:
                if not received and Path(stop_path).exists():
                    received = int(Path(stop_path).read_text() or signal.SIGTERM)
                    child.send_signal(received)
    return code, time.time() - start, received


def _die_with_parent() -> None:
    """In the child before ``exec``: SIGKILL when the parent dies (Linux ``prctl``)."""
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


def _wait(child: subprocess.Popen) -> int | None:
    try:
        return child.wait(timeout=POLL_S)
    except subprocess.TimeoutExpired:
        return None
