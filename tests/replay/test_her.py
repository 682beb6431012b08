"""HER properties: goal origins per strategy, the success store, hindsight rewards on pixels and
features, k copies, whole-episode relabelling across a season boundary, one trace, seed vmap,
and the memory bound.

Frames are ``uint8 [4, 4, 3]``: pixel ``[0, 0]`` encodes (episode, step, stream) and every
other pixel is ``30 * step``. So a goal names where it came from, and two frames of one
episode at different steps differ by at least 30 on 45 values, a normalised distance of at
least ``30 / 255 * sqrt(45) = 0.79 > 0.3``: within an episode the pixel reward is 1 exactly
when the goal is the transition's own next frame.
"""

import functools

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvis.networks.factory import NetworkConfig, make_networks
from jaxvis.replay import (
    HERConfig,
    add,
    feature_hindsight_reward,
    her_sample,
    hindsight_reward,
    init,
    median_neighbour_distance,
    parse_her,
    relabel_reward_rate,
    success_add,
    success_init,
)
from jaxvis.types import GoalTransition, Transition

OBS_SHAPE = (4, 4, 3)
_add = jax.jit(add)
_her_sample = jax.jit(her_sample, static_argnums=(3, 4, 5))
_success_add = jax.jit(success_add)


def _frame(episode: int, step: int, stream: int) -> np.ndarray:
    frame = np.full(OBS_SHAPE, 30 * step, np.uint8)
    frame[0, 0] = (episode, step, stream)
    return frame


def _rows(lengths: list[tuple[int, ...]], num_steps: int) -> list[Transition]:
    """``num_steps`` rows ``Transition [E]``; stream ``e`` runs episodes of ``lengths[e]``
    (cycled), terminated for even episodes and truncated for odd; env reward 1 on the last
    step of even episodes; ``action[0]`` is a unique id ``t * E + e``."""
    num_envs = len(lengths)
    position = [[0, 0] for _ in range(num_envs)]  # (episode, step) per stream
    rows = []
    for t in range(num_steps):
        fields = []
        for e, (episode, step) in enumerate(position):
            done = step + 1 == lengths[e][episode % len(lengths[e])]
            even = episode % 2 == 0
            fields.append(
                (
                    _frame(episode, step, e),
                    np.array([t * num_envs + e, 0.0], np.float32),
                    np.float32(done and even),
                    _frame(episode, step + 1, e),
                    done and even,
                    done and not even,
                )
            )
            position[e] = [episode + 1, 0] if done else [episode, step + 1]
        rows.append(Transition(*(np.stack(f) for f in zip(*fields, strict=True))))
    return rows


LENGTHS = [(1, 3, 4, 2), (4, 2, 3)]  # per stream: 1-step episodes, long ones, both end kinds


def _fill(rows: list[Transition], capacity: int = 64, state=None):
    if state is None:
        example = jax.tree.map(lambda x: x[0], rows[0])
        state = init(example, capacity, rows[0].reward.shape[0], extra_frames=1.0)
    for row in rows:
        state = _add(state, row)
    return state


def _ids(frames: np.ndarray) -> np.ndarray:
    """(episode, step, stream) int ``[B, 3]`` of frames ``[B, 4, 4, 3]``."""
    return np.asarray(frames)[:, 0, 0].astype(int)


def _stored_lengths(rows: list[Transition]) -> dict[tuple[int, int], int]:
    """Transitions added so far per (stream, episode)."""
    counts: dict[tuple[int, int], int] = {}
    for row in rows:
        for episode, _, stream in _ids(row.obs):
            counts[stream, episode] = counts.get((stream, episode), 0) + 1
    return counts


def _pixel_reward(achieved: np.ndarray, goal: np.ndarray, threshold: float = 0.3) -> np.ndarray:
    diff = (goal.astype(np.float64) - achieved.astype(np.float64)) / 255
    return (np.linalg.norm(diff.reshape(len(diff), -1), axis=1) < threshold).astype(np.float32)


