"""Shared agent plumbing: per-loss optimisers over one params dict, gradient step, polyak."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvis.agents.base import gradient_step, make_loss_optimizer, polyak_update, prefixed


def params():
    return {"torso": {"w": jnp.ones(2)}, "actor": {"w": jnp.ones(2)}, "critic": {"w": jnp.ones(2)}}


def loss(p):
    # Every subtree gets a gradient, so a zero update can only come from the optimiser mask.
    total = sum(jnp.sum(jnp.square(leaf)) for leaf in jax.tree.leaves(p))
    return total, {"total": total}


def test_loss_optimizer_trains_only_its_subtrees():
    p = params()
    optimizer = make_loss_optimizer(p, ("torso", "actor"), learning_rate=0.1)
    new, _, value, aux = gradient_step(loss, optimizer, p, optimizer.init(p))
    assert float(value) == 6.0 and float(aux["total"]) == 6.0  # 3 subtrees x 2 leaves x 1^2
    # Adam's first step moves each trained leaf by lr * sign(grad) = 0.1.
    np.testing.assert_allclose(new["torso"]["w"], 0.9, rtol=1e-5)
    np.testing.assert_allclose(new["actor"]["w"], 0.9, rtol=1e-5)
    np.testing.assert_array_equal(new["critic"]["w"], 1.0)


def test_unknown_subtree_is_rejected():
    with pytest.raises(ValueError, match=r"\['baseline'\] are not in params"):
        make_loss_optimizer(params(), ("torso", "baseline"), learning_rate=0.1)


def test_polyak_update_keeps_the_stated_fraction():
    target, online = {"w": jnp.array([1.0])}, {"w": jnp.array([3.0])}
    # 0.995 * 1 + 0.005 * 3 = 1.01
    np.testing.assert_allclose(polyak_update(target, online, keep=0.995)["w"], [1.01], rtol=1e-6)


def test_prefixed():
    assert prefixed({"loss": 1}, "critic") == {"critic/loss": 1}
