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
very rows of :meth:`Collector.collect`. A policy that changes during the season (SAC's update
bursts) changes only between the segments of a :class:`SeasonCollection`, which end on
per-env limits (episodes finished, steps made), so the same holds segment by segment.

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


def act_per_env(agent: Any, state: Any, obs: jax.Array, key: jax.Array, steps: jax.Array):
    """Per seed: stochastic actions ``[E, A]`` for obs ``[E, ...]``, env ``e``'s drawn with
    ``fold_in(fold_in(key, e), steps[e])`` (module docstring)."""

    def one_env(o: jax.Array, e: jax.Array, t: jax.Array) -> jax.Array:
        env_key = jax.random.fold_in(jax.random.fold_in(key, e), t)
        action, extras = agent.act(state, o[None], env_key)
        return extras.get("stored_action", action)[0]

    return jax.vmap(one_env)(obs, jnp.arange(obs.shape[0]), steps)


class GoalTracker:
    """The desired goal of every sub-env's running episode: its initial observation
    (docs/protocol.md §10). :meth:`pair` builds the (state, goal) observations that
    goal-conditioned agents take."""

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
        self, states: Any, keys: jax.Array, steps: int, seed: int
    ) -> tuple[Transition, EpisodeStats]:
        """Resets the envs with ``seed`` and collects ``steps`` steps per env in lockstep
        (any gymnasium vector env).

        Args:
            states: agent states ``[S]``.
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
        return stack_rows(rows), stats

    def start_season(
        self, steps: int, seed: int, on_recv: Callable | None = None
    ) -> SeasonCollection:
        """Resets the envs (a pool) with ``seed`` for a season of ``steps`` steps per env,
        to be collected in segments (:class:`SeasonCollection`)."""
        return SeasonCollection(self, steps, seed, on_recv)

    def collect_ready_first(
        self, states: Any, keys: jax.Array, steps: int, seed: int, on_recv: Callable | None = None
    ) -> tuple[Transition, EpisodeStats]:
        """:meth:`collect` without lockstep: the whole season as one ready-first segment
        (``states`` stay fixed, as PPO and IPG need). Returns exactly :meth:`collect`'s rows
        and stats (module docstring)."""
        season = self.start_season(steps, seed, on_recv)
        season.run(states, keys, WHOLE_SEASON)
        return season.finish()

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


@dataclasses.dataclass(frozen=True)
class Segment:
    """How far a :class:`SeasonCollection` steps its envs before the learner may run: each
    env until it has finished ``episodes[i]`` more episodes of its own (``[S * E]``; None: no
    episode limit) and made at most ``steps`` more steps (None: no limit), always stopping at
    the season's ``T``. ``lockstep`` steps every env together (all results back before the
    next actions); otherwise each env is stepped again as soon as its result is back.
    Segments end on per-env limits, not on whichever env happens to be fastest, so which
    steps a segment holds never depends on timing."""

    episodes: np.ndarray | None = None
    steps: int | None = None
    lockstep: bool = False


WHOLE_SEASON = Segment()


class SeasonCollection:
    """One season of ``N = S * E`` env streams of ``T`` steps, collected in segments
    (:meth:`run`); the policy may change between segments (SAC's update bursts), never
    within one. Env ``e``'s action at its step ``t`` has its own key (module docstring), so a
    stream's rows depend only on its reset seed, its draws and the segments' policies, and
    ready-first and lockstep segments give the same rows.

    Made by :meth:`Collector.start_season`, which resets the envs with ``seed``.

    Args:
        collector: its env must be a pool (``EnvPool``/``InProcessPool``).
        steps: ``T``, the steps each env makes this season.
        on_recv: called after every batch of results with the env steps done so far (all
            envs), the episodes finished so far and their summed return (progress, and a
            place to raise on a stop signal).
    """

    def __init__(
        self, collector: Collector, steps: int, seed: int, on_recv: Callable | None = None
    ) -> None:
        env = self.env = collector.env
        n, space = env.num_envs, env.single_observation_space
        self.collector, self.num_seeds, self.goals = collector, collector.num_seeds, collector.goals
        self.steps, self.on_recv = steps, on_recv
        self.obs = np.zeros((n, *space.shape), space.dtype)  # each env's current obs
        self.goal = np.zeros_like(self.obs)  # its episode's desired goal (first obs)
        self.started = np.zeros(n, bool)  # its reset has come back
        self.in_flight = np.ones(n, bool)  # a command of it is running (the resets first)
        self.count = np.zeros(n, np.int64)  # steps recorded
        self.finished = np.zeros(n, np.int64)  # episodes it ended itself (not the season cut)
        self.action = np.zeros((n, *env.single_action_space.shape), np.float32)  # in flight
        pair = (2,) if self.goals else ()
        self.record_obs = np.zeros((n, steps, *pair, *space.shape), space.dtype)
        self.record_next = np.zeros_like(self.record_obs)
        self.record_action = np.zeros((n, steps, *self.action.shape[1:]), np.float32)
        self.flags = np.zeros((4, n, steps), np.float32)  # reward, terminated, truncated, ended
        self.running = np.zeros(n)  # return of each env's running episode
        self.episodes, self.return_sum = 0, 0.0  # finished episodes (progress only)
        self.taken = np.zeros(self.num_seeds, np.int64)  # rows per seed handed out by take_rows
        self._finished: tuple[Transition, EpisodeStats] | None = None
        env.send_reset(seed=seed)

    @property
    def done(self) -> bool:
        """Whether every env has made its ``T`` steps."""
        return bool(np.all(self.count == self.steps))

    def steps_by_seed(self) -> np.ndarray:
        """int ``[S]``, env steps made so far this season (summed over the seed's envs)."""
        return unflatten_seeds(self.count, self.num_seeds).sum(axis=1)

    def episodes_by_seed(self) -> np.ndarray:
        """int ``[S]``, episodes the envs ended so far this season (the cut ones excluded)."""
        return unflatten_seeds(self.finished, self.num_seeds).sum(axis=1)

    def run(self, states: Any, keys: jax.Array, segment: Segment) -> None:
        """Steps the envs with ``states`` (``[S]``) until ``segment``'s limits; returns when
        no step is in flight."""
        step_limit = np.full(len(self.count), self.steps)
        if segment.steps is not None:
            step_limit = np.minimum(step_limit, self.count + segment.steps)
        episode_limit = None if segment.episodes is None else self.finished + segment.episodes

        def owed(ids: Any) -> np.ndarray:
            ids = np.asarray(ids, np.int64)
            more = self.count[ids] < step_limit[ids]
            if episode_limit is not None:
                more &= self.finished[ids] < episode_limit[ids]
            return ids[more]

        self._send(states, keys, owed(np.flatnonzero(self.started & ~self.in_flight)))
        while self.env.pending:
            results = self.env.recv(self.env.pending if segment.lockstep else 1)
            self._send(states, keys, owed(self._record(*results)))
            if self.on_recv is not None:
                self.on_recv(int(self.count.sum()), self.episodes, self.return_sum)

    def _send(self, states: Any, keys: jax.Array, ready: np.ndarray) -> None:
        if not ready.size:
            return
        obs = np.stack([self.obs, self.goal], axis=1) if self.goals else self.obs
        policy_obs = unflatten_seeds(obs, self.num_seeds)
        env_steps = unflatten_seeds(self.count, self.num_seeds)
        actions = self.collector.act(states, policy_obs, keys, env_steps)
        actions = flatten_seeds(np.asarray(actions))
        self.action[ready] = actions[ready]
        self.in_flight[ready] = True
        self.env.send(self.collector.env_action(actions[ready]), ready)

    def _paired(self, obs: np.ndarray, i: int) -> np.ndarray:
        return np.stack([obs, self.goal[i]]) if self.goals else obs

    def _record(self, obs, reward, terminated, truncated, info, env_ids) -> np.ndarray:
        """Books one ``recv`` batch; returns its env ids."""
        next_obs = next_observations(obs, info)
        self.in_flight[env_ids] = False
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
                self.finished[i] += ended
                self._book_return(i, reward[k], ended)
                if not ended:
                    self.obs[i] = obs[k]
                    continue
            self.obs[i] = self.goal[i] = obs[k]  # a new episode starts: its goal
        return env_ids

    def _book_return(self, i: int, reward: float, ended: bool) -> None:
        """Env ``i``'s running return, and the finished episodes' count and summed return."""
        self.running[i] += reward
        if ended:
            self.episodes += 1
            self.return_sum += self.running[i]
            self.running[i] = 0.0

    def _fields(self) -> tuple[np.ndarray, ...]:
        """The records ``[N, T, ...]`` in ``Transition``'s field order."""
        reward, terminated, truncated, _ = self.flags
        return (self.record_obs, self.record_action, reward, self.record_next,
                terminated.astype(bool), truncated.astype(bool))  # fmt: skip

    def take_rows(self) -> list[Transition]:
        """Per seed, the rows ``Transition [T_s, E, ...]`` not taken yet that every env of the
        seed has made (steps ``[taken_s, min_e count)``): a seed's envs are at different
        steps after a ready-first segment, and a replay buffer adds rows of all its envs at
        once, so the leading envs' newest steps wait for the next take."""
        counts = unflatten_seeds(self.count, self.num_seeds).min(axis=1)
        fields = [unflatten_seeds(x, self.num_seeds) for x in self._fields()]
        rows = []
        for s, (start, stop) in enumerate(zip(self.taken, counts, strict=True)):
            rows.append(Transition(*(np.swapaxes(x[s, :, start:stop], 0, 1) for x in fields)))
        self.taken = counts
        return rows

    def finish(self) -> tuple[Transition, EpisodeStats]:
        """The season's rows ``Transition [S, T, E, ...]`` and its finished episodes (the
        cut-short last ones excluded), as :meth:`Collector.collect` returns them."""
        if not self.done:
            raise RuntimeError(f"the season is not collected: env steps {self.count.tolist()}")
        if self._finished is not None:
            return self._finished

        def seed_time_env(x: np.ndarray) -> np.ndarray:  # [N, T, ...] -> [S, T, E, ...]
            return np.swapaxes(unflatten_seeds(x, self.num_seeds), 1, 2)

        rows = Transition(*(seed_time_env(x) for x in self._fields()))
        ended = seed_time_env(self.flags[3].astype(bool))
        self._finished = rows, episode_stats(rows.reward, ended)
        return self._finished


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
