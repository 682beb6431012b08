"""PPO configuration (SPEC §4; defaults from the original code unless stated)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from jaxvis.agents.onpolicy import check_onpolicy_fields, check_onpolicy_network
from jaxvis.networks import NetworkConfig


def default_ppo_network() -> NetworkConfig:
    """Shared torso with a clipped-Gaussian actor and a V baseline (no Q critic)."""
    return NetworkConfig(heads=("actor", "baseline"), policy="clipped_gaussian")


@dataclass(frozen=True, kw_only=True)
class PPOConfig:
    """Static PPO hyperparameters; every number of SPEC §4 is a field."""

    network: NetworkConfig = dataclasses.field(default_factory=default_ppo_network)
    gamma: float = 0.993  # discount (original code; the paper table says 0.995)
    gae_lambda: float = 0.7  # GAE trace parameter (original)
    learning_rate: float = 2e-4  # Adam step of the actor and baseline losses (original)
    adam_eps: float = 1e-7  # Adam epsilon (Keras default, as the original)
    season_steps: int = 1024  # env steps per seed per season, T * E (original)
    num_epochs: int = 20  # passes over the season per update (original)
    num_minibatches: int = 8  # minibatches per epoch: 1024 / 8 = 128 (original batch 128)
    clip_epsilon: float = 0.2  # PPO clip range (original)
    entropy_coef: float = 0.0  # entropy bonus weight (original c2 = 0)
    per_dimension_ratio: bool = False  # one ratio per action dim (original) vs joint (standard)
    # True: no bootstrap through env time limits (original); the season-end cut always bootstraps
    time_limit_as_terminal: bool = False
    # One Adam step per minibatch on actor loss + baseline_coef * baseline loss, the torso run
    # once (Stable-Baselines3, CleanRL), instead of the original's actor step then baseline
    # step with an Adam each: about half the compute per minibatch (opt-in, not the spec).
    joint_step: bool = False
    baseline_coef: float = 0.5  # weight of the baseline loss in the joint step (SB3 vf_coef)
    # Which action the likelihood ratio is taken on: the raw Gaussian sample (SB3, CleanRL),
    # or the clipped env action under the unclipped density (the original; agents.onpolicy).
    likelihood: str = "raw_sample"
    # Stop the season's epochs after one whose mean approx KL exceeds this (SB3's target_kl);
    # None runs every epoch, as the original.
    target_kl: float | None = None

    def __post_init__(self) -> None:
        check_onpolicy_fields(self)
        check_onpolicy_network("PPOConfig", self.network, ("actor", "baseline"))

    @classmethod
    def paper_table(cls, **overrides: Any) -> PPOConfig:
        """The paper table's values (gamma 0.995, lr 0.002) instead of the code's."""
        return cls(**{"gamma": 0.995, "learning_rate": 0.002, **overrides})
