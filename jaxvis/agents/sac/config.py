"""SAC hyperparameters: defaults are the original code's, ``paper_table`` the paper's."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from jaxvis.agents.base import check_gamma
from jaxvis.losses.temperature import default_target_entropy
from jaxvis.networks import NetworkConfig
from jaxvis.validation import check_bool, check_choice, check_field, check_int, is_real, reject

SCHEDULES = ("episodes", "ratio")


def default_sac_network() -> NetworkConfig:
    """The original's networks with SAC's policy: tanh-Gaussian actor and twin Q, no baseline."""
    return NetworkConfig(policy="tanh_gaussian", heads=("actor", "critic"), num_q=2)


def _fail(name: str, value: Any, allowed: str) -> None:
    reject("SACConfig", name, value, allowed)


def _check_network(network: Any) -> None:
    """SAC needs the tanh-Gaussian actor and exactly two Q critics."""
    if not isinstance(network, NetworkConfig):
        _fail("network", network, "a NetworkConfig")
    if network.policy != "tanh_gaussian":
        _fail("network.policy", network.policy, "'tanh_gaussian' (reparameterised SAC actor)")
    if set(network.heads) != {"actor", "critic"}:
        _fail("network.heads", network.heads, "('actor', 'critic') (SAC has no V baseline)")
    if network.num_q != 2:
        _fail("network.num_q", network.num_q, "2 (twin Q with the min over both targets)")
    if network.resolved_norm == "batch":
        _fail("network.norm", network.norm, "'auto', 'affine' or 'none' (no running stats)")


@dataclass(frozen=True, kw_only=True)
class SACConfig:
    """Static SAC settings; every number of the update is a field."""

    # Feature torso + tanh-Gaussian actor + twin Q heads, sharing one torso.
    network: NetworkConfig = dataclasses.field(default_factory=default_sac_network)
    gamma: float = 0.993  # discount; the original code (the paper table says 0.995)
    learning_rate: float = 2e-4  # Adam step size of every loss; code (paper table: 0.002)
    adam_eps: float = 1e-7  # Adam epsilon; Keras' default, as the original
    batch_size: int = 128  # replay minibatch per gradient step; original
    replay_capacity: int = 20000  # replay buffer slots; original
    polyak_keep: float = 0.995  # target <- keep * target + (1 - keep) * online; original tau
    initial_alpha: float = 0.2  # temperature at init (fixed value when learn_alpha=False)
    # Learn log_alpha (docs/protocol.md §9); False keeps alpha at initial_alpha.
    learn_alpha: bool = True
    # Entropy target of the alpha loss; None means -action_dim (docs/protocol.md §9,
    # Haarnoja et al. 2018b).
    target_entropy: float | None = None
    # Whether the actor loss also trains the shared torso. False (default) detaches the
    # features for the actor, the usual image-SAC practice (SAC-AE, DrQ): the torso is shaped
    # by the critic loss only. True reproduces the original, where every loss moved it.
    actor_trains_torso: bool = False
    # Update schedule (schedule.updates_due): 'episodes' = the original's `gradient_steps`
    # steps after every `episodes_per_update` finished episodes; 'ratio' = `updates_per_step`
    # gradient steps per env step.
    schedule: str = "episodes"
    episodes_per_update: int = 20  # original run(train_freq=20)
    gradient_steps: int = 20  # original train(): 20 gradient steps per call
    updates_per_step: float = 1.0  # 'ratio' schedule: gradient steps per env step
    # Env steps (all envs together) before the first update. The original had no warm-up and
    # sampled smaller batches; fixed shapes need at least batch_size stored transitions.
    warmup_steps: int = 128

    def __post_init__(self) -> None:
        _check_network(self.network)
        check_gamma("SACConfig", self.gamma)
        keep = self.polyak_keep
        check_field("SACConfig", "polyak_keep", keep, is_real(keep) and 0.0 < keep < 1.0,
                    "a float in (0, 1)")  # fmt: skip
        for name in ("learning_rate", "adam_eps", "initial_alpha", "updates_per_step"):
            value = getattr(self, name)
            check_field("SACConfig", name, value, is_real(value) and value > 0.0, "a float > 0")
        for name in ("batch_size", "replay_capacity", "episodes_per_update", "gradient_steps"):
            check_int("SACConfig", name, getattr(self, name), 1)
        check_int("SACConfig", "warmup_steps", self.warmup_steps, 0)
        for name in ("learn_alpha", "actor_trains_torso"):
            check_bool("SACConfig", name, getattr(self, name))
        check_choice("SACConfig", "schedule", self.schedule, SCHEDULES)
        if self.batch_size > self.replay_capacity:
            _fail("batch_size", self.batch_size, f"<= replay_capacity={self.replay_capacity}")
        if not self.batch_size <= self.warmup_steps:
            _fail("warmup_steps", self.warmup_steps, f">= batch_size={self.batch_size}")
        entropy = self.target_entropy
        check_field("SACConfig", "target_entropy", entropy, entropy is None or is_real(entropy),
                    "None or a float")  # fmt: skip

    @classmethod
    def paper_table(cls, **overrides: Any) -> SACConfig:
        """The paper table's values (gamma 0.995, lr 0.002), other fields default."""
        return cls(**{"gamma": 0.995, "learning_rate": 0.002, **overrides})

    def resolved_target_entropy(self, action_dim: int) -> float:
        """``target_entropy``, or ``-action_dim`` when it is None."""
        if self.target_entropy is None:
            return default_target_entropy(action_dim)
        return float(self.target_entropy)
