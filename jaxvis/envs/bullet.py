"""Shared PyBullet plumbing: every env owns one DIRECT client, freed by ``close()``."""

from __future__ import annotations

import gymnasium as gym

from jaxvis.envs.quiet import quiet

# pybullet prints "pybullet build time: ..." from C on its first import in a process (quiet.py).
with quiet():
    import pybullet
    import pybullet_data
    from pybullet_utils.bullet_client import BulletClient

DATA_PATH = pybullet_data.getDataPath()


class BulletEnv(gym.Env):
    """Base class for the PyBullet ports.

    Subclasses call ``super().__init__()`` first and then use ``self._p`` (a ``BulletClient``
    bound to this env's own headless physics server), so many envs live in one process.
    """

    def __init__(self) -> None:
        with quiet():  # connect prints "argv[0]=" from C
            self._p: BulletClient | None = BulletClient(connection_mode=pybullet.DIRECT)

    @property
    def client(self) -> BulletClient:
        """The env's physics client; raises once the env is closed."""
        if self._p is None:
            raise RuntimeError(f"{type(self).__name__} is closed")
        return self._p

    def close(self) -> None:
        if self._p is not None:
            self._p.disconnect()
            self._p = None
        super().close()
