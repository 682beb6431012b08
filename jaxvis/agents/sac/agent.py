"""Soft actor-critic on images (Haarnoja et al. 2018b) over one shared feature torso.

One gradient step (:meth:`SACAgent.update`) does, in the original's order:

1. **Critic.** ``a' ~ pi(.|s')`` from the online torso and actor; the soft target
   ``y = r + gamma (1 - terminated) (min(Q1', Q2')(s', a') - alpha log pi(a'|s'))`` uses
   **both target critics and the target torso** (``target_params = {'torso', 'critic'}``, a
   polyak copy of the online subtrees, initialised equal to them). The original used the
   online second critic and, through the shared Keras layers, the online torso: neither is
   reproduced. Both online critics regress to ``y``; the loss trains ``{'torso', 'critic'}``.
2. **Actor.** ``mean(alpha log pi(a|s) - min(Q1, Q2)(s, a))`` with the reparameterised
   ``a ~ pi(.|s)``, on the params the critic step just produced. Its optimiser covers
   ``{'torso', 'actor'}``, but by default the features are detached, so only the actor head
   moves (the torso is the critic's, as in SAC-AE/DrQ); ``actor_trains_torso=True`` lets the
   gradient reach the torso as in the original. The critic heads are never moved by it.
3. **Temperature.** ``-alpha mean(log pi + H_target)`` on ``log_alpha`` with the actor
   step's ``log pi``. With ``learn_alpha=False`` the alpha optimiser ends in
   ``optax.set_to_zero()`` (its state has the same structure either way).
4. **Polyak.** ``target <- keep * target + (1 - keep) * online`` on torso and critic.

Each loss has its own Adam state over the shared params (``agents.base``). Truncated steps
bootstrap; only ``terminated`` removes the bootstrap.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import ClassVar

import chex
import flax.struct
import gymnasium
import jax
import jax.numpy as jnp
import optax

from jaxvis.agents.base import (
    check_spaces,
    gradient_step,
    make_loss_optimizer,
    polyak_update,
    prefixed,
    q_success_gap,
)
from jaxvis.agents.sac.config import SACConfig
from jaxvis.losses.policy import sac_actor_loss
from jaxvis.losses.temperature import temperature_loss
from jaxvis.losses.value import mse_loss, soft_q_target
from jaxvis.networks import Networks
from jaxvis.networks.distributions import (
    sample_tanh_gaussian,
    tanh_gaussian_log_prob,
    tanh_gaussian_mode,
)
from jaxvis.networks.goal import make_agent_networks
from jaxvis.types import Metrics, Params, PRNGKey, Transition

TARGET_SUBTREES = ("torso", "critic")  # what the polyak target network copies


@flax.struct.dataclass
class SACState:
    """Everything SAC learns (arrays only; the structure never depends on the config).

    Attributes:
        params: shared online params ``{'torso', 'actor', 'critic'}`` (critic stacked [2]).
        target_params: polyak copies ``{'torso', 'critic'}`` of the online subtrees.
        critic_opt_state: Adam state of the critic loss (moves torso and critic).
        actor_opt_state: Adam state of the actor loss (torso and actor; the torso's updates
            are zero while the features are detached).
        log_alpha: float32 scalar, log of the temperature.
        alpha_opt_state: Adam state of ``log_alpha`` (zeroed updates when alpha is fixed).
        step: int32 scalar, gradient steps done.
    """

    params: Params
    target_params: Params
    critic_opt_state: optax.OptState
    actor_opt_state: optax.OptState
    log_alpha: jax.Array
    alpha_opt_state: optax.OptState
    step: jax.Array


def soft_targets(
    networks: Networks,
    params: Params,
    target_params: Params,
    batch: Transition,
    alpha: jax.Array,
    key: PRNGKey,
    gamma: float,
) -> jax.Array:
    """Soft Bellman targets ``y [B]`` (eq. 3/5 with both target critics), gradients stopped.

    ``a' ~ pi(.|s')`` comes from the online torso and actor; ``Q1', Q2'`` from the target
    torso and target critics.
    """
    bound = networks.config.action_bound
    mean, log_std = networks.actor(params, batch.next_obs)
    a_t, log_pi_t = sample_tanh_gaussian(key, mean, log_std, bound)
    q_t = networks.q(target_params, batch.next_obs, a_t)  # [B, 2]
    target = jax.vmap(soft_q_target, in_axes=(0, 0, 0, 0, 0, None, None))
    return target(batch.reward, batch.terminated, q_t[:, 0], q_t[:, 1], log_pi_t, gamma, alpha)


def critic_loss(
    params: Params, networks: Networks, batch: Transition, y: jax.Array
) -> tuple[jax.Array, Metrics]:
    """``sum_i mean_b (Q_i(s_b, a_b) - y_b)^2`` over both online critics; ``y [B]`` fixed.

    Aux: ``q_mean`` and ``q_gap``, :func:`~jaxvis.agents.base.q_success_gap` of the two
    critics' mean (NaN for a batch without successes or without failures)."""
    q_tm1 = networks.q(params, batch.obs, batch.action)  # [B, 2]
    loss = jnp.sum(jax.vmap(mse_loss, in_axes=(1, None))(q_tm1, y))
    q_gap = q_success_gap(jnp.mean(q_tm1, axis=1), batch.reward)
    return loss, {"q_mean": jnp.mean(q_tm1), "q_gap": q_gap}


