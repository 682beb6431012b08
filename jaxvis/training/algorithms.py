"""The algorithm table: every algorithm the harness trains, and all it needs to know of one.

Adding an algorithm means adding its row to :data:`ALGORITHMS` (with its agent config,
agent factory and learner written elsewhere): the CLI's choices, the config's validation
and presets, the run builder, the metrics columns and the report read it from here (the
zoo's ``ALGOS``, acme's builders).
"""

from __future__ import annotations

import dataclasses
import functools
import operator
from collections.abc import Callable, Mapping
from typing import Any

from jaxvis.agents import IPGAgent, PPOAgent, SACAgent, make_ipg, make_ppo, make_sac
from jaxvis.agents.chance import ChanceAgent, RandomConfig, ZeroConfig, make_chance
from jaxvis.agents.ipg.config import IPGConfig
from jaxvis.agents.ppo.config import PPOConfig
from jaxvis.agents.sac.config import SACConfig
from jaxvis.training.learners import ChanceLearner, IPGLearner, PPOLearner, SACLearner


@dataclasses.dataclass(frozen=True, kw_only=True)
class Algorithm:
    """One row of :data:`ALGORITHMS`.

    Attributes:
        config_cls: the agent config class; ``config_cls()`` holds the original code's
            values and ``config_cls.paper_table()`` the paper table's.
        make_agent: ``make_agent(config, obs_space, action_space)`` -> the agent.
        agent_cls: the agent's class, whose ``metric_names`` are metrics.csv's update columns.
        learner: the host learner class (``jaxvis.training.learners``), built as
            ``learner(agent, seed_path, update_loop, her)``.
        her_batch: the agent config field of the replay batch HER relabels (``k + 1`` must
            divide it); None: the algorithm takes no HER.
        chance: a chance baseline (``jaxvis.agents.chance``): no network, nothing learned.
        on_policy: it learns from the season's rollout (PPO, IPG).
        original: ``--preset original``'s agent switches: the authors' code paths, bugs
            included, that jaxvis corrects by default (docs/protocol.md §16).
        original_sampled_validation: the HER settings (False: without, True: with) under
            which the original validated the sampled policy, not its mean.
    """

    config_cls: type
    make_agent: Callable[..., Any]
    agent_cls: type
    learner: type
    her_batch: str | None = None
    chance: bool = False
    on_policy: bool = False
    original: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    original_sampled_validation: tuple[bool, ...] = ()

    @property
    def supports_her(self) -> bool:
        """Whether HER can relabel the algorithm's replay batches."""
        return self.her_batch is not None


_ORIGINAL_LIKELIHOOD = {"likelihood": "clipped_action", "per_dimension_ratio": True,
                        "time_limit_as_terminal": True}  # fmt: skip

ALGORITHMS: dict[str, Algorithm] = {
    "sac": Algorithm(
        config_cls=SACConfig, make_agent=make_sac, agent_cls=SACAgent, learner=SACLearner,
        her_batch="batch_size", original={"actor_trains_torso": True},
        original_sampled_validation=(False, True),
    ),
    "ppo": Algorithm(
        config_cls=PPOConfig, make_agent=make_ppo, agent_cls=PPOAgent, learner=PPOLearner,
        on_policy=True, original=_ORIGINAL_LIKELIHOOD,
    ),
    "ipg": Algorithm(
        config_cls=IPGConfig, make_agent=make_ipg, agent_cls=IPGAgent, learner=IPGLearner,
        her_batch="replay_batch_size", on_policy=True,
        original={**_ORIGINAL_LIKELIHOOD, "off_policy_scale": "original", "target_keep": 0.0,
                  "dpg_through_critic_state": True, "baseline_broadcast": True,
                  "critic_broadcast": True},
        original_sampled_validation=(False,),
    ),
    # Chance baselines: the same harness with uniform or zero actions.
    "random": Algorithm(
        config_cls=RandomConfig, make_agent=make_chance, agent_cls=ChanceAgent,
        learner=ChanceLearner, chance=True,
    ),
    "zero": Algorithm(
        config_cls=ZeroConfig, make_agent=make_chance, agent_cls=ChanceAgent,
        learner=ChanceLearner, chance=True,
    ),
}  # fmt: skip

# Views of the table, for the code that wants one column of it.
ALGOS = tuple(ALGORITHMS)
CHANCE_ALGOS = tuple(name for name, a in ALGORITHMS.items() if a.chance)
AGENT_CONFIGS: dict[str, type] = {name: a.config_cls for name, a in ALGORITHMS.items()}
# The type of ``RunConfig.agent``: the union of the agent config classes.
AgentConfig = functools.reduce(operator.or_, AGENT_CONFIGS.values())
