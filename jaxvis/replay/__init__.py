"""Device-side storage: the frame-deduplicating replay buffer and HER.

The buffer's functions are re-exported here (``jaxvis.replay.add`` ...), and so is HER's API
(:mod:`jaxvis.replay.her`: ``her_sample``, ``HERConfig`` ...).
"""

from jaxvis.replay import her
from jaxvis.replay.buffer import (
    DEFAULT_CAPACITY,
    DEFAULT_EXTRA_FRAMES,
    BufferState,
    EpisodeInfo,
    add,
    can_sample,
    desired_goal,
    episode_info,
    episode_slot,
    gather,
    init,
    sample,
    sample_indices,
    sampleable,
    size,
)
from jaxvis.replay.her import (
    HER_NAMES,
    HERConfig,
    SuccessStore,
    feature_hindsight_reward,
    her_sample,
    hindsight_reward,
    median_neighbour_distance,
    parse_her,
    relabel,
    relabel_reward_rate,
    select_goals,
    success_add,
    success_init,
)

__all__ = [
    "DEFAULT_CAPACITY",
    "DEFAULT_EXTRA_FRAMES",
    "HER_NAMES",
    "BufferState",
    "EpisodeInfo",
    "HERConfig",
    "SuccessStore",
    "add",
    "can_sample",
    "desired_goal",
    "episode_info",
    "episode_slot",
    "feature_hindsight_reward",
    "gather",
    "her",
    "her_sample",
    "hindsight_reward",
    "init",
    "median_neighbour_distance",
    "parse_her",
    "relabel",
    "relabel_reward_rate",
    "sample",
    "sample_indices",
    "sampleable",
    "select_goals",
    "size",
    "success_add",
    "success_init",
]
