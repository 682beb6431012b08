"""Device-side storage for off-policy agents: the pure replay buffer."""

from jaxvis.replay.buffer import (
    DEFAULT_CAPACITY,
    Buffer,
    BufferState,
    add,
    can_sample,
    init,
    make_buffer,
    sample,
)

__all__ = [
    "DEFAULT_CAPACITY",
    "Buffer",
    "BufferState",
    "add",
    "can_sample",
    "init",
    "make_buffer",
    "sample",
]
