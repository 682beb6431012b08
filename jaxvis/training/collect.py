"""Host-side stepping of the training envs: one vector env of ``S * E`` sub-envs driven by a
seed-batched jitted policy, returning time-major rows ``[S, T, E]`` and per-seed episode stats.

The envs are reset at the start of every collection with a seed derived from the season, and
the last step of each env in a collection is marked ``truncated`` (an episode the harness cut
short, which bootstraps like a time limit). Episodes therefore never straddle a season, so a
run resumed from a season checkpoint (which cannot hold the simulators' state) continues
exactly like an uninterrupted one.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

from jaxvis.envs.vector import flatten_seeds, next_observations, unflatten_seeds
from jaxvis.types import Transition

# act(states [S], obs [S, E, ...], keys [S]) -> (actions [S, E, A], keys [S])
ActFn = Callable[[Any, np.ndarray, jax.Array], tuple[jax.Array, jax.Array]]
# Called after every env step with the rows and episodes so far in this collection; returns
# the states to act with from then on (SAC updates during the season).
StepHook = Callable[[list[Transition], "EpisodeStats"], Any]


def act_and_split(agent: Any, state: Any, obs: jax.Array, key: jax.Array):
    """Per seed: a stochastic action ``[E, A]`` and the next key (one jitted call per step)."""
    key, act_key = jax.random.split(key)
    action, _ = agent.act(state, obs, act_key)
    return action, key


class GoalTracker:
    """The desired goal of every sub-env's running episode: its initial observation (SPEC
    §5). :meth:`pair` builds the (state, goal) observations goal-conditioned agents take."""

    def __init__(self, obs: np.ndarray) -> None:
        self.goal = np.array(obs, copy=True)

    def pair(self, obs: np.ndarray) -> np.ndarray:
        """``[S, E, *obs_shape]`` -> ``[S, E, 2, *obs_shape]`` with the current goals."""
        return np.stack([obs, self.goal], axis=2)

    def update(self, new_obs: np.ndarray, ended: np.ndarray) -> None:
        """Where an episode ended, ``new_obs`` is the next episode's first obs: its goal."""
        self.goal[ended] = new_obs[ended]


def plain(obs: jax.Array) -> jax.Array:
    """The states of paired observations ``[S, T, E, 2, ...]`` -> ``[S, T, E, ...]``."""
    return obs[:, :, :, 0]


@dataclasses.dataclass
class EpisodeStats:
    """Finished episodes of one collection, per seed: returns and lengths."""

    returns: list[list[float]]
    lengths: list[list[int]]

    @classmethod
    def empty(cls, num_seeds: int) -> EpisodeStats:
        return cls([[] for _ in range(num_seeds)], [[] for _ in range(num_seeds)])

    def count(self) -> np.ndarray:
        """int ``[S]``, episodes finished per seed."""
        return np.array([len(r) for r in self.returns])


class Collector:
    """Steps ``env`` (``S * E`` sub-envs, seed-major) with a seed-batched policy."""

    def __init__(self, env: Any, act: ActFn, num_seeds: int, goals: bool = False) -> None:
        self.env, self.act, self.num_seeds, self.goals = env, act, num_seeds, goals
        self.envs_per_seed = env.num_envs // num_seeds

    def collect(
        self, states: Any, keys: jax.Array, steps: int, seed: int, on_step: StepHook | None = None
    ) -> tuple[Transition, jax.Array, EpisodeStats]:
        """Resets the envs with ``seed`` and collects ``steps`` steps per env.

        Returns:
            ``Transition`` rows ``[S, T, E, ...]`` (numpy; with ``goals`` the observations
            are (state, desired goal) pairs ``[S, T, E, 2, ...]``), the advanced keys ``[S]``,
            and the episodes that finished (the last, cut-short ones excluded).
        """
        obs, _ = self.env.reset(seed=seed)
        obs = unflatten_seeds(obs, self.num_seeds)
        self.tracker = GoalTracker(obs) if self.goals else None
        stats = EpisodeStats.empty(self.num_seeds)
        running = np.zeros((2, self.num_seeds, self.envs_per_seed))  # return, length
        rows: list[Transition] = []
        for t in range(steps):
            policy_obs = obs if self.tracker is None else self.tracker.pair(obs)
            actions, keys = self.act(states, policy_obs, keys)
            row, obs, ended = self._step(obs, np.asarray(actions), last=t == steps - 1)
            _count_episodes(row.reward, ended, running, stats)
            rows.append(row)
            if on_step is not None:
                states = on_step(rows, stats)
        return stack_rows(rows), keys, stats

    def _step(
        self, obs: np.ndarray, actions: np.ndarray, last: bool
    ) -> tuple[Transition, np.ndarray, np.ndarray]:
        """One env step: the ``Transition [S, E]`` row, the next obs ``[S, E, ...]`` and which
        episodes the env itself ended (bool ``[S, E]``; the harness's last-step cut is not)."""
        new_obs, reward, terminated, truncated, info = self.env.step(flatten_seeds(actions))
        next_obs = unflatten_seeds(next_observations(new_obs, info), self.num_seeds)
        new_obs = unflatten_seeds(new_obs, self.num_seeds)
        ended = unflatten_seeds(terminated | truncated, self.num_seeds)
        truncated = truncated | (last & ~terminated)
        if self.tracker is not None:
            obs, next_obs = self.tracker.pair(obs), self.tracker.pair(next_obs)
            self.tracker.update(new_obs, ended)
        row = Transition(
            obs=obs,
            action=actions.astype(np.float32),
            reward=unflatten_seeds(reward.astype(np.float32), self.num_seeds),
            next_obs=next_obs,
            terminated=unflatten_seeds(terminated, self.num_seeds),
            truncated=unflatten_seeds(truncated, self.num_seeds),
        )
        return row, new_obs, ended


def _count_episodes(
    reward: np.ndarray, ended: np.ndarray, running: np.ndarray, stats: EpisodeStats
) -> None:
    """Adds the step's ``reward [S, E]`` to the running return/length ``[2, S, E]`` and books
    the episodes that ``ended``."""
    running[0] += reward
    running[1] += 1
    for s, e in zip(*np.nonzero(ended), strict=True):
        stats.returns[s].append(float(running[0, s, e]))
        stats.lengths[s].append(int(running[1, s, e]))
        running[:, s, e] = 0.0


def stack_rows(rows: list[Transition]) -> Transition:
    """``T`` rows ``[S, E, ...]`` -> ``Transition [S, T, E, ...]``."""
    return Transition(*(np.stack(field, axis=1) for field in zip(*rows, strict=True)))
