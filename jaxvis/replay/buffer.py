"""A pure, fixed-capacity replay buffer over a pytree of arrays (flashbax-style functions).

``init`` allocates every leaf as ``[capacity, ...]`` from one example transition, ``add``
writes a batch ``[N, ...]`` at the insert index with circular overwrite of the oldest slots,
and ``sample`` draws uniformly (with replacement) from the filled slots. All functions are
pure and jittable; ``make_buffer`` binds the static sizes into a :class:`Buffer`.

The stored pytree is whatever the caller adds (e.g. a ``Transition`` with ``uint8`` frames),
so later extensions stay inside this design: per-slot episode bookkeeping for HER (episode
id, start, length) is a few more leaves, and storing each frame once (``obs`` and
``next_obs`` sharing one frame array) is a change to the stored tree and to ``sample``'s
gather, not to the state's shape. Neither is implemented yet.
"""

import dataclasses
import functools
from collections.abc import Callable

import chex
import flax.struct
import jax
import jax.numpy as jnp

DEFAULT_CAPACITY = 20000  # replay capacity of the paper's code


@flax.struct.dataclass
class BufferState:
    """Buffer contents and cursors (arrays only).

    Attributes:
        data: pytree whose leaves are ``[capacity, ...]``, dtypes as in the example.
        insert_index: int32 scalar, the slot the next added item goes to.
        size: int32 scalar, number of filled slots, at most ``capacity``.
    """

    data: chex.ArrayTree
    insert_index: jax.Array
    size: jax.Array


def _capacity(state: BufferState) -> int:
    return jax.tree_util.tree_leaves(state.data)[0].shape[0]


def init(example: chex.ArrayTree, capacity: int = DEFAULT_CAPACITY) -> BufferState:
    """An empty buffer for items shaped like ``example`` (one item, no batch axis).

    Raises:
        ValueError: if ``capacity`` is not positive.
    """
    if capacity < 1:
        raise ValueError(f"capacity must be positive, got {capacity}")
    data = jax.tree.map(
        lambda x: jnp.zeros((capacity, *jnp.shape(x)), jnp.asarray(x).dtype), example
    )
    zero = jnp.zeros((), jnp.int32)
    return BufferState(data=data, insert_index=zero, size=zero)


def add(state: BufferState, batch: chex.ArrayTree) -> BufferState:
    """Writes ``batch`` (leaves ``[N, ...]``, ``N <= capacity``) over the oldest slots.

    Raises:
        ValueError: if ``N`` exceeds the capacity (the writes would collide).
    """
    chex.assert_trees_all_equal_dtypes(state.data, batch)
    capacity = _capacity(state)
    num_items = jax.tree_util.tree_leaves(batch)[0].shape[0]
    if num_items > capacity:
        raise ValueError(f"cannot add {num_items} items to a buffer of capacity {capacity}")
    chex.assert_tree_shape_prefix(batch, (num_items,))
    indices = (state.insert_index + jnp.arange(num_items, dtype=jnp.int32)) % capacity
    data = jax.tree.map(lambda store, x: store.at[indices].set(x), state.data, batch)
    return BufferState(
        data=data,
        insert_index=(state.insert_index + num_items) % capacity,
        size=jnp.minimum(state.size + num_items, capacity).astype(jnp.int32),
    )


def sample(state: BufferState, key: jax.Array, batch_size: int) -> chex.ArrayTree:
    """``batch_size`` items drawn uniformly with replacement from the filled slots.

    The filled slots are always ``0 .. size - 1``. Sampling an empty buffer returns slot 0's
    zeros; guard with :func:`can_sample`.
    """
    indices = jax.random.randint(key, (batch_size,), 0, jnp.maximum(state.size, 1))
    return jax.tree.map(lambda store: store[indices], state.data)


def can_sample(state: BufferState, min_size: int) -> jax.Array:
    """Bool scalar: at least ``min_size`` items have been stored."""
    return state.size >= min_size


@dataclasses.dataclass(frozen=True)
class Buffer:
    """The buffer functions with their static sizes bound (see :func:`make_buffer`)."""

    init: Callable[[chex.ArrayTree], BufferState]
    add: Callable[[BufferState, chex.ArrayTree], BufferState]
    sample: Callable[[BufferState, jax.Array], chex.ArrayTree]
    can_sample: Callable[[BufferState], jax.Array]


def make_buffer(
    capacity: int = DEFAULT_CAPACITY, sample_batch_size: int = 128, min_size: int = 128
) -> Buffer:
    """Binds capacity, sample batch size and warm-up size into a :class:`Buffer`.

    Raises:
        ValueError: naming the first non-positive or inconsistent size.
    """
    if capacity < 1:
        raise ValueError(f"capacity must be positive, got {capacity}")
    if sample_batch_size < 1:
        raise ValueError(f"sample_batch_size must be positive, got {sample_batch_size}")
    if not 1 <= min_size <= capacity:
        raise ValueError(f"min_size must be in [1, capacity={capacity}], got {min_size}")
    return Buffer(
        init=functools.partial(init, capacity=capacity),
        add=add,
        sample=functools.partial(sample, batch_size=sample_batch_size),
        can_sample=functools.partial(can_sample, min_size=min_size),
    )
