"""IPG (Gu et al. 2017): PPO's clipped term interpolated with an off-policy DPG term.

The protocol, and where it departs from the original, is docs/protocol.md §8.

One ``update`` consumes an :class:`IPGBatch`: the season ``Transition [T, E]`` (every
transition of it also went to the replay buffer) and ``num_epochs`` replay batches that the
host sampled from the buffer. Advantages, lambda-returns and behaviour log-probs come from the
shared on-policy code (``jaxvis.agents.onpolicy``), computed once from the unchanged params
that collected the season. Per epoch, with that epoch's replay batch ``R``:

1. for each on-policy minibatch ``M``: one actor step on
   ``(1 - nu) L_clip(M) - b mean_{s in R} Q_w(s, mu(s))`` (``('torso', 'actor')``), then one
   baseline step ``MSE(V, G^lambda)`` (``('torso', 'baseline')``);
2. one critic step, TD(0) on ``R`` (``('torso', 'critic')``), then a polyak step of the
   target params (torso, actor and critic), keep-fraction ``target_keep``.

The TD target is ``r + gamma (1 - terminated) Q'(s', mu'(s'))`` with the target torso, critic
and actor (the original used the online critic and had no target network). The DPG gradient
``grad_a Q_w(s, a)|_{mu(s)} grad_theta mu(s)`` reaches the actor head and the shared torso
through ``mu`` only: the critic's state features are held constant in that term, otherwise
the actor loss would train the shared torso to inflate ``Q`` (the original did; it is
``dpg_through_critic_state=True``, which made Q and V diverge on ImageReach). The actor's
optimiser leaves the critic head itself unchanged.

The critic and the control variate take the env action ``clip(a, -bound, bound)``, since the
stored ``a`` is the raw Gaussian sample by default (``jaxvis.agents.onpolicy``).

With the control variate, the learning signal ``l = A - A_w`` is normalised over the season,
``(l - mean l) / std l``, and the DPG term's weight ``b`` is divided by the same ``std l``:
the clipped surrogate is positively homogeneous in its signal, so the loss is then Gu et
al.'s estimator ``(1 - nu) L_clip(l - mean l) + b L_DPG`` scaled by ``1 / std l`` as a whole,
instead of one part normalised and the other not. Without the control variate the signal is
the normalised ``A`` and ``b = nu``, as the original.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any, ClassVar, NamedTuple

import chex
import gymnasium
import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxvis.agents.base import gradient_step, polyak_update, q_success_gap, scan_epochs
from jaxvis.agents.ipg.config import IPGConfig
from jaxvis.agents.onpolicy import (
    OnPolicyMethods,
    SeasonBatch,
    check_rollout,
    clipped_mean,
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
from jaxvis.losses.policy import NORMALIZE_EPS, dpg_loss, ipg_actor_loss, taylor_advantage
from jaxvis.losses.value import broadcast_td_loss, mse_loss, td_target
from jaxvis.networks import Networks
from jaxvis.types import Metrics, Params, PRNGKey, Transition

# The subtrees the target network copies (norm='batch', with its 'batch_stats', is refused).
TARGET_KEYS = ("torso", "actor", "critic")


class IPGBatch(NamedTuple):
    """One season's update input.

    Attributes:
        rollout: ``Transition [T, E]``, the season just collected.
        replay: ``Transition [num_epochs, B]``, one replay batch per epoch.
    """

    rollout: Transition
    replay: Transition


@struct.dataclass
class IPGState:
    """Arrays only; the same structure for every config.

    Attributes:
        params: shared params ``{'torso', 'actor', 'critic', 'baseline'}``.
        target_params: polyak copy of ``{'torso', 'actor', 'critic'}`` for the TD target.
        actor_opt_state: Adam state of the actor loss.
        baseline_opt_state: Adam state of the baseline loss.
        critic_opt_state: Adam state of the critic loss.
        step: int32 ``[]`` updates (seasons) done.
    """

    params: Params
    target_params: Params
    actor_opt_state: optax.OptState
    baseline_opt_state: optax.OptState
    critic_opt_state: optax.OptState
    step: jax.Array


def target_subset(params: Params) -> Params:
    """The subtrees of ``params`` the target network tracks (:data:`TARGET_KEYS`)."""
    return {name: params[name] for name in TARGET_KEYS}


def _q_sum(action: jax.Array, networks: Networks, params: Params, f_s: jax.Array) -> jax.Array:
    """``sum_b Q(s_b, a_b)``: its action gradient is ``grad_a Q`` per sample."""
    return jnp.sum(networks.q_apply(params, f_s, action)[..., 0])


def env_action(networks: Networks, action: jax.Array) -> jax.Array:
    """What the env did with a stored action ``[..., A]``: ``clip(a, -bound, bound)``."""
    bound = networks.config.action_bound
    return jnp.clip(action, -bound, bound)


def control_variate(
    networks: Networks, params: Params, obs: jax.Array, action: jax.Array
) -> jax.Array:
    """``A_w(s, a) = grad_a Q_w(s, mu(s)) (a - mu(s))`` ``[N]`` (``losses.taylor_advantage``)
    for the env actions ``a = clip(action)``."""
    return features_control_variate(networks, params, networks.features(params, obs), action)


def features_control_variate(
    networks: Networks, params: Params, f_s: jax.Array, action: jax.Array
) -> jax.Array:
    """:func:`control_variate` from the torso features ``f_s [N, F]`` of the states."""
    mu = clipped_mean(networks, params, f_s)
    dq_da = jax.grad(_q_sum)(mu, networks, params, f_s)
    return taylor_advantage(dq_da, env_action(networks, action), mu)


def _actor_terms(
    actor: Params,
    params: Params,
    f_s: jax.Array,
    f_replay: jax.Array,
    f_critic: jax.Array,
    networks: Networks,
    batch: SeasonBatch,
    config: IPGConfig,
    dpg_weight: jax.Array | float,
) -> tuple[jax.Array, tuple[jax.Array, jax.Array, Metrics]]:
    """``(loss, (dpg_term, q_mu, stats))`` of :func:`ipg_policy_loss` with the actor head's
    params ``actor`` in place of ``params['actor']``; ``dpg_term = -b mean Q_w(s, mu(s))``."""
    params = {**params, "actor": actor}
    per_dim = config.per_dimension_ratio
    log_pi, log_std = policy_log_prob(networks, params, f_s, batch.action, per_dim)
    q_mu = networks.q_apply(params, f_critic, clipped_mean(networks, params, f_replay))[..., 0]
    interpolated = ipg_actor_loss(log_pi, batch.log_pi_old, batch.signal, q_mu, config.nu,
                                  dpg_weight, config.clip_epsilon, per_dim)  # fmt: skip
    stats = policy_stats(log_pi, batch.log_pi_old, log_std, config.clip_epsilon)
    loss = interpolated - config.entropy_coef * stats["entropy"]
    return loss, (dpg_weight * dpg_loss(q_mu), q_mu, stats)


def _dpg_grad_share(terms: Callable[..., Any], actor: Params) -> jax.Array:
    """``||g_DPG|| / ||g_total||`` over the actor head's params, with the torso features
    held fixed (``terms``: :func:`_actor_terms` with every other argument bound). One
    forward pass through the head, pulled back twice: for the loss and for its DPG term."""

    def loss_and_dpg(a: Params) -> tuple[jax.Array, jax.Array]:
        loss, (dpg_term, _, _) = terms(a)
        return loss, dpg_term

    (loss, dpg_term), pull = jax.vjp(loss_and_dpg, actor)
    one, zero = jnp.ones_like(loss), jnp.zeros_like(dpg_term)
    (total,) = pull((one, zero))
    (dpg,) = pull((zero, one))
    return optax.tree.norm(dpg) / (optax.tree.norm(total) + NORMALIZE_EPS)


def ipg_policy_loss(
    params: Params,
    f_s: jax.Array,
    networks: Networks,
    batch: SeasonBatch,
    replay_obs: jax.Array,
    config: IPGConfig,
    dpg_scale: jax.Array | float = 1.0,
) -> tuple[jax.Array, Metrics]:
    """Actor loss ``(1 - nu) L_clip - b mean_{s~R} Q_w(s, mu(s)) - c_H H(pi)``.

    ``losses.policy.ipg_actor_loss`` with ``b = config.off_policy_weight * dpg_scale``
    (``dpg_scale``: ``1 / std(A - A_w)`` with the control variate, module docstring);
    ``batch`` is an on-policy minibatch ``[B]`` with torso features ``f_s [B, F]``,
    ``replay_obs`` the epoch's replay states ``[B']``. Metrics split the loss into its DPG
    term ``dpg_term`` and the rest ``clip_term``, and give ``dpg_grad_share``, the DPG term's
    share of the gradient on the actor head (:func:`_dpg_grad_share`).
    """
    f_replay = networks.features(params, replay_obs)
    # The DPG gradient is grad_a Q * grad_theta mu: the critic's state input is a constant
    # unless the original's extra path (torso trained to inflate Q) is asked for.
    f_critic = f_replay if config.dpg_through_critic_state else jax.lax.stop_gradient(f_replay)
    weight = config.off_policy_weight * dpg_scale
    terms = partial(_actor_terms, params=params, f_s=f_s, f_replay=f_replay, f_critic=f_critic,
                    networks=networks, batch=batch, config=config, dpg_weight=weight)  # fmt: skip
    loss, (dpg_term, q_mu, stats) = terms(params["actor"])
    fixed = jax.lax.stop_gradient((params, f_s, f_replay, f_critic))
    share = _dpg_grad_share(
        partial(terms, params=fixed[0], f_s=fixed[1], f_replay=fixed[2], f_critic=fixed[3]),
        fixed[0]["actor"],
    )
    return loss, {"loss": loss, "clip_term": loss - dpg_term, "dpg_term": dpg_term,
                  "dpg_grad_share": share, "q_mu": jnp.mean(q_mu), **stats}  # fmt: skip


def ipg_critic_loss(
    params: Params,
    networks: Networks,
    target_params: Params,
    replay: Transition,
    gamma: float,
    broadcast: bool = False,
) -> tuple[jax.Array, Metrics]:
    """TD(0) loss ``mean((y - Q_w(s, a))^2)``, ``y = r + gamma (1 - term) Q'(s', mu'(s'))``.

    Element-wise on a replay batch ``[B]``, or with ``broadcast`` the original's ``[B, B]``
    (``losses.value.broadcast_td_loss``); truncated steps bootstrap. The target uses the
    target torso, actor mean and critic. Aux: ``q_gap`` (:func:`q_success_gap`).
    """
    f_next = networks.features(target_params, replay.next_obs)
    mu_next = clipped_mean(networks, target_params, f_next)
    q_next = networks.q_apply(target_params, f_next, mu_next)[..., 0]
    q = networks.q(params, replay.obs, env_action(networks, replay.action))[..., 0]
    if broadcast:
        loss = broadcast_td_loss(q, replay.reward, replay.terminated, q_next, gamma)
    else:
        y = jax.vmap(partial(td_target, gamma=gamma))(replay.reward, replay.terminated, q_next)
        loss = mse_loss(q, y)
    return loss, {"q_gap": q_success_gap(q, replay.reward)}


@dataclass(frozen=True)
class IPGAgent(OnPolicyMethods):
    """Static bundle (config, networks, optimisers, example shapes) of pure functions.

    Build it with :func:`make_ipg`; satisfies ``jaxvis.agents.base.Agent`` with
    ``BatchT = IPGBatch``.
    """

    # The names of update's metrics (a season's means over its epochs), in metrics.csv order.
    metric_names: ClassVar[tuple[str, ...]] = (
        "actor/loss", "actor/q_mu", "actor/approx_kl", "actor/clip_fraction", "actor/entropy",
        "baseline/loss", "critic/loss", "update/epochs", "actor/clip_term", "actor/dpg_term",
        "actor/dpg_grad_share", "critic/q_gap",
    )  # fmt: skip
    sparse_metrics: ClassVar[tuple[str, ...]] = ("critic/q_gap",)
    config: IPGConfig
    critic_optimizer: optax.GradientTransformation

    def init(self, key: PRNGKey) -> IPGState:
        """Fresh params, the target as an exact copy, and one Adam state per loss."""
        params = init_params(self.networks, key, self.obs_shape, self.action_dim)
        return IPGState(
            params=params,
            target_params=target_subset(params),
            actor_opt_state=self.actor_optimizer.init(params),
            baseline_opt_state=self.baseline_optimizer.init(params),
            critic_opt_state=self.critic_optimizer.init(params),
            step=jnp.zeros((), jnp.int32),
        )

    def update(self, state: IPGState, batch: IPGBatch, key: PRNGKey) -> tuple[IPGState, Metrics]:
        """One season's update (module docstring). Metrics are means over the update."""
        return scan_epochs(self, state, batch, key)

    def prepare(
        self, state: IPGState, batch: IPGBatch, key: PRNGKey
    ) -> tuple[tuple[SeasonBatch, jax.Array], tuple[jax.Array, Transition]]:
        """The season batch with the DPG term's scale, and per epoch a key and the epoch's
        replay batch."""
        cfg = self.config
        check_rollout(batch.rollout, self.obs_shape, self.action_dim, self.config.network)
        check_rollout(batch.replay, self.obs_shape, self.action_dim, self.config.network)
        chex.assert_shape(batch.replay.reward, (cfg.num_epochs, cfg.replay_batch_size))
        season = self._season_batch(state.params, batch.rollout)
        return season, (jax.random.split(key, cfg.num_epochs), batch.replay)

    def epoch(
        self,
        state: IPGState,
        context: tuple[SeasonBatch, jax.Array],
        x: tuple[PRNGKey, Transition],
        unroll: bool = False,
    ) -> tuple[IPGState, Metrics]:
        """All on-policy minibatches against one replay batch, then one critic step."""
        (season, dpg_scale), (key, replay) = context, x
        step = partial(self._onpolicy_step, replay.obs, dpg_scale)
        cfg = self.config
        state, metrics = scan_minibatches(step, state, season, key, cfg.num_minibatches, unroll)
        state, critic_metrics = self._critic_step(state, replay)
        return state, {**metrics, **critic_metrics}

    def minibatch_plan(
        self, context: tuple[SeasonBatch, jax.Array], x: tuple[PRNGKey, Transition]
    ) -> jax.Array:
        """The epoch's on-policy minibatch indices ``[M, N / M]`` (as :meth:`epoch`)."""
        season, key = context[0], x[0]
        return minibatch_indices(key, season.signal.shape[0], self.config.num_minibatches)

    def minibatch(
        self,
        state: IPGState,
        context: tuple[SeasonBatch, jax.Array],
        x: tuple[PRNGKey, Transition],
        idx: jax.Array,
    ) -> tuple[IPGState, Metrics]:
        """One of :meth:`epoch`'s minibatch steps, on the on-policy minibatch ``idx``."""
        (season, dpg_scale), replay = context, x[1]
        return self._onpolicy_step(replay.obs, dpg_scale, state, take_minibatch(season, idx))

    def epoch_end(
        self, state: IPGState, context: tuple[SeasonBatch, jax.Array], x: tuple[PRNGKey, Transition]
    ) -> tuple[IPGState, Metrics]:
        """What :meth:`epoch` does after its minibatches: the critic step on its replay."""
        return self._critic_step(state, x[1])

    def _season_batch(self, params: Params, rollout: Transition) -> tuple[SeasonBatch, jax.Array]:
        """Shared GAE; with the control variate the signal is ``A - A_w`` before normalising
        and the DPG scale ``1 / std(A - A_w)`` (module docstring), else 1."""
        cfg = self.config
        extra = partial(features_control_variate, self.networks, params)
        passes, adv, target = prepare_season(self.networks, params, rollout, cfg,
                                             extra if cfg.control_variate else None)  # fmt: skip
        dpg_scale = jnp.ones((), jnp.float32)
        if cfg.control_variate:
            adv = adv - passes.extra.reshape(adv.shape)
            dpg_scale = 1.0 / (jnp.std(adv) + NORMALIZE_EPS)
        season = season_batch(rollout, passes.log_pi_old, adv, target)
        return season, jax.lax.stop_gradient(dpg_scale)

    def _onpolicy_step(
        self, replay_obs: jax.Array, dpg_scale: jax.Array, state: IPGState, batch: SeasonBatch
    ) -> tuple[IPGState, Metrics]:
        """One actor step, then one baseline step (the original's order), or the joint step
        (``onpolicy.minibatch_step``)."""
        actor_loss = partial(
            ipg_policy_loss,
            networks=self.networks,
            batch=batch,
            replay_obs=replay_obs,
            config=self.config,
            dpg_scale=dpg_scale,
        )
        return minibatch_step(self, state, actor_loss, batch)

    def _critic_step(self, state: IPGState, replay: Transition) -> tuple[IPGState, Metrics]:
        """One TD(0) step on the replay batch, then the polyak step of the target. With
        ``target_keep=0`` the TD target takes the online params as they are at this step
        (the original: no target network), which the actor steps since the last critic step
        have changed."""
        cfg = self.config
        online = cfg.target_keep == 0.0
        target = target_subset(state.params) if online else state.target_params
        params, critic_opt, loss, aux = gradient_step(
            ipg_critic_loss, self.critic_optimizer, state.params, state.critic_opt_state,
            self.networks, jax.lax.stop_gradient(target), replay, cfg.gamma,
            cfg.critic_broadcast,
        )  # fmt: skip
        target = polyak_update(state.target_params, target_subset(params), cfg.target_keep)
        state = state.replace(params=params, critic_opt_state=critic_opt, target_params=target)
        return state, {"critic/loss": loss, "critic/q_gap": aux["q_gap"]}


def make_ipg(
    config: IPGConfig, obs_space: gymnasium.spaces.Box, action_space: gymnasium.spaces.Box
) -> IPGAgent:
    """Builds IPG for gymnasium Box spaces (validated by ``onpolicy.check_spaces``)."""
    return IPGAgent(
        **onpolicy_parts(
            "make_ipg", config, obs_space, action_space, ("actor", "baseline", "critic")
        )
    )
