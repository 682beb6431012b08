"""Advantage and return estimators over one trajectory, keeping termination apart from truncation.

All functions are unbatched (rlax style): they take one time-major trajectory of length ``T``
and are vmapped by the caller over any batch axis (``jax.vmap(gae, in_axes=1, out_axes=1)``
for ``[T, B]`` data).

Notation (rlax): step ``t`` goes from ``s_t`` to ``s'_t`` with reward ``r_t``;
``v_tm1[t] = V(s_t)`` is the value of the state the step starts from and ``v_t[t] = V(s'_t)``
the value of the *true* next state. For a truncated step ``s'_t`` is the real final
observation (the ``SAME_STEP`` vector env puts it in ``info``), not the next episode's reset
observation, so ``v_t`` never mixes two episodes.

Episode ends of either kind cut the lambda-trace, but only termination removes the bootstrap:

    delta_t = r_t + gamma (1 - terminated_t) v_t - v_tm1
    A_t     = delta_t + gamma lambda (1 - terminated_t) (1 - truncated_t) A_{t+1}

The last step of the trajectory (e.g. the end of a 1024-step season) has ``A = delta``, which
bootstraps from its own ``v_t``. ``time_limit_as_terminal=True`` reproduces the original code,
which treated time-limit ends as terminal (no bootstrap through truncation).
"""

import chex
import jax
import jax.numpy as jnp


def episode_discounts(
    terminated_t: chex.Array,
    truncated_t: chex.Array,
    gamma: float,
    time_limit_as_terminal: bool = False,
) -> tuple[jax.Array, jax.Array]:
    """Per-step bootstrap and trace discounts from the two end flags.

    Args:
        terminated_t: ``[T]`` bool or float, 1 where ``s'_t`` is a terminal state.
        truncated_t: ``[T]`` bool or float, 1 where the episode was cut by a time limit.
        gamma: discount factor.
        time_limit_as_terminal: treat truncation as termination (the original's behaviour).

    Returns:
        ``(discount_t, trace_t)``, both float32 ``[T]``: ``discount_t = gamma (1 - terminated_t)``
        multiplies ``v_t`` in the one-step target, and
        ``trace_t = gamma (1 - terminated_t) (1 - truncated_t)`` carries the trace to ``t + 1``.
    """
    chex.assert_rank([terminated_t, truncated_t], 1)
    chex.assert_equal_shape([terminated_t, truncated_t])
    terminated = jnp.asarray(terminated_t, jnp.float32)
    truncated = jnp.asarray(truncated_t, jnp.float32)
    if time_limit_as_terminal:
        terminated = jnp.maximum(terminated, truncated)
    not_terminated = 1.0 - terminated
    return gamma * not_terminated, gamma * not_terminated * (1.0 - truncated)


def gae(
    r_t: chex.Array,
    terminated_t: chex.Array,
    truncated_t: chex.Array,
    v_tm1: chex.Array,
    v_t: chex.Array,
    gamma: float,
    lambda_: float,
    time_limit_as_terminal: bool = False,
) -> jax.Array:
    """Generalised advantage estimation (Schulman et al. 2016, eq. 16) with truncation.

    ``A_t = delta_t + gamma lambda (1 - terminated_t)(1 - truncated_t) A_{t+1}`` with
    ``delta_t = r_t + gamma (1 - terminated_t) v_t - v_tm1``; see the module docstring.
    With ``lambda_ = 1`` this is the bootstrapped discounted return minus ``v_tm1``; with
    ``lambda_ = 0`` it is the TD error.

    Args:
        r_t: ``[T]`` float rewards.
        terminated_t: ``[T]`` bool or float termination flags.
        truncated_t: ``[T]`` bool or float truncation flags.
        v_tm1: ``[T]`` float ``V(s_t)``.
        v_t: ``[T]`` float ``V(s'_t)`` of the true next states (final obs where truncated).
        gamma: discount factor.
        lambda_: trace parameter in ``[0, 1]``.
        time_limit_as_terminal: treat truncation as termination (no bootstrap through it).

    Returns:
        ``[T]`` float32 advantages. Gradients flow into ``v_tm1`` and ``v_t``; callers that
        use the result as a fixed target wrap it in ``jax.lax.stop_gradient``.
    """
    chex.assert_rank([r_t, v_tm1, v_t], 1)
    chex.assert_type([r_t, v_tm1, v_t], float)
    chex.assert_equal_shape([r_t, terminated_t, truncated_t, v_tm1, v_t])
    discount_t, trace_t = episode_discounts(
        terminated_t, truncated_t, gamma, time_limit_as_terminal
    )
    delta_t = r_t + discount_t * v_t - v_tm1

    def _backward(acc: jax.Array, xs: tuple[jax.Array, jax.Array]) -> tuple[jax.Array, jax.Array]:
        delta, trace = xs
        acc = delta + lambda_ * trace * acc
        return acc, acc

    init = jnp.zeros((), delta_t.dtype)
    _, advantages = jax.lax.scan(_backward, init, (delta_t, trace_t), reverse=True)
    return advantages


def lambda_returns(
    r_t: chex.Array,
    terminated_t: chex.Array,
    truncated_t: chex.Array,
    v_tm1: chex.Array,
    v_t: chex.Array,
    gamma: float,
    lambda_: float,
    time_limit_as_terminal: bool = False,
) -> jax.Array:
    """Lambda-returns ``G^lambda_t = A_t + V(s_t)``, the regression targets of ``V``.

    Arguments as in :func:`gae`. Returns ``[T]`` float32.
    """
    advantages = gae(
        r_t, terminated_t, truncated_t, v_tm1, v_t, gamma, lambda_, time_limit_as_terminal
    )
    return advantages + v_tm1
