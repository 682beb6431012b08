"""Torso shapes, flatten sizes, parameter counts and the CNN-LSTM recurrence."""

from functools import partial

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvis.networks import FeatureNetwork, KerasLSTMCell
from jaxvis.networks.cnn import auto_conv_chunk, max_pool_2x2

KUKA = (48, 48, 3)
RACECAR = (40, 40, 3)


def _count(tree) -> int:
    return sum(int(np.prod(leaf.shape)) for leaf in jax.tree.leaves(tree))


def _init_apply(net: FeatureNetwork, obs: np.ndarray):
    variables = net.init(jax.random.key(0), obs)
    return variables["params"], net.apply(variables, obs)


@pytest.mark.parametrize(("frame", "flat"), [(KUKA, 1152), (RACECAR, 800)])
def test_single_frame_shapes(images, frame, flat):
    params, feat = _init_apply(FeatureNetwork(), images((2, *frame)))
    assert feat.shape == (2, 64) and feat.dtype == jnp.float32
    assert params["mlp"]["dense_0"]["kernel"].shape == (flat, 128)


@pytest.mark.parametrize(("frame", "flat"), [(KUKA, 1152), (RACECAR, 800)])
def test_stack_without_lstm_concatenates_frames(images, frame, flat):
    params, feat = _init_apply(FeatureNetwork(frame_stack=7), images((2, 7, *frame)))
    assert feat.shape == (2, 64)
    assert params["mlp"]["dense_0"]["kernel"].shape == (7 * flat, 128)


@pytest.mark.parametrize("frame", [KUKA, RACECAR])
def test_stack_with_lstm(images, frame):
    # 48 -> conv 24 -> pool 12 -> 6 -> 3 -> 2 -> 1; 40 -> 20 -> 10 -> 5 -> 3 -> 2 -> 1.
    net = FeatureNetwork(frame_stack=7, lstm_units=7, norm="none")
    params, feat = _init_apply(net, images((2, 7, *frame)))
    assert feat.shape == (2, 64)
    assert params["lstm"]["cell"]["input"]["kernel"].shape == (32, 28)
    assert params["mlp"]["dense_0"]["kernel"].shape == (7, 128)


def test_unbatched_and_multi_batch_axes(images):
    net = FeatureNetwork()
    obs = images((2, 3, *KUKA))
    variables = net.init(jax.random.key(0), obs[0, 0])
    batched = net.apply(variables, obs)
    assert batched.shape == (2, 3, 64)
    np.testing.assert_allclose(net.apply(variables, obs[1, 2]), batched[1, 2], atol=1e-5)


def test_default_parameter_count(kuka_obs):
    conv = (5 * 5 * 3 * 16 + 16) + (5 * 5 * 16 * 32 + 32) + (5 * 5 * 32 * 32 + 32)  # 39680
    affine = 2 * (16 + 32 + 32)  # gamma and beta per channel: 160
    dense = (1152 * 128 + 128) + (128 * 128 + 128) + (128 * 64 + 64)  # 172352
    assert conv + affine + dense == 212192
    params, _ = _init_apply(FeatureNetwork(), kuka_obs)
    assert _count(params) == 212192


def test_lstm_parameter_count(kuka_stack):
    conv = 1216 + 12832 + 25632
    lstm = 4 * (32 * 7 + 7 * 7 + 7)  # Keras: kernel, recurrent kernel, bias
    dense = (7 * 128 + 128) + (128 * 128 + 128) + (128 * 64 + 64)
    params, _ = _init_apply(FeatureNetwork(frame_stack=7, lstm_units=7, norm="none"), kuka_stack)
    assert _count(params) == conv + lstm + dense


def test_rejects_float_and_wrong_stack(kuka_obs, kuka_stack):
    net = FeatureNetwork(frame_stack=7)
    with pytest.raises(ValueError, match="uint8"):
        net.init(jax.random.key(0), kuka_stack.astype(np.float32))
    with pytest.raises(ValueError, match="expected 7"):
        net.init(jax.random.key(0), kuka_stack[:, :5])
    with pytest.raises(ValueError, match="rank"):
        FeatureNetwork().init(jax.random.key(0), kuka_obs[0, 0])


