"""Small deterministic inputs shared by the network tests."""

from collections.abc import Callable

import numpy as np
import pytest

KUKA_SHAPE = (48, 48, 3)
RACECAR_SHAPE = (40, 40, 3)


def _make_images(shape: tuple[int, ...], seed: int = 0) -> np.ndarray:
    """Seeded uint8 images of the given shape (no global RNG)."""
    return np.random.default_rng(seed).integers(0, 256, size=shape, dtype=np.uint8)


@pytest.fixture
def images() -> Callable[..., np.ndarray]:
    """``images(shape, seed=0)`` -> seeded ``uint8`` array."""
    return _make_images


@pytest.fixture
def kuka_obs() -> np.ndarray:
    """Two Kuka observations ``uint8 [2, 48, 48, 3]``."""
    return _make_images((2, *KUKA_SHAPE))


@pytest.fixture
def kuka_stack() -> np.ndarray:
    """Two stacked Kuka observations ``uint8 [2, 7, 48, 48, 3]``."""
    return _make_images((2, 7, *KUKA_SHAPE), seed=1)
