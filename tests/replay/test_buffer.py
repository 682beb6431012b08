"""Replay buffer properties: exact round trips (stacks, episode ends, truncation final frames),
wrap-around, frames never mixed across episodes, can_sample, one trace, the memory bound.

Streams come from a tiny counting env behind the real ``FrameStack`` wrapper: every frame's
pixels encode (episode, step, stream), so a stack or next observation that mixed two episodes,
steps or streams cannot equal the recorded one.
"""

import functools
import re

import chex
import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium import spaces

from jaxvis.envs.wrappers import FrameStack
from jaxvis.replay import (
    add,
    can_sample,
    desired_goal,
    episode_info,
    gather,
    init,
    sample,
    sample_indices,
    sampleable,
    size,
)
from jaxvis.types import Transition

LENGTHS = (1, 3, 5, 2)  # episode lengths cycled per stream: starts, ends and 1-step episodes

# Jitted once per shape: far fewer compiles than running the functions op by op.
_add = jax.jit(add)
_sample = jax.jit(sample, static_argnums=2)
_gather = jax.jit(gather)
_episode_info = jax.jit(episode_info)
_desired_goal = jax.jit(desired_goal)


class _Counting(gym.Env):
    """Frames ``uint8 [2, 2, 3]`` with pixels (episode, step, stream); episode ``k`` lasts
    ``LENGTHS[(k + stream) % 4]`` steps, ending terminated for even ``k``, truncated for odd."""

    observation_space = spaces.Box(0, 255, (2, 2, 3), np.uint8)
    action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)

    def __init__(self, stream: int) -> None:
        self.stream, self.episode, self.step_index = stream, -1, 0

    def _frame(self) -> np.ndarray:
        return np.broadcast_to(
            np.array([self.episode, self.step_index, self.stream], np.uint8), (2, 2, 3)
        ).copy()

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.episode, self.step_index = self.episode + 1, 0
        return self._frame(), {}

    def step(self, action):
        self.step_index += 1
        done = self.step_index >= LENGTHS[(self.episode + self.stream) % len(LENGTHS)]
        even = self.episode % 2 == 0
        return self._frame(), float(self.step_index), done and even, done and not even, {}


def _rows(num_envs: int, num_steps: int, stack: int | None) -> list[Transition]:
    """``num_steps`` rows ``Transition [E]`` (SAME_STEP autoreset); ``action[0]`` is a unique
    id ``t * E + e``."""
    envs = [
        _Counting(e) if stack is None else FrameStack(_Counting(e), stack) for e in range(num_envs)
    ]
    obs = [env.reset(seed=0)[0] for env in envs]
    rows = []
    for t in range(num_steps):
        fields = []
        for e, env in enumerate(envs):
            action = np.array([t * num_envs + e, 0.0], np.float32)
            next_obs, reward, terminated, truncated, _ = env.step(action)
            fields.append((obs[e], action, np.float32(reward), next_obs, terminated, truncated))
            obs[e] = env.reset()[0] if terminated or truncated else next_obs
        rows.append(Transition(*(np.stack(f) for f in zip(*fields, strict=True))))
    return rows


def _example(row: Transition) -> Transition:
    return jax.tree.map(lambda x: x[0], row)


def _fill(rows: list[Transition], capacity: int, extra_frames: float = 1.0, frame_stack: int = 1):
    """A buffer with ``rows`` added; ``extra_frames=1`` keeps every kept transition's frames
    (at most two frames per step), so only the transition ring evicts."""
    num_envs = rows[0].reward.shape[0]
    state = init(_example(rows[0]), capacity, num_envs, extra_frames, frame_stack=frame_stack)
    for row in rows:
        state = _add(state, row)
    return state


def _by_id(rows: list[Transition]) -> Transition:
    """All rows flattened to ``[T * E]``, indexed by the id in ``action[0]``."""
    return jax.tree.map(lambda *x: np.concatenate(x), *rows)


def _assert_matches_recorded(batch: Transition, recorded: Transition) -> None:
    ids = np.asarray(batch.action[:, 0]).astype(int)
    expected = jax.tree.map(lambda x: x[ids], recorded)
    for name, got, want in zip(Transition._fields, batch, expected, strict=True):
        np.testing.assert_array_equal(np.asarray(got), want, err_msg=name)