def _np_keras_lstm(frames, kernel, recurrent, bias):
    """Keras LSTM (activation relu, gates i f c o) in float64 over ``[S, D]``, last output."""
    units = recurrent.shape[0]
    c = np.zeros(units)
    h = np.zeros(units)
    sigmoid = lambda z: 1.0 / (1.0 + np.exp(-z))  # noqa: E731
    for x in frames:  # oldest -> newest
        z = x @ kernel + h @ recurrent + bias
        i, f, g, o = np.split(z, 4)
        c = sigmoid(f) * c + sigmoid(i) * np.maximum(g, 0.0)
        h = sigmoid(o) * np.maximum(c, 0.0)
    return h


def test_lstm_reads_frames_oldest_first():
    from jaxvis.networks import FrameLSTM

    frames = np.random.default_rng(0).normal(size=(2, 7, 32)).astype(np.float32)
    module = FrameLSTM(units=7)
    params = module.init(jax.random.key(1), frames)["params"]["cell"]
    out = module.apply({"params": {"cell": params}}, frames)
    k, u = params["input"]["kernel"], params["recurrent"]["kernel"]
    b = params["recurrent"]["bias"]
    np.testing.assert_allclose(b, [0] * 7 + [1] * 7 + [0] * 14)  # unit forget bias
    np.testing.assert_allclose(np.asarray(u) @ np.asarray(u).T, np.eye(7), atol=1e-5)
    for n in range(2):
        ref = _np_keras_lstm(frames[n].astype(np.float64), *map(np.asarray, (k, u, b)))
        np.testing.assert_allclose(out[n], ref, rtol=1e-5, atol=1e-6)
    assert KerasLSTMCell(7).num_feature_axes == 1


def test_batch_norm_option(kuka_obs):
    net = FeatureNetwork(norm="batch")
    variables = net.init(jax.random.key(0), kuka_obs)
    assert set(variables) == {"params", "batch_stats"}
    _, updates = net.apply(variables, kuka_obs, train=True, mutable=["batch_stats"])
    mean = updates["batch_stats"]["block_0"]["norm"]["mean"]
    assert np.all(np.isfinite(mean)) and np.any(mean != 0)


def _conv_count(net: FeatureNetwork, variables, obs) -> int:
    return str(jax.make_jaxpr(lambda v: net.apply(v, obs))(variables)).count("conv_general")


TINY = {"conv_filters": (4, 4, 4), "hidden": (8,)}
CHUNKED = [
    # (module kwargs, obs shape, chunk, conv calls = 3 blocks x ceil(frames / chunk))
    (TINY, (2, 35, 8, 8, 3), 32, 3 * 3),  # 70 frames: 32 + 32 + 6
    ({**TINY, "frame_stack": 3, "attention": "luong"}, (5, 3, 8, 8, 3), 4, 3 * 4),  # 15 frames
    ({**TINY, "frame_stack": 3, "lstm_units": 7, "norm": "none"}, (4, 3, 8, 8, 3), 5, 3 * 3),
]


@pytest.mark.parametrize(("kwargs", "shape", "chunk", "convs"), CHUNKED)
def test_conv_chunks_give_the_same_features_and_gradients(images, kwargs, shape, chunk, convs):
    whole, chunked = FeatureNetwork(**kwargs), FeatureNetwork(**kwargs, conv_chunk=chunk)
    obs = images(shape)
    variables = whole.init(jax.random.key(0), obs)
    assert jax.tree.structure(chunked.init(jax.random.key(0), obs)) == jax.tree.structure(variables)
    assert _conv_count(whole, variables, obs) == 3
    assert _conv_count(chunked, variables, obs) == convs

    @jax.jit
    def features_and_grads(v):
        def loss(net, v):
            return jnp.sum(jnp.sin(net.apply(v, obs)))

        grads = [jax.grad(partial(loss, net))(v) for net in (chunked, whole)]
        return chunked.apply(v, obs), whole.apply(v, obs), grads

    feat_chunked, feat_whole, grads = features_and_grads(variables)
    np.testing.assert_allclose(feat_chunked, feat_whole, rtol=1e-5, atol=1e-6)
    jax.tree.map(partial(np.testing.assert_allclose, rtol=1e-4, atol=1e-6), *grads)


