"""The hyperparameters PPO and IPG share (:class:`OnPolicyConfig`) and the checks of their
networks and rollouts (``jaxvis.agents.onpolicy``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Self

import chex

from jaxvis.agents.base import check_gamma
from jaxvis.networks import NetworkConfig
from jaxvis.types import Transition
from jaxvis.validation import check_bool, check_field, is_int, is_real

LIKELIHOODS = ("raw_sample", "clipped_action")


@dataclass(frozen=True, kw_only=True)
class OnPolicyConfig:
    """The hyperparameters PPO and IPG share; defaults are the original code's.

    A subclass gives ``network`` its default and sets ``required_heads`` (a class attribute,
    not a field), the heads its network must have; its own fields follow these. The season's
    length is the run's (``RunConfig.season_steps``): the update reads ``T * E`` from the
    rollout, which must split into ``num_minibatches`` equal minibatches.
    """

    required_heads = ("actor", "baseline")

    # Shared torso, clipped-Gaussian actor and the required heads (no batch norm).
    network: NetworkConfig
    gamma: float = 0.993  # discount (original code; the paper table says 0.995)
    gae_lambda: float = 0.7  # GAE trace parameter (original)
    learning_rate: float = 2e-4  # Adam step of every loss (original; the paper table: 0.002)
    adam_eps: float = 1e-7  # Adam epsilon (Keras default, as the original)
    num_epochs: int = 20  # passes over the season per update; IPG: one replay batch each (original)
    num_minibatches: int = 8  # minibatches per epoch: 1024 / 8 = 128 steps (original batch 128)
    clip_epsilon: float = 0.2  # clip range of the PPO ratio term (original)
    entropy_coef: float = 0.0  # entropy bonus weight in the actor loss (original: none, c2 = 0)
    per_dimension_ratio: bool = False  # one ratio per action dim (original) vs joint (standard)
    # True: no GAE bootstrap through env time limits (original); the season-end cut bootstraps
    time_limit_as_terminal: bool = False
    # One Adam step per minibatch on actor loss + baseline_coef * baseline loss, the torso run
    # once (Stable-Baselines3, CleanRL), instead of the original's actor step then baseline
    # step with an Adam each: about half the compute per minibatch (opt-in, not the original).
    joint_step: bool = False
    baseline_coef: float = 0.5  # weight of the baseline loss in the joint step (SB3 vf_coef)
    # Which action the likelihood ratio is taken on: the raw Gaussian sample (SB3, CleanRL),
    # or the clipped env action under the unclipped density (the original; module docstring).
    likelihood: str = "raw_sample"
    # Stop the season's epochs after one whose mean approx KL exceeds this (SB3's target_kl);
    # None runs every epoch, as the original.
    target_kl: float | None = None
    # Season steps per chunk of the update's no-gradient passes over the season (values of
    # obs and next_obs, behaviour log-probs, IPG's control variate), a lax.map over chunks;
    # 0: the whole season in one pass. Only memory and compile time change (module docstring).
    season_chunk: int = 64
    # The original IPG's baseline loss broadcast [128] targets against [128, 1] values: its
    # gradient pulls every V(s) to the minibatch's mean lambda-return (losses.value.
    # broadcast_mse_loss). Its PPO squeezed the shapes (element-wise, the default).
    baseline_broadcast: bool = False

    def __post_init__(self) -> None:
        """Validates the shared fields (ValueError names the field and its value)."""
        owner = type(self).__name__
        check_gamma(owner, self.gamma)
        lam = self.gae_lambda
        check_field(owner, "gae_lambda", lam, is_real(lam) and 0.0 <= lam <= 1.0,
                    "a float in [0, 1]")  # fmt: skip
        for name in ("learning_rate", "adam_eps", "clip_epsilon", "baseline_coef"):
            value = getattr(self, name)
            check_field(owner, name, value, is_real(value) and value > 0, "a float > 0")
        coef = self.entropy_coef
        check_field(owner, "entropy_coef", coef, is_real(coef) and coef >= 0, "a float >= 0")
        for name in ("num_epochs", "num_minibatches"):
            value = getattr(self, name)
            check_field(owner, name, value, is_int(value) and value >= 1, "an int >= 1")
        for name in ("per_dimension_ratio", "time_limit_as_terminal", "joint_step",
                     "baseline_broadcast"):  # fmt: skip
            check_bool(owner, name, getattr(self, name))
        check_field(owner, "likelihood", self.likelihood, self.likelihood in LIKELIHOODS,
                    f"one of {LIKELIHOODS}")  # fmt: skip
        chunk = self.season_chunk
        check_field(owner, "season_chunk", chunk, is_int(chunk) and chunk >= 0, "an int >= 0")
        kl = self.target_kl
        ok = kl is None or (is_real(kl) and kl > 0)
        check_field(owner, "target_kl", kl, ok, "None (every epoch runs) or a float > 0")
        check_onpolicy_network(owner, self.network, self.required_heads)

    @classmethod
    def paper_table(cls, **overrides: Any) -> Self:
        """The paper table's values (gamma 0.995, lr 0.002) instead of the code's."""
        return cls(**{"gamma": 0.995, "learning_rate": 0.002, **overrides})


def check_onpolicy_network(owner: str, network: NetworkConfig, heads: tuple[str, ...]) -> None:
    """The network must have ``heads``, the clipped Gaussian policy and no batch norm."""
    check_field(
        owner,
        "network.policy",
        network.policy,
        network.policy == "clipped_gaussian",
        "'clipped_gaussian' (the tanh-squashed policy is SAC's)",
    )
    missing = [h for h in heads if h not in network.heads]
    check_field(owner, "network.heads", network.heads, not missing, f"a tuple containing {heads}")
    check_field(
        owner,
        "network.norm",
        network.norm,
        network.norm != "batch",
        "'auto', 'affine' or 'none' (the running batch statistics are not updated here)",
    )


def check_rollout(
    rollout: Transition, obs_shape: tuple[int, ...], action_dim: int, network: NetworkConfig
) -> None:
    """Shape/dtype checks of a time-major ``Transition [T, E]`` at the update's entry."""
    chex.assert_rank([rollout.reward, rollout.terminated, rollout.truncated], 2)
    t_e = rollout.reward.shape
    chex.assert_shape([rollout.obs, rollout.next_obs], (*t_e, *obs_shape))
    chex.assert_shape(rollout.action, (*t_e, action_dim))
    chex.assert_type([rollout.obs, rollout.next_obs], network.obs_dtype)
    chex.assert_type([rollout.action, rollout.reward], float)
