"""A pure replay buffer of ``E`` env streams that stores every image frame once.

Layout. The buffer holds ``E`` parallel streams (stream ``e`` = env ``e``), each with a ring of
``C = ceil(capacity / E)`` transition slots and a ring of ``N`` frame slots. A *frame* is the
newest image of an observation: ``obs[-1]`` of a host ``FrameStack`` observation ``(F,
*frame_shape)`` when the buffer is made with ``frame_stack=F > 1``, or the whole observation
with the default ``frame_stack=1``, whatever its rank or dtype (an ``(H, W, C)`` image, a float
vector, a ``(2, H, W, C)`` (state, goal) pair or two-camera image, which therefore need no
special case). Stacking is explicit because the shape cannot tell: the buffer used to read
every ``uint8`` rank-4 observation as a stack, so it kept only ``obs[-1]`` of such pairs and
rebuilt the rest from neighbouring frames, silently returning wrong observations. Frames carry
absolute indices per stream (frame ``f`` lives in slot ``f % N``), and each transition stores
the absolute indices of its observation's frames (``[F]`` for stacks) instead of pixels.

Adding one step of ``E`` envs (:func:`add`) writes, per stream, the newest frame of
``next_obs`` and, only where an episode starts, the newest frame of ``obs`` too: otherwise
``obs`` is the previous step's ``next_obs``, already stored. So an episode of ``L`` steps
costs ``L + 1`` frames (its first observation plus ``L`` next observations, the last one
being the episode's true final frame) however large ``F`` is. An episode starts after a step
flagged ``terminated`` or ``truncated``, at the first add, and wherever ``obs``'s newest frame
differs from the last stored frame (a run resumed on freshly reset envs): the buffer never
stitches frames across such a break.

Stacks are rebuilt from indices exactly as ``FrameStack`` builds them: at an episode start all
``F`` slots point at the first frame, and every step drops the oldest index and appends the
new one, so the indices are those of the last ``F`` frames clamped at the episode's first.

Sampling (:func:`sample`) is uniform with replacement over *sampleable* transitions: those still
in the transition ring whose episode's first transition is still in the transition ring with
its frames still in the frame ring. The episode's first frame is its oldest and frame indices
never decrease, so that test covers the whole stack and the next frame; and it keeps every
sampled transition's desired goal (the episode's initial observation, :func:`desired_goal`)
and later transitions (HER's hindsight goals) reachable. A transition whose frames or episode
start were overwritten is never sampled, hence wrap-around drops the oldest, no sample mixes
two episodes' frames, and an episode of more than ``C`` steps is sampleable only for its first
``C`` positions while they are kept.

Frame-ring sizing: ``N = C + ceil(extra_frames * C) + F``. The last ``C`` adds write ``C``
frames plus one per episode start among them, and the oldest kept transition may reach ``F``
frames further back (its stack history and own obs frame). So every kept transition whose
episode start is kept stays sampleable while the kept episodes average at least
``1 / extra_frames`` steps (4 at the default 0.25; Kuka's average about 8, the original's 128
episodes per 1024-step season, docs/protocol.md §1); with shorter episodes the oldest kept
transitions become unsampleable a little before the transition ring overwrites them. The
kept tail of an episode whose first transition the ring overwrote is unsampleable too.
:func:`size` counts the sampleable ones. For 20000 Kuka
transitions (48x48x3, stack 7) the state is about 174 MB, against 1.9 GB for both stacks per
transition.

Episode bookkeeping (for HER): each transition keeps its stream-local ``episode_id`` and its
position ``episode_step`` in that episode, and a per-stream table indexed by
``episode_id % C`` keeps how many transitions each episode has stored so far (an unfinished
episode's count grows). Kept transitions span fewer than ``C`` consecutive episode ids, so the
table never aliases. See :class:`EpisodeInfo` for how to reach an episode's later transitions.

All functions are pure and jittable; donate the state in the jitted caller so that ``add``
updates the frame ring in place.
"""

import math
from typing import NamedTuple

import chex
import flax.struct
import jax
import jax.numpy as jnp

from jaxvis.types import PRNGKey, Transition

DEFAULT_CAPACITY = 20000  # replay capacity of the paper's code (transitions, all streams)
DEFAULT_EXTRA_FRAMES = 0.25  # frame slots per transition slot for episodes' extra frames