def actor_loss(
    params: Params,
    networks: Networks,
    obs: jax.Array,
    alpha: jax.Array,
    key: PRNGKey,
    trains_torso: bool,
) -> tuple[jax.Array, jax.Array]:
    """SAC actor loss (eq. 7, twin-critic min) on ``obs [B, ...]``; aux is ``log pi [B]``.

    The online critics score the reparameterised action; their heads get gradients here but
    the actor optimiser leaves them unchanged. ``trains_torso=False`` detaches the features.
    """
    features = networks.features(params, obs)
    if not trains_torso:
        features = jax.lax.stop_gradient(features)
    mean, log_std = networks.actor_apply(params, features)
    action, log_pi = sample_tanh_gaussian(key, mean, log_std, networks.config.action_bound)
    q = networks.q_apply(params, features, action)  # [B, 2]
    return sac_actor_loss(log_pi, q[:, 0], q[:, 1], alpha), log_pi


def alpha_loss(
    log_alpha: jax.Array, log_pi: jax.Array, target_entropy: float
) -> tuple[jax.Array, jax.Array]:
    """:func:`temperature_loss` (eq. 18) with ``alpha = exp(log_alpha)`` as aux."""
    return temperature_loss(log_alpha, log_pi, target_entropy), jnp.exp(log_alpha)


