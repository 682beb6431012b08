"""``python guard_child.py KIND``: a process with an installed ``RunGuard`` whose main thread
then gets stuck in a way of KIND, for tests/training/test_lifecycle.py to signal. No JAX:
each run takes a fraction of a second. It prints ``READY`` once the guard is installed, and
the guard's last word says whether the watchdog got the checkpoint lock.

KINDs: ``event`` (a lock wait, as in a long XLA call), ``select`` (a wait on a pipe that
never answers, as on a stopped env worker), ``sleep``, ``busy`` (Python code that never
checks), ``checked`` (a loop that checks the guard: the main thread stops by itself),
``slow-checkpoint`` (holds the checkpoint lock for 2 s, then blocks), ``hung-checkpoint``
(holds the lock forever).
"""

from __future__ import annotations

import multiprocessing
import sys
import threading
import time
from multiprocessing.connection import wait

from jaxvis.training.lifecycle import Interrupted, RunGuard


def last_word(reason: BaseException, locked: bool) -> tuple[int, str]:
    return 128 + reason.args[0], f"last word: locked={locked}"


def stuck(kind: str, guard: RunGuard) -> None:
    if kind == "event":
        threading.Event().wait()
    elif kind == "select":
        reader, _writer = multiprocessing.Pipe(duplex=False)
        wait([reader])
    elif kind == "sleep":
        time.sleep(1e6)
    elif kind == "busy":
        while True:
            pass
    elif kind == "checked":
        while True:
            guard.check()
            time.sleep(0.01)
    elif kind == "slow-checkpoint":
        with guard.lock:
            time.sleep(2.0)
        threading.Event().wait()
    elif kind == "hung-checkpoint":
        with guard.lock:
            threading.Event().wait()


if __name__ == "__main__":
    guard = RunGuard()
    guard.install()
    guard.hard_stop = last_word
    print("READY", flush=True)
    try:
        stuck(sys.argv[1], guard)
    except Interrupted as stop:
        print("stopped by itself", flush=True)
        sys.exit(128 + stop.args[0])
