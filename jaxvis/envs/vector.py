"""Vector envs for S seeds x E envs per seed, and reshapes between (S*E, ...) and (S, E, ...).

Sub-env ``i`` (seed-major: seed ``i // E``, env ``i % E``) is seeded ``base_seed + i`` by
``reset(seed=base_seed)``. Every backend uses SAME_STEP autoreset: when an episode ends, the step
returns the next episode's first observation and puts the true final observation in
``info["final_obs"]`` (mask ``info["_final_obs"]``), so there are no dead steps and truncated
steps can bootstrap from the real final state (``next_observations`` recovers it).

Backends (``make_vector_env(..., backend=...)``):
- ``"pool"`` (default): ``EnvPool``, W worker processes each owning several envs. Besides the
  lockstep gymnasium ``step``, it steps ready-first (``send``/``recv``, as EnvPool's async
  mode): whichever envs are done are handed back at once, so Kuka's 25-fold step-time spread
  (30 ms steps, 0.7 s grasps, 0.4 s resets) does not leave cores idle.
  With ``workers=1`` it is an ``InProcessPool``: the same interface with every sub-env in
  this process.
- ``"gymnasium"``: gymnasium's ``AsyncVectorEnv`` (one process per env, lockstep), or
  ``SyncVectorEnv`` with ``workers=1``; the baseline in ``benchmarks/env_throughput.py``.

Workers start with ``spawn`` (never fork after JAX is imported). A worker that dies (SIGKILL, a
segfault in PyBullet, the OOM killer) is noticed by whatever is waiting on it, through its
process sentinel, and raised as ``EnvWorkerDied``.
"""

from __future__ import annotations

import contextlib
import functools
import multiprocessing as mp
import signal
import time
import traceback
from collections.abc import Callable, Sequence
from multiprocessing.connection import Connection, wait
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AsyncVectorEnv, AutoresetMode, SyncVectorEnv, VectorEnv
from gymnasium.vector.utils import batch_space, concatenate, create_empty_array

__all__ = [
    "BACKENDS",
    "EnvPool",
    "EnvWorkerDied",
    "InProcessPool",
    "flatten_seeds",
    "make_env",
    "make_vector_env",
    "next_observations",
    "unflatten_seeds",
]

BACKENDS = ("pool", "gymnasium")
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


def make_env(env_id: str, env_kwargs: dict | None = None, wrappers: Sequence = ()) -> gym.Env:
    """``gym.make(env_id, **env_kwargs)`` with ``wrappers`` applied in order (picklable)."""
    import jaxvis.envs  # noqa: F401  (registers our ids inside spawned workers)

    env = gym.make(env_id, **(env_kwargs or {}))
    for wrapper in wrappers:
        env = wrapper(env)
    return env


def make_vector_env(
    env_id: str,
    num_seeds: int = 1,
    envs_per_seed: int = 1,
    *,
    workers: int | None = None,
    backend: str = "pool",
    env_kwargs: dict | None = None,
    wrappers: Sequence = (),
) -> VectorEnv:
    """Builds ``num_seeds * envs_per_seed`` copies of ``env_id`` as one vector env.

    Args:
        env_id: a registered gymnasium id.
        num_seeds, envs_per_seed: S and E; sub-envs are ordered seed-major.
        workers: worker processes (default: one per env for "gymnasium", min(envs, cores) for
            "pool"); 1 keeps every sub-env in this process (an ``InProcessPool`` for "pool", a
            ``SyncVectorEnv`` for "gymnasium").
        backend: "pool" or "gymnasium" (see the module docstring).
        env_kwargs: passed to ``gym.make``.
        wrappers: picklable callables ``env -> env`` applied in order (e.g. a frame stack).
    """
    _check_vector_args(num_seeds, envs_per_seed, workers, backend)
    num_envs = num_seeds * envs_per_seed
    env_fns = [functools.partial(make_env, env_id, env_kwargs, tuple(wrappers))] * num_envs
    if backend == "pool":
        if workers == 1:
            return InProcessPool(env_fns)
        return EnvPool(env_fns, workers=workers or min(num_envs, mp.cpu_count()))
    if workers == 1:
        return SyncVectorEnv(env_fns, autoreset_mode=AutoresetMode.SAME_STEP)
    return AsyncVectorEnv(env_fns, context="spawn", autoreset_mode=AutoresetMode.SAME_STEP)


