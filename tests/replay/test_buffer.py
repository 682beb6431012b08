"""Replay buffer properties: round trip, wrap-around, can_sample threshold, one trace."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvis.replay import add, can_sample, init, make_buffer, sample

CAPACITY = 5


def _items(start: int, count: int) -> dict[str, jax.Array]:
    """Items ``i`` in ``start .. start + count - 1``: obs ``[i, i]`` (uint8), reward ``10 i``."""
    i = jnp.arange(start, start + count)
    return {
        "obs": jnp.stack([i, i], axis=-1).astype(jnp.uint8),
        "reward": (10.0 * i).astype(jnp.float32),
    }


def _example() -> dict[str, jax.Array]:
    return {"obs": jnp.zeros(2, jnp.uint8), "reward": jnp.zeros((), jnp.float32)}


def test_init_shapes_and_dtypes():
    state = init(_example(), capacity=CAPACITY)
    chex.assert_shape(state.data["obs"], (CAPACITY, 2))
    assert state.data["obs"].dtype == jnp.uint8
    assert state.insert_index.dtype == jnp.int32 and state.size.dtype == jnp.int32
    assert int(state.size) == 0


def test_add_sample_round_trip_only_filled_slots():
    state = add(init(_example(), capacity=8), _items(0, 3))
    batch = sample(state, jax.random.key(0), 32)
    chex.assert_shape(batch["obs"], (32, 2))
    ids = np.asarray(batch["obs"][:, 0])
    # Every sample is one of the three stored items, with its fields kept together.
    assert set(ids.tolist()) <= {0, 1, 2}
    np.testing.assert_allclose(batch["reward"], 10.0 * ids)
    np.testing.assert_array_equal(batch["obs"][:, 1], ids)


def test_wrap_around_overwrites_oldest():
    state = add(init(_example(), capacity=CAPACITY), _items(0, 3))
    state = add(state, _items(3, 4))
    # Items 0..6 into 5 slots: 5 and 6 overwrite the oldest (0 and 1) in slots 0 and 1.
    np.testing.assert_array_equal(state.data["obs"][:, 0], [5, 6, 2, 3, 4])
    np.testing.assert_allclose(state.data["reward"], [50.0, 60.0, 20.0, 30.0, 40.0])
    assert int(state.insert_index) == 2 and int(state.size) == CAPACITY


def test_can_sample_threshold():
    state = init(_example(), capacity=CAPACITY)
    assert not bool(can_sample(state, 3))
    state = add(state, _items(0, 2))
    assert not bool(can_sample(state, 3))
    state = add(state, _items(2, 1))
    assert bool(can_sample(state, 3))


def test_add_too_many_raises():
    with pytest.raises(ValueError, match="capacity"):
        add(init(_example(), capacity=CAPACITY), _items(0, CAPACITY + 1))


def test_make_buffer_validates():
    with pytest.raises(ValueError, match="min_size"):
        make_buffer(capacity=4, sample_batch_size=2, min_size=5)


def test_jitted_buffer_traces_once():
    buffer = make_buffer(capacity=CAPACITY, sample_batch_size=4, min_size=2)

    @jax.jit
    @chex.assert_max_traces(n=1)
    def step(state, batch, key):
        state = buffer.add(state, batch)
        return state, buffer.sample(state, key), buffer.can_sample(state)

    state = buffer.init(_example())
    for i, key in enumerate(jax.random.split(jax.random.key(1), 3)):
        state, batch, ready = step(state, _items(2 * i, 2), key)
    # 6 items in 5 slots: the last add wrote items 4 and 5 into slots 4 and 0.
    np.testing.assert_array_equal(state.data["obs"][:, 0], [5, 1, 2, 3, 4])
    assert bool(ready)
    chex.assert_shape(batch["reward"], (4,))