@flax.struct.dataclass
class BufferState:
    """Frame rings, per-transition records and stream cursors (arrays only).

    ``E`` streams, ``C`` transition slots and ``N`` frame slots per stream, ``F`` stack size
    (the trailing ``F`` axes are absent with ``frame_stack=1``).

    Attributes:
        frames: obs dtype ``[E, N, *frame_shape]``; absolute frame ``f`` is in slot ``f % N``.
        frame_count: int32 ``[E]``, frames written per stream so far.
        last_frame: obs dtype ``[E, *frame_shape]``, a copy of each stream's newest frame.
            ``add`` compares the next obs with it instead of reading ``frames``: on XLA:CPU
            any read of ``frames`` in ``add`` made the in-place writes copy the whole ring
            (about 50 ms per add for a 20000-slot Kuka buffer).
        obs_frames: int32 ``[E, C(, F)]``, absolute frame indices of each transition's obs.
        action: ``[E, C, *action_shape]``, as added.
        reward: ``[E, C]``, as added.
        terminated: bool ``[E, C]``.
        truncated: bool ``[E, C]``.
        episode_id: int32 ``[E, C]``, stream-local episode counter of each transition.
        episode_step: int32 ``[E, C]``, position of each transition in its episode (0 first).
        episode_length: int32 ``[E, C]``, transitions stored so far by episode ``i`` at
            ``[e, i % C]``.
        current_episode: int32 ``[E]``, the episode the next add continues or starts.
        current_step: int32 ``[E]``, its next position; 0 means the next add starts it.
        step_count: int32 scalar, adds so far (transition ``t`` is in slot ``t % C``).
    """

    frames: jax.Array
    frame_count: jax.Array
    last_frame: jax.Array
    obs_frames: jax.Array
    action: jax.Array
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    episode_id: jax.Array
    episode_step: jax.Array
    episode_length: jax.Array
    current_episode: jax.Array
    current_step: jax.Array
    step_count: jax.Array


class EpisodeInfo(NamedTuple):
    """Where sampled transitions sit in their episodes, all int32 ``[B]``.

    The transition at position ``k`` (``0 <= k < length``) of the same episode is in the
    same stream at slot ``(slot + k - step) % C``; all of them are stored with their frames
    whenever the transition at ``slot`` is sampleable (the first by the sampleable rule, later
    ones because they are newer).

    Attributes:
        stream: env stream of the transition.
        slot: its slot in the stream's transition ring.
        episode_id: stream-local episode counter (unique per stream, not across streams).
        step: position in the episode, 0 for the episode's first transition.
        length: transitions the episode has stored so far (its length ``L`` once it ended).
    """

    stream: jax.Array
    slot: jax.Array
    episode_id: jax.Array
    step: jax.Array
    length: jax.Array


def _slots(state: BufferState) -> tuple[int, int]:
    """(transition slots ``C``, frame slots ``N``) per stream."""
    return state.episode_id.shape[1], state.frames.shape[1]


def _stacked(state: BufferState) -> bool:
    return state.obs_frames.ndim == 3


def _push(stack: jax.Array, index: jax.Array) -> jax.Array:
    """FrameStack's step on frame indices: drop the oldest, append ``index`` ([...] -> [..., F]).

    For unstacked observations (``stack`` of the same rank as ``index``) the result is ``index``.
    """
    if stack.ndim == index.ndim:
        return index
    return jnp.concatenate([stack[..., 1:], index[..., None]], axis=-1)


def _newest_index(stack: jax.Array, batch_rank: int) -> jax.Array:
    """The newest frame index of each stack ``[..., (F)]`` with ``batch_rank`` leading axes."""
    return stack[..., -1] if stack.ndim > batch_rank else stack


def _check_sizes(capacity: int, num_envs: int, extra_frames: float) -> None:
    if num_envs < 1:
        raise ValueError(f"num_envs must be positive, got {num_envs}")
    if capacity < num_envs:
        raise ValueError(f"capacity must be at least num_envs={num_envs}, got {capacity}")
    if extra_frames < 0:
        raise ValueError(f"extra_frames must be non-negative, got {extra_frames}")


def _check_frame_stack(frame_stack: int) -> None:
    if isinstance(frame_stack, bool) or not isinstance(frame_stack, int) or frame_stack < 1:
        raise ValueError(f"frame_stack={frame_stack!r} is not allowed; allowed: an int >= 1")


def _check_stack_shape(frame_stack: int, obs: jax.Array) -> None:
    # Catches a frame_stack that disagrees with the env's stacks; a (2, ...) pair passed with
    # frame_stack=2 still passes, which is why only the caller can say what is a stack.
    if frame_stack > 1 and (obs.ndim < 2 or obs.shape[0] != frame_stack):
        raise ValueError(
            f"frame_stack={frame_stack} needs observations shaped ({frame_stack}, "
            f"*frame_shape) of rank >= 2, got {obs.dtype}{obs.shape}"
        )