def test_auto_conv_chunk_is_a_pixel_budget_on_the_cpu(images):
    assert jax.default_backend() == "cpu"  # the suite runs on the CPU
    # 51200 pixels per call: 32 Racecar frames (40 x 40), 22 Kuka (48 x 48), 200 of 16 x 16.
    assert [auto_conv_chunk(hw) for hw in ((40, 40), (48, 48), (16, 16), (400, 400))] == [
        32, 22, 200, 1,
    ]  # fmt: skip
    net, obs = FeatureNetwork(), images((33, *RACECAR))  # conv_chunk=None: 32 + 1 frames
    assert _conv_count(net, net.init(jax.random.key(0), obs[:1]), obs) == 3 * 2
    # At most 8 calls: a stack-7 minibatch of (state, goal) pairs, 1,792 frames, in 8 of 224.
    assert auto_conv_chunk((48, 48), 1792) == 224 and auto_conv_chunk((48, 48), 128) == 22
    obs = images((300, 16, 16, 3))  # 200-frame budget: 2 calls; capped: still 2
    assert _conv_count(net, net.init(jax.random.key(0), obs[:1]), obs) == 3 * 2
    obs = images((17 * 8 + 1, 4, 4, 3))  # a budget of 3,200 frames: one call
    assert _conv_count(net, net.init(jax.random.key(0), obs[:1]), obs) == 3


def test_the_lstm_torsos_max_pool_equals_flaxs_forward_and_gradient():
    """``max_pool_2x2`` (a reshape and a max, whose gradient needs no select-and-scatter) on
    even and odd sizes: flax's values, and its gradient where there are no ties."""

    def flax_pool(v):
        return nn.max_pool(v, (2, 2), strides=(2, 2), padding="SAME")

    def weighted(pool, weights):
        return jax.grad(lambda v: jnp.sum(pool(v) * weights))

    x = jax.random.normal(jax.random.key(3), (2, 7, 6, 5))  # continuous: no ties
    for y in (x, x[:, :6, :5]):
        np.testing.assert_array_equal(max_pool_2x2(y), flax_pool(y))
        weights = jax.random.normal(jax.random.key(4), flax_pool(y).shape)
        grads = [weighted(pool, weights)(y) for pool in (max_pool_2x2, flax_pool)]
        np.testing.assert_array_equal(*grads)
    tie = jnp.ones((1, 2, 2, 1))  # at a tie the gradient is shared
    np.testing.assert_allclose(jax.grad(lambda v: jnp.sum(max_pool_2x2(v)))(tie), 0.25)


def test_conv_chunks_are_not_used_with_batch_norm(images):
    # Batch statistics are over the whole batch, so the frames must go through in one call.
    net = FeatureNetwork(norm="batch", conv_chunk=2)
    obs = images((6, 16, 16, 3))
    variables = net.init(jax.random.key(0), obs)
    assert _conv_count(net, variables, obs) == 3


def test_a_marked_frame_enters_unscaled_and_the_mark_is_not_an_input(images):
    """``first_mark``: the last channel is the mark of an episode's first observation
    (``envs.wrappers.MarkFirstObservation``); marked frames are in [0, 255], the others
    divided by 255, and an unmarked frame's features equal the plain network's."""
    plain = FeatureNetwork(conv_filters=(4, 4), hidden=(8,))
    marked = plain.clone(first_mark=True)
    frames = jnp.asarray(images((2, 16, 16, 3)))
    params = plain.init(jax.random.key(0), frames)
    mark = np.zeros((2, 16, 16, 1), np.uint8)
    mark[1] = 255
    with_mark = jnp.concatenate([frames, jnp.asarray(mark)], axis=-1)
    assert jax.tree.map(jnp.shape, marked.init(jax.random.key(0), with_mark)) == jax.tree.map(
        jnp.shape, params
    )
    features = marked.apply(params, with_mark)
    np.testing.assert_array_equal(features[0], plain.apply(params, frames)[0])
    assert not np.allclose(features[1], plain.apply(params, frames)[1])
    scaled = marked.apply(params, with_mark, method=FeatureNetwork._scaled)
    np.testing.assert_array_equal(scaled[1], np.asarray(frames[1], np.float32))
    np.testing.assert_allclose(scaled[0], np.asarray(frames[0], np.float32) / 255.0, rtol=1e-6)
