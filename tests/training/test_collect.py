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
from jaxvis.training.collect import Collector, act_per_env, episode_stats
from jaxvis.training.evaluation import deterministic_act, evaluate
from jaxvis.training.loop import agent_obs_space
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
    agent = make_ppo(PPOConfig(network=network, season_steps=STEPS * ENVS), obs_space,
                     pool.single_action_space)  # fmt: skip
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


@pytest.mark.parametrize("goals", [False, True])
def test_ready_first_validation_plays_the_lockstep_episodes(pool, goals):
    """The deterministic policy on envs that run out of step: each env plays its quota of
    the same episodes as in lockstep (7 episodes over 2 envs per seed: quotas 4 and 3)."""
    agent, states = agent_and_states(pool, goals)
    act = over_seeds(functools.partial(deterministic_act, agent))
    args = (pool, act, states, SEEDS, 7, 11, goals)
    lockstep, ready = evaluate(*args, ready_first=False), evaluate(*args, ready_first=True)
    np.testing.assert_array_equal(ready[0], lockstep[0])
    np.testing.assert_array_equal(ready[1], lockstep[1])
    assert np.all(lockstep[1] > 0)


def test_episode_stats_books_in_time_order():
    reward = np.zeros((1, 4, 2), np.float32)
    ended = np.zeros((1, 4, 2), bool)
    reward[0, 1, 1], ended[0, 1, 1] = 1.0, True  # env 1 ends after 2 steps with return 1
    ended[0, 2, 0] = True  # env 0 ends after 3 steps with return 0
    stats = episode_stats(reward, ended)
    assert stats.returns == [[1.0, 0.0]] and stats.lengths == [[2, 3]]