def _check_example(example: Transition) -> None:
    if not isinstance(example, Transition):
        raise ValueError(f"example must be a Transition, got {type(example).__name__}")
    obs, next_obs = jnp.asarray(example.obs), jnp.asarray(example.next_obs)
    if obs.shape != next_obs.shape or obs.dtype != next_obs.dtype:
        raise ValueError(
            f"example obs {obs.dtype}{obs.shape} and next_obs {next_obs.dtype}"
            f"{next_obs.shape} must match"
        )
    for name in ("reward", "terminated", "truncated"):
        if jnp.ndim(getattr(example, name)) != 0:
            raise ValueError(f"example {name} must be a scalar (one transition, no env axis)")


def _check_batch(state: BufferState, batch: Transition) -> None:
    if not isinstance(batch, Transition):
        raise ValueError(f"batch must be a Transition, got {type(batch).__name__}")
    num_envs = state.frame_count.shape[0]
    stack_shape = state.obs_frames.shape[2:]
    chex.assert_shape(
        [batch.obs, batch.next_obs], (num_envs, *stack_shape, *state.frames.shape[2:])
    )
    chex.assert_shape(batch.action, (num_envs, *state.action.shape[2:]))
    chex.assert_shape([batch.reward, batch.terminated, batch.truncated], (num_envs,))
    fields = (batch.obs, batch.next_obs, batch.action, batch.reward, batch.terminated)
    stored = (state.frames, state.frames, state.action, state.reward, state.terminated)
    chex.assert_type([*fields, batch.truncated], [x.dtype for x in (*stored, state.truncated)])


def _zero_rows(x: jax.Array, num_envs: int, slots: int) -> jax.Array:
    """Zeros ``[num_envs, slots, *x.shape]`` of ``x``'s dtype."""
    x = jnp.asarray(x)
    return jnp.zeros((num_envs, slots, *x.shape), x.dtype)


def _checked_obs(
    example: Transition, capacity: int, num_envs: int, extra_frames: float, frame_stack: int
) -> jax.Array:
    """``example.obs`` as an array, after every check of :func:`init`'s arguments."""
    _check_sizes(capacity, num_envs, extra_frames)
    _check_frame_stack(frame_stack)
    _check_example(example)
    obs = jnp.asarray(example.obs)
    _check_stack_shape(frame_stack, obs)
    return obs


