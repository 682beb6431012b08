"""Validation: episodes of the deterministic (or the sampled) policy on separate evaluation
envs (docs/protocol.md §3).

The evaluation vector env has its own ``S * E`` sub-envs, reset with a seed derived from the
season, so validation never touches the training envs mid-episode and is reproducible on
resume. Each sub-env plays a fixed share of the episodes (``episodes`` split as evenly as
possible over a seed's ``E`` envs), so short episodes are not over-represented the way
"first ``n`` to finish" would over-represent them. The policy gets each env's step count in
the validation, so that a sampled policy draws env ``e``'s ``t``-th action with a key of
``(e, t)`` alone (``collect.act_per_env``): the same actions whatever order the envs answer.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

from jaxvis.envs.vector import flatten_seeds, unflatten_seeds
from jaxvis.training.collect import GoalTracker

# act(states [S], obs [S, E, ...], env steps [S, E]) -> actions [S, E, A]
EvalAct = Callable[[Any, np.ndarray, np.ndarray], jax.Array]


def deterministic_act(agent: Any, state: Any, obs: jax.Array, steps: Any = None) -> jax.Array:
    """Per seed: the deterministic action ``[E, A]`` (the key and ``steps`` are unused)."""
    action, _ = agent.act(state, obs, jax.random.key(0), deterministic=True)
    return action


def sampled_policy(act: Callable, keys: jax.Array, action_space: Any) -> EvalAct:
    """The :data:`EvalAct` of ``act(states, obs, keys, steps)`` (``over_seeds`` of
    ``collect.act_per_env``: the policy sampled as in training) with the season's ``keys``
    ``[S]``, its actions clipped to ``action_space`` as the collector clips what the env gets
    (the agents' stored action is the raw Gaussian sample)."""
    low, high = action_space.low, action_space.high
    return lambda states, obs, steps: np.clip(act(states, obs, keys, steps), low, high)


def episode_quota(episodes: int, envs_per_seed: int) -> np.ndarray:
    """Episodes each of a seed's envs plays: ``[E]`` ints summing to ``episodes``."""
    base, extra = divmod(episodes, envs_per_seed)
    return base + (np.arange(envs_per_seed) < extra)


def evaluate(
    env: Any,
    act: EvalAct,
    states: Any,
    num_seeds: int,
    episodes: int,
    seed: int,
    goals: bool = False,
    ready_first: bool | None = None,
    on_recv: Callable[[], None] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Plays ``episodes`` episodes per seed of ``act`` (with ``goals``, the policy sees
    (state, initial observation) pairs, as in training). ``on_recv`` is called after every
    batch of env results: the trainer's stop check, which raises to end validation early.

    ``ready_first`` (default: where the env offers it, ``EnvPool``) steps each env again as
    soon as its result is back, until it has played its quota, so no env waits for the
    slowest; otherwise every env steps together until every quota is played. The policy acts
    per env, from its observation and its step count alone, so both count the same episodes
    (each env's first ``episode_quota``), and both sum them exactly (``math.fsum``): the same
    numbers.

    Returns:
        ``(mean_return [S], mean_length [S])``.
    """
    quota = np.tile(episode_quota(episodes, env.num_envs // num_seeds), num_seeds)
    if ready_first is None:
        ready_first = hasattr(env, "recv")
    play = _play_ready_first if ready_first else _play_lockstep
    finished = play(env, functools.partial(act, states), num_seeds, quota, seed, goals,
                    on_recv or _nothing)  # fmt: skip
    per_seed = np.array_split(np.arange(env.num_envs), num_seeds)
    means = [
        [math.fsum(x[k] for i in envs for x in finished[i]) / episodes for k in (0, 1)]
        for envs in per_seed
    ]
    return tuple(np.array(column) for column in zip(*means, strict=True))


# Each sub-env's (return, length) of its counted episodes, in order.
Finished = list[list[tuple[float, int]]]
# obs [S, E, ...], env steps [S, E] -> actions [S, E, A]
Policy = Callable[[np.ndarray, np.ndarray], jax.Array]


def _nothing() -> None:
    pass


def _play_lockstep(
    env: Any, policy: Policy, num_seeds: int, quota: np.ndarray, seed: int, goals: bool,
    on_recv: Callable[[], None],
) -> Finished:  # fmt: skip
    """Steps every env together until every quota (int ``[S * E]``) is played."""
    quota = quota.reshape(num_seeds, -1).copy()
    returns, lengths = np.zeros((2, *quota.shape))
    finished: Finished = [[] for _ in range(env.num_envs)]
    obs, _ = env.reset(seed=seed)
    obs = unflatten_seeds(obs, num_seeds)
    tracker = GoalTracker(obs) if goals else None
    steps = np.zeros(quota.shape, np.int32)  # every env's steps in this validation
    while quota.any():
        actions = np.asarray(policy(obs if tracker is None else tracker.pair(obs), steps))
        steps += 1
        obs, reward, terminated, truncated, _ = env.step(flatten_seeds(actions))
        on_recv()
        obs = unflatten_seeds(obs, num_seeds)
        returns += unflatten_seeds(reward, num_seeds)
        lengths += 1
        ended = unflatten_seeds(terminated | truncated, num_seeds)
        if tracker is not None:
            tracker.update(obs, ended)
        for s, e in zip(*np.nonzero(ended), strict=True):
            if quota[s, e] > 0:
                quota[s, e] -= 1
                finished[s * quota.shape[1] + e].append((returns[s, e], lengths[s, e]))
            returns[s, e] = lengths[s, e] = 0.0
    return finished


def _play_ready_first(
    env: Any, policy: Policy, num_seeds: int, quota: np.ndarray, seed: int, goals: bool,
    on_recv: Callable[[], None],
) -> Finished:  # fmt: skip
    """Steps each env as soon as its result is back until its quota is played."""
    n, space, quota = env.num_envs, env.single_observation_space, quota.copy()
    obs = np.zeros((n, *space.shape), space.dtype)
    goal = np.zeros_like(obs)  # each env's episode's first observation
    returns, lengths = np.zeros((2, n))
    steps = np.zeros(n, np.int32)  # every env's steps in this validation
    started = np.zeros(n, bool)
    finished: Finished = [[] for _ in range(n)]
    env.send_reset(seed=seed)
    while env.pending:
        new_obs, reward, terminated, truncated, _, env_ids = env.recv()
        on_recv()
        for k, i in enumerate(env_ids):
            obs[i] = new_obs[k]
            if not started[i]:
                started[i], goal[i] = True, new_obs[k]
                continue
            returns[i] += reward[k]
            lengths[i] += 1
            steps[i] += 1
            if terminated[k] or truncated[k]:
                quota[i] -= 1
                finished[i].append((returns[i], lengths[i]))
                returns[i] = lengths[i] = 0.0
                goal[i] = new_obs[k]  # the next episode's first observation
        ready = np.array([i for i in env_ids if quota[i] > 0], np.int64)
        if ready.size:
            policy_obs = np.stack([obs, goal], axis=1) if goals else obs
            by_seed = unflatten_seeds((policy_obs, steps), num_seeds)
            actions = np.asarray(policy(*by_seed))
            env.send(flatten_seeds(actions)[ready], ready)
    return finished
