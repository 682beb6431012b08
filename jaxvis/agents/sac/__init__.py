"""Soft actor-critic: config, agent factory and the host-side update schedule."""

from jaxvis.agents.sac.agent import SACAgent, SACState, make_sac
from jaxvis.agents.sac.config import SACConfig
from jaxvis.agents.sac.schedule import owed_updates, updates_due

__all__ = ["SACAgent", "SACConfig", "SACState", "make_sac", "owed_updates", "updates_due"]
