"""Host-side stepping of the training envs: one vector env of ``S * E`` sub-envs driven by a
seed-batched jitted policy, returning time-major rows ``[S, T, E]`` and per-seed episode stats.

The envs are reset at the start of every collection with a seed derived from the season, and
the last step of each env in a collection is marked ``truncated`` (an episode the harness cut
short, which bootstraps like a time limit). Episodes therefore never straddle a season, so a
run resumed from a season checkpoint (which cannot hold the simulators' state) continues
exactly like an uninterrupted one.

Env ``e``'s action at its step ``t`` is drawn with the key ``fold_in(fold_in(k_s, e), t)`` of
its seed's collection key ``k_s`` alone. So with a policy that stays fixed during the season
(PPO, IPG), an env's trajectory depends only on its reset seed and its own draws, never on
which other envs were stepped with it, and :meth:`Collector.collect_ready_first` (each env
stepped as soon as its last step is done, no lockstep waiting for the slowest) returns the
very rows of :meth:`Collector.collect`.

The rows store the action the agent learns from (``extras['stored_action']`` of ``act`` where
the agent gives one: PPO/IPG's raw Gaussian sample by default), and the env gets it clipped to
its action space (a no-op for actions already inside it).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxvis.envs.vector import flatten_seeds, next_observations, unflatten_seeds
from jaxvis.types import Transition

# act(states [S], obs [S, E, ...], keys [S], env steps [S, E]) -> actions [S, E, A]
ActFn = Callable[[Any, np.ndarray, jax.Array, np.ndarray], jax.Array]
# Called after every env step with the rows and episodes so far in this collection; returns
# the states to act with from then on (SAC updates during the season).
StepHook = Callable[[list[Transition], "EpisodeStats"], Any]


def act_per_env(agent: Any, state: Any, obs: jax.Array, key: jax.Array, steps: jax.Array):
    """Per seed: stochastic actions ``[E, A]`` for obs ``[E, ...]``, env ``e``'s drawn with
    ``fold_in(fold_in(key, e), steps[e])`` (module docstring)."""

    def one_env(o: jax.Array, e: jax.Array, t: jax.Array) -> jax.Array:
        env_key = jax.random.fold_in(jax.random.fold_in(key, e), t)
        action, extras = agent.act(state, o[None], env_key)
        return extras.get("stored_action", action)[0]

    return jax.vmap(one_env)(obs, jnp.arange(obs.shape[0]), steps)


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

    def all_returns(self) -> list[float]:
        """The finished episodes' returns of every seed, seed by seed."""
        return [r for seed_returns in self.returns for r in seed_returns]


class Collector:
    """Steps ``env`` (``S * E`` sub-envs, seed-major) with a seed-batched policy."""

    def __init__(self, env: Any, act: ActFn, num_seeds: int, goals: bool = False) -> None:
        self.env, self.act, self.num_seeds, self.goals = env, act, num_seeds, goals
        self.envs_per_seed = env.num_envs // num_seeds
        space = env.single_action_space
        self.action_low, self.action_high = space.low, space.high

    def env_action(self, actions: np.ndarray) -> np.ndarray:
        """The stored actions clipped to the env's action space (module docstring)."""
        return np.clip(actions, self.action_low, self.action_high)

    @property
    def can_run_ready_first(self) -> bool:
        """Whether the env offers ready-first stepping (``EnvPool``'s ``send``/``recv``)."""
        return hasattr(self.env, "recv") and hasattr(self.env, "send_reset")

    def collect(
        self, states: Any, keys: jax.Array, steps: int, seed: int, on_step: StepHook | None = None
    ) -> tuple[Transition, EpisodeStats]:
        """Resets the envs with ``seed`` and collects ``steps`` steps per env in lockstep.

        Args:
            states: agent states ``[S]``; ``on_step`` may replace them after any step.
            keys: the collection's acting keys ``[S]`` (module docstring).

        Returns:
            ``Transition`` rows ``[S, T, E, ...]`` (numpy; with ``goals`` the observations
            are (state, desired goal) pairs ``[S, T, E, 2, ...]``) and the episodes that
            finished (the last, cut-short ones excluded).
        """
        obs, _ = self.env.reset(seed=seed)
        obs = unflatten_seeds(obs, self.num_seeds)
        self.tracker = GoalTracker(obs) if self.goals else None
        stats = EpisodeStats.empty(self.num_seeds)
        running = np.zeros((2, self.num_seeds, self.envs_per_seed))  # return, length
        rows: list[Transition] = []
        for t in range(steps):
            policy_obs = obs if self.tracker is None else self.tracker.pair(obs)
            env_steps = np.full((self.num_seeds, self.envs_per_seed), t)
            actions = self.act(states, policy_obs, keys, env_steps)
            row, obs, ended = self._step(obs, np.asarray(actions), last=t == steps - 1)
            _count_episodes(row.reward, ended, running, stats)
            rows.append(row)
            if on_step is not None:
                states = on_step(rows, stats)
        return stack_rows(rows), stats

    def collect_ready_first(
        self, states: Any, keys: jax.Array, steps: int, seed: int, on_recv: Callable | None = None
    ) -> tuple[Transition, EpisodeStats]:
        """:meth:`collect` without lockstep: each env is stepped again as soon as its step
        is done, until it has made ``steps`` steps (``states`` stay fixed, as PPO and IPG
        need). Returns exactly :meth:`collect`'s rows and stats (module docstring).

        Args:
            on_recv: called with the env steps done so far, the episodes finished so far and
                their summed return after every batch of results (progress, and a place to
                raise on a stop signal).
        """
        streams = _ReadyFirstStreams(self.env, steps, self.goals)
        self.env.send_reset(seed=seed)
        while self.env.pending:
            ready = streams.record(*self.env.recv())
            if ready.size:
                policy_obs = unflatten_seeds(streams.policy_obs(), self.num_seeds)
                env_steps = unflatten_seeds(streams.count, self.num_seeds)
                actions = flatten_seeds(np.asarray(self.act(states, policy_obs, keys, env_steps)))
                streams.action[ready] = actions[ready]
                self.env.send(self.env_action(actions[ready]), ready)
            if on_recv is not None:
                on_recv(int(streams.count.sum()), streams.episodes, streams.return_sum)
        rows, ended = streams.rows(self.num_seeds)
        return rows, episode_stats(rows.reward, ended)

    def _step(
        self, obs: np.ndarray, actions: np.ndarray, last: bool
    ) -> tuple[Transition, np.ndarray, np.ndarray]:
        """One env step: the ``Transition [S, E]`` row, the next obs ``[S, E, ...]`` and which
        episodes the env itself ended (bool ``[S, E]``; the harness's last-step cut is not)."""
        new_obs, reward, terminated, truncated, info = self.env.step(
            flatten_seeds(self.env_action(actions))
        )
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