def _check_vector_args(num_seeds: int, envs_per_seed: int, workers: int | None, backend: str):
    for name, value in [("num_seeds", num_seeds), ("envs_per_seed", envs_per_seed)]:
        if not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be a positive int, got {value!r}")
    if workers is not None and (not isinstance(workers, int) or workers < 1):
        raise ValueError(f"workers must be a positive int or None, got {workers!r}")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")


def unflatten_seeds(tree: Any, num_seeds: int) -> Any:
    """Reshapes every array leaf from (S*E, ...) to (S, E, ...); inverse of ``flatten_seeds``."""

    def split(x):
        x = np.asarray(x)
        if x.shape[0] % num_seeds:
            raise ValueError(f"leading axis {x.shape[0]} is not a multiple of {num_seeds} seeds")
        return x.reshape(num_seeds, x.shape[0] // num_seeds, *x.shape[1:])

    return _map_arrays(split, tree)


def flatten_seeds(tree: Any) -> Any:
    """Reshapes every array leaf from (S, E, ...) to (S*E, ...)."""
    return _map_arrays(lambda x: np.asarray(x).reshape(-1, *np.shape(x)[2:]), tree)


def _map_arrays(fn: Callable, tree: Any) -> Any:
    if isinstance(tree, dict):
        return {key: _map_arrays(fn, value) for key, value in tree.items()}
    if isinstance(tree, tuple | list):
        return type(tree)(_map_arrays(fn, value) for value in tree)
    return fn(tree)


def next_observations(obs: np.ndarray, info: dict) -> np.ndarray:
    """The true next observation of every sub-env under SAME_STEP autoreset.

    Args:
        obs: (N, ...) observations returned by ``step`` (first obs of a new episode where one
            ended).
        info: the step's vector info; ``final_obs`` (N,) objects with mask ``_final_obs``.

    Returns:
        (N, ...) array: ``final_obs[i]`` where sub-env i's episode ended, else ``obs[i]``.
    """
    mask = info.get("_final_obs")
    if mask is None or not np.any(mask):
        return obs
    next_obs = np.array(obs, copy=True)
    for i in np.flatnonzero(mask):
        next_obs[i] = info["final_obs"][i]
    return next_obs


# -- EnvPool -------------------------------------------------------------------------------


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
        while True:
            command, i, data = conn.recv()
            if command == "close":
                break
            try:
                conn.send(("ok", i, _serve(envs[i], command, data)))
            except Exception:  # noqa: BLE001  (reported to the parent, which raises)
                conn.send(("error", i, traceback.format_exc()))
    finally:
        for env in envs.values():
            env.close()
        conn.close()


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
    ``reset`` that meets it (waits include the processes' sentinels, so this is immediate).
    Either way the pool is then in an undefined state and should be closed.
    """

    CLOSE_TIMEOUT_S = 10.0  # for the workers to finish their command and close their envs

    def __init__(self, env_fns: Sequence[EnvFn], workers: int, context: str = "spawn") -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.num_envs = len(env_fns)
        self.num_workers = min(workers, self.num_envs)
        ctx = mp.get_context(context)
        self._conns: list[Connection] = []
        self._procs = []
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
        self._closed = False
        try:
            self._init_spaces()
        except BaseException:
            self.close_extras()
            raise

    def _init_spaces(self) -> None:
        self._send_one("space", 0, None)
        (obs_space, action_space, metadata) = self._collect(1)[0]
        self.single_observation_space, self.single_action_space = obs_space, action_space
        self.observation_space = batch_space(obs_space, self.num_envs)
        self.action_space = batch_space(action_space, self.num_envs)
        self.metadata = {**metadata, "autoreset_mode": AutoresetMode.SAME_STEP}

    def _send_one(self, command: str, i: int, data: Any) -> None:
        if self._in_flight[i]:
            raise RuntimeError(f"sub-env {i} already has a command in flight")
        self._in_flight[i] = True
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
        return EnvWorkerDied(w, proc.pid, proc.exitcode, self._worker_env_ids(w))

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
            ready = wait(self._wait_list)
            for obj in ready:
                if isinstance(obj, int):  # a sentinel: that worker exited
                    raise self._worker_died(self._sentinels[obj])
            for conn in ready:
                w = self._conn_worker[conn]
                while self._poll(w):
                    i, payload = self._recv_one(w)
                    results[i] = payload
        return results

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
        self.num_envs, self.num_workers = len(env_fns), 0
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
