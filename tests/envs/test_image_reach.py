"""Tests for the ImageReach probe env: API, determinism, known optimal policy, sparse reward."""

from __future__ import annotations

import numpy as np

import jaxvis  # noqa: F401  (registers the jaxvis ids)
from jaxvis.envs.image_reach import ImageReachEnv


def _run(env: ImageReachEnv, seed: int, policy) -> tuple[list, bool, int]:
    """Runs one episode; returns (rewards, success, length)."""
    env.reset(seed=seed)
    rewards = []
    while True:
        _, reward, terminated, truncated, info = env.step(policy())
        rewards.append(reward)
        if terminated or truncated:
            return rewards, info["is_success"], len(rewards)


def test_observation_and_info():
    env = ImageReachEnv()
    obs, info = env.reset(seed=0)
    assert obs.shape == (16, 16, 3) and obs.dtype == np.uint8
    assert info["distance"] >= env.min_start_distance and not info["is_success"]
    # Both the green target and the red dot are visible.
    assert (obs[..., 1] > 150).any() and (obs[..., 0] > 150).any()


def test_seeded_episodes_are_identical_and_seeds_differ():
    actions = np.random.default_rng(7).uniform(-1, 1, (20, 2)).astype(np.float32)

    def rollout(seed: int) -> list:
        env = ImageReachEnv()
        steps = [env.reset(seed=seed)[0]]
        steps += [env.step(action)[:4] for action in actions]
        return steps

    first, second = rollout(3), rollout(3)
    np.testing.assert_array_equal(first[0], second[0])
    for a, b in zip(first[1:], second[1:], strict=True):
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1:] == b[1:]
    assert not np.array_equal(first[0], rollout(4)[0])


def test_optimal_policy_always_succeeds_quickly():
    env = ImageReachEnv()
    for seed in range(200):
        rewards, success, length = _run(env, seed, env.optimal_action)
        assert success and length <= 7
        assert rewards == [0.0] * (length - 1) + [1.0]  # sparse: only the last step pays


def test_random_policy_rarely_succeeds_and_truncates_at_max_steps():
    env = ImageReachEnv()
    rng = np.random.default_rng(0)
    results = [_run(env, seed, lambda: rng.uniform(-1, 1, 2).astype(np.float32))
               for seed in range(300)]  # fmt: skip
    successes = sum(success for _, success, _ in results)
    assert successes / len(results) < 0.15
    assert all(length == 20 for _, success, length in results if not success)


def test_dot_stays_in_arena_and_render_upscales():
    env = ImageReachEnv(render_mode="rgb_array")
    env.reset(seed=1)
    for _ in range(10):
        env.step(np.array([5.0, -5.0], np.float32))  # clipped to [-1, 1], then to the arena
    np.testing.assert_array_equal(env._dot, [1.0, 0.0])
    frame = env.render()
    assert frame.shape == (256, 256, 3) and frame.dtype == np.uint8


def test_goal_cue_shows_the_dot_on_the_target_at_reset_only():
    cued, plain = ImageReachEnv(goal_cue=True), ImageReachEnv()
    cue, info = cued.reset(seed=3)
    start, plain_info = plain.reset(seed=3)
    assert info == plain_info  # same episode: the real dot starts where the plain one does
    target = cued._target.copy()
    plain._dot = target  # the plain env's image with its dot moved onto the target
    np.testing.assert_array_equal(cue, plain._image())
    assert not np.array_equal(cue, start)
    action = np.array([0.5, -0.5], np.float32)
    obs, *_ = cued.step(action)
    plain.reset(seed=3)
    expected, *_ = plain.step(action)
    np.testing.assert_array_equal(obs, expected)  # from the first step on, the plain env's
    # The goal image is what reaching looks like: the optimal policy ends within reach of it.
    cued.reset(seed=4)
    while True:
        obs, reward, terminated, truncated, _ = cued.step(cued.optimal_action())
        if terminated or truncated:
            break
    assert terminated and reward == 1.0
