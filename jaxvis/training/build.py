"""A run built from its ``RunConfig`` and the env's spaces: the HER config, the agent, its
learner and the seed-stacked learner state. The one place that does it, used by the trainer
(``jaxvis.training.loop``), ``experiments/visualize.py`` and the benchmarks.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np

from jaxvis.replay.her import HERConfig, success_init
from jaxvis.training.algorithms import ALGORITHMS
from jaxvis.training.config import RunConfig
from jaxvis.training.learners import LearnerState
from jaxvis.training.seeds import over_seeds
from jaxvis.types import Transition

# Views of the algorithm table (``jaxvis.training.algorithms``): the agent factories and
# the agent classes.
MAKERS = {name: a.make_agent for name, a in ALGORITHMS.items()}
AGENTS = {name: a.agent_cls for name, a in ALGORITHMS.items()}


@dataclasses.dataclass(frozen=True)
class Run:
    """The pieces of a run (:func:`build_run`).

    Attributes:
        config: the run config.
        her: the HER config, or None without HER (``config.her``).
        agent: the agent, for (state, goal) pairs of observations with HER.
        learner: the agent's learner (``jaxvis.training.learners``).
        example: one zero transition of the env's plain spaces (the buffers' shapes).
    """

    config: RunConfig
    her: HERConfig | None
    agent: Any
    learner: Any
    example: Transition

    def initial_state(self) -> LearnerState:
        """The fresh seed-stacked ``[S]`` learner state: agent states from the run's seed,
        empty replay buffers (and HER success stores), and the learner keys."""
        cfg = self.config
        keys = jax.random.split(jax.random.key(cfg.seed), 2 * cfg.seeds)
        agent_state = over_seeds(self.agent.init, cfg.seed_path)(keys[: cfg.seeds])
        buffer = jax.vmap(lambda _: self.learner.init_buffer(self.example, cfg.envs_per_seed))(
            np.arange(cfg.seeds)
        )
        success = {}
        if self.her is not None:
            store = success_init(self.example.obs.shape, self.her.success_capacity)
            success = jax.tree.map(lambda x: jnp.stack([x] * cfg.seeds), store)
        return LearnerState(
            agent=agent_state, buffer=buffer, success=success, key=keys[cfg.seeds :]
        )

    def state_shape(self) -> LearnerState:
        """Shapes and dtypes of :meth:`initial_state`, the target a checkpoint restores into."""
        return jax.eval_shape(self.initial_state)


def build_run(
    config: RunConfig, obs_space: gymnasium.spaces.Box, action_space: gymnasium.spaces.Box
) -> Run:
    """The run of ``config`` on an env with one sub-env's ``obs_space`` and ``action_space``."""
    her = config.her
    algorithm = ALGORITHMS[config.algo]
    agent_space = agent_obs_space(obs_space, her is not None)
    agent = algorithm.make_agent(config.agent, agent_space, action_space)
    learner = algorithm.learner(agent, config.seed_path, config.update_loop, her)
    return Run(config, her, agent, learner, example_transition(obs_space, action_space))


def agent_obs_space(space: gymnasium.spaces.Box, goals: bool) -> gymnasium.spaces.Box:
    """The env's observation space, or (state, goal) pairs of it for HER."""
    if not goals:
        return space
    low, high = (np.stack([bound] * 2) for bound in (space.low, space.high))
    return gymnasium.spaces.Box(low, high, (2, *space.shape), space.dtype)


def example_transition(
    obs_space: gymnasium.spaces.Box, action_space: gymnasium.spaces.Box
) -> Transition:
    """One zero transition of one env's spaces (shapes and dtypes for the buffers)."""
    obs = np.zeros(obs_space.shape, obs_space.dtype)
    action = np.zeros(action_space.shape, np.float32)
    return Transition(obs, action, np.float32(0), obs, np.bool_(False), np.bool_(False))
