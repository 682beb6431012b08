"""Seed axis: both paths equal separate per-seed runs; path resolution and errors."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jaxvis.training.seeds import (
    num_seeds,
    over_seeds,
    resolve_seed_path,
    seed_slice,
    stack_seeds,
)


def init(key):
    return {"w": jax.random.normal(key, (3, 2)), "step": jnp.zeros((), jnp.int32)}


def update(state, x, key):
    """A noisy gradient step on a least-squares loss, returning (state, metrics)."""
    loss, grad = jax.value_and_grad(lambda w: jnp.mean(jnp.square(x @ w - 1.0)))(state["w"])
    noise = 1e-3 * jax.random.normal(key, grad.shape)
    new = {"w": state["w"] - 0.1 * grad + noise, "step": state["step"] + 1}
    return new, {"loss": loss}


@pytest.mark.parametrize("path", ["vmap", "sequential"])
def test_both_paths_equal_separate_runs(path):
    keys = jax.random.split(jax.random.key(0), 3)
    xs = jnp.stack([jnp.full((4, 3), i + 1.0) for i in range(3)])
    states = over_seeds(init, path)(keys)
    step = over_seeds(update, path)
    new_states, metrics = step(states, xs, keys)
    for i in range(3):
        alone, alone_metrics = update(init(keys[i]), xs[i], keys[i])
        np.testing.assert_allclose(new_states["w"][i], alone["w"], rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(metrics["loss"][i], alone_metrics["loss"], rtol=1e-6)
    assert new_states["step"].dtype == jnp.int32 and new_states["step"].shape == (3,)


def test_stack_and_slice_round_trip():
    trees = [{"a": jnp.full(2, i), "b": (jnp.array(i),)} for i in range(4)]
    stacked = stack_seeds(trees)
    assert num_seeds(stacked) == 4
    same = jax.tree.map(lambda x, y: bool(jnp.all(x == y)), seed_slice(stacked, 2), trees[2])
    assert jax.tree.leaves(same) == [True, True]
    assert stacked["a"].shape == (4, 2)


def test_resolve_seed_path():
    assert resolve_seed_path("auto", backend="cpu") == "sequential"
    assert resolve_seed_path("auto", backend="gpu") == "vmap"
    assert resolve_seed_path("vmap", backend="cpu") == "vmap"
    with pytest.raises(ValueError, match="seed_path must be one of"):
        resolve_seed_path("pmap")


def test_num_seeds_rejects_ragged_trees():
    with pytest.raises(ValueError, match="disagree on the seed axis"):
        num_seeds({"a": jnp.zeros(2), "b": jnp.zeros(3)})


def test_sequential_path_works_with_optax_states():
    optimizer = optax.adam(0.1)

    def step(params, key):
        grads = jax.grad(lambda p: jnp.sum(p**2))(params)
        return params - 0.1 * grads + 0 * jax.random.uniform(key), optimizer.init(params)

    params = jnp.ones((2, 3))
    out, opt_state = over_seeds(step, "sequential")(params, jax.random.split(jax.random.key(1), 2))
    assert out.shape == (2, 3) and num_seeds(opt_state) == 2