def _all_slots(num_envs: int, num_slots: int) -> tuple[jax.Array, jax.Array]:
    stream, slot = np.divmod(np.arange(num_envs * num_slots), num_slots)
    return jnp.asarray(stream, jnp.int32), jnp.asarray(slot, jnp.int32)


@pytest.mark.parametrize("stack", [3, None])
def test_every_slot_round_trips_with_stacks_starts_ends_and_truncations(stack):
    rows = _rows(num_envs=2, num_steps=12, stack=stack)
    state = _fill(rows, capacity=24, frame_stack=stack or 1)
    assert int(size(state)) == 24
    batch = _gather(state, *_all_slots(2, 12))
    _assert_matches_recorded(batch, _by_id(rows))
    # The data did contain episode starts, 1-step episodes, terminations and truncations.
    assert np.any(_by_id(rows).terminated) and np.any(_by_id(rows).truncated)


def test_float_vector_observations_round_trip():
    image_rows = _rows(num_envs=2, num_steps=10, stack=None)
    to_vector = lambda x: x.reshape(x.shape[0], -1)[:, :3].astype(np.float32) / 7.0  # noqa: E731
    rows = [r._replace(obs=to_vector(r.obs), next_obs=to_vector(r.next_obs)) for r in image_rows]
    state = _fill(rows, capacity=20)
    chex.assert_shape(state.frames, (2, None, 3))
    _assert_matches_recorded(_gather(state, *_all_slots(2, 10)), _by_id(rows))


def _pair_rows(num_steps: int) -> list[Transition]:
    """One stream of ``uint8 [2, 2, 2, 3]`` (state, goal)-like pairs: half 0 is the step
    ``t``, half 1 is 200; a terminated episode of 3 steps, then a running one."""
    halves = lambda t: [np.full((2, 2, 3), v, np.uint8) for v in (t, 200)]  # noqa: E731
    pair = lambda t: np.stack(halves(t))  # noqa: E731
    return [
        Transition(
            obs=pair(t)[None],
            action=np.array([[t, 0.0]], np.float32),
            reward=np.zeros(1, np.float32),
            next_obs=pair(t + 1)[None],
            terminated=np.array([t == 2]),
            truncated=np.array([False]),
        )
        for t in range(num_steps)
    ]


def test_uint8_pairs_round_trip_whole_without_frame_stack():
    # A uint8 rank-4 observation is not a stack unless frame_stack says so: read as one, a
    # (t, 200) pair came back as (200, 200) (only obs[-1] stored, the "stack" rebuilt).
    rows = _pair_rows(num_steps=6)
    state = _fill(rows, capacity=8)
    chex.assert_shape(state.frames, (1, None, 2, 2, 2, 3))
    recorded = _by_id(rows)
    _assert_matches_recorded(_gather(state, *_all_slots(1, 6)), recorded)
    batch = _sample(state, jax.random.key(5), 32)
    chex.assert_shape(batch.obs, (32, 2, 2, 2, 3))
    _assert_matches_recorded(batch, recorded)


@pytest.mark.parametrize(
    ("frame_stack", "shape", "dtype"),
    [(7, (2, 8, 8, 3), np.uint8), (3, (4, 4, 3), np.uint8), (3, (3,), np.float32)],
)
def test_init_rejects_observations_not_shaped_as_the_frame_stack(frame_stack, shape, dtype):
    obs = np.zeros(shape, dtype)
    example = Transition(obs, np.zeros(2, np.float32), np.float32(0), obs, False, False)
    text = f"frame_stack={frame_stack} needs observations shaped ({frame_stack}, "
    got = f"got {np.dtype(dtype)}{shape}"
    with pytest.raises(ValueError, match=re.escape(text) + ".*" + re.escape(got)):
        init(example, capacity=8, frame_stack=frame_stack)


@pytest.mark.parametrize("frame_stack", [0, -1, True, 2.0, "3"])
def test_frame_stack_must_be_an_int_of_at_least_one(frame_stack):
    example = _example(_pair_rows(num_steps=1)[0])
    message = re.escape(f"frame_stack={frame_stack!r} is not allowed; allowed: an int >= 1")
    with pytest.raises(ValueError, match=message):
        init(example, capacity=8, frame_stack=frame_stack)


