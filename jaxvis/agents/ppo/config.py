"""PPO configuration: the on-policy fields of ``OnPolicyConfig`` (defaults from the original
code unless stated) with PPO's network, a clipped-Gaussian actor and a V baseline."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from jaxvis.agents.onpolicy import OnPolicyConfig
from jaxvis.networks import NetworkConfig


def default_ppo_network() -> NetworkConfig:
    """Shared torso with a clipped-Gaussian actor and a V baseline (no Q critic)."""
    return NetworkConfig(heads=("actor", "baseline"), policy="clipped_gaussian")


@dataclass(frozen=True, kw_only=True)
class PPOConfig(OnPolicyConfig):
    """Static PPO hyperparameters; every number of the update is a field (``OnPolicyConfig``)."""

    required_heads = ("actor", "baseline")

    network: NetworkConfig = dataclasses.field(default_factory=default_ppo_network)
