"""A season's update, less the losses: the passes over it in chunks (values, old log-probs),
its advantages and targets, the flattened batch, the per-epoch minibatch scan, the early
stop and the per-epoch means (``jaxvis.agents.onpolicy``).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from jaxvis.agents.base import EPOCH_RAN
from jaxvis.agents.onpolicy.config import OnPolicyConfig
from jaxvis.agents.onpolicy.steps import SeasonBatch, StepFn, policy_log_prob
from jaxvis.losses import gae, normalize_advantages
from jaxvis.networks import Networks
from jaxvis.types import Metrics, Params, PRNGKey, Transition


def map_in_chunks(fn: Callable[..., Any], chunk: int, *xs: Any) -> Any:
    """``fn(*xs)``, for an ``fn`` whose output rows depend only on the same rows of its inputs
    (a forward pass without batch statistics), run ``chunk`` rows of the leading axis at a time.

    A ``lax.map`` over the full chunks (one chunk's program, compiled once), then one call on
    the remaining rows; ``chunk=0``, or no more rows than ``chunk``, calls ``fn`` once. A host
    loop is not possible here: the update's stages are jitted (``training.updates``).
    """
    rows = jax.tree.leaves(xs)[0].shape[0]
    if chunk == 0 or rows <= chunk:
        return fn(*xs)
    whole = rows - rows % chunk
    head = jax.tree.map(lambda x: x[:whole].reshape(-1, chunk, *x.shape[1:]), xs)
    out = jax.lax.map(lambda args: fn(*args), head)
    out = jax.tree.map(lambda y: y.reshape(whole, *y.shape[2:]), out)
    if whole == rows:
        return out
    tail = fn(*jax.tree.map(lambda x: x[whole:], xs))
    return jax.tree.map(lambda a, b: jnp.concatenate([a, b]), out, tail)


# extra(f_s, action) -> per-step values [B, ...] from the torso features of the states.
ExtraFn = Callable[[jax.Array, jax.Array], Any]


class SeasonPasses(NamedTuple):
    """What the update takes from the params that collected the season, per step ``[N]``.

    Attributes:
        value: ``V(s_t)``.
        next_value: ``V(s'_t)``.
        log_pi_old: behaviour log-probs ``[N]`` (joint) or ``[N, A]`` of the stored actions.
        extra: what the agent's ``extra(f_s, action)`` gave (IPG's control variate), or None.
    """

    value: jax.Array
    next_value: jax.Array
    log_pi_old: jax.Array
    extra: Any


def _passes(
    networks: Networks,
    params: Params,
    per_dimension: bool,
    extra: ExtraFn | None,
    obs: jax.Array,
    next_obs: jax.Array,
    action: jax.Array,
) -> SeasonPasses:
    """One chunk's passes: the torso once on the states, once on the next states."""
    f_s = networks.features(params, obs)
    log_pi_old, _ = policy_log_prob(networks, params, f_s, action, per_dimension)
    more = None if extra is None else extra(f_s, action)
    return SeasonPasses(networks.value_apply(params, f_s), networks.value(params, next_obs),
                        log_pi_old, more)  # fmt: skip


def season_passes(
    networks: Networks,
    params: Params,
    rollout: Transition,
    per_dimension: bool,
    chunk: int,
    extra: ExtraFn | None = None,
) -> SeasonPasses:
    """The season's no-gradient passes (module docstring), ``chunk`` steps at a time
    (:func:`map_in_chunks`; 0: the whole season in one pass); rows in time-major order."""
    obs, next_obs, action = flatten_season((rollout.obs, rollout.next_obs, rollout.action))
    fn = partial(_passes, networks, params, per_dimension, extra)
    return jax.lax.stop_gradient(map_in_chunks(fn, chunk, obs, next_obs, action))


def gae_targets(
    rollout: Transition,
    v_tm1: jax.Array,
    v_t: jax.Array,
    gamma: float,
    gae_lambda: float,
    time_limit_as_terminal: bool,
) -> tuple[jax.Array, jax.Array]:
    """GAE per env (vmapped over ``E``) from the values ``V(s_t)``, ``V(s'_t)`` ``[T, E]``;
    returns ``(A, G^lambda)`` ``[T, E]`` (:func:`season_advantages`)."""
    terminated = rollout.terminated
    if time_limit_as_terminal:
        env_limit = jnp.asarray(rollout.truncated).at[-1].set(False)
        terminated = jnp.asarray(terminated) | env_limit
    gae_fn = partial(gae, gamma=gamma, lambda_=gae_lambda)
    adv = jax.vmap(gae_fn, in_axes=1, out_axes=1)(
        rollout.reward, terminated, rollout.truncated, v_tm1, v_t
    )
    return jax.lax.stop_gradient(adv), jax.lax.stop_gradient(adv + v_tm1)


def season_advantages(
    networks: Networks,
    params: Params,
    rollout: Transition,
    gamma: float,
    gae_lambda: float,
    time_limit_as_terminal: bool,
) -> tuple[jax.Array, jax.Array]:
    """GAE per env (vmapped over ``E``) from the baseline; returns ``(A, G^lambda)`` ``[T, E]``.

    ``V(s'_t)`` is evaluated on the stored true ``next_obs``, so truncated steps bootstrap
    from their final observation (``jaxvis.losses.returns``); ``time_limit_as_terminal``
    reproduces the original, which treated time limits as terminal. The season's last row
    ``t = T - 1`` is the harness's cut (``jaxvis.training.collect``), which the original did
    not have (its episodes ran on across seasons), so it bootstraps under either setting; an
    env time limit that falls on that very step bootstraps with it. (The agents take the
    values from :func:`season_passes`, with the log-probs; this is the same in one pass.)
    """
    v_tm1 = networks.value(params, rollout.obs)
    v_t = networks.value(params, rollout.next_obs)
    return gae_targets(rollout, v_tm1, v_t, gamma, gae_lambda, time_limit_as_terminal)


def prepare_season(
    networks: Networks,
    params: Params,
    rollout: Transition,
    config: OnPolicyConfig,
    extra: ExtraFn | None = None,
) -> tuple[SeasonPasses, jax.Array, jax.Array]:
    """The season's passes in ``config.season_chunk`` chunks, and from them GAE's
    ``(A, G^lambda)`` ``[T, E]`` (:func:`season_advantages`)."""
    passes = season_passes(networks, params, rollout, config.per_dimension_ratio,
                           config.season_chunk, extra)  # fmt: skip
    v_tm1, v_t = (v.reshape(rollout.reward.shape) for v in passes[:2])
    adv, target = gae_targets(rollout, v_tm1, v_t, config.gamma, config.gae_lambda,
                              config.time_limit_as_terminal)  # fmt: skip
    return passes, adv, target


def flatten_season(tree: Any) -> Any:
    """``[T, E, ...] -> [T * E, ...]`` on every leaf (time-major order)."""
    return jax.tree.map(lambda x: jnp.reshape(x, (-1, *x.shape[2:])), tree)


def season_batch(
    rollout: Transition, log_pi_old: jax.Array, signal: jax.Array, target: jax.Array
) -> SeasonBatch:
    """The flattened season with its behaviour log-probs ``[N(, A)]`` and the signal
    (advantages ``[T, E]``) normalised over the season (:func:`make_season_batch`)."""
    obs, action = flatten_season((rollout.obs, rollout.action))
    return SeasonBatch(
        obs=obs,
        action=action,
        log_pi_old=jax.lax.stop_gradient(log_pi_old),
        signal=normalize_advantages(signal.reshape(-1)),
        target=target.reshape(-1),
    )


def make_season_batch(
    networks: Networks,
    params: Params,
    rollout: Transition,
    signal: jax.Array,
    target: jax.Array,
    per_dimension: bool,
) -> SeasonBatch:
    """Flattens the season and adds the behaviour log-probs and the normalised signal (the
    agents take the log-probs from :func:`season_passes`; this is the same in one pass).

    Args:
        signal: ``[T, E]`` raw learning signal (advantages), normalised here over the season.
        target: ``[T, E]`` lambda-returns.
    """
    obs, action = flatten_season((rollout.obs, rollout.action))
    f_s = networks.features(params, obs)
    log_pi_old, _ = policy_log_prob(networks, params, f_s, action, per_dimension)
    return season_batch(rollout, log_pi_old, signal, target)


def minibatch_indices(key: PRNGKey, num_samples: int, num_minibatches: int) -> jax.Array:
    """A random permutation of ``num_samples`` split into int32 ``[M, num_samples / M]``."""
    if num_samples % num_minibatches:
        raise ValueError(
            f"the season has T * E = {num_samples} steps, not divisible by "
            f"num_minibatches={num_minibatches}"
        )
    order = jax.random.permutation(key, num_samples).astype(jnp.int32)
    return order.reshape(num_minibatches, -1)


def take_minibatch(batch: SeasonBatch, idx: jax.Array) -> SeasonBatch:
    """The minibatch of ``batch`` at the indices ``idx [B]`` (a row of
    :func:`minibatch_indices`)."""
    return jax.tree.map(lambda x: x[idx], batch)


def _take_step(step_fn: StepFn, batch: SeasonBatch, carry: Any, idx: jax.Array):
    return step_fn(carry, take_minibatch(batch, idx))


def scan_minibatches(
    step_fn: StepFn,
    carry: Any,
    batch: SeasonBatch,
    key: PRNGKey,
    num_minibatches: int,
    unroll: bool = False,
) -> tuple[Any, Metrics]:
    """One epoch: ``step_fn(carry, minibatch)`` on each minibatch of a fresh permutation.

    ``unroll=True`` unrolls the minibatch loop: XLA:CPU runs CNN update steps inside a while
    loop about 20x slower than unrolled (``benchmarks/scan_vs_loop.py``), so the host-driven
    update (``jaxvis.training.updates``) compiles its epochs unrolled.

    Returns the final carry and the metrics averaged over the minibatches.
    """
    idx = minibatch_indices(key, batch.signal.shape[0], num_minibatches)
    carry, metrics = jax.lax.scan(
        partial(_take_step, step_fn, batch), carry, idx, unroll=num_minibatches if unroll else 1
    )
    return carry, jax.tree.map(jnp.mean, metrics)


def kl_exceeded(target_kl: float, metrics: Metrics) -> jax.Array:
    """bool ``[]``: the epoch's mean ``actor/approx_kl`` exceeds ``target_kl``."""
    return jnp.mean(metrics["actor/approx_kl"]) > target_kl


def _epoch_mean(ran: jax.Array, values: jax.Array, skip_nan: bool) -> jax.Array:
    """Mean of per-epoch ``values`` over the epochs that ran (and, ``skip_nan``, where the
    value is defined); NaN where no epoch counts."""
    counted = (ran > 0) & ~jnp.isnan(values) if skip_nan else ran > 0
    return jnp.sum(jnp.where(counted, values, 0.0)) / jnp.sum(counted)


def finish_season(
    state: Any, metrics: Metrics, sparse: tuple[str, ...] = ()
) -> tuple[Any, Metrics]:
    """End of a season's update: count it (``state.step + 1``) and average the per-epoch
    metrics ``[num_epochs]`` over the epochs that ran (all of them unless ``target_kl``
    stopped the update early; ``update/epochs`` counts them). The ``sparse`` metrics are NaN
    in an epoch where they are undefined (a replay batch without a success) and average over
    the epochs where they are defined; a NaN anywhere else stays, so a diverged loss shows."""
    metrics = dict(metrics)
    ran = metrics.pop(EPOCH_RAN, None)
    if ran is None:
        ran = jnp.ones(jax.tree.leaves(metrics)[0].shape, jnp.float32)
    means = {name: _epoch_mean(ran, m, name in sparse) for name, m in metrics.items()}
    return state.replace(step=state.step + 1), {**means, "update/epochs": jnp.sum(ran)}
