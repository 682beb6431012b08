"""Agents (SAC, PPO, IPG) as static bundles of pure functions over array-only states."""

from jaxvis.agents.base import (
    Agent,
    gradient_step,
    make_loss_optimizer,
    polyak_update,
    prefixed,
    trained_labels,
)
from jaxvis.agents.ipg import IPGAgent, IPGBatch, IPGConfig, IPGState, make_ipg
from jaxvis.agents.ppo import PPOAgent, PPOConfig, PPOState, make_ppo
from jaxvis.agents.sac import SACAgent, SACConfig, SACState, make_sac, updates_due

__all__ = [
    "Agent",
    "IPGAgent",
    "IPGBatch",
    "IPGConfig",
    "IPGState",
    "PPOAgent",
    "PPOConfig",
    "PPOState",
    "SACAgent",
    "SACConfig",
    "SACState",
    "gradient_step",
    "make_ipg",
    "make_loss_optimizer",
    "make_ppo",
    "make_sac",
    "polyak_update",
    "prefixed",
    "trained_labels",
    "updates_due",
]
