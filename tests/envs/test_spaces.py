"""Which envs the agents train on, and the adapters (rescaled actions, float32 vectors)."""

import gymnasium as gym
import numpy as np
import pytest

from jaxvis.envs.spaces import adapter_wrappers, check_env_id, is_vector_env


def test_pendulum_is_a_vector_env_with_rescaled_actions():
    assert is_vector_env("Pendulum-v1") and not is_vector_env("jaxvis/ImageReach-v0")
    env = gym.make("Pendulum-v1")
    for wrapper in adapter_wrappers("Pendulum-v1"):
        env = wrapper(env)
    assert np.all(env.action_space.low == -1.0) and np.all(env.action_space.high == 1.0)
    env.reset(seed=0)
    env.step(np.array([1.0], np.float32))
    # Pendulum's torque limit is 2: the agent's +1 must arrive as +2.
    assert env.unwrapped.last_u == pytest.approx(2.0)
    env.close()


def test_image_envs_need_no_adapter():
    assert adapter_wrappers("jaxvis/ImageReach-v0") == ()


@pytest.mark.parametrize(
    ("env_id", "match"),
    [
        ("CartPole-v1", r"action space Discrete\(2\) is not a 1-D Box"),
        ("NoSuchEnv-v0", r"not registered"),
    ],
)
def test_unsupported_envs_are_refused_with_the_reason(env_id, match):
    with pytest.raises(ValueError, match=rf"env='{env_id}' is not allowed; allowed: .*{match}"):
        check_env_id(env_id)
