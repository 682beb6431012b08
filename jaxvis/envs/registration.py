"""Gymnasium ids of the jaxvis environments, registered on ``import jaxvis``."""

from __future__ import annotations

import gymnasium as gym

# id -> (entry point, default kwargs). The robots keep their own step limits (the original
# Kuka ends the physics loop early on its last step, so the limit is part of the simulation);
# Racecar40 and ImageReach get theirs from their factories.
ENV_SPECS: dict[str, tuple[str, dict]] = {
    "jaxvis/KukaDiverseObject-v0": ("jaxvis.envs.kuka:KukaDiverseObjectEnv", {"is_test": False}),
    "jaxvis/KukaDiverseObjectTest-v0": (
        "jaxvis.envs.kuka:KukaDiverseObjectEnv",
        {"is_test": True},
    ),
    "jaxvis/RacecarZED-v0": ("jaxvis.envs.racecar:RacecarZEDEnv", {}),
    "jaxvis/RacecarZED40-v0": ("jaxvis.envs.racecar:make_racecar40", {}),
    "jaxvis/ImageReach-v0": ("jaxvis.envs.image_reach:ImageReachEnv", {}),
    # Twice the step: random play succeeds in 22 % of episodes instead of 9.5 %, so a short
    # run shows learning (README's 5-minute check; the learning tests train at this step).
    "jaxvis/ImageReachEasy-v0": ("jaxvis.envs.image_reach:ImageReachEnv", {"step_size": 0.3}),
    # The reset observation is the goal image, the desired goal HER takes (docs/protocol.md §10).
    "jaxvis/ImageReachGoal-v0": ("jaxvis.envs.image_reach:ImageReachEnv", {"goal_cue": True}),
    # Both: the probe mechanism study's task, where 51 200 steps show learning (at step 0.15
    # IPG moved from 0.10 to 0.19 training success in them).
    "jaxvis/ImageReachGoalEasy-v0": (
        "jaxvis.envs.image_reach:ImageReachEnv",
        {"goal_cue": True, "step_size": 0.3},
    ),
}


def register_envs() -> None:
    """Registers every id in ``ENV_SPECS`` with gymnasium (idempotent)."""
    for env_id, (entry_point, kwargs) in ENV_SPECS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry_point, kwargs=kwargs)