def _split(batch: GoalTransition, k: int) -> tuple[GoalTransition, list[GoalTransition]]:
    """(base part ``[n]``, the ``k`` relabelled copies ``[n]`` each)."""
    n = batch.reward.shape[0] // (k + 1)
    part = lambda c: jax.tree.map(lambda x: np.asarray(x[c * n : (c + 1) * n]), batch)  # noqa: E731
    return part(0), [part(c) for c in range(1, k + 1)]


# CONFIG


def test_parse_her_maps_every_cli_name():
    assert parse_her("none") is None
    assert parse_her("future") == HERConfig(strategy="future")
    assert parse_her("final-F") == HERConfig(strategy="final", feature_distance=True)
    assert parse_her("success-F").feature_distance and not parse_her("success").feature_distance
    with pytest.raises(ValueError, match="future-F"):
        parse_her("futur")


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"strategy": "episode"}, "strategy"),
        ({"threshold": 0.0}, "threshold"),
        ({"threshold": float("inf")}, "threshold"),
        ({"k": 0}, "k"),
        ({"k": 1.5}, "k"),
        ({"success_capacity": 0}, "success_capacity"),
        ({"feature_distance": 1}, "feature_distance"),
        ({"ignore_env_termination": "yes"}, "ignore_env_termination"),
    ],
)
def test_config_validation_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=f"HERConfig.{field}="):
        HERConfig(**{"strategy": "future", **kwargs})


def test_her_sample_validates_batch_size_and_features_fn():
    state = _fill(_rows(LENGTHS, 6))
    with pytest.raises(ValueError, match="batch_size=7"):
        her_sample(state, None, jax.random.key(0), 7, HERConfig(strategy="future"))
    with pytest.raises(ValueError, match="features_fn"):
        her_sample(state, None, jax.random.key(0), 8, parse_her("future-F"))
    with pytest.raises(ValueError, match="SuccessStore"):
        her_sample(state, None, jax.random.key(0), 8, HERConfig(strategy="success"))


# GOAL SELECTION


def test_future_goal_is_a_later_next_obs_of_the_same_episode():
    rows = _rows(LENGTHS, 20)
    state, lengths = _fill(rows), _stored_lengths(rows)
    batch = _her_sample(state, None, jax.random.key(1), 512, HERConfig(strategy="future"), None)
    _, (copy,) = _split(batch, 1)
    (episode, step, stream), goal = _ids(copy.obs).T, _ids(copy.goal)
    np.testing.assert_array_equal(goal[:, 0], episode)
    np.testing.assert_array_equal(goal[:, 2], stream)
    length = np.array([lengths[s, e] for s, e in zip(stream, episode, strict=True)])
    # The goal is s'_j, the frame of step j + 1, with i <= j <= L - 1.
    assert np.all((goal[:, 1] >= step + 1) & (goal[:, 1] <= length))
    np.testing.assert_array_equal(copy.goal, np.stack([_frame(*g) for g in goal]))
    # Uniform over {i .. L-1}: from step 0 of a 4-step episode every j in 0..3 shows up.
    starts = (step == 0) & (length == 4)
    assert set(goal[starts, 1]) == {1, 2, 3, 4}


def test_final_goal_is_the_last_next_obs_even_of_an_unfinished_episode():
    # Stream 0's episodes 0..6 take t = 0 | 1-3 | 4-7 | 8-9 | 10 | 11-13 | 14-17: after 16
    # steps its 4-step episode 6 has stored 2.
    rows = _rows(LENGTHS, 16)
    state, lengths = _fill(rows), _stored_lengths(rows)
    batch = _her_sample(state, None, jax.random.key(2), 512, HERConfig(strategy="final"), None)
    _, (copy,) = _split(batch, 1)
    (episode, _, stream), goal = _ids(copy.obs).T, _ids(copy.goal)
    length = np.array([lengths[s, e] for s, e in zip(stream, episode, strict=True)])
    np.testing.assert_array_equal(goal, np.stack([episode, length, stream], 1))
    assert lengths[0, 6] == 2 and np.any((stream == 0) & (episode == 6))  # the unfinished one
    np.testing.assert_array_equal(goal[(stream == 0) & (episode == 6), 1], 2)


