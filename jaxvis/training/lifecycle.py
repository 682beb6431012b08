"""A run's lifecycle: its phases, its stop requests (signals, dead env workers), its exit
statuses and stop messages (docs/protocol.md §4).

Exit statuses of a run: 0 done; 1 failed (the loss diverged, an env worker died or hung, a
checkpoint could not be written); 2 bad input or an unwritable run directory; 75
(``os.EX_TEMPFAIL``) the next season would not finish before ``--max-hours``; 128 + N stopped
by signal N (SIGINT, SIGTERM). Every stop keeps the last finished season's checkpoint.

Why a watchdog thread. The main thread honours a stop at its next env result (collection and
validation call :meth:`RunGuard.check` there), which comes within a second. But in an update,
an XLA compile (minutes for the large torsos) or a wait on a worker that never answers, it
reaches no such point, and Python runs signal handlers only in the main thread, between
bytecodes. So a signal is also written to a wakeup socket (``signal.set_wakeup_fd``, done by
the C-level handler whatever the main thread is doing) that a watchdog thread waits on, along
with every env pool's worker sentinels, so an idle pool's dead worker (validation's, during
collection) is seen at once too. When the main thread has not stopped ``grace_s`` after a
stop request, the watchdog stops the process itself: it waits for a checkpoint being written
(the guard's ``lock``), has the trainer save the last finished season if it is not saved yet
and say what it kept, kills the env workers and exits with the status. JAX releases the GIL
while it compiles and runs programs, so the watchdog runs during both.
"""

from __future__ import annotations

import contextlib
import errno
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable
from multiprocessing.connection import wait
from pathlib import Path
from typing import Any, Protocol

EX_TEMPFAIL = os.EX_TEMPFAIL  # a run stopped by its deadline: resume later (sysexits.h)
EXIT_MEANINGS = {
    0: "done",
    1: "failed",
    2: "bad input or an unwritable run directory",
    EX_TEMPFAIL: "out of time",
}
SIGNAL_NAMES = {int(s): s.name for s in signal.Signals}
PHASES = ("starting", "collecting", "updating", "validating", "checkpointing", "stopping")
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
GRACE_S = 4.0  # after a stop request, for the main thread to stop by itself
STOP_LIMIT_S = 9.0  # after a stop request, for the whole stop (a checkpoint write included)
TICK_S = 1.0  # the watchdog's period: progress refresh and dead-worker checks
DEFAULT_ENV_TIMEOUT_S = 120.0  # far above Kuka's slowest step (a 0.7 s grasp) or reset


def exit_meaning(code: int) -> str:
    """The words for a run's exit status ``code`` (module docstring), for readers of a run's
    record (``run.json``) who did not see its last message."""
    if code in EXIT_MEANINGS:
        return EXIT_MEANINGS[code]
    if code > 128:
        name = SIGNAL_NAMES.get(code - 128)
        return f"stopped by signal {code - 128}" + (f" ({name})" if name else "")
    return f"unknown exit status {code}"


class Interrupted(Exception):
    """SIGINT/SIGTERM arrived (``args[0]``: the signal number); raised at the next check."""


class OutOfTime(Exception):
    """The next season would not finish before the deadline (``--max-hours``)."""


class WriteFailed(OSError):
    """A file of the run could not be written (a full disk, a read-only mount, ...).

    Attributes:
        path: the file or directory being written.
        reason: the cause, errno name first where there is one (``ENOSPC (No space left on
            device)``), found anywhere in the exception's chain: orbax and TensorStore wrap
            the operating system's error in their own.
    """

    def __init__(self, path: str | Path, error: BaseException) -> None:
        self.path, self.reason = Path(path), describe_write_error(error)
        super().__init__(f"cannot write {self.path}: {self.reason}")

    def __reduce__(self):
        return _rebuild_write_failed, (str(self.path), self.reason)


def _rebuild_write_failed(path: str, reason: str) -> WriteFailed:
    error = WriteFailed(path, RuntimeError(reason))
    error.reason = reason
    return error


def describe_write_error(error: BaseException) -> str:
    """``'ENOSPC (No space left on device)'`` for an error that is, or wraps, that errno (by
    number, or by its message where a library kept only the text); else type and message."""
    chain, seen = [], error
    while seen is not None and len(chain) < 20:
        chain.append(seen)
        seen = seen.__cause__ or seen.__context__
    for link in chain:
        if isinstance(link, OSError) and link.errno in errno.errorcode:
            return f"{errno.errorcode[link.errno]} ({os.strerror(link.errno)})"
    text = " ".join(str(link) for link in chain)
    for number in (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EIO):
        if os.strerror(number) in text:
            return f"{errno.errorcode[number]} ({os.strerror(number)})"
    first = " ".join(str(error).split())[:300]
    return f"{type(error).__name__}: {first}"


