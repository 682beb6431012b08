"""Proximal policy optimisation (Schulman et al. 2017) on the shared feature network."""

from jaxvis.agents.ppo.agent import PPOAgent, PPOState, make_ppo, ppo_actor_loss
from jaxvis.agents.ppo.config import PPOConfig

__all__ = ["PPOAgent", "PPOConfig", "PPOState", "make_ppo", "ppo_actor_loss"]
