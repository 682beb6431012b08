"""PPO: a clipped-Gaussian actor and a V baseline on one shared torso (docs/protocol.md §7).

One ``update`` consumes one season ``Transition [T, E]``: GAE per env from the baseline
(advantages normalised over the season, lambda-returns as V targets, both fixed for the
update), then ``num_epochs`` epochs of ``num_minibatches`` minibatches; on each minibatch one
actor step (clipped surrogate, ``('torso', 'actor')``) then one baseline step (MSE,
``('torso', 'baseline')``), each with its own Adam state, as the original. The behaviour
log-probs are computed at the start of the update from the unchanged params, which are the
ones that collected the season (see ``jaxvis.agents.onpolicy`` for the action they use).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import ClassVar

import gymnasium
import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxvis.agents.base import scan_epochs
from jaxvis.agents.onpolicy import (
    OnPolicyMethods,
    SeasonBatch,
    check_rollout,
    init_params,
    minibatch_indices,
    minibatch_step,
    onpolicy_parts,
    policy_log_prob,
    policy_stats,
    prepare_season,
    scan_minibatches,
    season_batch,
    take_minibatch,
)
from jaxvis.agents.ppo.config import PPOConfig
from jaxvis.losses.policy import clipped_surrogate_loss
from jaxvis.networks import Networks
from jaxvis.types import Metrics, Params, PRNGKey, Transition


@struct.dataclass
class PPOState:
    """Arrays only; the same structure for every config.

    Attributes:
        params: shared params ``{'torso', 'actor', 'baseline'}``.
        actor_opt_state: Adam state of the actor loss.
        baseline_opt_state: Adam state of the baseline loss.
        step: int32 ``[]`` updates (seasons) done.
    """

    params: Params
    actor_opt_state: optax.OptState
    baseline_opt_state: optax.OptState
    step: jax.Array


def ppo_actor_loss(
    params: Params, f_s: jax.Array, networks: Networks, batch: SeasonBatch, config: PPOConfig
) -> tuple[jax.Array, Metrics]:
    """``L_clip - c_H H(pi)`` on a minibatch ``[B]`` (Schulman et al. 2017, eqs. 7 and 9),
    from the torso features ``f_s [B, F]`` of ``batch.obs``.

    Returns the scalar loss and ``{'loss', 'approx_kl', 'clip_fraction', 'entropy'}``.
    """
    per_dim = config.per_dimension_ratio
    log_pi, log_std = policy_log_prob(networks, params, f_s, batch.action, per_dim)
    surrogate = clipped_surrogate_loss(
        log_pi, batch.log_pi_old, batch.signal, config.clip_epsilon, per_dim
    )
    stats = policy_stats(log_pi, batch.log_pi_old, log_std, config.clip_epsilon)
    loss = surrogate - config.entropy_coef * stats["entropy"]
    return loss, {"loss": loss, **stats}


@dataclass(frozen=True)
class PPOAgent(OnPolicyMethods):
    """Static bundle (config, networks, optimisers, example shapes) of pure functions.

    Build it with :func:`make_ppo`; satisfies ``jaxvis.agents.base.Agent`` with
    ``BatchT = Transition [T, E]``.
    """

    # The names of update's metrics (a season's means over its epochs), in metrics.csv order.
    metric_names: ClassVar[tuple[str, ...]] = (
        "actor/loss", "actor/approx_kl", "actor/clip_fraction", "actor/entropy",
        "baseline/loss", "update/epochs",
    )  # fmt: skip
    config: PPOConfig

    def init(self, key: PRNGKey) -> PPOState:
        """Fresh params (shared torso) and one Adam state per loss."""
        params = init_params(self.networks, key, self.obs_shape, self.action_dim)
        return PPOState(
            params=params,
            actor_opt_state=self.actor_optimizer.init(params),
            baseline_opt_state=self.baseline_optimizer.init(params),
            step=jnp.zeros((), jnp.int32),
        )

    def update(
        self, state: PPOState, rollout: Transition, key: PRNGKey
    ) -> tuple[PPOState, Metrics]:
        """One season's update on ``rollout`` ``[T, E]`` (any ``T * E`` divisible by
        ``num_minibatches``). Metrics are means over all minibatch steps."""
        return scan_epochs(self, state, rollout, key)

    def prepare(
        self, state: PPOState, rollout: Transition, key: PRNGKey
    ) -> tuple[SeasonBatch, jax.Array]:
        """The season batch (GAE from the unchanged params) and one key per epoch."""
        check_rollout(rollout, self.obs_shape, self.action_dim, self.config.network)
        cfg = self.config
        passes, adv, target = prepare_season(self.networks, state.params, rollout, cfg)
        batch = season_batch(rollout, passes.log_pi_old, adv, target)
        return batch, jax.random.split(key, cfg.num_epochs)

    def epoch(
        self, state: PPOState, batch: SeasonBatch, key: PRNGKey, unroll: bool = False
    ) -> tuple[PPOState, Metrics]:
        """One pass over the season in ``num_minibatches`` minibatches."""
        return scan_minibatches(
            self._minibatch_step, state, batch, key, self.config.num_minibatches, unroll
        )

    def minibatch_plan(self, batch: SeasonBatch, key: PRNGKey) -> jax.Array:
        """The epoch's minibatch indices ``[M, N / M]`` (as :meth:`epoch` draws them)."""
        return minibatch_indices(key, batch.signal.shape[0], self.config.num_minibatches)

    def minibatch(
        self, state: PPOState, batch: SeasonBatch, key: PRNGKey, idx: jax.Array
    ) -> tuple[PPOState, Metrics]:
        """One of :meth:`epoch`'s minibatch steps, on the minibatch ``idx [N / M]``."""
        return self._minibatch_step(state, take_minibatch(batch, idx))

    def epoch_end(
        self, state: PPOState, batch: SeasonBatch, key: PRNGKey
    ) -> tuple[PPOState, Metrics]:
        """What :meth:`epoch` does after its minibatches: nothing for PPO."""
        return state, {}

    def _minibatch_step(self, state: PPOState, batch: SeasonBatch) -> tuple[PPOState, Metrics]:
        """One actor step, then one baseline step (the original's order), or the joint step
        (``onpolicy.minibatch_step``)."""
        actor_loss = partial(
            ppo_actor_loss, networks=self.networks, batch=batch, config=self.config
        )
        return minibatch_step(self, state, actor_loss, batch)


def make_ppo(
    config: PPOConfig, obs_space: gymnasium.spaces.Box, action_space: gymnasium.spaces.Box
) -> PPOAgent:
    """Builds PPO for gymnasium Box spaces (validated by ``onpolicy.check_spaces``)."""
    return PPOAgent(
        **onpolicy_parts("make_ppo", config, obs_space, action_space, ("actor", "baseline"))
    )
