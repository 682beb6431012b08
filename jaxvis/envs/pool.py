"""``EnvPool``: S * E sub-envs in W worker processes, stepped in lockstep (gymnasium's
``step``) or ready-first (``send``/``recv``, as EnvPool's async mode), and ``InProcessPool``,
the same interface in this process. ``jaxvis.envs.vector.make_vector_env`` builds them.

Workers start with ``spawn`` (never fork after JAX is imported). A worker that dies (SIGKILL, a
segfault in PyBullet, the OOM killer) is noticed by whatever is waiting on it, through its
process sentinel, and raised as ``EnvWorkerDied``; one that does not answer a command within
the pool's ``timeout_s`` (a PyBullet call that never returns) is raised as ``EnvWorkerHung``.
An idle pool's workers are watched from outside through :meth:`EnvPool.sentinels` and
:meth:`EnvPool.dead_worker` (the run's watchdog, ``jaxvis.training.lifecycle``).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import pickle
import signal
import sys
import time
import traceback
import types
from collections.abc import Callable, Sequence
from multiprocessing.connection import Connection, wait
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space, concatenate, create_empty_array

__all__ = ["EnvPool", "EnvWorkerDied", "EnvWorkerHung", "InProcessPool"]

EnvFn = Callable[[], gym.Env]


class EnvWorkerDied(RuntimeError):
    """An ``EnvPool`` worker process exited while the pool was using it.

    Attributes:
        worker: the worker's index in the pool.
        pid: its process id.
        exitcode: ``Process.exitcode`` (``-N`` if killed by signal N; None if unknown).
        env_ids: the sub-env ids it ran.

    The pool is unusable afterwards; ``close()`` it (which does not hang or raise).
    """

    def __init__(self, worker: int, pid: int | None, exitcode: int | None, env_ids: Sequence[int]):
        self.worker, self.pid, self.exitcode = worker, pid, exitcode
        self.env_ids = [int(i) for i in env_ids]
        super().__init__(
            f"env worker {worker} (pid {pid}) died ({_describe_exitcode(exitcode)}); "
            f"it ran sub-envs {self.env_ids}"
        )

    def __reduce__(self):
        return type(self), (self.worker, self.pid, self.exitcode, self.env_ids)


class EnvWorkerHung(EnvWorkerDied):
    """An ``EnvPool`` worker did not answer a command within the pool's ``timeout_s``.

    Attributes (besides :class:`EnvWorkerDied`'s): ``env_id`` the sub-env, ``command`` what it
    was asked (``"step"``, ``"reset"``, ...), ``timeout_s`` the limit.
    """

    def __init__(self, worker, pid, env_ids, env_id: int, command: str, timeout_s: float):
        self.worker, self.pid, self.exitcode = worker, pid, None
        self.env_ids = [int(i) for i in env_ids]
        self.env_id, self.command, self.timeout_s = int(env_id), command, float(timeout_s)
        RuntimeError.__init__(
            self,
            f"env worker {worker} (pid {pid}) hung: sub-env {env_id} did not answer its "
            f"{command} within {timeout_s:g} s (--env-timeout); it ran sub-envs {self.env_ids}",
        )

    def __reduce__(self):
        fields = (self.env_id, self.command, self.timeout_s)
        return type(self), (self.worker, self.pid, self.env_ids, *fields)


def _describe_exitcode(exitcode: int | None) -> str:
    """``"killed by signal 9, SIGKILL"``, ``"exit code 1"`` or ``"exit code unknown"``."""
    if exitcode is None:
        return "exit code unknown"
    if exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            return f"killed by signal {-exitcode}"
        return f"killed by signal {-exitcode}, {name}"
    return f"exit code {exitcode}"


def _worker(conn: Connection, env_fns: dict[int, EnvFn]) -> None:
    """Runs the envs it owns; answers each command as soon as it is done.

    Workers ignore SIGINT and SIGTERM: Ctrl-C (or ``timeout``) signals the whole process
    group, and the parent must be able to finish its step, save a checkpoint and close the
    workers itself rather than find them dead.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    envs = {i: fn() for i, fn in env_fns.items()}
    try:
        with contextlib.suppress(EOFError, BrokenPipeError, ConnectionResetError):
            _serve_forever(conn, envs)  # until "close", or the parent is gone (killed)
    finally:
        for env in envs.values():
            env.close()
        conn.close()


def _serve_forever(conn: Connection, envs: dict[int, gym.Env]) -> None:
    while (message := conn.recv())[0] != "close":
        command, i, data = message
        try:
            result = ("ok", i, _serve(envs[i], command, data))
        except Exception:  # noqa: BLE001  (reported to the parent, which raises)
            result = ("error", i, traceback.format_exc())
        conn.send(result)


def _serve(env: gym.Env, command: str, data: Any) -> tuple:
    if command == "reset":
        obs, info = env.reset(**data)
        return obs, 0.0, False, False, info
    if command == "step":
        obs, reward, terminated, truncated, info = env.step(data)
        if terminated or truncated:
            final_obs, final_info = obs, info
            obs, info = env.reset()
            info = {**info, "final_obs": final_obs, "final_info": final_info}
        return obs, reward, terminated, truncated, info
    if command == "space":
        return env.observation_space, env.action_space, env.metadata
    raise ValueError(f"unknown command {command!r}")


@contextlib.contextmanager
def _bare_main(env_fns: Sequence[EnvFn], context: str):
    """Starts spawned workers with an empty ``__main__`` where the env factories need nothing
    from it. ``spawn`` runs each child by importing the parent's main script or ``-m`` module
    first; for ``run.py`` that is JAX, flax and the agents, about 190 MB a worker that only
    steps PyBullet (a Kuka worker: 303 MB, 114 MB with a bare ``__main__``). Factories that
    name something of ``__main__`` (a wrapper defined in the user's script) keep it."""
    main = sys.modules.get("__main__")
    if context != "spawn" or main is None or b"__main__" in pickle.dumps(list(env_fns)):
        yield
        return
    sys.modules["__main__"] = types.ModuleType("__main__")
    try:
        yield
    finally:
        sys.modules["__main__"] = main


class _InfoBatch:
    """Batches K per-env infos with gymnasium's own rules (``VectorEnv._add_info`` sizes its
    arrays by ``self.num_envs``, which for a ready-first batch is K, not the pool size)."""

    _add_info = VectorEnv._add_info

    def __init__(self, num_envs: int) -> None:
        self.num_envs = num_envs

    def stack(self, infos: Sequence[dict]) -> dict:
        batched: dict = {}
        for k, info in enumerate(infos):
            batched = self._add_info(batched, info, k)
        return batched


class EnvPool(VectorEnv):
    """Vector env over ``workers`` processes, env ``i`` living in worker ``i % workers``.

    Lockstep use is gymnasium's ``reset``/``step``. Ready-first use::

        pool.send_reset(seed=0)
        while ...:
            obs, reward, terminated, truncated, info, env_ids = pool.recv()
            pool.send(policy(obs), env_ids)

    ``recv`` returns every result that is ready (at least ``min_results``), each row tagged by
    its sub-env id in ``env_ids``; each env has at most one command in flight. An exception in
    a sub-env is raised here as a ``RuntimeError`` with the worker's traceback; a worker
    process that dies is raised as ``EnvWorkerDied`` by the ``send``/``recv``/``step``/
    ``reset`` that meets it (waits include the processes' sentinels, so this is immediate),
    and a command unanswered for ``timeout_s`` seconds as ``EnvWorkerHung``. Either way the
    pool is then in an undefined state and should be closed (which kills such a worker at
    once).
    """

    CLOSE_TIMEOUT_S = 10.0  # for the workers to finish their command and close their envs
    STARTUP_TIMEOUT_S = 600.0  # for a worker to start and make its envs, with a timeout_s

    def __init__(
        self,
        env_fns: Sequence[EnvFn],
        workers: int,
        context: str = "spawn",
        timeout_s: float | None = None,
    ) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.timeout_s = self._limit_s = timeout_s
        self.num_envs = len(env_fns)
        self.num_workers = min(workers, self.num_envs)
        ctx = mp.get_context(context)
        self._conns: list[Connection] = []
        self._procs = []
        with _bare_main(env_fns, context):
            for w in range(self.num_workers):
                parent, child = ctx.Pipe()
                owned = {i: env_fns[i] for i in range(w, self.num_envs, self.num_workers)}
                proc = ctx.Process(target=_worker, args=(child, owned), daemon=True)
                proc.start()
                child.close()
                self._conns.append(parent)
                self._procs.append(proc)
        self._sentinels = {proc.sentinel: w for w, proc in enumerate(self._procs)}
        self._conn_worker = {conn: w for w, conn in enumerate(self._conns)}
        self._wait_list = [*self._conns, *self._sentinels]
        self._in_flight = np.zeros(self.num_envs, bool)
        self._sent_at = np.zeros(self.num_envs)  # time.monotonic() of each in-flight command
        self._commands = [""] * self.num_envs
        self._broken: set[int] = set()  # workers known dead or hung: killed at close
        self._closed = False
        try:
            self._init_spaces()
        except BaseException:
            self.close_extras()
            raise

    def _init_spaces(self) -> None:
        """Asks every worker for its spaces, so all have made their envs before the first
        command with a time limit (start-up takes seconds: imports, PyBullet, the scenes)."""
        limit, self._limit_s = self._limit_s, max(self._limit_s or 0.0, self.STARTUP_TIMEOUT_S)
        first_envs = range(max(self.num_workers, 1))  # sub-env w lives in worker w
        for i in first_envs:
            self._send_one("space", i, None)
        (obs_space, action_space, metadata) = self._collect(len(first_envs))[0]
        self._limit_s = limit
        self.single_observation_space, self.single_action_space = obs_space, action_space
        self.observation_space = batch_space(obs_space, self.num_envs)
        self.action_space = batch_space(action_space, self.num_envs)
        self.metadata = {**metadata, "autoreset_mode": AutoresetMode.SAME_STEP}

    def _send_one(self, command: str, i: int, data: Any) -> None:
        if self._in_flight[i]:
            raise RuntimeError(f"sub-env {i} already has a command in flight")
        self._in_flight[i] = True
        self._sent_at[i], self._commands[i] = time.monotonic(), command
        w = i % self.num_workers
        try:
            self._conns[w].send((command, i, data))
        except (BrokenPipeError, ConnectionResetError, EOFError) as error:
            raise self._worker_died(w) from error

    def _recv_one(self, w: int) -> tuple[int, tuple]:
        try:
            status, i, payload = self._conns[w].recv()
        except (EOFError, BrokenPipeError, ConnectionResetError) as error:
            raise self._worker_died(w) from error
        self._in_flight[i] = False
        if status == "error":
            raise RuntimeError(f"sub-env {i} failed in its worker:\n{payload}")
        return i, payload

    def _worker_env_ids(self, w: int) -> list[int]:
        return list(range(w, self.num_envs, self.num_workers))

    def _worker_died(self, w: int) -> EnvWorkerDied:
        proc = self._procs[w]
        proc.join(timeout=1.0)  # its sentinel or pipe can be ready a moment before it is reaped
        self._broken.add(w)
        return EnvWorkerDied(w, proc.pid, proc.exitcode, self._worker_env_ids(w))

    def _worker_hung(self, i: int) -> EnvWorkerHung:
        w = i % self.num_workers
        self._broken.add(w)
        ids = self._worker_env_ids(w)
        return EnvWorkerHung(w, self._procs[w].pid, ids, i, self._commands[i], self._limit_s)

    # -- watched from outside (the run's watchdog thread) --------------------------------

    def sentinels(self) -> list[int]:
        """The process sentinels of the workers still running (none once closed): each
        becomes ready when its worker exits."""
        if self._closed:
            return []
        return [p.sentinel for w, p in enumerate(self._procs) if w not in self._broken]

    def dead_worker(self) -> EnvWorkerDied | None:
        """The error of a worker that has exited, if one has (an open pool's workers never
        exit by themselves); does not wait."""
        if self._closed:
            return None
        for obj in wait(self.sentinels(), timeout=0):
            return self._worker_died(self._sentinels[obj])
        return None

    def kill_workers(self) -> None:
        """SIGKILLs every worker at once (a run that must end now; ``close`` is polite)."""
        for proc in self._procs:
            with contextlib.suppress(OSError, ValueError):
                proc.kill()

    # -- ready-first ---------------------------------------------------------------------

    def send_reset(self, seed: int | None = None, options: dict | None = None) -> None:
        """Starts a reset of every sub-env; sub-env i gets seed ``seed + i``."""
        for i in range(self.num_envs):
            self._send_one(
                "reset", i, {"seed": None if seed is None else seed + i, "options": options}
            )

    def send(self, actions: np.ndarray, env_ids: Sequence[int]) -> None:
        """Starts a step of each sub-env in ``env_ids`` with the matching row of ``actions``."""
        for action, i in zip(actions, env_ids, strict=True):
            self._send_one("step", int(i), action)

    def recv(self, min_results: int = 1) -> tuple:
        """Waits for at least ``min_results`` results; returns all that are ready.

        Returns:
            (obs, reward, terminated, truncated, info, env_ids) with a leading axis over the
            returned sub-envs, ``env_ids`` (K,) int64 naming them.
        """
        if not 1 <= min_results <= self.pending:
            raise ValueError(f"min_results must be in [1, {self.pending}] (commands in flight)")
        return self._batch(self._collect(min_results))

    @property
    def pending(self) -> int:
        """Sub-envs with a command in flight (whose results ``recv`` has yet to return)."""
        return int(self._in_flight.sum())

    def _collect(self, min_results: int) -> dict[int, tuple]:
        """Results by sub-env id: at least ``min_results``, plus whatever else is ready."""
        results: dict[int, tuple] = {}
        while len(results) < min_results:
            # The sentinels make ``wait`` return as soon as a worker exits, so a dead worker is
            # raised at once rather than waited on forever (and at no cost per step).
            ready = wait(self._wait_list, timeout=self._wait_timeout())
            if not ready:
                self._raise_if_hung()
            for obj in ready:
                if isinstance(obj, int):  # a sentinel: that worker exited
                    raise self._worker_died(self._sentinels[obj])
            for conn in ready:
                w = self._conn_worker[conn]
                while self._poll(w):
                    i, payload = self._recv_one(w)
                    results[i] = payload
        return results

    def _wait_timeout(self) -> float | None:
        """Seconds until the oldest command in flight has been unanswered for ``timeout_s``."""
        if self._limit_s is None or not self._in_flight.any():
            return None
        oldest = self._sent_at[self._in_flight].min()
        return max(oldest + self._limit_s - time.monotonic(), 0.0)

    def _raise_if_hung(self) -> None:
        waited = np.where(self._in_flight, time.monotonic() - self._sent_at, -np.inf)
        if self._limit_s is not None and waited.max() >= self._limit_s:
            raise self._worker_hung(int(np.argmax(waited)))

    def _poll(self, w: int) -> bool:
        try:
            return self._conns[w].poll()
        except (EOFError, BrokenPipeError, ConnectionResetError) as error:
            raise self._worker_died(w) from error

    def _batch(self, results: dict[int, tuple]) -> tuple:
        env_ids = np.fromiter(results, np.int64, len(results))
        obs, reward, terminated, truncated, infos = zip(*results.values(), strict=True)
        space = self.single_observation_space
        batch = concatenate(space, obs, create_empty_array(space, len(env_ids)))
        info = _InfoBatch(len(env_ids)).stack(infos)
        return (batch, np.asarray(reward, np.float64), np.asarray(terminated, bool),
                np.asarray(truncated, bool), info, env_ids)  # fmt: skip

    # -- gymnasium lockstep API ----------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self.send_reset(seed, options)
        obs, _, _, _, info, _ = self._gather_all()
        return obs, info

    def step(self, actions):
        self.send(actions, range(self.num_envs))
        obs, reward, terminated, truncated, info, _ = self._gather_all()
        return obs, reward, terminated, truncated, info

    def _gather_all(self) -> tuple:
        return self._batch(dict(sorted(self._collect(self.num_envs).items())))

    def close_extras(self, **kwargs) -> None:
        """Asks every worker to close its envs and waits ``CLOSE_TIMEOUT_S`` for them all,
        discarding results still in flight (so no worker blocks on a full pipe); kills what is
        left (workers ignore SIGTERM). Never raises or hangs on a dead worker."""
        if self._closed:
            return
        self._closed = True
        for w in self._broken:  # dead, or hung in a call it would never return from
            with contextlib.suppress(OSError, ValueError):
                self._procs[w].kill()
        for conn in self._conns:
            with contextlib.suppress(OSError, EOFError):  # the worker may be gone
                conn.send(("close", -1, None))
        deadline = time.monotonic() + self.CLOSE_TIMEOUT_S
        open_conns = set(self._conns)
        while any(proc.is_alive() for proc in self._procs):
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            alive = [p.sentinel for p in self._procs if p.exitcode is None]
            for obj in wait([*open_conns, *alive], timeout=min(remaining, 1.0)):
                if obj in open_conns:
                    try:
                        obj.recv()  # a result nobody will read
                    except Exception:  # noqa: BLE001  (EOF from a closed or dead worker, ...)
                        open_conns.discard(obj)
        for proc in self._procs:
            if proc.is_alive():
                with contextlib.suppress(OSError):
                    proc.kill()
            proc.join(timeout=1.0)
        for conn in self._conns:
            with contextlib.suppress(OSError):
                conn.close()
        self._in_flight[:] = False


class InProcessPool(EnvPool):
    """:class:`EnvPool`'s interface (lockstep and ready-first) with every sub-env in this
    process: a command runs when it is sent, so ``recv`` returns every result in flight at
    once. It lets the trainer drive one kind of env whatever the worker count, and is what
    ``make_vector_env(workers=1)`` gives. A sub-env's exception is raised by the ``send``
    that runs it."""

    def __init__(self, env_fns: Sequence[EnvFn]) -> None:
        self.num_envs, self.num_workers, self.timeout_s = len(env_fns), 0, None
        self._limit_s = None
        self._procs, self._sentinels, self._broken = [], {}, set()  # no workers to watch
        self._envs = [fn() for fn in env_fns]
        self._results: dict[int, tuple] = {}
        self._in_flight = np.zeros(self.num_envs, bool)
        self._closed = False
        self._init_spaces()

    def _send_one(self, command: str, i: int, data: Any) -> None:
        if self._in_flight[i]:
            raise RuntimeError(f"sub-env {i} already has a command in flight")
        self._results[i] = _serve(self._envs[i], command, data)
        self._in_flight[i] = True

    def _collect(self, min_results: int) -> dict[int, tuple]:
        results, self._results = self._results, {}
        self._in_flight[list(results)] = False
        return results

    def close_extras(self, **kwargs) -> None:
        if self._closed:
            return
        self._closed = True
        for env in self._envs:
            env.close()
        self._results.clear()
        self._in_flight[:] = False
