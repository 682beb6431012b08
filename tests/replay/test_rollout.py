"""Season storage: round trip in time order, full flag, writes past full dropped, clear."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvis.replay import rollout
from jaxvis.types import Transition

T, E = 3, 2


def _step(t: int) -> Transition:
    """Step ``t`` of ``E`` envs: env ``e`` has obs pixels ``10 t + e`` and reward ``t + e / 10``."""
    ids = 10 * t + jnp.arange(E)
    return Transition(
        obs=jnp.broadcast_to(ids[:, None, None, None], (E, 2, 2, 1)).astype(jnp.uint8),
        action=jnp.stack([ids, -ids], axis=-1).astype(jnp.float32),
        reward=(t + jnp.arange(E) / 10).astype(jnp.float32),
        next_obs=jnp.broadcast_to(ids[:, None, None, None] + 1, (E, 2, 2, 1)).astype(jnp.uint8),
        terminated=jnp.array([t == 1, False]),
        truncated=jnp.array([False, t == 2]),
    )


def _example() -> Transition:
    return jax.tree.map(lambda x: x[0], _step(0))


_add = jax.jit(rollout.add)


def test_round_trip_time_major_in_order_and_full_flag():
    state = rollout.init(_example(), num_steps=T, num_envs=E)
    assert not bool(rollout.full(state))
    for t in range(T):
        state = _add(state, _step(t))
        assert bool(rollout.full(state)) == (t == T - 1)
    season = rollout.as_transition(state)
    chex.assert_shape(season.obs, (T, E, 2, 2, 1))
    expected = jax.tree.map(lambda *x: np.stack(x), *[_step(t) for t in range(T)])
    chex.assert_trees_all_equal(season, expected)
    assert season.obs.dtype == jnp.uint8 and season.terminated.dtype == jnp.bool_


def test_add_past_full_is_dropped_and_clear_restarts():
    state = rollout.init(_example(), num_steps=T, num_envs=E)
    for t in range(T + 1):
        state = _add(state, _step(t))
    np.testing.assert_allclose(rollout.as_transition(state).reward[:, 0], [0.0, 1.0, 2.0])
    assert int(state.index) == T
    state = _add(rollout.clear(state), _step(7))
    assert not bool(rollout.full(state))
    np.testing.assert_allclose(rollout.as_transition(state).reward[:, 0], [7.0, 1.0, 2.0])


def test_jitted_add_traces_once():
    @jax.jit
    @chex.assert_max_traces(n=1)
    def add(state, transition):
        return rollout.add(state, transition)

    state = rollout.init(_example(), num_steps=T, num_envs=E)
    for t in range(T):
        state = add(state, _step(t))
    assert bool(rollout.full(state))


def test_validates():
    with pytest.raises(ValueError, match="num_steps"):
        rollout.init(_example(), num_steps=0, num_envs=E)
    with pytest.raises(ValueError, match="num_envs"):
        rollout.init(_example(), num_steps=T, num_envs=0)
    with pytest.raises(AssertionError):
        rollout.add(rollout.init(_example(), num_steps=T, num_envs=E + 1), _step(0))
