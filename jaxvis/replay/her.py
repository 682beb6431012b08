"""Hindsight experience replay (HER) for single-goal image envs, relabelled on device.

The protocol and the original's HER are in docs/protocol.md §10.

Goals are never stored per transition. The desired goal of every episode is its initial
observation (as in the original code, whose second reset image was the goal), which the
replay buffer already holds as the obs of the episode's first transition
(:func:`jaxvis.replay.buffer.desired_goal`). Hindsight goals are drawn at *sample* time from
the buffer's per-slot episode bookkeeping (stable-baselines3 ``HerReplayBuffer`` style), so an
episode split over several host seasons is relabelled as a whole, and the hindsight reward of
the ``-F`` variants uses the feature params current at the update, not those at insertion.

For the transition at position ``i`` of an episode with ``L`` transitions stored so far and
next observations ``s'_0 .. s'_{L-1}``, the hindsight goal ``g`` is

- ``future``: ``s'_j`` with ``j`` uniform in ``{i, ..., L-1}`` (``j = i`` allowed, as in the
  original);
- ``final``: ``s'_{L-1}``;
- ``success``: a uniform entry of a bounded :class:`SuccessStore` of next observations that
  earned env reward 1 (from any episode); ``final`` while the store is empty;

and the hindsight reward is ``r = 1[d(g, s'_i) < h]`` with ``d = ||phi(g) - phi(s'_i)||_2``
and ``phi`` the normalised pixels ``x / 255`` (the whole array, stacks included) or, for
``-F``, the feature network's output. The relabelled ``terminated`` is ``r = 1`` or env
termination; with ``ignore_env_termination`` it is ``r = 1`` alone, as in the original.

The threshold is absolute by default (``threshold_scale='absolute'``, the paper's ``h = 0.3``
on either distance). On features that makes ``-F`` call nearly every goal reached: the
untrained torso maps one Kuka episode's frames a median 0.011 apart (pixels: 1.5), so every
relabelled copy gets ``r = 1`` whatever its goal, in the original as here. With
``threshold_scale='median'`` the distance is divided by the batch's median distance between
the next observations of *different* draws, ``median_b d(s'_b, s'_{b+1})`` (rows of one
batch), so ``h`` is a fraction of the typical distance between two replay states on either
``phi``, whatever the features' scale. The fraction of relabelled copies rewarded is logged
per season (``her/relabel_reward_rate``, :func:`relabel_reward_rate`).

:func:`her_sample` returns ``n = B / (k + 1)`` uniformly drawn env transitions with their
desired goal, env reward and env termination, followed by ``k`` relabelled copies of them
(``k = 1``: the original's 1:1 mix of env and relabelled transitions). Everything here is pure
and jittable with static ``batch_size``, ``config`` and ``features_fn``, and vmaps over a
leading seed axis of the buffer state, store and key.
"""

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import chex
import flax.struct
import jax
import jax.numpy as jnp

from jaxvis.replay import buffer
from jaxvis.replay.buffer import BufferState, EpisodeInfo
from jaxvis.types import GoalTransition, PRNGKey, Transition

STRATEGIES = ("future", "final", "success")
THRESHOLD_SCALES = ("absolute", "median")
HER_NAMES = ("none", *STRATEGIES, *(f"{s}-F" for s in STRATEGIES))

FeaturesFn = Callable[[jax.Array], jax.Array]  # obs [B, ...] -> features [B, D]
TreeT = TypeVar("TreeT")


def _reject(name: str, value: object, allowed: str) -> None:
    from jaxvis.validation import reject

    reject("HERConfig", name, value, allowed)


