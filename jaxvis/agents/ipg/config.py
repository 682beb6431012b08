"""IPG configuration (SPEC §4, Gu et al. 2017; defaults from the original code unless stated)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from jaxvis.agents.onpolicy import check_field, check_onpolicy_fields, check_onpolicy_network
from jaxvis.networks import NetworkConfig

OFF_POLICY_SCALES = ("correct", "original")


def default_ipg_network() -> NetworkConfig:
    """Shared torso with a clipped-Gaussian actor, one Q critic and a V baseline."""
    return NetworkConfig(heads=("actor", "critic", "baseline"), policy="clipped_gaussian", num_q=1)


@dataclass(frozen=True, kw_only=True)
class IPGConfig:
    """Static IPG hyperparameters; every number of SPEC §4 is a field."""

    network: NetworkConfig = dataclasses.field(default_factory=default_ipg_network)
    gamma: float = 0.993  # discount (original code; the paper table says 0.995)
    gae_lambda: float = 0.7  # GAE trace parameter (original)
    learning_rate: float = 2e-4  # Adam step of the actor, baseline and critic losses (original)
    adam_eps: float = 1e-7  # Adam epsilon (Keras default, as the original)
    season_steps: int = 1024  # env steps per seed per season, T * E (original)
    num_epochs: int = 20  # epochs per season; each uses one replay batch (original)
    num_minibatches: int = 8  # on-policy minibatches per epoch: 1024 / 8 = 128 (original)
    clip_epsilon: float = 0.2  # clip range of the on-policy PPO term (original)
    entropy_coef: float = 0.0  # entropy bonus weight in the actor loss (original: none)
    per_dimension_ratio: bool = False  # one ratio per action dim (original) vs joint (standard)
    # True: no GAE bootstrap through env time limits (original); the season-end cut bootstraps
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
    nu: float = 0.2  # interpolation weight of the off-policy DPG term (original, Gu et al.)
    control_variate: bool = False  # learning signal A - A_w, off-policy weight 1 (original off)
    off_policy_scale: str = "correct"  # 'original' divides the weight by the replay batch
    dpg_through_critic_state: bool = False  # DPG also trains torso via Q's input (original)
    replay_batch_size: int = 128  # replay transitions per epoch (original batch 128)
    replay_capacity: int = 20_000  # replay buffer size, used by the host loop (original)
    # Polyak keep-fraction of the target torso/actor/critic per critic step (one an epoch):
    # keep ** num_epochs = 0.36 of the old target is left after a season, a time constant of
    # one season (exp(-1 / num_epochs) gives that lag for other epoch counts); SPEC's 0.995
    # left 0.90, a lag of about 10 seasons. Chosen on the probe task (README: 0.995 scored
    # 0.29 on average over 4 seeds, the one-season lag 0.52 over 2, no lag 0.48 over 4). The
    # original had no target network; the closest setting is 0 (the online net after each step).
    target_keep: float = 0.95

    def __post_init__(self) -> None:
        check_onpolicy_fields(self)
        check_onpolicy_network("IPGConfig", self.network, ("actor", "critic", "baseline"))
        check_field("IPGConfig", "network.num_q", self.network.num_q, self.network.num_q == 1, "1")
        for name in ("nu", "target_keep"):
            value = getattr(self, name)
            check_field("IPGConfig", name, value, 0.0 <= value <= 1.0, "a float in [0, 1]")
        check_field(
            "IPGConfig",
            "off_policy_scale",
            self.off_policy_scale,
            self.off_policy_scale in OFF_POLICY_SCALES,
            f"one of {OFF_POLICY_SCALES}",
        )
        for name in ("replay_batch_size", "replay_capacity"):
            value = getattr(self, name)
            ok = isinstance(value, int) and not isinstance(value, bool) and value >= 1
            check_field("IPGConfig", name, value, ok, "an int >= 1")

    @property
    def off_policy_weight(self) -> float:
        """``b`` of Gu et al. 2017 Alg. 1: ``nu`` (1 with the control variate), divided by
        the replay batch size with ``off_policy_scale='original'`` (0.2 / 128 there)."""
        weight = 1.0 if self.control_variate else self.nu
        if self.off_policy_scale == "original":
            weight /= self.replay_batch_size
        return weight

    @classmethod
    def paper_table(cls, **overrides: Any) -> IPGConfig:
        """The paper table's values (gamma 0.995, lr 0.002) instead of the code's."""
        return cls(**{"gamma": 0.995, "learning_rate": 0.002, **overrides})