def test_success_goals_come_from_the_store_and_fall_back_to_final():
    rows = _rows(LENGTHS, 20)
    state, lengths = _fill(rows), _stored_lengths(rows)
    config = HERConfig(strategy="success", success_capacity=8)
    store = success_init(OBS_SHAPE, 8)
    batch = _her_sample(state, store, jax.random.key(3), 256, config, None)
    _, (copy,) = _split(batch, 1)
    (episode, _, stream), goal = _ids(copy.obs).T, _ids(copy.goal)
    length = np.array([lengths[s, e] for s, e in zip(stream, episode, strict=True)])
    np.testing.assert_array_equal(goal, np.stack([episode, length, stream], 1))  # final

    markers = np.stack([np.full(OBS_SHAPE, 200 + m, np.uint8) for m in range(3)])
    store = _success_add(store, markers, jnp.ones(3))
    batch = _her_sample(state, store, jax.random.key(3), 256, config, None)
    _, (copy,) = _split(batch, 1)
    drawn = copy.goal[:, 0, 0, 0].astype(int)
    # Only stored successes, all three of them, never the empty slots 3..7 (zeros).
    assert set(drawn) == {200, 201, 202}
    np.testing.assert_array_equal(copy.goal, markers[drawn - 200])


def test_success_add_stores_only_reward_one_rows_and_wraps():
    store = success_init((2,), capacity=3, dtype=jnp.float32)
    obs = jnp.arange(10, dtype=jnp.float32)[:, None] * jnp.ones(2)  # row r is [r, r]
    # Rows 1, 3, 4 earn exactly 1 (0.5 and 2 are not successes).
    reward = jnp.array([0, 1, 0.5, 1, 1, 2, 0, 0, 0, 0], jnp.float32)
    store = _success_add(store, obs, reward)
    np.testing.assert_array_equal(store.goals[:, 0], [1, 3, 4])
    assert int(store.count) == 3
    # Two more successes (rows 6 and 7) overwrite the two oldest: slots 0 and 1.
    store = _success_add(store, obs, jnp.zeros(10).at[6:8].set(1))
    np.testing.assert_array_equal(store.goals[:, 0], [6, 7, 4])
    # Five successes in one call (numbers 5..9, rows 5..9) into 3 slots: the newest three,
    # numbers 7, 8, 9, survive at slots 7 % 3 = 1, 8 % 3 = 2, 9 % 3 = 0.
    store = _success_add(store, obs, jnp.zeros(10).at[5:].set(1))
    np.testing.assert_array_equal(store.goals[:, 0], [9, 7, 8])
    assert int(store.count) == 10


# HINDSIGHT REWARD


def test_pixel_reward_is_one_exactly_below_the_threshold():
    zeros = np.zeros((4, *OBS_SHAPE), np.uint8)
    goal = zeros.copy()
    goal[0, 0, 0, 0] = 76  # one value off by 76: 76 / 255 = 0.298 < 0.3
    goal[1, 0, 0, 0] = 77  # 77 / 255 = 0.302 > 0.3
    goal[2, 0, 0, :2] = 54  # two values off by 54: sqrt(2) * 54 / 255 = 0.2995 < 0.3
    goal[3, 0, 0, :2] = 55  # sqrt(2) * 55 / 255 = 0.3050 > 0.3
    reward = jax.jit(hindsight_reward)(zeros, goal, 0.3)
    np.testing.assert_array_equal(reward, [1.0, 0.0, 1.0, 0.0])
    assert reward.dtype == jnp.float32
    # The whole array counts, stacks included: 7 values off by 30 gives 30 * sqrt(7) / 255
    # = 0.311 > 0.3, though each is small.
    stacks = np.zeros((1, 7, *OBS_SHAPE), np.uint8)
    np.testing.assert_array_equal(hindsight_reward(stacks, stacks.copy(), 0.3), [1.0])
    far = stacks.copy()
    far[0, :, 0, 0, 0] = 30
    np.testing.assert_array_equal(hindsight_reward(stacks, far, 0.3), [0.0])


