"""Pure diagonal-Gaussian helpers for the policies (PPO/IPG clipped, SAC tanh-squashed).

All functions take ``mean`` and ``log_std`` of shape ``[..., A]`` (as returned by the actor
head) and work on any leading axes. Keys are explicit arguments.

Clipped Gaussian (PPO/IPG): ``u ~ N(mean, sigma^2)``, the env gets ``clip(u, -bound, bound)``.
Log-probs are plain Gaussian ones; per-dimension values give the original's per-dimension
PPO ratios, joint (summed) values the standard ones.

Tanh-squashed Gaussian (SAC): ``u ~ N(mean, sigma^2)``, ``a = bound * tanh(u)`` and

    log pi(a) = sum_d [ log N(u_d; mean_d, sigma_d) - log(1 - tanh(u_d)^2) - log(bound) ],

with ``log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2 u))``, exact and finite for all ``u``.
"""

import math

import jax
import jax.numpy as jnp

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


def gaussian_log_prob_per_dim(x: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """``log N(x_d; mean_d, exp(log_std_d)^2)`` for each dimension, ``[..., A]``."""
    z = (x - mean) * jnp.exp(-log_std)
    return -0.5 * jnp.square(z) - log_std - _HALF_LOG_2PI


def gaussian_log_prob(x: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """Joint log-density of the diagonal Gaussian (sum over the last axis), ``[...]``."""
    return jnp.sum(gaussian_log_prob_per_dim(x, mean, log_std), axis=-1)


def gaussian_entropy_per_dim(log_std: jax.Array) -> jax.Array:
    """``H_d = log_std_d + 0.5 (1 + log 2 pi)`` for each dimension, ``[..., A]``."""
    return log_std + 0.5 + _HALF_LOG_2PI


def gaussian_entropy(log_std: jax.Array) -> jax.Array:
    """Joint entropy of the diagonal Gaussian, ``[...]``."""
    return jnp.sum(gaussian_entropy_per_dim(log_std), axis=-1)


def sample_gaussian(key: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """Reparameterised sample ``u = mean + exp(log_std) * eps``, ``eps ~ N(0, I)``."""
    eps = jax.random.normal(key, mean.shape, mean.dtype)
    return mean + jnp.exp(log_std) * eps


def sample_clipped_gaussian(
    key: jax.Array, mean: jax.Array, log_std: jax.Array, bound: float = 1.0
) -> tuple[jax.Array, jax.Array]:
    """PPO/IPG sampling: returns ``(clip(u, -bound, bound), u)``, both ``[..., A]``.

    The clipped action goes to the env; ``u`` is returned too, so the caller decides which
    of the two its likelihood ratio is evaluated on.
    """
    u = sample_gaussian(key, mean, log_std)
    return jnp.clip(u, -bound, bound), u


def log_one_minus_tanh_sq(u: jax.Array) -> jax.Array:
    """Stable ``log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2 u))``, element-wise."""
    return 2.0 * (math.log(2.0) - u - jax.nn.softplus(-2.0 * u))


def tanh_gaussian_log_prob(
    u: jax.Array, mean: jax.Array, log_std: jax.Array, bound: float = 1.0
) -> jax.Array:
    """Log-density ``[...]`` of ``a = bound * tanh(u)`` given the pre-tanh value ``u``."""
    correction = jnp.sum(log_one_minus_tanh_sq(u), axis=-1) + u.shape[-1] * math.log(bound)
    return gaussian_log_prob(u, mean, log_std) - correction


def sample_tanh_gaussian(
    key: jax.Array, mean: jax.Array, log_std: jax.Array, bound: float = 1.0
) -> tuple[jax.Array, jax.Array]:
    """SAC sampling: reparameterised ``(a [..., A], log pi(a) [...])``.

    ``mean`` is the pre-tanh mean (actor built with ``squash_mean=False``).
    """
    u = sample_gaussian(key, mean, log_std)
    return bound * jnp.tanh(u), tanh_gaussian_log_prob(u, mean, log_std, bound)


def tanh_gaussian_mode(mean: jax.Array, bound: float = 1.0) -> jax.Array:
    """Deterministic SAC action ``bound * tanh(mean)``, ``[..., A]``."""
    return bound * jnp.tanh(mean)
