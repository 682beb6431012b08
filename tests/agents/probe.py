"""A minimal host loop on the cheap ImageReach task, for the agents' learning tests.

Not the training harness (that is ``jaxvis/training``): just enough to collect time-major
rollouts and to score a deterministic policy; and the tree comparison the agents' tests share.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import jax
import numpy as np

from jaxvis.agents import IPGConfig
from jaxvis.envs.vector import make_vector_env, next_observations
from jaxvis.networks import NetworkConfig
from jaxvis.types import Transition

REACH = "jaxvis/ImageReach-v0"
# The learning tests train at this step size (more successes early) and score the policy on
# the default task (step 0.15).
TRAIN_STEP_SIZE = 0.3


def reach_ipg_config(num_envs: int, steps: int, epochs: int, replay_batch: int, **network):
    """The IPG settings that learn ImageReach in about a minute: small widths, gamma 0.9,
    seasons of ``num_envs * steps`` in 4 minibatches; ``network`` overrides NetworkConfig
    fields."""
    assert num_envs * steps % 4 == 0, "the season must split into 4 equal minibatches"
    widths = dict(
        num_q=1,
        conv_filters=(8, 8, 8),
        torso_hidden=(32, 32),
        actor_hidden=(32,),
        value_hidden=(32,),
        q_state_hidden=(16,),
        q_action_hidden=(16,),
        q_hidden=(32,),
        log_std_init=-0.5,
    )
    return IPGConfig(
        network=NetworkConfig(**{**widths, **network}),
        num_epochs=epochs,
        num_minibatches=4,
        replay_batch_size=replay_batch,
        learning_rate=1e-3,
        gamma=0.9,
        gae_lambda=0.9,
        # The default's one-season target lag (IPGConfig.target_keep) at `epochs` critic steps.
        target_keep=round(math.exp(-1.0 / epochs), 2),
    )


def reach_sac_network() -> NetworkConfig:
    """The SAC networks of the ImageReach learning tests (``benchmarks/critic_probe.py``
    measures their critic too): small widths, tanh-Gaussian actor at log-std -1."""
    return NetworkConfig(
        policy="tanh_gaussian",
        heads=("actor", "critic"),
        conv_filters=(8, 8, 8),
        torso_hidden=(64, 32),
        actor_hidden=(32,),
        q_state_hidden=(32,),
        q_action_hidden=(16,),
        q_hidden=(32,),
        log_std_init=-1.0,
    )


def leaves_differ(a, b) -> bool:
    """Whether any leaf of two same-structure trees differs."""
    pairs = zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)
    return not all(bool(np.all(np.asarray(x) == np.asarray(y))) for x, y in pairs)


def make_reach_env(num_envs: int, env_kwargs: dict | None = None):
    """``num_envs`` ImageReach copies in-process (a ``SyncVectorEnv``)."""
    return make_vector_env(REACH, 1, num_envs, workers=1, env_kwargs=env_kwargs)


class Collector:
    """Steps a vector env with a jitted ``act`` and returns ``Transition [T, E]`` rollouts."""

    def __init__(self, env, act: Callable, seed: int) -> None:
        self.env, self.act = env, jax.jit(act, static_argnames="deterministic")
        self.obs, _ = env.reset(seed=seed)
        self.returns = np.zeros(env.num_envs)
        self.finished: list[float] = []  # returns of finished episodes, in order

    def collect(self, state, key: jax.Array, steps: int) -> tuple[Transition, jax.Array]:
        rows = []
        for _ in range(steps):
            key, act_key = jax.random.split(key)
            env_action, extras = self.act(state, self.obs, act_key)
            # What the harness stores (jaxvis.training.collect): PPO/IPG's raw sample.
            action = np.asarray(extras.get("stored_action", env_action))
            obs, reward, terminated, truncated, info = self.env.step(np.asarray(env_action))
            next_obs = next_observations(obs, info)
            reward = reward.astype(np.float32)
            rows.append(Transition(self.obs, action, reward, next_obs, terminated, truncated))
            self._count(reward, terminated | truncated)
            self.obs = obs
        return Transition(*(np.stack(field) for field in zip(*rows, strict=True))), key

    def _count(self, reward: np.ndarray, done: np.ndarray) -> None:
        self.returns += reward
        for i in np.flatnonzero(done):
            self.finished.append(float(self.returns[i]))
            self.returns[i] = 0.0


def success_rate(agent, state, episodes: int = 50, seed: int = 10_000, num_envs: int = 10) -> float:
    """Fraction of ``episodes`` the deterministic policy reaches the target (reward 1)."""
    env = make_reach_env(num_envs)
    act = jax.jit(agent.act, static_argnames="deterministic")
    obs, _ = env.reset(seed=seed)
    returns, outcomes, key = np.zeros(num_envs), [], jax.random.key(0)
    while len(outcomes) < episodes:
        action, _ = act(state, obs, key, deterministic=True)
        obs, reward, terminated, truncated, _ = env.step(np.asarray(action))
        returns += reward
        for i in np.flatnonzero(terminated | truncated):
            outcomes.append(returns[i] >= 1.0)
            returns[i] = 0.0
    env.close()
    return float(np.mean(outcomes[:episodes]))
