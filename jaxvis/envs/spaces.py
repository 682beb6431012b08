"""Which gymnasium envs the agents can train on, and the wrappers that adapt them.

Supported: a ``Box`` observation that is a float state vector ``(D,)`` (the MLP torso) or a
uint8 image ``(H, W, C)`` (the CNN), and a 1-D ``Box`` action. Agents act in ``[-1, 1]``;
:func:`adapter_wrappers` rescales to the env's bounds and casts float observations to
float32.
"""

from __future__ import annotations

import functools

import gymnasium as gym
import numpy as np
from gymnasium import spaces

SUPPORTED = (
    "a Box observation (a float state vector (D,) or a uint8 image (H, W, C)) and a 1-D Box action"
)


@functools.cache
def env_spaces(env_id: str) -> tuple[gym.Space, gym.Space]:
    """``(observation_space, action_space)`` of a registered id (the env is made once)."""
    import jaxvis.envs  # noqa: F401  (registers our ids)

    env = gym.make(env_id)
    try:
        return env.observation_space, env.action_space
    finally:
        env.close()


def unsupported_reason(obs_space: gym.Space, action_space: gym.Space) -> str | None:
    """Why these spaces cannot be trained on, or None when they can."""
    if not isinstance(action_space, spaces.Box) or len(action_space.shape) != 1:
        return f"its action space {action_space} is not a 1-D Box"
    if not np.all(np.isfinite(action_space.low) & np.isfinite(action_space.high)):
        return f"its action space {action_space} is unbounded"
    if not isinstance(obs_space, spaces.Box):
        return f"its observation space {obs_space} is not a Box"
    vector = len(obs_space.shape) == 1 and np.issubdtype(obs_space.dtype, np.floating)
    image = len(obs_space.shape) == 3 and obs_space.dtype == np.uint8
    if not (vector or image):
        return f"its observation space {obs_space} is neither a float vector nor a uint8 image"
    return None


def check_env_id(env_id: str) -> None:
    """Raises ValueError naming the id and what is supported."""
    allowed = f"allowed: a registered gymnasium id with {SUPPORTED}"
    if env_id not in gym.registry:
        raise ValueError(f"env={env_id!r} is not allowed; {allowed} (it is not registered)")
    reason = unsupported_reason(*env_spaces(env_id))
    if reason is not None:
        raise ValueError(f"env={env_id!r} is not allowed; {allowed} ({reason})")


def is_vector_env(env_id: str) -> bool:
    """Whether the env observes a state vector (rank 1) rather than an image."""
    return len(env_spaces(env_id)[0].shape) == 1


def adapter_wrappers(env_id: str) -> tuple:
    """Picklable wrappers giving float32 vectors and actions in ``[-1, 1]``."""
    obs_space, action_space = env_spaces(env_id)
    wrappers = []
    if len(obs_space.shape) == 1 and obs_space.dtype != np.float32:
        wrappers.append(functools.partial(gym.wrappers.DtypeObservation, dtype=np.float32))
    if not (np.all(action_space.low == -1.0) and np.all(action_space.high == 1.0)):
        # float32 bounds: float64 ones make gymnasium warn that the Box lowers precision.
        unit = np.ones(action_space.shape, np.float32)
        rescale = functools.partial(gym.wrappers.RescaleAction, min_action=-unit, max_action=unit)
        wrappers.append(rescale)
    return tuple(wrappers)
