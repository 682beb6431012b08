"""Policy losses: PPO's clipped surrogate (joint or per-dimension ratios), SAC's actor loss,
the deterministic policy gradient term and IPG's interpolation of the two policy gradients.

Losses take batches ``[B]`` (or ``[B, A]`` for per-dimension log-probs), are scalar and are
*minimised*. Advantage-like inputs and old log-probs are treated as constants
(``stop_gradient``), so the losses can be differentiated directly in the new policy's params.
"""

import chex
import jax
import jax.numpy as jnp

NORMALIZE_EPS = 1e-8  # added to the std in normalize_advantages


def normalize_advantages(adv: chex.Array, eps: float = NORMALIZE_EPS) -> jax.Array:
    """``(A - mean(A)) / (std(A) + eps)`` over all elements (any shape, e.g. ``[T]``/``[T, B]``).

    The original used ``eps = 1e-10`` over the whole 1024-step season.
    """
    chex.assert_type(adv, float)
    return (adv - jnp.mean(adv)) / (jnp.std(adv) + eps)


def clipped_surrogate(ratio: chex.Array, adv: chex.Array, epsilon: float) -> jax.Array:
    """Elementwise PPO objective ``min(rho A, clip(rho, 1 - eps, 1 + eps) A)`` (to maximise).

    Schulman et al. 2017, eq. 7. ``ratio`` and ``adv`` broadcast against each other.
    """
    clipped = jnp.clip(ratio, 1.0 - epsilon, 1.0 + epsilon)
    return jnp.minimum(ratio * adv, clipped * adv)


def clipped_surrogate_loss(
    log_pi_t: chex.Array,
    log_pi_old_t: chex.Array,
    adv_t: chex.Array,
    epsilon: float,
    per_dimension: bool = False,
) -> jax.Array:
    """PPO clipped surrogate loss ``-mean(min(rho A, clip(rho, 1 - eps, 1 + eps) A))``.

    ``rho = exp(log_pi_t - log_pi_old_t)``. With ``per_dimension=False`` the log-probs are the
    joint (summed over action dimensions) ones, ``[B]``: the standard PPO ratio. With
    ``per_dimension=True`` they are per-dimension, ``[B, A]``, each dimension gets its own
    ratio ``rho_{b,d}``, the advantage is shared across dimensions and the mean is over
    ``b, d`` (the original kukacam code).

    Args:
        log_pi_t: ``[B]`` (joint) or ``[B, A]`` (per-dimension) log-probs under the new policy.
        log_pi_old_t: the same shape, log-probs under the policy that collected the data.
        adv_t: ``[B]`` advantages or learning signals (IPG), usually normalised.
        epsilon: clip range, 0.2 by default in the configs.
        per_dimension: selects the log-prob layout above.

    Returns:
        Scalar loss.
    """
    chex.assert_rank(adv_t, 1)
    chex.assert_rank([log_pi_t, log_pi_old_t], 2 if per_dimension else 1)
    chex.assert_equal_shape([log_pi_t, log_pi_old_t])
    chex.assert_equal_shape_prefix([log_pi_t, adv_t], 1)
    chex.assert_type([log_pi_t, log_pi_old_t, adv_t], float)
    ratio = jnp.exp(log_pi_t - jax.lax.stop_gradient(log_pi_old_t))
    adv = jax.lax.stop_gradient(adv_t)
    if per_dimension:
        adv = adv[:, None]
    return -jnp.mean(clipped_surrogate(ratio, adv, epsilon))


def sac_actor_loss(
    log_pi: chex.Array, q1: chex.Array, q2: chex.Array, alpha: chex.Numeric
) -> jax.Array:
    """SAC actor loss ``mean(alpha log pi(a|s) - min(Q1, Q2)(s, a))``, ``a ~ pi(.|s)``.

    Haarnoja et al. 2018b, eq. 7 with the twin-critic minimum. ``a`` is the reparameterised
    sample, so gradients reach the actor through both ``log_pi`` and the ``Q`` values.
    ``alpha`` is a constant here (its own loss is in ``temperature.py``).

    Args:
        log_pi: ``[B]`` joint log-probs of the sampled actions.
        q1: ``[B]`` first critic at ``(s, a)``.
        q2: ``[B]`` second critic at ``(s, a)``.
        alpha: scalar temperature.

    Returns:
        Scalar loss.
    """
    chex.assert_rank([log_pi, q1, q2, alpha], [1, 1, 1, 0])
    chex.assert_equal_shape([log_pi, q1, q2])
    chex.assert_type([log_pi, q1, q2], float)
    alpha = jax.lax.stop_gradient(alpha)
    return jnp.mean(alpha * log_pi - jnp.minimum(q1, q2))