def init(
    example: Transition,
    capacity: int = DEFAULT_CAPACITY,
    num_envs: int = 1,
    extra_frames: float = DEFAULT_EXTRA_FRAMES,
    frame_stack: int = 1,
) -> BufferState:
    """An empty buffer of ``num_envs`` streams for transitions shaped like ``example``.

    Args:
        example: one ``Transition`` without an env axis (only shapes and dtypes are used).
        capacity: transitions kept over all streams; each stream keeps
            ``ceil(capacity / num_envs)``.
        num_envs: ``E``, the env streams that every :func:`add` carries.
        extra_frames: frame-ring slots per transition slot beyond one, for the extra frame
            every episode stores (module docstring, "Frame-ring sizing").
        frame_stack: ``F``. With ``F > 1`` observations are host ``FrameStack`` stacks
            ``[F, *frame_shape]`` and each frame is stored once; with 1 every observation,
            whatever its rank or dtype (``uint8 [H, W, C]``, ``uint8 [2, H, W, C]`` (state,
            goal) pairs, a float vector), is one frame stored whole. It is not guessed from
            the shape: ``uint8 [2, H, W, C]`` pairs read as stacks came back wrong.

    Raises:
        ValueError: for a non-positive ``num_envs``, ``capacity < num_envs``, negative
            ``extra_frames``, an example that is not one transition, a ``frame_stack`` that
            is not an int >= 1, or ``F > 1`` with observations not shaped ``[F, ...]``.
    """
    obs = _checked_obs(example, capacity, num_envs, extra_frames, frame_stack)
    stacked = frame_stack > 1
    stack_shape, frame_shape = (obs.shape[:1], obs.shape[1:]) if stacked else ((), obs.shape)
    slots = -(-capacity // num_envs)
    # Per-episode extra frames, plus the oldest kept transition's stack history and obs frame.
    frame_slots = slots + math.ceil(extra_frames * slots) + frame_stack
    counters, per_env = jnp.zeros((num_envs, slots), jnp.int32), jnp.zeros(num_envs, jnp.int32)
    return BufferState(
        frames=jnp.zeros((num_envs, frame_slots, *frame_shape), obs.dtype),
        frame_count=per_env,
        last_frame=jnp.zeros((num_envs, *frame_shape), obs.dtype),
        obs_frames=jnp.zeros((num_envs, slots, *stack_shape), jnp.int32),
        action=_zero_rows(example.action, num_envs, slots),
        reward=_zero_rows(example.reward, num_envs, slots),
        terminated=_zero_rows(example.terminated, num_envs, slots),
        truncated=_zero_rows(example.truncated, num_envs, slots),
        episode_id=counters,
        episode_step=counters,
        episode_length=counters,
        current_episode=per_env,
        current_step=per_env,
        step_count=jnp.zeros((), jnp.int32),
    )


def _episode_starts(state: BufferState, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Which streams start an episode with this step (bool ``[E]``), and its episode ids."""
    newest = obs[:, -1] if _stacked(state) else obs
    continues = jnp.all((newest == state.last_frame).reshape(newest.shape[0], -1), axis=1)
    running = state.current_step > 0
    # A running episode whose obs is not the last stored frame was cut without a flag (envs
    # reset on resume): open a new episode rather than stitch frames across the break.
    broken = running & ~continues
    return ~running | broken, state.current_episode + broken.astype(jnp.int32)


def _write_frames(
    state: BufferState, batch: Transition, start: jax.Array
) -> tuple[BufferState, jax.Array]:
    """Stores next_obs's newest frame, and obs's where ``start``; returns obs's frame indices."""
    slots, frame_slots = _slots(state)
    stacked = _stacked(state)
    streams = jnp.arange(start.shape[0])
    count, starts = state.frame_count, start.astype(jnp.int32)
    # Without a start obs's frame is already stored (as frame count - 1); writing it anyway
    # lands in the slot that next_obs's frame overwrites just after, keeping shapes fixed.
    frames = state.frames.at[streams, count % frame_slots].set(
        batch.obs[:, -1] if stacked else batch.obs
    )
    obs_index = count - 1 + starts
    newest = batch.next_obs[:, -1] if stacked else batch.next_obs
    frames = frames.at[streams, (obs_index + 1) % frame_slots].set(newest)
    previous = state.obs_frames[:, (state.step_count - 1) % slots]
    # At a start every stack slot repeats the first frame, as FrameStack pads.
    fresh = jnp.broadcast_to(obs_index[:, None], previous.shape) if stacked else obs_index
    start_rows = start[:, None] if stacked else start
    obs_frames = jnp.where(start_rows, fresh, _push(previous, obs_index))
    state = state.replace(frames=frames, frame_count=count + 1 + starts, last_frame=newest)
    return state, obs_frames


def add(state: BufferState, batch: Transition) -> BufferState:
    """Appends one env step of all ``E`` streams, overwriting each stream's oldest when full.

    Args:
        state: the buffer.
        batch: ``Transition`` with leading axis ``[E]``: row ``e`` always from env ``e`` and
            successive adds in time order, ``next_obs`` the true next observation (the final
            one where ``terminated | truncated``). Dtypes and shapes as in ``init``'s example.

    Returns:
        The buffer with the step appended.
    """
    _check_batch(state, batch)
    slots, _ = _slots(state)
    start, episode = _episode_starts(state, batch.obs)
    state, obs_frames = _write_frames(state, batch, start)
    step = jnp.where(start, 0, state.current_step)
    rows = {
        "obs_frames": obs_frames,
        "action": batch.action,
        "reward": batch.reward,
        "terminated": batch.terminated,
        "truncated": batch.truncated,
        "episode_id": episode,
        "episode_step": step,
    }
    slot = state.step_count % slots
    state = state.replace(**{k: getattr(state, k).at[:, slot].set(v) for k, v in rows.items()})
    ended = batch.terminated | batch.truncated
    streams = jnp.arange(start.shape[0])
    return state.replace(
        episode_length=state.episode_length.at[streams, episode % slots].set(step + 1),
        current_episode=jnp.where(ended, episode + 1, episode),
        current_step=jnp.where(ended, 0, step + 1),
        step_count=state.step_count + 1,
    )


def _oldest_frames(state: BufferState) -> jax.Array:
    """Int32 ``[E, C]``: the oldest frame index of each slot's obs (its stack's first)."""
    return state.obs_frames[..., 0] if _stacked(state) else state.obs_frames


def sampleable(state: BufferState) -> jax.Array:
    """Bool ``[E, C]``: the slot holds a transition whose episode's first transition is still
    in the transition ring with all its frames still in the frame ring.

    The first transition is ``episode_step`` adds older, so it is kept iff the slot's age
    (adds since it was written, minus one) plus ``episode_step`` is below ``C``. Its frames are
    the episode's oldest (every stack slot points at the first frame), so when they are kept
    every frame of the episode's later transitions is kept too.
    """
    slots, frame_slots = _slots(state)
    slot = jnp.arange(slots)
    written = slot < state.step_count
    age = (state.step_count - 1 - slot) % slots
    first_kept = age + state.episode_step < slots
    first = (slot - state.episode_step) % slots
    first_frames = jnp.take_along_axis(_oldest_frames(state), first, axis=1)
    return written & first_kept & (first_frames >= (state.frame_count - frame_slots)[:, None])


def size(state: BufferState) -> jax.Array:
    """Int32 scalar: the number of sampleable transitions over all streams."""
    return jnp.sum(sampleable(state), dtype=jnp.int32)


def can_sample(state: BufferState, min_size: int) -> jax.Array:
    """Bool scalar: at least ``min_size`` transitions are sampleable."""
    return size(state) >= min_size


def sample_indices(
    state: BufferState, key: PRNGKey, batch_size: int
) -> tuple[jax.Array, jax.Array]:
    """(stream, slot), int32 ``[batch_size]`` each, uniform with replacement over sampleable.

    The ``r``-th sampleable slot (row-major over ``[E, C]``) is the first whose running count
    of sampleable slots exceeds ``r``. An empty buffer gives the last slot; guard with
    :func:`can_sample`.
    """
    mask = sampleable(state).reshape(-1)
    running = jnp.cumsum(mask, dtype=jnp.int32)
    draws = jax.random.randint(key, (batch_size,), 0, jnp.maximum(running[-1], 1))
    flat = jnp.minimum(jnp.searchsorted(running, draws, side="right"), mask.size - 1)
    slots, _ = _slots(state)
    return (flat // slots).astype(jnp.int32), (flat % slots).astype(jnp.int32)


def _observations(state: BufferState, stream: jax.Array, frames: jax.Array) -> jax.Array:
    """Observations ``[B, (F,) *frame_shape]`` from absolute frame indices ``[B(, F)]``."""
    _, frame_slots = _slots(state)
    rows = stream[:, None] if _stacked(state) else stream
    return state.frames[rows, frames % frame_slots]


def gather(state: BufferState, stream: jax.Array, slot: jax.Array) -> Transition:
    """The transitions at ``(stream, slot)`` (int ``[B]``), stacks rebuilt: ``Transition [B]``."""
    chex.assert_equal_shape([stream, slot])
    obs_frames = state.obs_frames[stream, slot]
    next_frames = _push(obs_frames, _newest_index(obs_frames, stream.ndim) + 1)
    return Transition(
        obs=_observations(state, stream, obs_frames),
        action=state.action[stream, slot],
        reward=state.reward[stream, slot],
        next_obs=_observations(state, stream, next_frames),
        terminated=state.terminated[stream, slot],
        truncated=state.truncated[stream, slot],
    )


def sample(state: BufferState, key: PRNGKey, batch_size: int) -> Transition:
    """``batch_size`` transitions uniform with replacement over the sampleable ones."""
    return gather(state, *sample_indices(state, key, batch_size))


def episode_info(state: BufferState, stream: jax.Array, slot: jax.Array) -> EpisodeInfo:
    """The episode bookkeeping of the transitions at ``(stream, slot)`` (int ``[B]``)."""
    slots, _ = _slots(state)
    episode = state.episode_id[stream, slot]
    return EpisodeInfo(
        stream=stream,
        slot=slot,
        episode_id=episode,
        step=state.episode_step[stream, slot],
        length=state.episode_length[stream, episode % slots],
    )


def episode_slot(state: BufferState, info: EpisodeInfo, position: jax.Array) -> jax.Array:
    """Int32 ``[B]``: the slot, in stream ``info.stream``, of position ``position`` (int
    ``[B]``, ``0 <= position < info.length``) of each transition's episode."""
    slots, _ = _slots(state)
    return ((info.slot + position - info.step) % slots).astype(jnp.int32)


def desired_goal(state: BufferState, stream: jax.Array, slot: jax.Array) -> jax.Array:
    """The desired goal of the transitions at ``(stream, slot)`` (int ``[B]``): their
    episode's initial observation, ``[B, (F,) *frame_shape]`` (a stack of the first frame).

    It is the obs of the episode's first transition, at slot ``(slot - episode_step) % C`` of
    the same stream, which :func:`sampleable` guarantees is still stored.
    """
    chex.assert_equal_shape([stream, slot])
    slots, _ = _slots(state)
    first = (slot - state.episode_step[stream, slot]) % slots
    return _observations(state, stream, state.obs_frames[stream, first])