@dataclasses.dataclass(frozen=True)
class SACAgent:
    """Static SAC: config, networks and optimisers, with pure jittable functions.

    Build it with :func:`make_sac`. Shapes: ``obs uint8 [B, (F,) H, W, C]``, actions
    ``[B, A]``; ``update`` takes a replay ``Transition [B]``.
    """

    # The names of update's metrics, in the order metrics.csv gives them.
    metric_names: ClassVar[tuple[str, ...]] = (
        "critic/loss", "critic/q_mean", "actor/loss", "actor/entropy", "alpha/loss", "alpha",
        "critic/q_gap",
    )  # fmt: skip
    # Metrics that a gradient step may leave undefined (NaN); the season's mean skips them.
    sparse_metrics: ClassVar[tuple[str, ...]] = ("critic/q_gap",)
    config: SACConfig
    networks: Networks
    obs_shape: tuple[int, ...]
    action_dim: int
    critic_optimizer: optax.GradientTransformation
    actor_optimizer: optax.GradientTransformation
    alpha_optimizer: optax.GradientTransformation

    def init(self, key: PRNGKey) -> SACState:
        """Fresh params, targets equal to the online torso and critic, ``alpha = initial_alpha``."""
        obs = jnp.zeros((1, *self.obs_shape), self.config.network.obs_dtype)
        params = self.networks.init(key, obs, jnp.zeros((1, self.action_dim), jnp.float32))
        log_alpha = jnp.log(jnp.asarray(self.config.initial_alpha, jnp.float32))
        return SACState(
            params=params,
            target_params={name: params[name] for name in TARGET_SUBTREES},
            critic_opt_state=self.critic_optimizer.init(params),
            actor_opt_state=self.actor_optimizer.init(params),
            log_alpha=log_alpha,
            alpha_opt_state=self.alpha_optimizer.init(log_alpha),
            step=jnp.zeros((), jnp.int32),
        )

    def act(
        self, state: SACState, obs: jax.Array, key: PRNGKey, deterministic: bool = False
    ) -> tuple[jax.Array, dict[str, jax.Array]]:
        """Actions ``[B, A]`` for ``obs [B, ...]``: a tanh-Gaussian sample, or
        ``bound * tanh(mean)`` when ``deterministic``; extras ``{'log_prob': [B]}``."""
        chex.assert_shape(obs, (None, *self.obs_shape))
        bound = self.networks.config.action_bound
        mean, log_std = self.networks.actor(state.params, obs)
        if deterministic:
            return tanh_gaussian_mode(mean, bound), {
                "log_prob": tanh_gaussian_log_prob(mean, mean, log_std, bound)
            }
        action, log_pi = sample_tanh_gaussian(key, mean, log_std, bound)
        return action, {"log_prob": log_pi}

    def update(self, state: SACState, batch: Transition, key: PRNGKey) -> tuple[SACState, Metrics]:
        """One gradient step: critic, actor, temperature, then polyak (module docstring).

        Returns:
            The new state and the metrics :attr:`metric_names`: 'critic/loss',
            'critic/q_mean', 'actor/loss', 'actor/entropy' (``-mean log pi``), 'alpha/loss',
            'alpha' (the temperature before the step) and 'critic/q_gap' (:func:`critic_loss`).
        """
        self._check_batch(batch)
        target_key, actor_key = jax.random.split(key)
        alpha = jnp.exp(state.log_alpha)
        params, critic_opt, critic_metrics = self._critic_step(state, batch, alpha, target_key)
        actor_fn = functools.partial(
            actor_loss,
            networks=self.networks,
            obs=batch.obs,
            alpha=alpha,
            key=actor_key,
            trains_torso=self.config.actor_trains_torso,
        )
        params, actor_opt, a_loss, log_pi = gradient_step(
            actor_fn, self.actor_optimizer, params, state.actor_opt_state
        )
        target_entropy = self.config.resolved_target_entropy(self.action_dim)
        log_alpha, alpha_opt, t_loss, _ = gradient_step(
            alpha_loss,
            self.alpha_optimizer,
            state.log_alpha,
            state.alpha_opt_state,
            log_pi,
            target_entropy,
        )
        online = {name: params[name] for name in TARGET_SUBTREES}
        new_state = SACState(
            params=params,
            target_params=polyak_update(state.target_params, online, self.config.polyak_keep),
            critic_opt_state=critic_opt,
            actor_opt_state=actor_opt,
            log_alpha=log_alpha,
            alpha_opt_state=alpha_opt,
            step=state.step + 1,
        )
        metrics = {
            **critic_metrics,
            **prefixed({"loss": a_loss, "entropy": -jnp.mean(log_pi)}, "actor"),
            "alpha/loss": t_loss,
            "alpha": alpha,
        }
        return new_state, metrics

    def _critic_step(
        self, state: SACState, batch: Transition, alpha: jax.Array, key: PRNGKey
    ) -> tuple[Params, optax.OptState, Metrics]:
        """The critic's gradient step on the soft targets; returns params, opt state, metrics."""
        y = soft_targets(
            self.networks, state.params, state.target_params, batch, alpha, key, self.config.gamma
        )
        loss_fn = functools.partial(critic_loss, networks=self.networks, batch=batch, y=y)
        params, opt_state, loss, aux = gradient_step(
            loss_fn, self.critic_optimizer, state.params, state.critic_opt_state
        )
        return params, opt_state, prefixed({"loss": loss, **aux}, "critic")

    def _check_batch(self, batch: Transition) -> None:
        """Shapes ``[B]``/``[B, A]``/``[B, *obs_shape]`` and dtypes of a replay batch."""
        batch_size = batch.reward.shape[0]
        chex.assert_shape([batch.obs, batch.next_obs], (batch_size, *self.obs_shape))
        chex.assert_shape(batch.action, (batch_size, self.action_dim))
        chex.assert_shape([batch.reward, batch.terminated, batch.truncated], (batch_size,))
        chex.assert_type([batch.obs, batch.next_obs], self.config.network.obs_dtype)
        chex.assert_type([batch.action, batch.reward], jnp.float32)


def make_alpha_optimizer(config: SACConfig) -> optax.GradientTransformation:
    """Adam on ``log_alpha``; with ``learn_alpha=False`` its updates are zeroed
    (``optax.set_to_zero``), keeping the same state structure either way."""
    last = optax.identity() if config.learn_alpha else optax.set_to_zero()
    return optax.chain(optax.adam(config.learning_rate, eps=config.adam_eps), last)


def make_sac(
    config: SACConfig, obs_space: gymnasium.spaces.Box, action_space: gymnasium.spaces.Box
) -> SACAgent:
    """Builds the SAC agent for these spaces.

    Raises:
        ValueError: if the spaces do not suit ``config`` (``agents.base.check_spaces``:
            uint8 images, (state, goal) pairs when goal-conditioned, symmetric Box actions
            whose bound equals ``network.action_bound``).
    """
    _, action_dim = check_spaces("make_sac", config.network, obs_space, action_space)
    networks = make_agent_networks(config.network, action_dim)
    obs = jnp.zeros((1, *obs_space.shape), config.network.obs_dtype)
    example = jax.eval_shape(networks.init, jax.random.key(0), obs, jnp.zeros((1, action_dim)))
    optimizer = functools.partial(
        make_loss_optimizer, example, learning_rate=config.learning_rate, eps=config.adam_eps
    )
    return SACAgent(
        config=config,
        networks=networks,
        obs_shape=tuple(obs_space.shape),
        action_dim=action_dim,
        critic_optimizer=optimizer(("torso", "critic")),
        # Always ('torso', 'actor'), so the state structure does not depend on the config:
        # detached features give the torso zero gradients, and Adam turns those into exactly
        # zero updates.
        actor_optimizer=optimizer(("torso", "actor")),
        alpha_optimizer=make_alpha_optimizer(config),
    )