def dpg_loss(q_mu: chex.Array) -> jax.Array:
    """Deterministic policy gradient loss ``-mean_{s~B} Q(s, mu(s))`` (Silver et al. 2014).

    ``q_mu`` ``[B]`` must be computed from ``mu(s)`` with gradients, so differentiating
    reaches the actor through the critic (DDPG style); the critic's own params get gradients
    too, which the caller's optimiser leaves untouched.
    """
    chex.assert_rank(q_mu, 1)
    chex.assert_type(q_mu, float)
    return -jnp.mean(q_mu)


def ipg_actor_loss(
    log_pi_t: chex.Array,
    log_pi_old_t: chex.Array,
    signal_t: chex.Array,
    q_mu: chex.Array,
    nu: float,
    off_policy_weight: float,
    epsilon: float,
    per_dimension: bool = False,
) -> jax.Array:
    """Interpolated policy gradient loss (Gu et al. 2017, Alg. 1, with PPO's clipped term).

        L = (1 - nu) L_clip(rho, l) + b (-mean_{s~replay} Q_w(s, mu(s)))

    ``L_clip`` is :func:`clipped_surrogate_loss` on the on-policy minibatch with learning
    signal ``l``; the second term is :func:`dpg_loss` on a replay batch. Without the control
    variate ``l = A`` and ``b = nu``; with it ``l = A - A_w`` (:func:`taylor_advantage`) and
    ``b = 1``, because the control variate's analytic correction ``(1 - nu) E[grad Q]`` joins
    the ``nu E[grad Q]`` term. The original effectively used ``b = nu / 128``.

    Args:
        log_pi_t: ``[B]`` (or ``[B, A]`` per-dimension) log-probs under the new policy.
        log_pi_old_t: the same shape, under the behaviour policy.
        signal_t: ``[B]`` learning signal ``l``.
        q_mu: ``[B']`` ``Q_w(s, mu(s))`` on replay states, with gradients through ``mu``.
        nu: interpolation weight in ``[0, 1]`` (0: PPO only; 1: off-policy term only).
        off_policy_weight: ``b`` above.
        epsilon: PPO clip range.
        per_dimension: per-dimension ratios, as in :func:`clipped_surrogate_loss`.

    Returns:
        Scalar loss.
    """
    on_policy = clipped_surrogate_loss(log_pi_t, log_pi_old_t, signal_t, epsilon, per_dimension)
    return (1.0 - nu) * on_policy + off_policy_weight * dpg_loss(q_mu)


def taylor_advantage(dq_da_t: chex.Array, a_t: chex.Array, mu_t: chex.Array) -> jax.Array:
    """First-order Taylor control variate ``A_w(s, a) = grad_a Q_w(s, a)|_{a = mu(s)} (a - mu(s))``.

    Gu et al. 2017 (Q-Prop, eq. 7): the linearisation of ``Q_w(s, a) - Q_w(s, mu(s))``
    around the policy mean. (The original multiplied ``Q`` itself, not its action gradient,
    by ``a - mu``.) Treated as a constant part of the learning signal.

    Args:
        dq_da_t: ``[B, A]`` action gradient of ``Q_w`` at ``mu(s)``.
        a_t: ``[B, A]`` actions taken.
        mu_t: ``[B, A]`` policy means.

    Returns:
        ``[B]`` control-variate advantages, gradients stopped.
    """
    chex.assert_rank([dq_da_t, a_t, mu_t], 2)
    chex.assert_equal_shape([dq_da_t, a_t, mu_t])
    chex.assert_type([dq_da_t, a_t, mu_t], float)
    return jax.lax.stop_gradient(jnp.sum(dq_da_t * (a_t - mu_t), axis=-1))
