"""Device-side storage: the frame-deduplicating replay buffer, HER and the season rollout.

The buffer's functions are re-exported here (``jaxvis.replay.add`` ...), and so is HER's API
(:mod:`jaxvis.replay.her`: ``her_sample``, ``HERConfig`` ...); the on-policy season storage
lives in :mod:`jaxvis.replay.rollout` (``rollout.init``, ``rollout.add`` ...).
"""

from jaxvis.replay import her, rollout
from jaxvis.replay.buffer import (
    DEFAULT_CAPACITY,
    DEFAULT_EXTRA_FRAMES,
    Buffer,
    BufferState,
    EpisodeInfo,
    add,
    can_sample,
    desired_goal,
    episode_info,
    episode_slot,
    gather,
    init,
    make_buffer,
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
from jaxvis.replay.rollout import RolloutState

__all__ = [
    "DEFAULT_CAPACITY",
    "DEFAULT_EXTRA_FRAMES",
    "HER_NAMES",
    "Buffer",
    "BufferState",
    "EpisodeInfo",
    "HERConfig",
    "RolloutState",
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
    "make_buffer",
    "median_neighbour_distance",
    "parse_her",
    "relabel",
    "relabel_reward_rate",
    "rollout",
    "sample",
    "sample_indices",
    "sampleable",
    "select_goals",
    "size",
    "success_add",
    "success_init",
]
