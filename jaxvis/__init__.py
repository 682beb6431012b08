"""jaxvis: SAC, PPO and IPG (+HER, attention, LSTM features) on image-observation robots.

``import jaxvis`` registers the gymnasium ids and stays light (no JAX import), because every
env worker process imports it; the JAX subpackages load on first use
(``jaxvis.networks``, ``jaxvis.losses``, ``jaxvis.replay``).
"""

import importlib
from types import ModuleType

from jaxvis import envs

# The one place the version is written: pyproject.toml reads it from here (a plain string,
# so the build reads it without importing jaxvis), and run.json records it.
__version__ = "0.1.0"

_LAZY_SUBPACKAGES = ("agents", "losses", "networks", "replay", "training")

__all__ = ["envs", "__version__", *_LAZY_SUBPACKAGES]


def __getattr__(name: str) -> ModuleType:
    if name in _LAZY_SUBPACKAGES:
        return importlib.import_module(f"jaxvis.{name}")
    raise AttributeError(f"module 'jaxvis' has no attribute {name!r}")