def test_feature_reward_uses_the_features_and_the_params_passed_in():
    achieved = jnp.zeros((3, 2))
    goal = jnp.array([[0.29, 0.0], [0.0, 0.31], [0.18, 0.24]])  # |.| = 0.29, 0.31, 0.30
    linear = lambda w, obs: obs @ w  # noqa: E731
    identity = jax.jit(feature_hindsight_reward, static_argnums=0)(
        functools.partial(linear, jnp.eye(2)), achieved, goal, 0.3
    )
    np.testing.assert_array_equal(identity, [1.0, 0.0, 0.0])  # 0.30 is not below 0.3
    halved = feature_hindsight_reward(
        functools.partial(linear, jnp.eye(2) / 2), achieved, goal, 0.3
    )
    np.testing.assert_array_equal(halved, [1.0, 1.0, 1.0])  # 0.145, 0.155, 0.15


def _scaled_features(scale: jax.Array, obs: jax.Array) -> jax.Array:
    """Features ``[B, 1]``: ``scale`` times the step encoded in pixel [0, 0] (channel 1)."""
    return scale * obs[:, 0, 0, 1:2].astype(jnp.float32)


@pytest.mark.parametrize("strategy", ["future", "success"])
@pytest.mark.parametrize("ignore_env_termination", [False, True])
def test_relabelled_reward_and_termination(strategy, ignore_env_termination):
    rows = _rows(LENGTHS, 20)
    state = _fill(rows)
    config = HERConfig(strategy=strategy, ignore_env_termination=ignore_env_termination)
    # Stored successes: stream 0's terminal frame of episode 2 and an unreachable frame.
    goals = np.stack([_frame(2, 4, 0), _frame(0, 7, 0)])
    store = _success_add(success_init(OBS_SHAPE, 4), goals, jnp.ones(2))
    batch = _her_sample(state, store, jax.random.key(4), 512, config, None)
    _, (copy,) = _split(batch, 1)
    reward = _pixel_reward(copy.next_obs, copy.goal)
    np.testing.assert_array_equal(copy.reward, reward)
    # Only frames of the same step are within 0.3 (module docstring): pixel [0, 0] alone
    # differs by a few units there.
    np.testing.assert_array_equal(reward, _ids(copy.goal)[:, 1] == _ids(copy.next_obs)[:, 1])
    assert 0 < reward.mean() < 1
    recorded = jax.tree.map(lambda *x: np.concatenate(x), *rows)
    ids = copy.action[:, 0].astype(int)
    env_terminated = recorded.terminated[ids]
    expected = (reward > 0) | (env_terminated & (not ignore_env_termination))
    np.testing.assert_array_equal(copy.terminated, expected)
    np.testing.assert_array_equal(copy.truncated, recorded.truncated[ids])
    assert np.any(env_terminated) and np.any(recorded.truncated[ids])
    if strategy == "future":  # a terminal transition's only future goal is its own s'
        assert np.all(reward[env_terminated] == 1)
    else:  # goals from other episodes: the two settings differ on this batch
        assert np.any(env_terminated & (reward == 0))


def test_feature_variant_rewards_follow_the_params():
    state = _fill(_rows(LENGTHS, 20))
    config = parse_her("future-F")

    def sample(scale):
        fn = functools.partial(_scaled_features, scale)
        return _split(her_sample(state, None, jax.random.key(5), 256, config, fn), 1)[1][0]

    # Goal and next frame steps differ by d in 0..3: distance scale * d.
    sharp, blurred = sample(jnp.float32(1.0)), sample(jnp.float32(0.1))
    d = np.abs(_ids(sharp.goal)[:, 1] - _ids(sharp.next_obs)[:, 1])
    np.testing.assert_array_equal(sharp.reward, d == 0)  # 1 * d < 0.3 only for d = 0
    np.testing.assert_array_equal(blurred.reward, d <= 2)  # 0.1 * d < 0.3 for d <= 2
    assert np.any(sharp.reward != blurred.reward)