def test_frames_are_stored_once():
    rows = _rows(num_envs=2, num_steps=12, stack=3)
    state = _fill(rows, capacity=24, frame_stack=3)
    chex.assert_shape(state.frames, (2, None, 2, 2, 3))  # one frame per slot, not a stack
    # Stream e stores one frame per step plus each episode's first: 12 + episodes started.
    episodes = [int(r) + 1 for r in np.asarray(state.current_episode - (state.current_step == 0))]
    np.testing.assert_array_equal(state.frame_count, [12 + n for n in episodes])


def test_sample_returns_added_transitions():
    rows = _rows(num_envs=2, num_steps=12, stack=3)
    state = _fill(rows, capacity=24, frame_stack=3)
    batch = _sample(state, jax.random.key(0), 64)
    chex.assert_shape(batch.obs, (64, 3, 2, 2, 3))
    _assert_matches_recorded(batch, _by_id(rows))
    # Uniform over 24 transitions: 64 draws reach most of them.
    assert len(set(np.asarray(batch.action[:, 0]).astype(int))) > 12


def test_wrap_around_overwrites_oldest():
    rows = _rows(num_envs=2, num_steps=10, stack=3)
    state = _fill(rows, capacity=12, frame_stack=3)  # 6 slots per stream
    # Steps 0..9 into 6 slots: step t sits in slot t % 6, so steps 0..3 are gone.
    stream, slot = _all_slots(2, 6)
    ids = np.asarray(_gather(state, stream, slot).action[:, 0]).astype(int)
    steps = np.where(np.arange(6) < 4, np.arange(6) + 6, np.arange(6))
    np.testing.assert_array_equal(ids, (2 * np.tile(steps, 2) + np.repeat([0, 1], 6)))
    drawn = _sample(state, jax.random.key(1), 256)
    assert np.all(drawn.action[:, 0] >= 2 * 4)  # never a step older than 4
    _assert_matches_recorded(drawn, _by_id(rows))


def test_samples_never_mix_episodes_when_frames_are_evicted():
    rows = _rows(num_envs=2, num_steps=60, stack=3)
    recorded = _by_id(rows)
    state = init(_example(rows[0]), capacity=16, num_envs=2, extra_frames=0.0, frame_stack=3)
    chex.assert_shape(state.frames, (2, 8 + 3, 2, 2, 3))  # C + F slots: short episodes evict

    @jax.jit
    def step(state, row, key):
        state = add(state, row)
        return state, sample(state, key, 32), sampleable(state)

    evicted = 0
    for t, key in enumerate(jax.random.split(jax.random.key(2), len(rows))):
        state, batch, mask = step(state, rows[t], key)
        _assert_matches_recorded(batch, recorded)
        obs = np.concatenate([batch.obs, batch.next_obs[:, -1:]], axis=1)
        # Within a stack plus its next frame: one stream, one episode, steps not decreasing.
        assert np.all(obs[..., 2] == obs[:, :1, ..., 2]) and np.all(
            obs[..., 0] == obs[:, :1, ..., 0]
        )
        assert np.all(np.diff(obs[:, :, 0, 0, 1].astype(int), axis=1) >= 0)
        assert np.all(mask[:, t % 8])  # the newest transition is always sampleable
        evicted = max(evicted, int(min(t + 1, 8) * 2 - mask.sum()))
    assert evicted > 0  # the setting did evict frames of kept transitions


def test_break_without_end_flag_starts_a_new_episode():
    rows = _rows(num_envs=1, num_steps=3, stack=3)  # stream 0: episodes of 1 and 3 steps
    fresh = _rows(num_envs=1, num_steps=6, stack=3)[5]  # mid-episode row from another run
    state = _fill(rows[:2], capacity=8, frame_stack=3)
    resumed_obs = np.repeat(fresh.obs[:, -1:], 3, axis=1)  # a reset stack of another frame
    resumed = fresh._replace(obs=resumed_obs)
    state = _add(state, resumed)
    got = _gather(state, jnp.array([0]), jnp.array([2]))
    np.testing.assert_array_equal(got.obs, resumed_obs)
    info = _episode_info(state, jnp.array([0, 0]), jnp.array([1, 2]))
    np.testing.assert_array_equal(info.episode_id, [1, 2])
    np.testing.assert_array_equal(info.step, [0, 0])


