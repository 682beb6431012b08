"""Ready-first collection returns exactly the lockstep rows and episode stats, with and without
HER goal pairs, although the envs run at different speeds and out of step."""

from __future__ import annotations

import functools
import time

import gymnasium
import jax
import numpy as np
import pytest

from jaxvis.agents import PPOConfig, make_ppo
from jaxvis.envs.vector import make_vector_env
from jaxvis.networks import NetworkConfig
from jaxvis.training.build import agent_obs_space
from jaxvis.training.collect import Collector, Segment, act_per_env, episode_stats
from jaxvis.training.evaluation import deterministic_act, evaluate, sampled_policy
from jaxvis.training.seeds import over_seeds

SEEDS, ENVS, STEPS = 2, 2, 24


class UnevenSteps(gymnasium.Wrapper):
    """Sleeps 0-6 ms per step, varying with the observation, so envs finish out of order; and
    refuses actions outside the action space (the collector must clip what it stores)."""

    def step(self, action):
        if not self.action_space.contains(np.asarray(action, np.float32)):
            raise ValueError(f"the env got {action}, outside {self.action_space}")
        result = self.env.step(action)
        time.sleep(int(result[0].sum()) % 7 / 1000)
        return result


@pytest.fixture(scope="module")
def pool():
    env = make_vector_env(
        "jaxvis/ImageReach-v0", SEEDS, ENVS, workers=SEEDS * ENVS, wrappers=(UnevenSteps,)
    )
    yield env
    env.close()


def agent_and_states(pool, goals: bool):
    """A tiny PPO agent for the pool's spaces and its states for SEEDS seeds."""
    network = NetworkConfig(
        heads=("actor", "baseline"),
        conv_filters=(4, 4),
        torso_hidden=(8,),
        actor_hidden=(8,),
        value_hidden=(8,),
        goal_conditioned=goals,
    )
    obs_space = agent_obs_space(pool.single_observation_space, goals)
    agent = make_ppo(PPOConfig(network=network), obs_space, pool.single_action_space)
    return agent, over_seeds(agent.init)(jax.random.split(jax.random.key(0), SEEDS))


def collector_pair(pool, goals: bool) -> tuple[Collector, object]:
    agent, states = agent_and_states(pool, goals)
    act = over_seeds(functools.partial(act_per_env, agent))
    return Collector(pool, act, SEEDS, goals=goals), states


@pytest.mark.parametrize("goals", [False, True])
def test_ready_first_rows_equal_lockstep_rows(pool, goals):
    collector, states = collector_pair(pool, goals)
    assert collector.can_run_ready_first
    keys = jax.random.split(jax.random.key(1), SEEDS)
    lockstep, lock_stats = collector.collect(states, keys, STEPS, seed=5)
    progress: list[int] = []
    ready, ready_stats = collector.collect_ready_first(
        states, keys, STEPS, 5, lambda done, *_: progress.append(done)
    )
    for name, want, got in zip(lockstep._fields, lockstep, ready, strict=True):
        assert got.dtype == want.dtype, name
        np.testing.assert_array_equal(got, want, err_msg=name)
    assert lockstep.obs.shape[:3] == (SEEDS, STEPS, ENVS)
    assert lock_stats == ready_stats and sum(lock_stats.count()) > 0
    # Out of step: some batch of results came back with the envs at different step counts.
    assert progress[-1] == STEPS * SEEDS * ENVS
    assert any(done % (SEEDS * ENVS) for done in progress)
    assert (lockstep.truncated[:, -1] | lockstep.terminated[:, -1]).all()  # the season cut
    # PPO stores its raw Gaussian samples (sigma 1: a third past the bound); the env got
    # them clipped (UnevenSteps refuses anything else).
    assert np.abs(lockstep.action).max() > 1.0


@pytest.mark.parametrize("goals, mode", [(False, "deterministic"), (True, "deterministic"),
                                         (True, "sampled")])  # fmt: skip
def test_ready_first_validation_plays_the_lockstep_episodes(pool, goals, mode):
    """The deterministic or the sampled policy on envs that run out of step: each env plays
    its quota of the same episodes as in lockstep (7 episodes over 2 envs per seed: quotas 4
    and 3); a sampled action depends on the env and its step alone, so it replays too."""
    agent, states = agent_and_states(pool, goals)
    act = over_seeds(functools.partial(deterministic_act, agent))
    if mode == "sampled":
        keys = jax.random.split(jax.random.key(5), SEEDS)
        sample = over_seeds(functools.partial(act_per_env, agent))
        act = sampled_policy(sample, keys, pool.single_action_space)
    args = (pool, act, states, SEEDS, 7, 11, goals)
    lockstep, ready = evaluate(*args, ready_first=False), evaluate(*args, ready_first=True)
    np.testing.assert_array_equal(ready[0], lockstep[0])
    np.testing.assert_array_equal(ready[1], lockstep[1])
    assert np.all(lockstep[1] > 0)
    if mode == "sampled":  # the samples, not the mean: other episodes than the mean plays
        mean = over_seeds(functools.partial(deterministic_act, agent))
        assert not np.array_equal(evaluate(pool, mean, states, SEEDS, 7, 11, goals)[1],
                                  lockstep[1])  # fmt: skip


