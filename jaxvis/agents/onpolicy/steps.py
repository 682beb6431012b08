"""PPO's and IPG's params, acting, log-probs and policy statistics, the baseline loss and the
minibatch step: the original's actor step then baseline step, or the opt-in joint step
(``jaxvis.agents.onpolicy``).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Any, NamedTuple

import gymnasium
import jax
import jax.numpy as jnp
import optax

from jaxvis.agents.base import check_spaces, gradient_step, make_loss_optimizer, prefixed
from jaxvis.losses import broadcast_mse_loss, mse_loss
from jaxvis.networks import (
    Networks,
    gaussian_entropy,
    gaussian_log_prob_per_dim,
    sample_clipped_gaussian,
)
from jaxvis.networks.goal import make_agent_networks
from jaxvis.types import Metrics, Params, PRNGKey

StepFn = Callable[[Any, Any], tuple[Any, Metrics]]
# actor_loss(params, f_s) -> (loss, metrics), f_s the torso features [B, F] of the minibatch.
ActorLoss = Callable[[Params, jax.Array], tuple[jax.Array, Metrics]]


class SeasonBatch(NamedTuple):
    """A flattened season ``[N = T * E]``, fixed for the whole update.

    Attributes:
        obs: uint8 ``[N, (F,) H, W, C]``.
        action: float32 ``[N, A]`` stored actions (the raw samples by default, the clipped
            env actions with ``likelihood='clipped_action'``; module docstring).
        log_pi_old: float32 ``[N]`` joint, or ``[N, A]`` per-dimension, behaviour log-probs.
        signal: float32 ``[N]`` learning signal (normalised advantage; IPG may subtract its
            control variate first).
        target: float32 ``[N]`` lambda-returns, the baseline's regression targets.
    """

    obs: jax.Array
    action: jax.Array
    log_pi_old: jax.Array
    signal: jax.Array
    target: jax.Array


def init_params(
    networks: Networks, key: PRNGKey, obs_shape: tuple[int, ...], action_dim: int
) -> Params:
    """Shared params from zero examples of one observation and one action."""
    obs = jnp.zeros(obs_shape, networks.config.obs_dtype)
    return networks.init(key, obs, jnp.zeros((action_dim,), jnp.float32))


def params_structure(networks: Networks, obs_shape: tuple[int, ...], action_dim: int) -> Any:
    """The params tree as ``ShapeDtypeStruct`` s (no compute), to build the optimisers."""
    init = partial(init_params, networks, obs_shape=obs_shape, action_dim=action_dim)
    return jax.eval_shape(init, jax.random.key(0))


def onpolicy_parts(
    owner: str,
    config: Any,
    obs_space: gymnasium.spaces.Box,
    action_space: gymnasium.spaces.Box,
    heads: tuple[str, ...],
) -> dict[str, Any]:
    """The fields ``make_ppo``/``make_ipg`` give their agent: config, networks, spaces, and
    one ``<head>_optimizer`` per head, training ``('torso', head)`` (``agents.base``).

    With ``config.joint_step`` the actor's optimizer trains the baseline head too (one Adam
    over the summed loss) and the baseline's changes nothing and keeps no state.
    """
    obs_shape, action_dim = check_spaces(owner, config.network, obs_space, action_space)
    networks = make_agent_networks(config.network, action_dim)
    example = params_structure(networks, obs_shape, action_dim)
    lr, eps = config.learning_rate, config.adam_eps
    optimizers = {
        f"{head}_optimizer": make_loss_optimizer(example, ("torso", head), lr, eps)
        for head in heads
    }
    if config.joint_step:
        joint = ("torso", "actor", "baseline")
        optimizers["actor_optimizer"] = make_loss_optimizer(example, joint, lr, eps)
        optimizers["baseline_optimizer"] = optax.set_to_zero()
    return {"config": config, "networks": networks, "obs_shape": obs_shape,
            "action_dim": action_dim, **optimizers}  # fmt: skip


def clipped_mean(networks: Networks, params: Params, f_s: jax.Array) -> jax.Array:
    """``mu(s) = clip(mean, -bound, bound)`` ``[..., A]`` from torso features ``[..., F]``."""
    mean, _ = networks.actor_apply(params, f_s)
    bound = networks.config.action_bound
    return jnp.clip(mean, -bound, bound)


def deterministic_action(networks: Networks, params: Params, obs: jax.Array) -> jax.Array:
    """The deterministic action, the clipped Gaussian mean ``[..., A]``, from images."""
    return clipped_mean(networks, params, networks.features(params, obs))


def clipped_gaussian_act(
    networks: Networks,
    params: Params,
    obs: jax.Array,
    key: PRNGKey,
    deterministic: bool,
    likelihood: str = "raw_sample",
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """Env actions ``[B, A]``: ``clip(u, -bound, bound)``, ``u ~ N(mu, sigma)``, or the
    clipped mean when ``deterministic``.

    ``extras['raw_action']`` is ``u`` (the mean when deterministic), and
    ``extras['stored_action']`` what the collector stores for the update's likelihood: ``u``
    with ``likelihood='raw_sample'``, the env action with ``'clipped_action'``.
    """
    if deterministic:
        action = deterministic_action(networks, params, obs)
        return action, {"raw_action": action, "stored_action": action}
    mean, log_std = networks.actor(params, obs)
    action, raw = sample_clipped_gaussian(key, mean, log_std, networks.config.action_bound)
    stored = raw if likelihood == "raw_sample" else action
    return action, {"raw_action": raw, "stored_action": stored}


def policy_log_prob(
    networks: Networks, params: Params, f_s: jax.Array, action: jax.Array, per_dimension: bool
) -> tuple[jax.Array, jax.Array]:
    """``(log pi(a|s), log_std)`` from torso features ``f_s [B, F]``: log-probs ``[B]``
    (joint) or ``[B, A]``, log-std ``[B, A]``."""
    mean, log_std = networks.actor_apply(params, f_s)
    log_pi = gaussian_log_prob_per_dim(action, mean, log_std)
    return (log_pi if per_dimension else jnp.sum(log_pi, axis=-1)), log_std


def policy_stats(
    log_pi: jax.Array, log_pi_old: jax.Array, log_std: jax.Array, epsilon: float
) -> Metrics:
    """Diagnostics of one actor step.

    ``approx_kl`` is the non-negative estimator ``mean((rho - 1) - log rho)`` of
    KL(old || new) on the joint log-probs; ``clip_fraction`` the fraction of ratios (per
    dimension where the ratios are) outside ``[1 - eps, 1 + eps]``; ``entropy`` the mean joint
    Gaussian entropy (differentiable, for an entropy bonus).
    """
    log_ratio = jax.lax.stop_gradient(log_pi - log_pi_old)
    joint = log_ratio if log_ratio.ndim == 1 else jnp.sum(log_ratio, axis=-1)
    return {
        "approx_kl": jnp.mean(jnp.expm1(joint) - joint),
        "clip_fraction": jnp.mean(jnp.abs(jnp.expm1(log_ratio)) > epsilon),
        "entropy": jnp.mean(gaussian_entropy(log_std)),
    }


def value_regression(prediction: jax.Array, target: jax.Array, broadcast: bool) -> jax.Array:
    """The baseline's loss on ``[B]`` values and lambda-returns: element-wise MSE, or the
    original IPG's ``[B, B]`` broadcast (``losses.value.broadcast_mse_loss``)."""
    return (broadcast_mse_loss if broadcast else mse_loss)(prediction, target)


