"""Every registered id passes gymnasium's env checker; nothing pulls in the retired gym."""

import subprocess
import sys

import gymnasium as gym
import pytest
from gymnasium.utils.env_checker import check_env

from jaxvis.envs import ENV_IDS


# Racecar40 is wrappers by design, and the checker warns that it is not its unwrapped self.
@pytest.mark.filterwarnings("ignore:.*is different from the unwrapped version")
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_check_env(env_id):
    env = gym.make(env_id, render_mode="rgb_array", disable_env_checker=True)
    try:
        check_env(env, skip_render_check=False)
    finally:
        env.close()


def test_all_ids_registered_on_import():
    assert set(ENV_IDS) == {
        "jaxvis/KukaDiverseObject-v0",
        "jaxvis/KukaDiverseObjectTest-v0",
        "jaxvis/RacecarZED-v0",
        "jaxvis/RacecarZED40-v0",
        "jaxvis/ImageReach-v0",
        "jaxvis/ImageReachEasy-v0",
        "jaxvis/ImageReachGoal-v0",
        "jaxvis/ImageReachGoalEasy-v0",
    }
    assert all(env_id in gym.registry for env_id in ENV_IDS)


def test_importing_jaxvis_never_imports_gym_or_pybullet_envs():
    code = "import sys, jaxvis; print(sorted({'gym', 'pybullet_envs'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]"