class _Stop(Exception):
    pass


@pytest.mark.parametrize("ready_first", [False, True], ids=["lockstep", "ready-first"])
def test_validation_checks_for_a_stop_after_every_env_result(pool, ready_first):
    """The trainer's stop check runs inside validation too (a signal need not wait for 50
    Kuka episodes): the first check that raises ends it."""
    agent, states = agent_and_states(pool, False)
    act = over_seeds(functools.partial(deterministic_act, agent))
    calls = []
    evaluate(pool, act, states, SEEDS, 4, 11, ready_first=ready_first,
             on_recv=lambda: calls.append(1))  # fmt: skip
    # At least one result per env step of the episodes played (20 steps at most each).
    assert len(calls) >= 4 * SEEDS if ready_first else len(calls) >= 2

    def stop_at_third():
        calls.append(1)
        if len(calls) == 3:
            raise _Stop

    calls.clear()
    with pytest.raises(_Stop):
        evaluate(pool, act, states, SEEDS, 4, 11, ready_first=ready_first,
                 on_recv=stop_at_third)  # fmt: skip
    assert len(calls) == 3
    while pool.pending:  # the steps sent before the stop, so the next test gets a quiet pool
        pool.recv()


def test_episode_stats_books_in_time_order():
    reward = np.zeros((1, 4, 2), np.float32)
    ended = np.zeros((1, 4, 2), bool)
    reward[0, 1, 1], ended[0, 1, 1] = 1.0, True  # env 1 ends after 2 steps with return 1
    ended[0, 2, 0] = True  # env 0 ends after 3 steps with return 0
    stats = episode_stats(reward, ended)
    assert stats.returns == [[1.0, 0.0]] and stats.lengths == [[2, 3]]


def _season_in_segments(collector, versions, keys, lockstep: bool):
    """A season collected in segments of at most 1 finished episode and 7 steps per env,
    acting with the next of ``versions`` (agent states ``[S]``) in each segment."""
    season = collector.start_season(STEPS, 5)
    taken, segments = [], 0
    while not season.done:
        before, finished = season.count.copy(), season.finished.copy()
        segment = Segment(episodes=np.ones(SEEDS * ENVS, int), steps=7, lockstep=lockstep)
        season.run(versions[segments % len(versions)], keys, segment)
        # Each env stopped at its own limit: one more episode, 7 more steps or the season end.
        moved, ended = season.count - before, season.finished - finished
        assert np.all((ended == 1) | (moved == 7) | (season.count == STEPS)), (moved, ended)
        assert np.all(ended <= 1) and not season.env.pending
        taken.append(season.take_rows())
        segments += 1
    rows, stats = season.finish()
    return rows, stats, taken, segments


def test_segments_with_a_changing_policy_give_the_same_rows_ready_first_and_in_lockstep(pool):
    """The policy changes between segments (as SAC's bursts change it): ready-first and
    lockstep segments still give the same rows; the rows handed out segment by segment add up
    to the season's, each seed's only as far as all its envs have come."""
    collector, _ = collector_pair(pool, False)
    agent, _ = agent_and_states(pool, False)
    versions = [over_seeds(agent.init)(jax.random.split(jax.random.key(v), SEEDS)) for v in (3, 4)]
    keys = jax.random.split(jax.random.key(1), SEEDS)
    ready = _season_in_segments(collector, versions, keys, lockstep=False)
    lockstep = _season_in_segments(collector, versions, keys, lockstep=True)
    assert ready[3] == lockstep[3] >= 4  # at least 24 / 7 segments
    for name, want, got in zip(lockstep[0]._fields, lockstep[0], ready[0], strict=True):
        np.testing.assert_array_equal(got, want, err_msg=name)
    assert ready[1] == lockstep[1]
    # Another policy in the first segment changes the rows: the segments' policies are used.
    other = _season_in_segments(collector, versions[::-1], keys, lockstep=False)
    assert not np.array_equal(other[0].action, ready[0].action)
    for s in range(SEEDS):
        for name, whole in zip(ready[0]._fields, ready[0], strict=True):
            parts = [getattr(take[s], name) for take in ready[2]]
            np.testing.assert_array_equal(np.concatenate(parts), whole[s], err_msg=name)
