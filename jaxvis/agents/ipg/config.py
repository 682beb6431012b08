"""IPG configuration (Gu et al. 2017): the on-policy fields of ``OnPolicyConfig`` (defaults
from the original code unless stated), IPG's network and its off-policy fields."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from jaxvis.agents.onpolicy import OnPolicyConfig
from jaxvis.networks import NetworkConfig
from jaxvis.validation import check_bool, check_choice, check_field, is_int, is_real

OFF_POLICY_SCALES = ("correct", "original")


def default_ipg_network() -> NetworkConfig:
    """Shared torso with a clipped-Gaussian actor, one Q critic and a V baseline."""
    return NetworkConfig(heads=("actor", "critic", "baseline"), policy="clipped_gaussian", num_q=1)


@dataclass(frozen=True, kw_only=True)
class IPGConfig(OnPolicyConfig):
    """Static IPG hyperparameters; every number of the update is a field (``OnPolicyConfig``
    has the on-policy ones)."""

    required_heads = ("actor", "critic", "baseline")

    network: NetworkConfig = dataclasses.field(default_factory=default_ipg_network)
    nu: float = 0.2  # interpolation weight of the off-policy DPG term (original, Gu et al.)
    control_variate: bool = False  # learning signal A - A_w, off-policy weight 1 (original off)
    off_policy_scale: str = "correct"  # 'original' divides the weight by the replay batch
    dpg_through_critic_state: bool = False  # DPG also trains torso via Q's input (original)
    # The original's critic loss broadcast [128] rewards against [128, 1] values: each Q is
    # regressed on the batch-mean reward plus its own bootstrap (losses.value.
    # broadcast_td_loss), so no transition's reward reaches its own Q.
    critic_broadcast: bool = False
    replay_batch_size: int = 128  # replay transitions per epoch (original batch 128)
    replay_capacity: int = 20_000  # replay buffer size, used by the host loop (original)
    # Polyak keep-fraction of the target torso/actor/critic per critic step (one an epoch):
    # keep ** num_epochs = 0.36 of the old target is left after a season, a time constant of
    # one season (exp(-1 / num_epochs) gives that lag for other epoch counts); the paper's
    # tau = 0.995 (docs/protocol.md §8) left 0.90, a lag of about 10 seasons. Chosen on the
    # probe task (README: 0.995 scored 0.29 on average over 4 seeds, the one-season lag 0.52
    # over 2, no lag 0.48 over 4). The original had no target network; the closest setting
    # is 0 (the online net after each step).
    target_keep: float = 0.95

    def __post_init__(self) -> None:
        super().__post_init__()
        check_field("IPGConfig", "network.num_q", self.network.num_q, self.network.num_q == 1, "1")
        for name in ("nu", "target_keep"):
            value = getattr(self, name)
            ok = is_real(value) and 0.0 <= value <= 1.0
            check_field("IPGConfig", name, value, ok, "a float in [0, 1]")
        for name in ("control_variate", "dpg_through_critic_state", "critic_broadcast"):
            check_bool("IPGConfig", name, getattr(self, name))
        check_choice("IPGConfig", "off_policy_scale", self.off_policy_scale, OFF_POLICY_SCALES)
        for name in ("replay_batch_size", "replay_capacity"):
            value = getattr(self, name)
            check_field("IPGConfig", name, value, is_int(value) and value >= 1, "an int >= 1")

    @property
    def off_policy_weight(self) -> float:
        """``b`` of Gu et al. 2017 Alg. 1: ``nu`` (1 with the control variate), divided by
        the replay batch size with ``off_policy_scale='original'`` (0.2 / 128 there)."""
        weight = 1.0 if self.control_variate else self.nu
        if self.off_policy_scale == "original":
            weight /= self.replay_batch_size
        return weight