def baseline_loss(
    params: Params, networks: Networks, batch: SeasonBatch, broadcast: bool = False
) -> tuple[jax.Array, Metrics]:
    """``mean((G^lambda - V(s))^2)`` on a minibatch, element-wise ``[B]`` against ``[B]``
    (or :func:`value_regression`'s broadcast)."""
    return value_regression(networks.value(params, batch.obs), batch.target, broadcast), {}


def _actor_loss_on_images(
    params: Params, actor_loss: ActorLoss, networks: Networks, obs: jax.Array
) -> tuple[jax.Array, Metrics]:
    return actor_loss(params, networks.features(params, obs))


def actor_then_baseline_step(
    state: Any,
    actor_loss: ActorLoss,
    actor_optimizer: optax.GradientTransformation,
    baseline_optimizer: optax.GradientTransformation,
    networks: Networks,
    batch: SeasonBatch,
    broadcast: bool = False,
) -> tuple[Any, Metrics]:
    """One actor step on ``actor_loss``, then one baseline step on ``batch`` (the original's
    order; ``broadcast``: :func:`value_regression`). ``state`` has ``params``,
    ``actor_opt_state``, ``baseline_opt_state``.
    """
    params, actor_opt, _, actor_aux = gradient_step(
        _actor_loss_on_images, actor_optimizer, state.params, state.actor_opt_state,
        actor_loss, networks, batch.obs,
    )  # fmt: skip
    params, baseline_opt, value_loss, _ = gradient_step(
        baseline_loss, baseline_optimizer, params, state.baseline_opt_state, networks, batch,
        broadcast,
    )  # fmt: skip
    state = state.replace(params=params, actor_opt_state=actor_opt, baseline_opt_state=baseline_opt)
    return state, {**prefixed(actor_aux, "actor"), "baseline/loss": value_loss}


def _joint_loss(
    params: Params,
    actor_loss: ActorLoss,
    networks: Networks,
    batch: SeasonBatch,
    baseline_coef: float,
    broadcast: bool,
) -> tuple[jax.Array, tuple[Metrics, jax.Array]]:
    """``L_actor + c_V mean((G^lambda - V(s))^2)`` with the torso run once on ``batch.obs``."""
    f_s = networks.features(params, batch.obs)
    actor, actor_aux = actor_loss(params, f_s)
    value = value_regression(networks.value_apply(params, f_s), batch.target, broadcast)
    return actor + baseline_coef * value, (actor_aux, value)


def joint_step(
    state: Any,
    actor_loss: ActorLoss,
    optimizer: optax.GradientTransformation,
    networks: Networks,
    batch: SeasonBatch,
    baseline_coef: float,
    broadcast: bool = False,
) -> tuple[Any, Metrics]:
    """One step of ``optimizer`` (on ``state.actor_opt_state``) on the joint loss
    ``L_actor + baseline_coef * L_V`` (Stable-Baselines3's PPO, with ``vf_coef``)."""
    params, opt_state, _, (actor_aux, value_loss) = gradient_step(
        _joint_loss, optimizer, state.params, state.actor_opt_state,
        actor_loss, networks, batch, baseline_coef, broadcast,
    )  # fmt: skip
    state = state.replace(params=params, actor_opt_state=opt_state)
    return state, {**prefixed(actor_aux, "actor"), "baseline/loss": value_loss}


def minibatch_step(agent: Any, state: Any, actor_loss: ActorLoss, batch: SeasonBatch):
    """The configured minibatch step of a PPO or IPG ``agent`` (module docstring)."""
    cfg = agent.config
    if cfg.joint_step:
        return joint_step(state, actor_loss, agent.actor_optimizer, agent.networks, batch,
                          cfg.baseline_coef, cfg.baseline_broadcast)  # fmt: skip
    return actor_then_baseline_step(state, actor_loss, agent.actor_optimizer,
                                    agent.baseline_optimizer, agent.networks, batch,
                                    cfg.baseline_broadcast)  # fmt: skip
