"""KukaDiverseObject port: API, seeding, episode structure, grasping, fast reset."""

import gymnasium as gym
import numpy as np
import pybullet
import pytest

import jaxvis  # noqa: F401  (registers the ids)
from jaxvis.envs.kuka import KukaDiverseObjectEnv, object_urdfs

DOWN = np.zeros(3, np.float32)  # no lateral motion: the height hack takes the gripper down


def run_episode(env, seed, policy):
    obs, _ = env.reset(seed=seed)
    frames, rewards, flags = [obs], [], []
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(len(rewards)))
        frames.append(obs)
        rewards.append(reward)
        flags.append((terminated, truncated, info["grasp_success"]))
        if terminated or truncated:
            return np.stack(frames), rewards, flags


@pytest.fixture(scope="module")
def env():
    env = KukaDiverseObjectEnv()
    yield env
    env.close()


def test_spaces():
    env = gym.make("jaxvis/KukaDiverseObject-v0")
    assert env.observation_space == gym.spaces.Box(0, 255, (48, 48, 3), np.uint8)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    env.close()


def test_object_splits_are_disjoint_and_complete():
    train, test = object_urdfs(False), object_urdfs(True)
    assert len(train) == 900 and len(test) == 100
    assert not set(train) & set(test)


def test_same_seed_same_actions_identical(env):
    actions = np.random.default_rng(0).uniform(-1, 1, (20, 3)).astype(np.float32)
    first = run_episode(env, 7, lambda t: actions[t])
    run_episode(env, 3, lambda t: actions[t])  # another scene in between
    fresh = KukaDiverseObjectEnv()
    try:
        for again in (
            run_episode(env, 7, lambda t: actions[t]),
            run_episode(fresh, 7, lambda t: actions[t]),
        ):
            np.testing.assert_array_equal(first[0], again[0])
            assert first[1] == again[1] and first[2] == again[2]
    finally:
        fresh.close()


def test_different_seeds_give_different_scenes(env):
    obs = [env.reset(seed=s)[0] for s in range(3)]
    assert not np.array_equal(obs[0], obs[1]) and not np.array_equal(obs[1], obs[2])


def test_time_limit_is_truncation_not_termination():
    env = KukaDiverseObjectEnv(max_steps=2)
    try:
        _, rewards, flags = run_episode(env, 0, lambda t: DOWN)
    finally:
        env.close()
    # Two steps from z=0.5 never reach the grasp height, so the episode is cut by the limit.
    assert flags == [(False, False, 0), (False, True, 0)]
    assert rewards == [0.0, 0.0]


@pytest.mark.slow
def test_random_actions_episode_lengths_and_rewards(env):
    # 10 seeded episodes: every one is checked for the reward and flag structure; the success
    # rate itself is measured by the chance baselines (README's environment table).
    rng = np.random.default_rng(1)
    lengths, successes = [], []
    for seed in range(10):
        _, rewards, flags = run_episode(env, 1000 + seed, lambda t: rng.uniform(-1, 1, 3))
        lengths.append(len(rewards))
        successes.append(rewards[-1])
        assert all(r == 0.0 for r in rewards[:-1])  # sparse: only the grasp step can pay
        assert flags[-1][0] or flags[-1][1]
        assert rewards[-1] == float(flags[-1][2])
    assert all(1 <= n <= 20 for n in lengths)
    print(f"random actions: success rate {np.mean(successes):.2f}, lengths {sorted(set(lengths))}")


@pytest.mark.slow
def test_scripted_straight_down_grasps_a_fair_share(env):
    outcomes = []
    for seed in range(20):
        _, rewards, flags = run_episode(env, 2000 + seed, lambda t: DOWN)
        assert flags[-1][0], "straight down always reaches the grasp height and terminates"
        outcomes.append(rewards[-1])
    rate = float(np.mean(outcomes))
    print(f"straight-down success rate over 20 seeded episodes: {rate:.2f}")
    assert rate >= 0.2


@pytest.mark.slow
def test_fast_reset_matches_straightforward_reset():
    fast, slow = KukaDiverseObjectEnv(fast_reset=True), KukaDiverseObjectEnv(fast_reset=False)
    try:
        deviations = []
        for seed in range(8):
            fast.reset(seed=seed)
            slow.reset(seed=seed)
            deviations.append(
                np.linalg.norm(fast.object_poses()[:, :3] - slow.object_poses()[:, :3], axis=1)
            )
    finally:
        fast.close()
        slow.close()
    deviations = np.concatenate(deviations)
    # Early stopping only skips steps in which every object is at rest (< 1 mm/s), so the
    # typical object ends within a millimetre; a few rolling contacts amplify that a little.
    assert np.median(deviations) < 1e-3
    assert np.percentile(deviations, 90) < 1e-2
    assert deviations.max() < 5e-2


def test_render_and_close_free_the_client():
    env = KukaDiverseObjectEnv(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (256, 256, 3) and frame.dtype == np.uint8
    client_id = env.client._client
    env.close()
    assert not pybullet.getConnectionInfo(client_id)["isConnected"]
    with pytest.raises(RuntimeError, match="closed"):
        env.reset(seed=0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"max_steps": 0}, "max_steps"),
        ({"num_objects": -1}, "num_objects"),
        ({"render_mode": "human"}, "render_mode"),
    ],
)
def test_bad_arguments_are_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        KukaDiverseObjectEnv(**kwargs)
