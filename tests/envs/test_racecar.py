"""Tests for the RacecarZED port and the experiments' 40x40 version."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

import jaxvis  # noqa: F401  (registers the jaxvis ids)
from jaxvis.envs.racecar import RacecarZEDEnv


def steer_to_ball(env: RacecarZEDEnv) -> np.ndarray:
    """Scripted controller: full throttle, steering proportional to the ball's bearing.

    Uses the true poses from the simulation (positive steering turns left).
    """
    p = env.client
    car_position, car_orientation = p.getBasePositionAndOrientation(env.car_id)
    ball_position, _ = p.getBasePositionAndOrientation(env.ball_id)
    inverse_position, inverse_orientation = p.invertTransform(car_position, car_orientation)
    local, _ = p.multiplyTransforms(
        inverse_position, inverse_orientation, ball_position, (0.0, 0.0, 0.0, 1.0)
    )
    bearing = math.atan2(local[1], local[0])
    return np.array([1.0, np.clip(2.0 * bearing, -1.0, 1.0)], np.float32)


def _rollout(env: RacecarZEDEnv, seed: int, num_steps: int) -> list:
    """[reset obs, then (obs, reward, terminated, truncated) per scripted step]."""
    steps = [env.reset(seed=seed)[0]]
    steps += [env.step(steer_to_ball(env))[:4] for _ in range(num_steps)]
    return steps


def _assert_rollouts_equal(first: list, second: list) -> None:
    np.testing.assert_array_equal(first[0], second[0])
    for a, b in zip(first[1:], second[1:], strict=True):
        assert np.array_equal(a[0], b[0])
        assert a[1:] == b[1:]


def test_raw_spaces_and_frames():
    env = RacecarZEDEnv(render_mode="rgb_array")
    obs, info = env.reset(seed=0)
    assert obs.shape == (10, 100, 4) and obs.dtype == np.uint8
    assert env.action_space.shape == (2,) and env.action_space.dtype == np.float32
    assert 4.0 < info["distance"] < 7.5  # ball 5-7 m from the origin, minus car and ball size
    frame = env.render()
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    env.close()
    env.close()  # closing twice is allowed


def test_seeded_determinism_and_different_scenes():
    env = RacecarZEDEnv()
    _assert_rollouts_equal(_rollout(env, 5, 4), _rollout(env, 5, 4))
    balls = []
    for seed in (0, 1):
        env.reset(seed=seed)
        balls.append(env.client.getBasePositionAndOrientation(env.ball_id)[0])
    assert balls[0] != balls[1]
    env.close()


def test_render_once_equals_render_every_substep():
    fast, slow = RacecarZEDEnv(), RacecarZEDEnv(render_every_substep=True)
    _assert_rollouts_equal(_rollout(fast, 11, 5), _rollout(slow, 11, 5))
    fast.close()
    slow.close()


def test_racecar40_scripted_episode_approaches_ball_and_truncates_at_20():
    env = gym.make("jaxvis/RacecarZED40-v0")
    env.reset(seed=2)
    rewards, flags = [], []
    for _ in range(20):
        obs, reward, terminated, truncated, info = env.step(steer_to_ball(env.unwrapped))
        assert obs.shape == (40, 40, 3) and obs.dtype == np.uint8
        assert reward == -info["distance"]
        rewards.append(reward)
        flags.append((terminated, truncated))
    assert flags == [(False, False)] * 19 + [(False, True)]
    assert all(r < 0 for r in rewards)
    assert rewards[-1] > rewards[0] + 1.0  # the scripted car closes in on the ball
    assert np.sum(np.diff(rewards) > 0) >= 15  # mostly rising
    env.close()


def test_native_end_is_truncation_on_action_101_after_2_substeps(monkeypatch):
    env = RacecarZEDEnv()
    env.reset(seed=0)
    substeps = []
    step_simulation = env.client.stepSimulation
    monkeypatch.setattr(env.client, "stepSimulation", lambda: substeps.append(step_simulation()))
    action = np.zeros(2, np.float32)
    for _ in range(100):
        _, _, terminated, truncated, _ = env.step(action)
        assert not (terminated or truncated)
    assert len(substeps) == 1000
    _, _, terminated, truncated, _ = env.step(action)
    assert (terminated, truncated) == (False, True)
    assert len(substeps) == 1002
    env.close()