def test_feature_variant_with_the_real_feature_network():
    nets = make_networks(
        NetworkConfig(conv_filters=(4,), torso_hidden=(8,), heads=("actor",)), action_dim=2
    )
    params = nets.init(jax.random.key(6), jnp.zeros((1, *OBS_SHAPE), jnp.uint8), jnp.zeros((1, 2)))
    state = _fill(_rows(LENGTHS, 20))
    config = HERConfig(strategy="future", feature_distance=True, threshold=1e-4)

    @jax.jit
    def sample(params):
        fn = functools.partial(nets.features, params)
        return her_sample(state, None, jax.random.key(7), 64, config, fn)

    _, (copy,) = _split(sample(params), 1)
    f_goal, f_next = nets.features(params, copy.goal), nets.features(params, copy.next_obs)
    distance = np.linalg.norm(np.asarray(f_goal - f_next), axis=1)
    np.testing.assert_array_equal(copy.reward, distance < 1e-4)
    assert 0 < copy.reward.mean() < 1
    # All-zero params map every frame to the same features: every goal is reached.
    _, (zeroed,) = _split(sample(jax.tree.map(jnp.zeros_like, params)), 1)
    np.testing.assert_array_equal(zeroed.reward, 1.0)


@pytest.mark.parametrize("feature_distance", [False, True])
def test_median_threshold_is_scale_free(feature_distance):
    """``threshold_scale='median'``: the same rewards whatever the features' scale; the
    absolute threshold calls every goal reached once the features shrink (the ``-F``
    artefact of an untrained torso)."""
    state = _fill(_rows(LENGTHS, 20))

    def rewards(scale, threshold_scale):
        config = HERConfig(strategy="future", feature_distance=feature_distance,
                           threshold_scale=threshold_scale)  # fmt: skip
        fn = functools.partial(_scaled_features, jnp.float32(scale))
        if not feature_distance:  # pixels: shrink the frames' contrast instead
            scaled = state.replace(
                frames=(state.frames * scale).astype(jnp.uint8),
                last_frame=(state.last_frame * scale).astype(jnp.uint8),
            )
            return _split(her_sample(scaled, None, jax.random.key(5), 256, config), 1)[1][0].reward
        return _split(her_sample(state, None, jax.random.key(5), 256, config, fn), 1)[1][0].reward

    small = 1e-3 if feature_distance else 0.25
    median = rewards(1.0, "median")
    np.testing.assert_array_equal(median, rewards(small, "median"))
    assert 0 < median.mean() < 1
    if feature_distance:
        assert rewards(small, "absolute").mean() == 1.0


def test_median_neighbour_distance_and_relabel_reward_rate_worked_numbers():
    rows = jnp.array([[0.0], [1.0], [3.0], [6.0]])  # cyclic neighbour distances 6, 1, 2, 3
    np.testing.assert_allclose(median_neighbour_distance(rows), 2.5)
    reward = jnp.array([[1.0, 0.0, 1.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0, 1.0, 1.0]])
    # k = 2: rows 0-1 are the env transitions, rows 2-5 the relabelled copies.
    np.testing.assert_allclose(relabel_reward_rate(reward, 2), [0.5, 0.75])
    np.testing.assert_allclose(relabel_reward_rate(reward, 1), [1 / 3, 1.0])


# BATCH LAYOUT