def test_episode_info_locates_the_episode_and_its_later_transitions():
    rows = _rows(num_envs=2, num_steps=12, stack=3)
    state = _fill(rows, capacity=24, frame_stack=3)
    stream, slot = _all_slots(2, 12)
    info = _episode_info(state, stream, slot)
    obs = np.asarray(_gather(state, stream, slot).obs[:, -1, 0, 0])  # (episode, step, stream)
    np.testing.assert_array_equal(info.episode_id, obs[:, 0])
    np.testing.assert_array_equal(info.step, obs[:, 1])
    finished = np.asarray(info.episode_id < state.current_episode[stream])
    full = np.array(LENGTHS)[(obs[:, 0] + obs[:, 2]) % len(LENGTHS)]
    np.testing.assert_array_equal(np.asarray(info.length)[finished], full[finished])
    for k in range(1, max(LENGTHS)):  # position step + k, while inside the episode
        later = info.step + k < info.length
        other = _episode_info(state, stream, (slot + k) % 12)
        np.testing.assert_array_equal(other.episode_id[later], info.episode_id[later])
        np.testing.assert_array_equal(other.step[later], info.step[later] + k)


def _scripted_rows(lengths: tuple[int, ...]) -> list[Transition]:
    """One stream, unstacked frames ``uint8 [2, 2, 3]`` with pixels (episode, step, 0), one
    terminated episode per entry of ``lengths``."""
    frame = lambda e, k: np.full((1, 2, 2, 3), [e, k, 0], np.uint8)  # noqa: E731
    rows = []
    for episode, length in enumerate(lengths):
        for k in range(length):
            rows.append(
                Transition(
                    obs=frame(episode, k),
                    action=np.array([[len(rows), 0.0]], np.float32),
                    reward=np.zeros(1, np.float32),
                    next_obs=frame(episode, k + 1),
                    terminated=np.array([k == length - 1]),
                    truncated=np.array([False]),
                )
            )
    return rows


def test_sampleable_only_while_the_episode_start_is_in_the_transition_ring():
    rows = _scripted_rows((1, 3, 5, 2))  # steps t = 0 | 1-3 | 4-8 | 9-10
    state = _fill(rows[:8], capacity=4)  # slots hold t = 4..7: episode 2, steps 0..3
    np.testing.assert_array_equal(sampleable(state), [[True] * 4])
    state = _add(state, rows[8])  # t = 4, episode 2's start, is overwritten by t = 8
    np.testing.assert_array_equal(sampleable(state), [[False] * 4])
    state = _add(state, rows[9])  # t = 9 starts episode 3, in slot 1
    np.testing.assert_array_equal(sampleable(state), [[False, True, False, False]])


def test_sampleable_only_while_the_episode_start_frames_are_stored():
    rows = _scripted_rows((3, 1))
    state = _fill(rows, capacity=4, extra_frames=0.0)  # N = C + 1 = 5 frame slots
    # Frames: t0 obs 0 / next 1, t1 next 2, t2 next 3, t3 (a start) obs 4 / next 5: 6 frames,
    # so frame 0 is gone. t1 and t2 still have their own frames (1..3) but not episode 0's
    # first, its desired goal.
    np.testing.assert_array_equal(state.frame_count, [6])
    np.testing.assert_array_equal(sampleable(state), [[False, False, False, True]])


def test_desired_goal_is_the_episode_initial_observation():
    rows = _rows(num_envs=2, num_steps=12, stack=3)
    state = _fill(rows, capacity=24, frame_stack=3)
    stream, slot = _all_slots(2, 12)
    goal = np.asarray(_desired_goal(state, stream, slot))
    chex.assert_shape(goal, (24, 3, 2, 2, 3))
    obs = np.asarray(_gather(state, stream, slot).obs[:, -1, 0, 0])  # (episode, step, stream)
    # A reset stack repeats the first frame (episode, 0, stream) in all F slots.
    expected = np.broadcast_to(
        np.stack([obs[:, 0], np.zeros_like(obs[:, 0]), obs[:, 2]], -1)[:, None, None, None],
        goal.shape,
    )
    np.testing.assert_array_equal(goal, expected)
    # ... which is exactly the recorded obs of the episode's first transition.
    first = _by_id(rows)
    starts = np.flatnonzero(first.obs[:, -1, 0, 0, 1] == 0)
    for g, (e, s) in zip(goal, obs[:, [0, 2]], strict=True):
        match = starts[
            (first.obs[starts, -1, 0, 0, 0] == e) & (first.obs[starts, -1, 0, 0, 2] == s)
        ]
        np.testing.assert_array_equal(g, first.obs[match[0]])


