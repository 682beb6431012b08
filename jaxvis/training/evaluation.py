"""Validation: deterministic-policy episodes on separate evaluation envs (SPEC §6).

The evaluation vector env has its own ``S * E`` sub-envs, reset with a seed derived from the
season, so validation never touches the training envs mid-episode and is reproducible on
resume. Each sub-env plays a fixed share of the episodes (``episodes`` split as evenly as
possible over a seed's ``E`` envs), so short episodes are not over-represented the way
"first ``n`` to finish" would over-represent them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import numpy as np

from jaxvis.envs.vector import flatten_seeds, unflatten_seeds
from jaxvis.training.collect import GoalTracker

# act(states [S], obs [S, E, ...]) -> deterministic actions [S, E, A]
DeterministicAct = Callable[[Any, np.ndarray], jax.Array]


def deterministic_act(agent: Any, state: Any, obs: jax.Array) -> jax.Array:
    """Per seed: the deterministic action ``[E, A]`` (the key is unused by every agent)."""
    action, _ = agent.act(state, obs, jax.random.key(0), deterministic=True)
    return action


def episode_quota(episodes: int, envs_per_seed: int) -> np.ndarray:
    """Episodes each of a seed's envs plays: ``[E]`` ints summing to ``episodes``."""
    base, extra = divmod(episodes, envs_per_seed)
    return base + (np.arange(envs_per_seed) < extra)


def evaluate(
    env: Any,
    act: DeterministicAct,
    states: Any,
    num_seeds: int,
    episodes: int,
    seed: int,
    goals: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Plays ``episodes`` deterministic episodes per seed (with ``goals``, the policy sees
    (state, initial observation) pairs, as in training).

    Returns:
        ``(mean_return [S], mean_length [S])``.
    """
    quota = np.tile(episode_quota(episodes, env.num_envs // num_seeds), (num_seeds, 1))
    returns, lengths = np.zeros((2, *quota.shape))
    totals = np.zeros((2, num_seeds))  # summed returns and lengths of counted episodes
    obs, _ = env.reset(seed=seed)
    obs = unflatten_seeds(obs, num_seeds)
    tracker = GoalTracker(obs) if goals else None
    while quota.any():
        actions = np.asarray(act(states, obs if tracker is None else tracker.pair(obs)))
        obs, reward, terminated, truncated, _ = env.step(flatten_seeds(actions))
        obs = unflatten_seeds(obs, num_seeds)
        returns += unflatten_seeds(reward, num_seeds)
        lengths += 1
        ended = unflatten_seeds(terminated | truncated, num_seeds)
        if tracker is not None:
            tracker.update(obs, ended)
        for s, e in zip(*np.nonzero(ended), strict=True):
            if quota[s, e] > 0:
                quota[s, e] -= 1
                totals[:, s] += (returns[s, e], lengths[s, e])
            returns[s, e] = lengths[s, e] = 0.0
    return totals[0] / episodes, totals[1] / episodes
