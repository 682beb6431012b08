"""Gymnasium-native ports of the paper's PyBullet robots, a cheap probe task, wrappers and
vector envs. Importing this package registers the ``jaxvis/...`` ids."""

from jaxvis.envs.registration import ENV_SPECS, register_envs

register_envs()

ENV_IDS = tuple(ENV_SPECS)

__all__ = ["ENV_IDS", "ENV_SPECS", "register_envs"]