@dataclass(frozen=True, kw_only=True)
class HERConfig:
    """How transitions are relabelled (docs/protocol.md §10)."""

    strategy: str  # hindsight goal source: 'future' | 'final' | 'success'
    feature_distance: bool = False  # the "-F" variants: distance on features, not pixels
    threshold: float = 0.3  # h: goal reached iff distance < h (original: 0.3)
    # 'absolute': h in the distance's own units (the paper); 'median': h times the batch's
    # median distance between different draws' next observations (module docstring).
    threshold_scale: str = "absolute"
    k: int = 1  # relabelled copies per sampled transition (original: 1)
    success_capacity: int = 1000  # SuccessStore size (original: deque maxlen 1000)
    # True reproduces the original: a relabelled copy is terminal only if its goal is reached.
    ignore_env_termination: bool = False

    def __post_init__(self) -> None:
        if self.strategy not in STRATEGIES:
            _reject("strategy", self.strategy, str(STRATEGIES))
        if self.threshold_scale not in THRESHOLD_SCALES:
            _reject("threshold_scale", self.threshold_scale, str(THRESHOLD_SCALES))
        for name in ("feature_distance", "ignore_env_termination"):
            if not isinstance(getattr(self, name), bool):
                _reject(name, getattr(self, name), "True or False")
        if isinstance(self.threshold, bool) or not (
            isinstance(self.threshold, int | float) and 0 < self.threshold < math.inf
        ):
            _reject("threshold", self.threshold, "a finite float > 0")
        for name in ("k", "success_capacity"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                _reject(name, value, "an int >= 1")


def parse_her(name: str, **options: Any) -> HERConfig | None:
    """The config of a CLI HER name: None for 'none', ``HERConfig(strategy=s, **options)``
    for 's' and ``HERConfig(strategy=s, feature_distance=True, **options)`` for 's-F'.

    Raises:
        ValueError: for a name not in ``HER_NAMES``, listing them, or a bad option value.
    """
    if name not in HER_NAMES:
        raise ValueError(f"her={name!r} is not allowed; allowed: {HER_NAMES}")
    if name == "none":
        return None
    strategy, _, suffix = name.partition("-")
    return HERConfig(strategy=strategy, feature_distance=suffix == "F", **options)


def her_name(config: HERConfig | None) -> str:
    """The CLI name of a HER config, the inverse of :func:`parse_her` on its strategy:
    ``'none'``, ``'future'``, ``'future-F'``, ..."""
    if config is None:
        return "none"
    return f"{config.strategy}-F" if config.feature_distance else config.strategy


@flax.struct.dataclass
class SuccessStore:
    """A ring of next observations that earned env reward 1 (arrays only).

    Attributes:
        goals: obs dtype ``[K, *obs_shape]``; success ``n`` is in slot ``n % K``.
        count: int32 scalar, successes added so far (``min(count, K)`` slots are filled).
    """

    goals: jax.Array
    count: jax.Array


def success_init(
    obs_shape: tuple[int, ...], capacity: int = 1000, dtype: jnp.dtype = jnp.uint8
) -> SuccessStore:
    """An empty store of ``capacity`` observations shaped ``obs_shape`` (stack axis included).

    Raises:
        ValueError: for ``capacity < 1``.
    """
    if capacity < 1:
        raise ValueError(f"capacity must be >= 1, got {capacity}")
    return SuccessStore(
        goals=jnp.zeros((capacity, *obs_shape), dtype), count=jnp.zeros((), jnp.int32)
    )


def success_add(store: SuccessStore, next_obs: jax.Array, reward: jax.Array) -> SuccessStore:
    """Appends the rows of ``next_obs`` ``[B, *obs_shape]`` whose ``reward`` ``[B]`` is exactly
    1, in row order, overwriting the oldest stored ones when full."""
    capacity = store.goals.shape[0]
    chex.assert_shape(next_obs, (None, *store.goals.shape[1:]))
    chex.assert_shape(reward, next_obs.shape[:1])
    hits = reward == 1
    rank = jnp.cumsum(hits, dtype=jnp.int32) - 1  # position among this call's successes
    total = jnp.sum(hits, dtype=jnp.int32)
    # Only the newest `capacity` successes of one call survive, so the written slots are unique.
    keep = hits & (rank >= total - capacity)
    index = jnp.where(keep, (store.count + rank) % capacity, capacity)  # capacity: dropped
    goals = store.goals.at[index].set(next_obs.astype(store.goals.dtype), mode="drop")
    return SuccessStore(goals=goals, count=store.count + total)


def _normalised(obs: jax.Array) -> jax.Array:
    """float32 ``[B, D]``: uint8 pixels scaled to [0, 1], other observations as they are."""
    scale = 1 / 255 if obs.dtype == jnp.uint8 else 1.0
    return obs.reshape(obs.shape[0], -1).astype(jnp.float32) * scale


def median_neighbour_distance(achieved: jax.Array) -> jax.Array:
    """float32 ``[]``: ``median_b ||phi_b - phi_{b+1}||_2`` over rows ``[B, D]`` (cyclic), the
    typical distance between two different draws of one batch (module docstring)."""
    return jnp.median(jnp.linalg.norm(achieved - jnp.roll(achieved, 1, axis=0), axis=-1))


def _reached(
    achieved: jax.Array, goal: jax.Array, threshold: float, scale: str = "absolute"
) -> jax.Array:
    """float32 ``[B]``: ``1[||goal - achieved||_2 < threshold]`` over the rows ``[B, D]``, the
    threshold times :func:`median_neighbour_distance` with ``scale='median'``."""
    distance = jnp.linalg.norm(goal - achieved, axis=-1)
    if scale == "median":
        threshold = threshold * median_neighbour_distance(achieved)
    return (distance < threshold).astype(jnp.float32)


def hindsight_reward(
    achieved: jax.Array, goal: jax.Array, threshold: float, scale: str = "absolute"
) -> jax.Array:
    """Pixel hindsight reward ``1[||g / 255 - s' / 255||_2 < h]``, float32 ``[B]``.

    Args:
        achieved: next observations ``s'`` ``[B, ...]`` (uint8 pixels are divided by 255,
            other dtypes used as they are); the norm is over the whole array of each row.
        goal: goals ``g``, same shape and dtype.
        threshold: ``h``.
        scale: ``'absolute'`` or ``'median'`` (module docstring).
    """
    chex.assert_equal_shape([achieved, goal])
    chex.assert_rank(achieved, {2, 3, 4, 5})
    return _reached(_normalised(achieved), _normalised(goal), threshold, scale)


def feature_hindsight_reward(
    features_fn: FeaturesFn,
    achieved: jax.Array,
    goal: jax.Array,
    threshold: float,
    scale: str = "absolute",
) -> jax.Array:
    """Feature hindsight reward ``1[||phi(g) - phi(s')||_2 < h]``, float32 ``[B]``.

    Args:
        features_fn: ``phi``, obs ``[2B, ...] -> [2B, D]``, e.g.
            ``functools.partial(networks.features, params)`` with the current params.
        achieved: next observations ``s'`` ``[B, ...]``.
        goal: goals ``g``, same shape and dtype.
        threshold: ``h``.
        scale: ``'absolute'`` or ``'median'`` (module docstring).
    """
    chex.assert_equal_shape([achieved, goal])
    # One forward pass over both halves.
    features = features_fn(jnp.concatenate([achieved, goal]))
    chex.assert_rank(features, 2)
    phi_achieved, phi_goal = jnp.split(features.astype(jnp.float32), 2)
    return _reached(phi_achieved, phi_goal, threshold, scale)


def _final_goals(state: BufferState, info: EpisodeInfo) -> jax.Array:
    """``s'_{L-1}`` of each transition's episode, ``[B, *obs_shape]``."""
    slot = buffer.episode_slot(state, info, info.length - 1)
    return buffer.gather(state, info.stream, slot).next_obs


def _future_goals(state: BufferState, info: EpisodeInfo, key: PRNGKey) -> jax.Array:
    """``s'_j``, ``j`` uniform in ``{i, ..., L-1}`` per transition, ``[B, *obs_shape]``."""
    position = jax.random.randint(key, info.step.shape, info.step, info.length)
    slot = buffer.episode_slot(state, info, position)
    return buffer.gather(state, info.stream, slot).next_obs


def _success_goals(
    state: BufferState, store: SuccessStore, info: EpisodeInfo, key: PRNGKey
) -> jax.Array:
    """A uniform stored success per transition, or ``s'_{L-1}`` while the store is empty."""
    filled = jnp.minimum(store.count, store.goals.shape[0])
    index = jax.random.randint(key, info.step.shape, 0, jnp.maximum(filled, 1))
    final = _final_goals(state, info)
    return jnp.where(store.count > 0, store.goals[index].astype(final.dtype), final)


def select_goals(
    state: BufferState,
    store: SuccessStore | None,
    info: EpisodeInfo,
    key: PRNGKey,
    strategy: str,
) -> jax.Array:
    """Hindsight goals ``[B, *obs_shape]`` for the transitions ``info`` by ``strategy``.

    ``store`` is only read by ``'success'`` and may be None otherwise.

    Raises:
        ValueError: for an unknown strategy, or ``'success'`` without a store.
    """
    if strategy == "future":
        return _future_goals(state, info, key)
    if strategy == "final":
        return _final_goals(state, info)
    if strategy != "success":
        raise ValueError(f"strategy={strategy!r} is not allowed; allowed: {STRATEGIES}")
    if store is None:
        raise ValueError("strategy='success' needs a SuccessStore, got None")
    obs_shape = (*state.obs_frames.shape[2:], *state.frames.shape[2:])
    chex.assert_shape(store.goals, (None, *obs_shape))
    return _success_goals(state, store, info, key)


def relabel(
    batch: Transition, goal: jax.Array, config: HERConfig, features_fn: FeaturesFn | None
) -> GoalTransition:
    """``batch`` ``[B]`` conditioned on hindsight ``goal`` ``[B, ...]``: hindsight reward and
    ``terminated = reached | env terminated`` (``reached`` alone with
    ``config.ignore_env_termination``); obs, action and truncation unchanged.

    Raises:
        ValueError: if ``config.feature_distance`` and ``features_fn`` is None.
    """
    if config.feature_distance and features_fn is None:
        raise ValueError("HERConfig.feature_distance=True needs a features_fn, got None")
    h, scale = config.threshold, config.threshold_scale
    if config.feature_distance:
        reward = feature_hindsight_reward(features_fn, batch.next_obs, goal, h, scale)
    else:
        reward = hindsight_reward(batch.next_obs, goal, h, scale)
    reached = reward > 0
    terminated = reached if config.ignore_env_termination else reached | batch.terminated
    return GoalTransition(*batch._replace(reward=reward, terminated=terminated), goal=goal)


def _repeat(tree: TreeT, k: int) -> TreeT:
    """Every leaf ``[n, ...]`` stacked ``k`` times along axis 0: ``[k * n, ...]``."""
    return jax.tree.map(lambda x: jnp.concatenate([x] * k), tree)


def her_sample(
    buffer_state: BufferState,
    success_store: SuccessStore | None,
    key: PRNGKey,
    batch_size: int,
    config: HERConfig,
    features_fn: FeaturesFn | None = None,
) -> GoalTransition:
    """``batch_size`` goal transitions: ``n = batch_size / (k + 1)`` env transitions drawn
    uniformly over the sampleable ones, then ``k`` relabelled copies of them.

    Row ``c * n + b`` is copy ``c`` of draw ``b``: copy 0 has the episode's desired goal (its
    initial observation), env reward and env termination; copies ``1..k`` each have their own
    hindsight goal (``config.strategy``) with :func:`relabel`'s reward and termination.

    Args:
        buffer_state: a replay buffer with at least one sampleable transition (guard with
            ``buffer.can_sample``).
        success_store: the store of env successes; may be None unless strategy is 'success'.
        key: PRNG key.
        batch_size: ``B``, static, a multiple of ``k + 1``.
        config: static HER config.
        features_fn: static ``obs -> features``, required iff ``config.feature_distance``.

    Raises:
        ValueError: for a batch size that is not a positive multiple of ``k + 1``, a missing
            ``features_fn`` or store.
    """
    if batch_size < 1 or batch_size % (config.k + 1) != 0:
        raise ValueError(
            f"batch_size={batch_size} must be a positive multiple of k + 1 = {config.k + 1}"
        )
    index_key, goal_key = jax.random.split(key)
    stream, slot = buffer.sample_indices(buffer_state, index_key, batch_size // (config.k + 1))
    batch = buffer.gather(buffer_state, stream, slot)
    base = GoalTransition(*batch, goal=buffer.desired_goal(buffer_state, stream, slot))
    info = _repeat(buffer.episode_info(buffer_state, stream, slot), config.k)
    goal = select_goals(buffer_state, success_store, info, goal_key, config.strategy)
    relabelled = relabel(_repeat(batch, config.k), goal, config, features_fn)
    return jax.tree.map(lambda *x: jnp.concatenate(x), base, relabelled)


def relabel_reward_rate(reward: jax.Array, k: int) -> jax.Array:
    """The fraction of relabelled copies rewarded, ``[...]``, from HER batch rewards
    ``[..., B]`` (:func:`her_sample`'s layout: the first ``B / (k + 1)`` rows are the env
    transitions, the rest their relabelled copies)."""
    batch_size = reward.shape[-1]
    return jnp.mean(reward[..., batch_size // (k + 1) :], axis=-1)
