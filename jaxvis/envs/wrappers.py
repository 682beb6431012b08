"""Host-side observation wrappers: RGBA -> RGB, OpenCV-style area resize, frame stacking,
and the mark of an episode's first observation (the original's missing /255).

Observations stay uint8 throughout (they become float32 only inside the jitted network).
Time limits use ``gymnasium.wrappers.TimeLimit`` directly.

Area resize, as OpenCV's ``cv2.resize(..., interpolation=cv2.INTER_AREA)`` defines it for an
input of ``n_in`` pixels and output of ``n_out`` pixels along an axis (scale = n_in / n_out):

- If neither axis is upsampled (both scales >= 1), every output pixel is the mean of the input
  area it covers: output pixel ``d`` spans ``[d*scale, (d+1)*scale)`` and input pixel ``i``
  gets weight ``overlap([i, i+1), span) / scale``. For integer scales this is a box filter.
- If any axis is upsampled, OpenCV emulates "area" on *both* axes with a two-tap filter:
  ``s = floor(d*scale)``, ``f = (d+1) - (s+1)/scale``, ``f = 0 if f <= 0 else frac(f)``,
  ``out[d] = (1-f)*in[s] + f*in[s+1]`` (``s`` clamped to the last pixel with ``f = 0``). On an
  upsampled axis this is the exact area of the magnified input pixels that a destination pixel
  covers (integer factors repeat pixels); on a downsampled axis it blends only two neighbours.
  The Racecar's 10x100 -> 40x40 takes this branch on both axes.

The two axes are applied separably in float64 and rounded half up to uint8. OpenCV instead
uses fixed-point coefficients (1/2048) and, in its SIMD paths, truncating shifts, so its result
can differ by 1 grey level.
"""

from __future__ import annotations

import functools

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import FrameStackObservation


@functools.lru_cache(maxsize=64)
def _area_axis_weights(n_in: int, n_out: int) -> np.ndarray:
    """Exact-coverage area weights [n_out, n_in] for n_out <= n_in (rows sum to 1)."""
    scale = n_in / n_out
    start = np.arange(n_out, dtype=np.float64)[:, None] * scale
    left = np.arange(n_in, dtype=np.float64)[None, :]
    overlap = np.minimum(start + scale, left + 1.0) - np.maximum(start, left)
    return np.clip(overlap, 0.0, None) / scale


@functools.lru_cache(maxsize=64)
def _two_tap_axis_weights(n_in: int, n_out: int) -> np.ndarray:
    """OpenCV's INTER_AREA emulation weights [n_out, n_in] used when any axis upsamples."""
    inv_scale = n_out / n_in
    scale = 1.0 / inv_scale  # computed as OpenCV does, so floor() ties break the same way
    weights = np.zeros((n_out, n_in), np.float64)
    for d in range(n_out):
        s = int(np.floor(d * scale))
        # OpenCV keeps the fraction in float32.
        f = np.float32((d + 1) - (s + 1) * inv_scale)
        f = np.float32(0.0) if f <= 0 else f - np.floor(f)
        if s >= n_in - 1:
            s, f = n_in - 1, np.float32(0.0)
        weights[d, s] += np.float32(1.0) - f
        if f > 0:
            weights[d, s + 1] += f
    return weights


def area_resize(image: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Resizes an image the way ``cv2.resize(..., INTER_AREA)`` does (see module docstring).

    Args:
        image: uint8 [H, W, C].
        shape: (height, width) of the output.

    Returns:
        uint8 [height, width, C].
    """
    (h_in, w_in), (h_out, w_out) = image.shape[:2], shape
    axis_weights = _area_axis_weights if h_out <= h_in and w_out <= w_in else _two_tap_axis_weights
    w_y, w_x = axis_weights(h_in, h_out), axis_weights(w_in, w_out)
    rows = np.tensordot(w_y, image.astype(np.float64), axes=(1, 0))  # [h_out, W, C]
    resized = np.einsum("pj,ojc->opc", w_x, rows)  # [h_out, w_out, C]
    return np.clip(np.floor(resized + 0.5), 0, 255).astype(np.uint8)


def _require_image_space(space: gym.Space, channels: int | None = None) -> spaces.Box:
    """Checks that a space is a uint8 Box [H, W, C] (with C == channels if given)."""
    if not (isinstance(space, spaces.Box) and space.dtype == np.uint8 and len(space.shape) == 3):
        raise ValueError(f"expected a uint8 Box observation space [H, W, C], got {space}")
    if channels is not None and space.shape[-1] != channels:
        raise ValueError(f"expected {channels} channels, got shape {space.shape}")
    return space


class DropAlpha(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """RGBA -> RGB by dropping the alpha channel (cv2's COLOR_RGBA2RGB): [H, W, 4] -> [H, W, 3]."""

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.ObservationWrapper.__init__(self, env)
        height, width, _ = _require_image_space(env.observation_space, channels=4).shape
        self.observation_space = spaces.Box(0, 255, (height, width, 3), np.uint8)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(observation[..., :3])


class ResizeObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Area-resizes uint8 [H, W, C] observations to [height, width, C] (``area_resize``)."""

    def __init__(self, env: gym.Env, shape: tuple[int, int]) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, shape=shape)
        gym.ObservationWrapper.__init__(self, env)
        if len(shape) != 2 or min(shape) < 1:
            raise ValueError(f"shape must be (height, width) of positive ints, got {shape}")
        channels = _require_image_space(env.observation_space).shape[-1]
        self.shape = (int(shape[0]), int(shape[1]))
        self.observation_space = spaces.Box(0, 255, (*self.shape, channels), np.uint8)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return area_resize(observation, self.shape)


class FrameStack(FrameStackObservation):
    """Stacks the last ``num_stack`` frames on a new leading axis: uint8 [S, H, W, C].

    Frames are in chronological order (oldest first). At an episode start the missing slots
    repeat the first frame: this is gymnasium's ``FrameStackObservation`` with
    ``padding_type="reset"``, which already does exactly that.
    """

    def __init__(self, env: gym.Env, num_stack: int) -> None:
        # Recorded first so the env spec reproduces this class's own signature.
        gym.utils.RecordConstructorArgs.__init__(self, num_stack=num_stack)
        super().__init__(env, num_stack, padding_type="reset")


# The value of the mark channel on an episode's first observation (0 elsewhere).
FIRST_MARK = 255


class MarkFirstObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Appends a mark channel, uint8 [H, W, C] -> [H, W, C + 1]: ``FIRST_MARK`` on the
    observation ``reset`` returns when ``active``, 0 on every other.

    The original's PPO and non-HER IPG divided an observation by 255 except the one after
    each episode reset (docs/protocol.md §16.2); a network built with
    ``NetworkConfig.first_obs_unscaled`` reads this channel and leaves marked frames in
    [0, 255]. ``active=False`` (validation envs) gives the same shape with every frame scaled.
    """

    def __init__(self, env: gym.Env, active: bool = True) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, active=active)
        gym.ObservationWrapper.__init__(self, env)
        height, width, channels = _require_image_space(env.observation_space).shape
        self.active = bool(active)
        self.observation_space = spaces.Box(0, 255, (height, width, channels + 1), np.uint8)
        self._mark = 0

    def reset(self, **kwargs):
        self._mark = FIRST_MARK if self.active else 0
        return super().reset(**kwargs)

    def step(self, action):
        self._mark = 0
        return super().step(action)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        mark = np.full((*observation.shape[:-1], 1), self._mark, np.uint8)
        return np.concatenate([observation, mark], axis=-1)