@pytest.mark.parametrize("k", [1, 3])
def test_k_relabelled_copies_follow_the_env_transitions(k):
    rows = _rows(LENGTHS, 20)
    state = _fill(rows)
    recorded = jax.tree.map(lambda *x: np.concatenate(x), *rows)
    batch = _her_sample(state, None, jax.random.key(8), 64, HERConfig(strategy="future", k=k), None)
    chex.assert_shape(batch.goal, (64, *OBS_SHAPE))
    chex.assert_shape([batch.reward, batch.terminated, batch.truncated], (64,))
    base, copies = _split(batch, k)
    assert len(copies) == k and base.reward.shape == (64 // (k + 1),)
    # The base part: recorded env transitions with their episode's initial observation.
    ids = base.action[:, 0].astype(int)
    for name in Transition._fields:
        np.testing.assert_array_equal(getattr(base, name), getattr(recorded, name)[ids], name)
    episode, _, stream = _ids(base.obs).T
    np.testing.assert_array_equal(_ids(base.goal), np.stack([episode, 0 * episode, stream], 1))
    np.testing.assert_array_equal(
        base.goal, np.stack([_frame(e, 0, s) for e, s in zip(episode, stream, strict=True)])
    )
    # Each copy repeats the same transitions with its own goal.
    for copy in copies:
        for name in ("obs", "action", "next_obs", "truncated"):
            np.testing.assert_array_equal(getattr(copy, name), getattr(base, name), name)
    if k > 1:
        assert np.any(copies[0].goal != copies[1].goal)  # independent future draws


def test_episode_across_a_season_boundary_is_relabelled_as_a_whole():
    rows = _rows([(8,)], 8)  # one 8-step episode, added as two seasons of 4 steps
    config = HERConfig(strategy="future")
    first_season = _fill(rows[:4], capacity=16)
    batch = _her_sample(first_season, None, jax.random.key(9), 512, config, None)
    assert _ids(_split(batch, 1)[1][0].goal)[:, 1].max() == 4  # only s'_0 .. s'_3 stored yet
    state = _fill(rows[4:], state=first_season)
    base, (copy,) = _split(_her_sample(state, None, jax.random.key(9), 512, config, None), 1)
    first_part = _ids(copy.obs)[:, 1] < 4
    goal_steps = _ids(copy.goal)[first_part, 1]
    # First-season transitions draw goals from both seasons (s'_j for j = 0..7).
    assert set(goal_steps) == set(range(1, 9))
    # Second-season transitions keep the first season's initial frame as desired goal.
    np.testing.assert_array_equal(base.goal, np.broadcast_to(_frame(0, 0, 0), base.goal.shape))
    assert np.any(~first_part)


# JIT, VMAP, MEMORY


def test_jitted_her_sample_traces_once():
    state = _fill(_rows(LENGTHS, 12))
    store = _success_add(
        success_init(OBS_SHAPE, 4), jnp.zeros((2, *OBS_SHAPE), jnp.uint8), jnp.ones(2)
    )
    config = parse_her("success-F")

    @jax.jit
    @chex.assert_max_traces(n=1)
    def sample(state, store, key, scale):
        return her_sample(state, store, key, 16, config, functools.partial(_scaled_features, scale))

    for i, key in enumerate(jax.random.split(jax.random.key(10), 3)):
        batch = sample(state, store, key, jnp.float32(i))
    chex.assert_shape(batch.goal, (16, *OBS_SHAPE))


def test_her_sample_vmaps_over_seeds():
    states = [_fill(_rows(LENGTHS, 12)), _fill(_rows(LENGTHS[::-1], 12))]
    stores = [
        _success_add(
            success_init(OBS_SHAPE, 4), jnp.full((1, *OBS_SHAPE), 9, jnp.uint8), jnp.ones(1)
        ),
        success_init(OBS_SHAPE, 4),  # empty: falls back to final inside the vmap
    ]
    keys = jax.random.split(jax.random.key(11), 2)
    config = HERConfig(strategy="success", k=3)
    stack = lambda trees: jax.tree.map(lambda *x: jnp.stack(x), *trees)  # noqa: E731
    vmapped = jax.jit(jax.vmap(functools.partial(her_sample, batch_size=32, config=config)))(
        stack(states), stack(stores), keys
    )
    for s in range(2):
        single = _her_sample(states[s], stores[s], keys[s], 32, config, None)
        chex.assert_trees_all_equal(jax.tree.map(lambda x, s=s: x[s], vmapped), single)
    assert np.all(vmapped.goal[0, 8:] == 9) and not np.any(vmapped.goal[1, 8:] == 9)


def test_memory_of_a_20000_kuka_buffer_plus_success_store():
    example = Transition(
        obs=jax.ShapeDtypeStruct((48, 48, 3), jnp.uint8),
        action=jax.ShapeDtypeStruct((3,), jnp.float32),
        reward=jax.ShapeDtypeStruct((), jnp.float32),
        next_obs=jax.ShapeDtypeStruct((48, 48, 3), jnp.uint8),
        terminated=jax.ShapeDtypeStruct((), jnp.bool_),
        truncated=jax.ShapeDtypeStruct((), jnp.bool_),
    )
    buffer_state = jax.eval_shape(functools.partial(init, capacity=20000), example)
    store = jax.eval_shape(functools.partial(success_init, (48, 48, 3), 1000))
    nbytes = sum(x.size * x.dtype.itemsize for x in jax.tree.leaves((buffer_state, store)))
    print(f"Kuka 48x48x3 buffer (20000) + success store (1000): {nbytes / 1e6:.1f} MB")
    assert nbytes <= 200e6
