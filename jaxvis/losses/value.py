"""Critic targets and value losses: the soft Bellman target (SAC), TD(0) (IPG's Q) and MSE.

Targets are per transition (rlax style, rank-0 inputs) and are vmapped by the caller over the
batch. Transition notation: ``(s_tm1, a_tm1, r_t, terminated_t, s_t)`` with ``a_t ~ pi(.|s_t)``
(SAC) or the target actor's mean (IPG). Only termination removes the bootstrap: a step cut by
a time limit still bootstraps from its true final observation ``s_t``.
"""

import chex
import jax
import jax.numpy as jnp


def soft_q_target(
    r_t: chex.Numeric,
    terminated_t: chex.Numeric,
    q1_t: chex.Numeric,
    q2_t: chex.Numeric,
    log_pi_t: chex.Numeric,
    gamma: float,
    alpha: chex.Numeric,
) -> jax.Array:
    """Soft Bellman target with twin target critics (Haarnoja et al. 2018b, eqs. 3 and 5).

        y = r_t + gamma (1 - terminated_t) (min(Q1'(s_t, a_t), Q2'(s_t, a_t)) - alpha log pi_t)

    Both target critics enter the minimum (the original used the online second critic).

    Args:
        r_t: scalar reward.
        terminated_t: scalar bool or float, 1 where ``s_t`` is terminal. Truncation is not
            an input: it never zeroes the bootstrap.
        q1_t: scalar first target critic at ``(s_t, a_t)``.
        q2_t: scalar second target critic at ``(s_t, a_t)``.
        log_pi_t: scalar ``log pi(a_t|s_t)``.
        gamma: discount factor.
        alpha: scalar temperature (0 gives the hard target).

    Returns:
        Scalar float32 target, with gradients stopped.
    """
    chex.assert_rank([r_t, terminated_t, q1_t, q2_t, log_pi_t, alpha], 0)
    chex.assert_type([r_t, q1_t, q2_t, log_pi_t], float)
    not_terminated = 1.0 - jnp.asarray(terminated_t, jnp.float32)
    soft_v_t = jnp.minimum(q1_t, q2_t) - alpha * log_pi_t
    return jax.lax.stop_gradient(r_t + gamma * not_terminated * soft_v_t)


def td_target(
    r_t: chex.Numeric, terminated_t: chex.Numeric, q_t: chex.Numeric, gamma: float
) -> jax.Array:
    """TD(0) target ``y = r_t + gamma (1 - terminated_t) Q'(s_t, mu'(s_t))`` (IPG's critic).

    :func:`soft_q_target` with one critic and ``alpha = 0``. Scalars in, scalar out.
    """
    zero = jnp.zeros((), jnp.float32)
    return soft_q_target(r_t, terminated_t, q_t, q_t, zero, gamma, zero)


def mse_loss(prediction: chex.Array, target: chex.Array) -> jax.Array:
    """``mean((target - prediction)^2)`` with the target held constant.

    The shapes must match exactly (``[B]`` against ``[B]``): a ``[B, 1]`` prediction against a
    ``[B]`` target is refused instead of broadcasting to ``[B, B]`` as in the original V and Q
    losses.
    """
    chex.assert_equal_shape([prediction, target])
    chex.assert_type([prediction, target], float)
    return jnp.mean(jnp.square(jax.lax.stop_gradient(target) - prediction))


def broadcast_mse_loss(prediction: chex.Array, target: chex.Array) -> jax.Array:
    """The original's IPG baseline loss: ``mean_{i, j} (target_j - prediction_i)^2``.

    A ``[B]`` target against a ``[B, 1]`` prediction broadcasts to ``[B, B]``. Its gradient,
    ``-(2 / B) (mean(target) - prediction_i)`` for each ``i``, is that of :func:`mse_loss`
    against the batch-mean target ``mean(target)``: every prediction is pulled to the block
    mean, not to its own target. (The value is larger by ``var(target)``.)

    Args:
        prediction: ``[B]``.
        target: ``[B]``, held constant.
    """
    chex.assert_rank([prediction, target], 1)
    chex.assert_equal_shape([prediction, target])
    chex.assert_type([prediction, target], float)
    target = jax.lax.stop_gradient(target)
    return jnp.mean(jnp.square(target[None, :] - prediction[:, None]))


def broadcast_td_loss(
    q_tm1: chex.Array, r_t: chex.Array, terminated_t: chex.Array, q_t: chex.Array, gamma: float
) -> jax.Array:
    """The original's IPG critic loss: ``mean_{i, j} (r_j + gamma (1 - d_j) Q'_i - Q_i)^2``.

    ``r + gamma (1 - d) Q'`` with ``r, d`` of shape ``[B]`` and ``Q'`` of shape ``[B, 1]`` is
    ``[B, B]``, ``y[i, j] = r_j + gamma (1 - d_j) Q'_i``, regressed by ``Q [B, 1]``. The
    gradient on ``Q_i`` is that of the element-wise TD loss against
    ``mean(r) + gamma (1 - mean(d)) Q'_i``: no transition's own reward reaches its own Q.

    Args:
        q_tm1: ``[B]`` ``Q(s, a)``.
        r_t: ``[B]`` rewards.
        terminated_t: ``[B]`` bool or float terminal flags.
        q_t: ``[B]`` bootstrap values ``Q'(s', mu'(s'))``, held constant.
        gamma: discount.
    """
    chex.assert_rank([q_tm1, r_t, terminated_t, q_t], 1)
    chex.assert_equal_shape([q_tm1, r_t, terminated_t, q_t])
    not_terminated = 1.0 - jnp.asarray(terminated_t, jnp.float32)
    y = r_t[None, :] + gamma * not_terminated[None, :] * q_t[:, None]
    return jnp.mean(jnp.square(jax.lax.stop_gradient(y) - q_tm1[:, None]))
