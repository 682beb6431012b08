"""jaxvis: SAC, PPO and IPG (+HER, attention, LSTM features) on image-observation robots.

``import jaxvis`` registers the gymnasium ids and stays light (no JAX import), because every
env worker process imports it; the JAX subpackages load on first use
(``jaxvis.networks``, ``jaxvis.losses``, ``jaxvis.replay``), and so do
``jaxvis.load_policy`` and ``jaxvis.export_policy`` (``jaxvis.policy``).
"""

import importlib
from typing import Any

from jaxvis import envs

# The one place the version is written: pyproject.toml reads it from here (a plain string,
# so the build reads it without importing jaxvis), and run.json records it.
__version__ = "0.1.0"

_LAZY_SUBPACKAGES = ("agents", "losses", "networks", "replay", "training")
# Public functions whose modules import JAX: name -> module, imported on first use.
_LAZY_NAMES = {"load_policy": "jaxvis.policy", "export_policy": "jaxvis.policy"}

__all__ = ["envs", "__version__", *_LAZY_SUBPACKAGES, *_LAZY_NAMES]


def __getattr__(name: str) -> Any:
    if name in _LAZY_SUBPACKAGES:
        return importlib.import_module(f"jaxvis.{name}")
    if name in _LAZY_NAMES:
        return getattr(importlib.import_module(_LAZY_NAMES[name]), name)
    raise AttributeError(f"module 'jaxvis' has no attribute {name!r}")
