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

The pools, their workers and how they fail (dead and hung workers) are in
``jaxvis.envs.pool``.
"""

from __future__ import annotations

import functools
import multiprocessing as mp
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AsyncVectorEnv, AutoresetMode, SyncVectorEnv, VectorEnv

from jaxvis.envs.pool import EnvPool, EnvWorkerDied, EnvWorkerHung, InProcessPool

__all__ = [
    "BACKENDS",
    "EnvPool",
    "EnvWorkerDied",
    "EnvWorkerHung",
    "InProcessPool",
    "flatten_seeds",
    "make_env",
    "make_vector_env",
    "next_observations",
    "unflatten_seeds",
]

BACKENDS = ("pool", "gymnasium")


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
    timeout_s: float | None = None,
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
        timeout_s: an ``EnvPool`` worker that does not answer a command within this many
            seconds raises ``EnvWorkerHung`` (None: wait forever; in-process envs and the
            "gymnasium" backend cannot time out).
    """
    _check_vector_args(num_seeds, envs_per_seed, workers, backend)
    if timeout_s is not None and not timeout_s > 0:
        raise ValueError(f"timeout_s={timeout_s!r} is not allowed; allowed: seconds > 0 or None")
    num_envs = num_seeds * envs_per_seed
    env_fns = [functools.partial(make_env, env_id, env_kwargs, tuple(wrappers))] * num_envs
    if backend == "pool":
        if workers == 1:
            return InProcessPool(env_fns)
        workers = workers or min(num_envs, mp.cpu_count())
        return EnvPool(env_fns, workers=workers, timeout_s=timeout_s)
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
