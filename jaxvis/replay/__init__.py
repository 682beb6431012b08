"""Device-side storage: the frame-deduplicating replay buffer and the season rollout.

The buffer's functions are re-exported here (``jaxvis.replay.add`` ...); the on-policy season
storage lives in :mod:`jaxvis.replay.rollout` (``rollout.init``, ``rollout.add`` ...).
"""

from jaxvis.replay import rollout
from jaxvis.replay.buffer import (
    DEFAULT_CAPACITY,
    DEFAULT_EXTRA_FRAMES,
    Buffer,
    BufferState,
    EpisodeInfo,
    add,
    can_sample,
    episode_info,
    gather,
    init,
    make_buffer,
    sample,
    sample_indices,
    sampleable,
    size,
)
from jaxvis.replay.rollout import RolloutState

__all__ = [
    "DEFAULT_CAPACITY",
    "DEFAULT_EXTRA_FRAMES",
    "Buffer",
    "BufferState",
    "EpisodeInfo",
    "RolloutState",
    "add",
    "can_sample",
    "episode_info",
    "gather",
    "init",
    "make_buffer",
    "rollout",
    "sample",
    "sample_indices",
    "sampleable",
    "size",
]
