"""Agents (SAC, PPO, IPG) as static bundles of pure functions over array-only states."""

from jaxvis.agents.base import (
    Agent,
    gradient_step,
    make_loss_optimizer,
    polyak_update,
    prefixed,
    trained_labels,
)

__all__ = [
    "Agent",
    "gradient_step",
    "make_loss_optimizer",
    "polyak_update",
    "prefixed",
    "trained_labels",
]
