"""ImageReach: a cheap image task with a known optimal policy, for learning tests in seconds.

A red dot must be moved onto a green target in a small rendered image. Positions are
continuous in the unit square ``[0, 1]^2`` (x to the right, y down) and drawn as anti-aliased
discs, so sub-pixel moves change the image. The reward is sparse: 1.0 on reaching the target,
which ends the episode. The straight-to-target policy (``optimal_action``) reaches it in at
most ``ceil(1 / step_size)`` = 7 steps by default, well within the 20-step limit; uniform
random actions succeed in about 8 % of episodes.

``goal_cue=True`` (id ``jaxvis/ImageReachGoal-v0``) makes the paper's HER goal meaningful here:
HER takes an episode's initial observation as its desired goal (docs/protocol.md §10), so
the reset observation shows the dot already on the target, i.e. the goal image, while the
dot's real start stays hidden until the first step's observation. The first action is thus taken
without seeing the dot; everything else is unchanged.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

BACKGROUND = np.array([40.0, 40.0, 40.0])  # dark grey
TARGET_COLOUR = np.array([40.0, 220.0, 40.0])  # green
DOT_COLOUR = np.array([230.0, 40.0, 40.0])  # red
RENDER_SCALE = 16  # render_mode="rgb_array" upscales each pixel to a 16x16 block


def _disc_coverage(centre: np.ndarray, radius: float, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Approximate fraction [H, W, 1] of each pixel covered by a disc (1-pixel linear edge).

    Args:
        centre: float [2] disc centre (x, y) in pixels.
        radius: disc radius in pixels.
        xs: float [1, W] pixel-centre x coordinates; ys: float [H, 1] the y coordinates.
    """
    distance = np.hypot(xs - centre[0], ys - centre[1])
    return np.clip(radius + 0.5 - distance, 0.0, 1.0)[..., None]


class ImageReachEnv(gym.Env):
    """Move a dot onto a target seen in a uint8 [size, size, 3] image.

    Action: float32 [2] in [-1, 1]; the dot moves by ``step_size * action`` (the action is
    clipped to its bounds, the dot to the arena). Reward 1.0 and ``terminated`` when the dot
    is within ``success_radius`` of the target after the move, else 0.0; ``truncated`` after
    ``max_steps`` steps. ``info`` has ``"distance"`` (dot-target, arena units) and
    ``"is_success"``.
    """

    # render_view: the rgb_array view is the observation upscaled (jaxvis.recording shows
    # it alone rather than beside the same picture).
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10, "render_view": "observation"}

    def __init__(
        self,
        render_mode: str | None = None,
        size: int = 16,
        step_size: float = 0.15,
        success_radius: float = 0.1,
        dot_radius: float = 0.06,
        min_start_distance: float = 0.4,
        max_steps: int = 20,
        goal_cue: bool = False,
    ) -> None:
        """Args:
        render_mode: None or "rgb_array" (the observation upscaled 16x).
        size: image height and width in pixels.
        step_size: largest move per step and axis, in arena units (the arena is 1x1).
        success_radius: reach distance, also the radius of the drawn target.
        dot_radius: radius of the drawn dot.
        min_start_distance: least dot-target distance at reset (> success_radius).
        max_steps: steps before truncation.
        goal_cue: the reset observation shows the dot on the target (module docstring).
        """
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}")
        if not success_radius < min_start_distance <= 0.5:
            raise ValueError("min_start_distance must lie in (success_radius, 0.5]")
        if size < 4 or step_size <= 0 or max_steps < 1:
            raise ValueError("size >= 4, step_size > 0 and max_steps >= 1 are required")
        self.render_mode = render_mode
        self.size, self.step_size, self.max_steps = size, step_size, max_steps
        self.success_radius, self.dot_radius = success_radius, dot_radius
        self.min_start_distance = min_start_distance
        self.goal_cue = goal_cue
        self.observation_space = spaces.Box(0, 255, (size, size, 3), np.uint8)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        # Pixel-centre coordinates in pixels, [1, size] and [size, 1], broadcast by the drawing.
        self._xs = np.arange(size, dtype=np.float64)[None, :] + 0.5
        self._ys = np.arange(size, dtype=np.float64)[:, None] + 0.5
        self._dot = np.zeros(2)
        self._target = np.zeros(2)
        self._steps = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Draws target and dot uniformly, at least ``min_start_distance`` apart."""
        del options  # no reset options
        super().reset(seed=seed)
        self._steps = 0
        self._target = self.np_random.uniform(0.0, 1.0, 2)
        self._dot = self.np_random.uniform(0.0, 1.0, 2)
        while self._distance() < self.min_start_distance:
            self._dot = self.np_random.uniform(0.0, 1.0, 2)
        return self._image(self._target if self.goal_cue else self._dot), self._info()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Moves the dot by ``step_size * clip(action)`` [2] and scores the new position."""
        move = self.step_size * np.clip(np.asarray(action, np.float64), -1.0, 1.0)
        self._dot = np.clip(self._dot + move, 0.0, 1.0)
        self._steps += 1
        info = self._info()
        terminated = info["is_success"]
        truncated = not terminated and self._steps >= self.max_steps
        return self._image(), float(terminated), terminated, truncated, info

    def optimal_action(self) -> np.ndarray:
        """The straight-to-target action float32 [2]: lands on the target once within reach."""
        return np.clip((self._target - self._dot) / self.step_size, -1.0, 1.0).astype(np.float32)

    def render(self) -> np.ndarray | None:
        """The observation upscaled: uint8 [16*size, 16*size, 3]."""
        if self.render_mode != "rgb_array":
            return None
        return np.repeat(np.repeat(self._image(), RENDER_SCALE, axis=0), RENDER_SCALE, axis=1)

    def _distance(self) -> float:
        return float(np.linalg.norm(self._dot - self._target))

    def _info(self) -> dict[str, Any]:
        distance = self._distance()
        return {"distance": distance, "is_success": distance < self.success_radius}

    def _image(self, dot: np.ndarray | None = None) -> np.ndarray:
        """Background, then the target disc, then the dot disc (at ``dot``, default the
        dot's position) on top: uint8 [size, size, 3]."""
        dot_position = self._dot if dot is None else dot
        scale = self.size  # arena units -> pixels
        target = _disc_coverage(
            self._target * scale, self.success_radius * scale, self._xs, self._ys
        )
        dot = _disc_coverage(dot_position * scale, self.dot_radius * scale, self._xs, self._ys)
        image = BACKGROUND + (TARGET_COLOUR - BACKGROUND) * target
        image += (DOT_COLOUR - image) * dot
        return np.rint(image).astype(np.uint8)
