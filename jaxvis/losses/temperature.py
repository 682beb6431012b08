"""SAC temperature: the default target entropy and the loss on ``log_alpha``."""

import chex
import jax
import jax.numpy as jnp


def default_target_entropy(action_dim: int) -> float:
    """The usual SAC heuristic ``H_target = -action_dim`` (-3 for Kuka)."""
    return -float(action_dim)


def temperature_loss(
    log_alpha: chex.Numeric, log_pi: chex.Array, target_entropy: float
) -> jax.Array:
    """SAC temperature loss ``-alpha mean(log pi(a|s) + H_target)``, ``alpha = exp(log_alpha)``.

    Haarnoja et al. 2018b, eq. 18, parametrised by ``log_alpha`` so that ``alpha > 0`` (the
    original trained ``alpha`` itself, which can go negative). ``log_pi`` is a constant here.
    The gradient ``-alpha mean(log pi + H_target)`` raises ``alpha`` while the policy entropy
    ``-mean(log pi)`` is below the target and lowers it otherwise.

    Args:
        log_alpha: scalar, the trained parameter.
        log_pi: ``[B]`` joint log-probs of actions sampled from the current policy.
        target_entropy: ``H_target``, usually :func:`default_target_entropy`.

    Returns:
        Scalar loss.
    """
    chex.assert_rank([log_alpha, log_pi], [0, 1])
    chex.assert_type([log_alpha, log_pi], float)
    alpha = jnp.exp(log_alpha)
    return -alpha * jnp.mean(jax.lax.stop_gradient(log_pi) + target_entropy)
