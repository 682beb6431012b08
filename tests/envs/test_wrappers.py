"""Tests for jaxvis.envs.wrappers: area resize on worked numbers, RGBA -> RGB, frame stacking."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from jaxvis.envs.wrappers import (
    FIRST_MARK,
    DropAlpha,
    FrameStack,
    MarkFirstObservation,
    ResizeObservation,
    area_resize,
)


def _column(values: list[int]) -> np.ndarray:
    """A [N, 1, 1] uint8 image from a list of values (resizes along the height axis)."""
    return np.array(values, np.uint8).reshape(-1, 1, 1)


def test_integer_downsample_is_box_mean():
    # 4x4 -> 2x2: each output is the mean of a 2x2 block.
    # [[0, 2, 4, 6], [8, 10, 12, 14], ...] top-left block: (0 + 2 + 8 + 10) / 4 = 5.
    image = (2 * np.arange(16)).reshape(4, 4, 1).astype(np.uint8)
    expected = [[5, 9], [21, 25]]  # (4+6+12+14)/4 = 9, (16+18+24+26)/4 = 21, (20+...)/4 = 25
    np.testing.assert_array_equal(area_resize(image, (2, 2))[..., 0], expected)


def test_fractional_downsample_weights_by_coverage():
    # 6 -> 4 pixels, scale 1.5: output d covers [1.5 d, 1.5 d + 1.5).
    # d0: (0*1 + 10*0.5) / 1.5 = 3.33 -> 3;   d1: (10*0.5 + 20*1) / 1.5 = 16.67 -> 17
    # d2: (30*1 + 40*0.5) / 1.5 = 33.33 -> 33; d3: (40*0.5 + 50*1) / 1.5 = 46.67 -> 47
    resized = area_resize(_column([0, 10, 20, 30, 40, 50]), (4, 1))
    np.testing.assert_array_equal(resized[:, 0, 0], [3, 17, 33, 47])


def test_integer_upsample_repeats_pixels():
    # 2 -> 6 (factor 3): OpenCV's INTER_AREA on an upsampled axis covers whole magnified
    # pixels, so every source pixel is repeated 3 times (no blending, unlike bilinear).
    resized = area_resize(_column([10, 100]), (6, 1))
    np.testing.assert_array_equal(resized[:, 0, 0], [10, 10, 10, 100, 100, 100])


def test_fractional_upsample_blends_covered_area():
    # 3 -> 4, each source pixel spans 4/3 destination pixels: f = (d+1) - (s+1)*4/3.
    # d0: s0, f<0 -> 0;  d1: s0, f=2/3 -> 0*1/3 + 90*2/3 = 60;  d2: s1, f=1/3 -> 90*2/3 + 180/3
    # = 120;  d3: s2, f=0 -> 180.
    resized = area_resize(_column([0, 90, 180]), (4, 1))
    np.testing.assert_array_equal(resized[:, 0, 0], [0, 60, 120, 180])


def test_mixed_resize_uses_two_tap_filter_on_both_axes():
    # 3x4 -> 4x2 upsamples the height, so OpenCV uses its two-tap emulation on both axes.
    # Width 4 -> 2 (scale 2): d0: s=0, f = 1 - 1*0.5 = 0.5 -> mean of columns 0, 1;
    # d1: s=2, f = 2 - 3*0.5 = 0.5 -> mean of columns 2, 3. Rows become [10, 50], [90, 130],
    # [170, 210]; then the height blends as in the 3 -> 4 case: 10/3 + 90*2/3 = 63.33 -> 63,
    # 90*2/3 + 170/3 = 116.67 -> 117, 50/3 + 130*2/3 = 103.33 -> 103, 130*2/3 + 210/3 = 156.67.
    # (OpenCV's fixed-point SIMD path truncates 116.67 to 116: the documented +-1.)
    image = (20 * np.arange(12)).reshape(3, 4, 1).astype(np.uint8)
    expected = [[10, 50], [63, 103], [117, 157], [170, 210]]
    np.testing.assert_array_equal(area_resize(image, (4, 2))[..., 0], expected)


def test_racecar_shape_resize_keeps_constant_images_and_channels():
    image = np.zeros((10, 100, 3), np.uint8)
    image[..., 0], image[..., 1], image[..., 2] = 7, 128, 255
    resized = area_resize(image, (40, 40))
    assert resized.shape == (40, 40, 3) and resized.dtype == np.uint8
    np.testing.assert_array_equal(resized, np.broadcast_to([7, 128, 255], (40, 40, 3)))


class _CounterEnv(gym.Env):
    """Frames uint8 [2, 3, 4] filled with the step index; episodes last ``length`` steps."""

    def __init__(self, length: int = 10) -> None:
        self.observation_space = spaces.Box(0, 255, (2, 3, 4), np.uint8)
        self.action_space = spaces.Discrete(1)
        self._length, self._t = length, 0

    def _frame(self) -> np.ndarray:
        return np.full((2, 3, 4), self._t, np.uint8)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t = 0
        return self._frame(), {}

    def step(self, action):
        self._t += 1
        return self._frame(), 0.0, self._t >= self._length, False, {}


def _frame_ids(stack: np.ndarray) -> list[int]:
    return [int(frame.flat[0]) for frame in stack]


def test_frame_stack_is_chronological_and_pads_with_first_frame():
    env = FrameStack(_CounterEnv(), num_stack=3)
    assert env.observation_space.shape == (3, 2, 3, 4)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (3, 2, 3, 4) and obs.dtype == np.uint8
    assert _frame_ids(obs) == [0, 0, 0]
    assert _frame_ids(env.step(0)[0]) == [0, 0, 1]
    assert _frame_ids(env.step(0)[0]) == [0, 1, 2]
    assert _frame_ids(env.step(0)[0]) == [1, 2, 3]
    obs, _ = env.reset()
    assert _frame_ids(obs) == [0, 0, 0]  # no frames leak across episodes


def test_frame_stack_returns_fresh_arrays():
    env = FrameStack(_CounterEnv(), num_stack=2)
    first, _ = env.reset(seed=0)
    env.step(0)
    assert _frame_ids(first) == [0, 0]


class _ImageEnv(_CounterEnv):
    """A 10x100 RGBA image env, as the raw Racecar."""

    def __init__(self) -> None:
        super().__init__()
        self.observation_space = spaces.Box(0, 255, (10, 100, 4), np.uint8)

    def _frame(self) -> np.ndarray:
        frame = np.zeros((10, 100, 4), np.uint8)
        frame[..., :3], frame[..., 3] = (1, 2, 3), 255
        return frame


def test_drop_alpha_then_resize_gives_40x40_rgb():
    env = ResizeObservation(DropAlpha(_ImageEnv()), (40, 40))
    assert env.observation_space == spaces.Box(0, 255, (40, 40, 3), np.uint8)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (40, 40, 3) and obs.dtype == np.uint8
    np.testing.assert_array_equal(obs, np.broadcast_to([1, 2, 3], (40, 40, 3)))


def test_wrappers_reject_non_image_spaces():
    env = _CounterEnv()
    env.observation_space = spaces.Box(0.0, 1.0, (3,), np.float32)
    with pytest.raises(ValueError, match="uint8 Box"):
        ResizeObservation(env, (4, 4))
    rgb_env = DropAlpha(_ImageEnv())  # already 3 channels
    with pytest.raises(ValueError, match="4 channels"):
        DropAlpha(rgb_env)


@pytest.mark.parametrize("active", [True, False])
def test_the_first_observation_of_each_episode_is_marked(active):
    env = MarkFirstObservation(_CounterEnv(length=2), active=active)
    assert env.observation_space == spaces.Box(0, 255, (2, 3, 5), np.uint8)
    first = FIRST_MARK if active else 0
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs[..., :4], 0)  # the frame itself is unchanged
    np.testing.assert_array_equal(obs[..., 4], first)
    obs, *_ = env.step(0)
    np.testing.assert_array_equal(obs[..., 4], 0)
    np.testing.assert_array_equal(obs[..., :4], 1)
    obs, _ = env.reset()  # the next episode's first observation is marked again
    np.testing.assert_array_equal(obs[..., 4], first)


def test_marked_frames_stack_with_their_marks():
    env = FrameStack(MarkFirstObservation(_CounterEnv()), num_stack=3)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (3, 2, 3, 5)
    assert [int(frame[0, 0, 4]) for frame in obs] == [FIRST_MARK] * 3  # padding repeats it
    obs, *_ = env.step(0)
    assert [int(frame[0, 0, 4]) for frame in obs] == [FIRST_MARK, FIRST_MARK, 0]