def test_can_sample_threshold():
    rows = _rows(num_envs=2, num_steps=3, stack=3)
    state = init(_example(rows[0]), capacity=10, num_envs=2, frame_stack=3)
    assert not bool(can_sample(state, 3))
    state = _add(state, rows[0])
    assert not bool(can_sample(state, 3))
    state = _add(state, rows[1])
    assert bool(can_sample(state, 3)) and int(size(state)) == 4


def test_jitted_buffer_traces_once():
    rows = _rows(num_envs=2, num_steps=4, stack=3)

    @jax.jit
    @chex.assert_max_traces(n=1)
    def step(state, row, key):
        state = add(state, row)
        return state, sample(state, key, batch_size=4), can_sample(state, min_size=2)

    state = init(_example(rows[0]), capacity=6, num_envs=2, frame_stack=3)
    for row, key in zip(rows, jax.random.split(jax.random.key(3), len(rows)), strict=True):
        state, batch, ready = step(state, row, key)
    assert bool(ready)
    chex.assert_shape(batch.reward, (4,))
    _assert_matches_recorded(batch, _by_id(rows))


def test_memory_for_20000_kuka_transitions_with_stack_7():
    example = Transition(
        obs=jax.ShapeDtypeStruct((7, 48, 48, 3), jnp.uint8),
        action=jax.ShapeDtypeStruct((3,), jnp.float32),
        reward=jax.ShapeDtypeStruct((), jnp.float32),
        next_obs=jax.ShapeDtypeStruct((7, 48, 48, 3), jnp.uint8),
        terminated=jax.ShapeDtypeStruct((), jnp.bool_),
        truncated=jax.ShapeDtypeStruct((), jnp.bool_),
    )
    shapes = jax.eval_shape(functools.partial(init, capacity=20000, frame_stack=7), example)
    nbytes = sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(shapes))
    print(f"replay state for 20000 Kuka transitions, stack 7: {nbytes / 1e6:.1f} MB")
    assert nbytes <= 200e6


def test_sample_indices_are_uniform_over_sampleable_slots():
    rows = _rows(num_envs=2, num_steps=3, stack=None)
    state = _fill(rows, capacity=10)  # 5 slots per stream, 3 filled
    stream, slot = jax.jit(sample_indices, static_argnums=2)(state, jax.random.key(4), 6000)
    counts = np.bincount(np.asarray(stream * 5 + slot), minlength=10)
    assert np.all(counts[[3, 4, 8, 9]] == 0)
    np.testing.assert_allclose(counts[counts > 0] / 6000, 1 / 6, atol=0.02)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"capacity": 1, "num_envs": 2}, "capacity"),
        ({"num_envs": 0}, "num_envs"),
        ({"extra_frames": -0.1}, "extra_frames"),
    ],
)
def test_init_validates_sizes(kwargs, match):
    example = _example(_rows(num_envs=1, num_steps=1, stack=None)[0])
    with pytest.raises(ValueError, match=match):
        init(example, **kwargs)


def test_init_rejects_batched_example_and_add_rejects_wrong_env_count():
    row = _rows(num_envs=2, num_steps=1, stack=3)[0]
    with pytest.raises(ValueError, match="reward"):
        init(row)
    state = init(_example(row), capacity=8, num_envs=3, frame_stack=3)
    with pytest.raises(AssertionError):
        add(state, row)


@pytest.mark.parametrize("stack", [1, 3])
def test_add_writes_the_frame_ring_in_place(stack):
    """No ``copy`` of the frame ring in the compiled, donated ``add``: reading ``frames``
    inside ``add`` made XLA:CPU copy the whole ring on every step (50 ms per step at Kuka
    size), which the ``last_frame`` field avoids."""
    frame = (7, 9, 3)
    obs = np.zeros((stack, *frame) if stack > 1 else frame, np.uint8)
    example = Transition(obs, np.zeros(2, np.float32), np.float32(0), obs, False, False)
    state = jax.tree.map(jnp.copy, init(example, capacity=50, num_envs=2, frame_stack=stack))
    batch = jax.tree.map(lambda x: jnp.stack([jnp.asarray(x)] * 2), example)
    hlo = jax.jit(add, donate_argnums=0).lower(state, batch).compile().as_text()
    ring = "u8[" + ",".join(map(str, state.frames.shape)) + "]"
    copies = [line for line in hlo.splitlines() if " copy(" in line and ring in line]
    assert not copies, copies
