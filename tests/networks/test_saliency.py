"""Attention-received maps and Grad-CAM: worked numbers, a linear readout, real networks."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvis.networks import NetworkConfig
from jaxvis.networks.cnn import ConvBlock
from jaxvis.networks.goal import make_agent_networks
from jaxvis.networks.saliency import (
    action_grad_cam,
    attention_received,
    grad_cam_map,
    last_block_name,
    upsample,
)

TINY = {"conv_filters": (4, 4, 4), "torso_hidden": (8,), "actor_hidden": (8,)}


def test_uniform_attention_is_received_uniformly():
    # Every query spreads 1/w over the w keys, so each key receives 1/w = 0.25.
    received = attention_received(jnp.full((3, 5, 4, 4), 0.25))
    np.testing.assert_allclose(received, np.full((3, 5, 4), 0.25))
    # Spatial: 6 positions of a 2x3 map, each receives 1/6.
    spatial = attention_received(jnp.full((6, 6), 1 / 6), spatial_shape=(2, 3))
    np.testing.assert_allclose(spatial, np.full((2, 3), 1 / 6), rtol=1e-6)


def test_attention_received_worked_numbers():
    # Row of 2: query 0 attends only to key 0, query 1 half-half.
    # Key 0 receives (1 + 0.5) / 2 = 0.75, key 1 receives (0 + 0.5) / 2 = 0.25.
    scores = jnp.array([[[1.0, 0.0], [0.5, 0.5]]])
    np.testing.assert_allclose(jax.jit(attention_received)(scores), [[0.75, 0.25]])
    with pytest.raises(ValueError, match="spatial_shape"):
        attention_received(jnp.full((6, 6), 1 / 6), spatial_shape=(2, 2))


def test_grad_cam_map_worked_numbers():
    # A [1, 2, 2]: positions (1, 2) and (3, 4). Gradient channel means: c0 (1 + 3) / 2 = 2,
    # c1 (-1 + 1) / 2 = 0, so L = ReLU(2 * A_c0) = (2, 6).
    activation = jnp.array([[[1.0, 2.0], [3.0, 4.0]]])
    gradient = jnp.array([[[1.0, -1.0], [3.0, 1.0]]])
    np.testing.assert_allclose(grad_cam_map(activation, gradient), [[2.0, 6.0]])
    # A negative weighted sum is cut by the ReLU.
    np.testing.assert_allclose(grad_cam_map(activation, -gradient), [[0.0, 0.0]])
    with pytest.raises(ValueError, match="shapes differ"):
        grad_cam_map(activation, gradient[..., :1])


class _LinearReadout(nn.Module):
    """One conv block, then the fixed linear score ``y = sum(weights * A)``."""

    weights: jax.Array

    @nn.compact
    def __call__(self, obs):
        block = ConvBlock(3, attention="luong", arch=1, name="block_0")(obs / 255.0)
        return jnp.sum(self.weights * block, axis=(-3, -2, -1))


def test_grad_cam_of_a_linear_readout_is_the_relu_of_the_weight_weighted_map(images):
    obs = jnp.asarray(images((1, 8, 8, 3)), jnp.float32)
    weights = jnp.asarray(np.random.default_rng(3).normal(size=(4, 4, 3)), jnp.float32)
    model = _LinearReadout(weights)
    variables = model.init(jax.random.key(0), obs)
    cam = action_grad_cam(lambda o: model.apply(variables, o), obs, "block_0")
    # dy/dA = weights, so alpha_c = mean_uv weights[u, v, c] and L = ReLU(sum_c alpha_c A_c).
    activation = ConvBlock(3, attention="luong", arch=1).apply(
        {"params": variables["params"]["block_0"]}, obs / 255.0
    )
    alpha = weights.mean(axis=(0, 1))
    expected = np.maximum(np.einsum("buvc,c->buv", activation, alpha), 0.0)
    assert cam.shape == (1, 4, 4)
    np.testing.assert_allclose(cam, expected, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize(("goal", "cam_shape"), [(False, (1, 2, 2)), (True, (2, 1, 2, 2))])
def test_actor_grad_cam_on_the_networks(images, goal, cam_shape):
    # 16 -> 8 -> 4 -> 2 after three stride-2 blocks; goal pairs add the torso's pair axis.
    config = NetworkConfig(attention="luong", arch=1, goal_conditioned=goal, **TINY)
    networks = make_agent_networks(config, 2)
    obs = images((1, 2, 16, 16, 3) if goal else (1, 16, 16, 3))
    params = networks.init(jax.random.key(1), obs, jnp.zeros((1, 2)))
    block = last_block_name(len(config.conv_filters))
    cam = jax.jit(lambda o: action_grad_cam(lambda x: networks.actor(params, x)[0], o, block))(obs)
    assert cam.shape == cam_shape
    assert np.all(np.isfinite(cam)) and np.all(cam >= 0) and np.any(cam > 0)


def test_grad_cam_refuses_a_torso_that_ran_in_chunks(images):
    config = NetworkConfig(attention="luong", conv_chunk=1, **TINY)
    networks = make_agent_networks(config, 2)
    obs = images((2, 16, 16, 3))  # 2 frames, so 2 calls of each block
    params = networks.init(jax.random.key(1), obs, jnp.zeros((2, 2)))
    with pytest.raises(ValueError, match="ran 2 times.*conv_chunk=0"):
        action_grad_cam(lambda x: networks.actor(params, x)[0], obs, "block_2")


def test_upsample_keeps_a_constant_map_constant():
    np.testing.assert_allclose(upsample(jnp.full((2, 3, 3), 0.5), (12, 12)), 0.5)
    assert upsample(jnp.zeros((2, 2)), (16, 16)).shape == (16, 16)