class _ReadyFirstStreams:
    """Per-env records of a ready-first collection: ``N = S * E`` streams of ``T`` steps."""

    def __init__(self, env: Any, steps: int, goals: bool) -> None:
        n, space = env.num_envs, env.single_observation_space
        self.steps, self.goals = steps, goals
        self.obs = np.zeros((n, *space.shape), space.dtype)  # each env's current obs
        self.goal = np.zeros_like(self.obs)  # its episode's desired goal (first obs)
        self.started = np.zeros(n, bool)  # its reset has come back
        self.count = np.zeros(n, np.int64)  # steps recorded
        self.action = np.zeros((n, *env.single_action_space.shape), np.float32)  # in flight
        pair = (2,) if goals else ()
        self.record_obs = np.zeros((n, steps, *pair, *space.shape), space.dtype)
        self.record_next = np.zeros_like(self.record_obs)
        self.record_action = np.zeros((n, steps, *self.action.shape[1:]), np.float32)
        self.flags = np.zeros((4, n, steps), np.float32)  # reward, terminated, truncated, ended
        self.running = np.zeros(n)  # return of each env's running episode
        self.episodes, self.return_sum = 0, 0.0  # finished episodes (progress only)

    def _paired(self, obs: np.ndarray, i: int) -> np.ndarray:
        return np.stack([obs, self.goal[i]]) if self.goals else obs

    def policy_obs(self) -> np.ndarray:
        """``[N, ...]`` observations (paired with goals) to act on."""
        return np.stack([self.obs, self.goal], axis=1) if self.goals else self.obs

    def record(self, obs, reward, terminated, truncated, info, env_ids) -> np.ndarray:
        """Books one ``recv`` batch; returns the env ids that owe more steps."""
        next_obs = next_observations(obs, info)
        for k, i in enumerate(env_ids):
            if not self.started[i]:
                self.started[i] = True
            else:
                t = self.count[i]
                self.record_obs[i, t] = self._paired(self.obs[i], i)
                self.record_next[i, t] = self._paired(next_obs[k], i)
                self.record_action[i, t] = self.action[i]
                cut = t == self.steps - 1 and not terminated[k]
                ended = terminated[k] or truncated[k]
                self.flags[:, i, t] = (reward[k], terminated[k], truncated[k] or cut, ended)
                self.count[i] += 1
                self._book_return(i, reward[k], ended)
                if not ended:
                    self.obs[i] = obs[k]
                    continue
            self.obs[i] = self.goal[i] = obs[k]  # a new episode starts: its goal
        return np.array([i for i in env_ids if self.count[i] < self.steps], np.int64)

    def _book_return(self, i: int, reward: float, ended: bool) -> None:
        """Env ``i``'s running return, and the finished episodes' count and summed return."""
        self.running[i] += reward
        if ended:
            self.episodes += 1
            self.return_sum += self.running[i]
            self.running[i] = 0.0

    def rows(self, num_seeds: int) -> tuple[Transition, np.ndarray]:
        """``Transition [S, T, E, ...]`` and the env's own episode ends ``[S, T, E]``."""

        def seed_time_env(x: np.ndarray) -> np.ndarray:  # [N, T, ...] -> [S, T, E, ...]
            return np.swapaxes(unflatten_seeds(x, num_seeds), 1, 2)

        reward, terminated, truncated, ended = self.flags
        rows = Transition(
            obs=seed_time_env(self.record_obs),
            action=seed_time_env(self.record_action),
            reward=seed_time_env(reward),
            next_obs=seed_time_env(self.record_next),
            terminated=seed_time_env(terminated.astype(bool)),
            truncated=seed_time_env(truncated.astype(bool)),
        )
        return rows, seed_time_env(ended.astype(bool))


def episode_stats(reward: np.ndarray, ended: np.ndarray) -> EpisodeStats:
    """The episodes of rows ``[S, T, E]`` booked in time order, as :meth:`Collector.collect`
    books them while stepping."""
    num_seeds, steps, envs = reward.shape
    stats = EpisodeStats.empty(num_seeds)
    running = np.zeros((2, num_seeds, envs))
    for t in range(steps):
        _count_episodes(reward[:, t], ended[:, t], running, stats)
    return stats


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