class Watched(Protocol):
    """An env pool whose worker processes the watchdog watches (``EnvPool``)."""

    def dead_worker(self) -> BaseException | None: ...

    def sentinels(self) -> list[int]: ...

    def kill_workers(self) -> None: ...


# The trainer's last word when the watchdog stops the run: (exit status, message) for
# ``reason`` (an Interrupted or an EnvWorkerDied), having saved the last finished season if
# ``locked`` (no checkpoint write is running; without the lock it must not save).
HardStop = Callable[[BaseException, bool], tuple[int, str]]


class RunGuard:
    """The phase and the stop requests of one run; after :meth:`install`, its signal
    handlers and its watchdog thread (module docstring), until :meth:`close`.

    A stop ends within ``STOP_LIMIT_S`` of its request: the main thread has ``grace_s`` to
    reach a check, and once it is stopping by itself (saving, closing the envs) until
    ``STOP_LIMIT_S - 1``; then the watchdog waits for a checkpoint being written until
    ``STOP_LIMIT_S`` and exits without it if need be (the previous checkpoint stays whole).

    Attributes:
        lock: held while a checkpoint is written; the watchdog waits for it.
        phase: one of ``PHASES``, since ``phase_start`` (``time.monotonic()``).
        stop_signal: the first SIGINT/SIGTERM received, or None.
        failure: a dead or hung env worker's ``EnvWorkerDied`` seen by the watchdog, or None.
        hard_stop: the trainer's last word (``HardStop``), called by the watchdog.
        on_phase: called with the new phase's name (the progress line shows it).
        on_tick: called every ``TICK_S`` by the watchdog (the progress line refreshes).
    """

    def __init__(self, grace_s: float = GRACE_S) -> None:
        self.grace_s = grace_s
        self.lock = threading.RLock()
        self.phase, self.phase_start = PHASES[0], time.monotonic()
        self.stop_signal: int | None = None
        self.failure: BaseException | None = None
        self.hard_stop: HardStop | None = None
        self.on_phase: Callable[[str], None] = _ignore
        self.on_tick: Callable[[], None] = _nothing
        self._pools: list[Watched] = []
        self._failed: list[Watched] = []
        self._requested_at: float | None = None
        self._signals_seen = 0
        self._done = threading.Event()
        self._stopping = threading.Event()
        self._wake: tuple[socket.socket, socket.socket] | None = None
        self._previous: dict[int, Any] = {}
        self._thread: threading.Thread | None = None

    def watch(self, *pools: Any) -> None:
        """Watches the worker processes of ``pools`` (those without workers are skipped)."""
        self._pools += [pool for pool in pools if hasattr(pool, "sentinels")]

    def set_phase(self, name: str) -> None:
        if name not in PHASES:
            raise ValueError(f"phase={name!r} is not allowed; allowed: {', '.join(PHASES)}")
        self.phase, self.phase_start = name, time.monotonic()
        self.on_phase(name)

    def check(self) -> None:
        """Raises the dead worker's error or :class:`Interrupted` once a stop was requested."""
        if self.failure is not None:
            raise self.failure
        if self.stop_signal is not None:
            raise Interrupted(self.stop_signal)

    def stopping(self) -> None:
        """The main thread is stopping by itself (saving, closing): the watchdog gives it
        until ``STOP_LIMIT_S - 1`` rather than ``grace_s``."""
        self._stopping.set()
        self.set_phase("stopping")

    def request_stop(self, signum: int) -> None:
        """Records a stop by ``signum`` (the first signal counts), as its handler does."""
        if self.stop_signal is None:
            self.stop_signal = signum
        self._requested()

    def _requested(self) -> None:
        if self._requested_at is None:
            self._requested_at = time.monotonic()

    # -- installed: signal handlers and the watchdog ------------------------------------

    def install(self) -> None:
        """Installs the SIGINT/SIGTERM handlers and the wakeup socket (main thread only)
        and starts the watchdog."""
        reader, writer = socket.socketpair()
        reader.setblocking(False)
        writer.setblocking(False)
        self._wake = (reader, writer)
        signal.set_wakeup_fd(writer.fileno(), warn_on_full_buffer=False)
        for signum in STOP_SIGNALS:
            self._previous[signum] = signal.signal(signum, self._on_signal)
        self._thread = threading.Thread(target=self._watch, name="jaxvis-watchdog", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Ends the watchdog and restores the signal handlers; the pools may close next."""
        self._done.set()
        if self._thread is not None:
            self._thread.join(timeout=2 * TICK_S)
            signal.set_wakeup_fd(-1)
            for signum, previous in self._previous.items():
                signal.signal(signum, previous)
            for end in self._wake or ():
                end.close()
            self._thread = None

    def _on_signal(self, signum: int, _frame: Any) -> None:
        # Runs in the main thread, between bytecodes; the watchdog reads the same signal
        # from the wakeup socket at once, and counts it there.
        self.request_stop(signum)

    def _watch(self) -> None:
        while not self._done.is_set():
            sentinels = {s: pool for pool in self._live_pools() for s in pool.sentinels()}
            ready = wait([self._wake[0], *sentinels], timeout=TICK_S)
            if self._wake[0] in ready:
                self._read_signals()
            for pool in {sentinels[s] for s in ready if s in sentinels}:
                self._blame(pool)
            if self._due():
                self._stop_hard()
                return
            with contextlib.suppress(Exception):  # a display problem must not stop a run
                self.on_tick()

    def _live_pools(self) -> list[Watched]:
        return [pool for pool in self._pools if pool not in self._failed]

    def _read_signals(self) -> None:
        """Counts the signals written to the wakeup socket; a second one stops at once."""
        with contextlib.suppress(BlockingIOError, OSError):
            for signum in self._wake[0].recv(64):
                if signum in STOP_SIGNALS:
                    self._signals_seen += 1
                    self.request_stop(signum)
        if self._signals_seen > 1:
            self._requested_at = -float("inf")

    def _blame(self, pool: Watched) -> None:
        error = pool.dead_worker()
        if error is not None and not self._done.is_set():
            self._failed.append(pool)
            if self.failure is None:
                self.failure = error
            self._requested()

    def _due(self) -> bool:
        if self._requested_at is None or self._done.is_set():
            return False
        limit = STOP_LIMIT_S - 1.0 if self._stopping.is_set() else self.grace_s
        return time.monotonic() - self._requested_at > limit

    def _stop_hard(self) -> None:
        """Stops the process from the watchdog thread (module docstring)."""
        reason = self.failure or Interrupted(self.stop_signal)
        left = max(self._requested_at, time.monotonic() - STOP_LIMIT_S) + STOP_LIMIT_S
        locked = self.lock.acquire(timeout=max(left - time.monotonic(), 0.1))
        if self._done.is_set():  # the main thread finished meanwhile
            return
        code, message = hard_stop_words(self.hard_stop, reason, locked)
        for pool in self._pools:
            with contextlib.suppress(Exception):
                pool.kill_workers()
        print(message, flush=True)
        sys.stderr.flush()
        os._exit(code)


def hard_stop_words(hard_stop: HardStop | None, reason: BaseException, locked: bool):
    """``(exit status, message)`` of a stop by the watchdog: the trainer's, or a plain one
    before there is a trainer."""
    if hard_stop is not None:
        try:
            return hard_stop(reason, locked)
        except Exception as error:  # noqa: BLE001  (reported: the run is ending anyway)
            words = f"saving the last season failed: {error}"
    else:
        words = "before the run started: nothing was saved"
    code = 128 + reason.args[0] if isinstance(reason, Interrupted) else 1
    return code, f"{describe_stop(reason)}; {words}"


def saved_words(season: int) -> str:
    """What a stop after ``season`` finished seasons left saved, in words."""
    return f"season {season} is saved" if season else "no season had finished"


def resume_words(run_dir: Path) -> str:
    """The command that continues the run in ``run_dir``."""
    return f"continue with: jaxvis train --resume {run_dir}"


def stop_message(signum: int, season: int, run_dir: Path) -> str:
    """What a stop by ``signum`` during the season after ``season`` finished ones left."""
    if season == 0:
        return (
            f"stopped by signal {signum} during season 1, before any season finished: nothing "
            f"was saved, and --resume {run_dir} starts the run from scratch"
        )
    return (
        f"stopped by signal {signum} during season {season + 1}; season {season} (the last "
        f"finished) is saved; {resume_words(run_dir)}"
    )


def failure_message(error: BaseException, season: int, run_dir: Path) -> str:
    """A dead or hung env worker, or a failed write, after ``season`` saved seasons."""
    return f"run.py: error: {error}; {saved_words(season)}; {resume_words(run_dir)}"


def describe_stop(reason: BaseException) -> str:
    """One line saying why the run stopped: a signal, or the error of ``reason``."""
    if isinstance(reason, Interrupted):
        return f"stopped by signal {reason.args[0]}"
    return f"run.py: error: {reason}"


def _ignore(_name: str) -> None:
    pass


def _nothing() -> None:
    pass
