"""Interpolated policy gradient (Gu et al. 2017): PPO's clipped term plus an off-policy DPG
term through a TD(0) Q critic, on the shared feature network."""

from jaxvis.agents.ipg.agent import (
    IPGAgent,
    IPGBatch,
    IPGState,
    ipg_critic_loss,
    ipg_policy_loss,
    make_ipg,
)
from jaxvis.agents.ipg.config import IPGConfig

__all__ = [
    "IPGAgent",
    "IPGBatch",
    "IPGConfig",
    "IPGState",
    "ipg_critic_loss",
    "ipg_policy_loss",
    "make_ipg",
]
