"""NetworkConfig validation, shared-torso params, heads, gradients, jit/vmap and scores."""

import functools
import re

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvis.networks import NetworkConfig, gaussian_log_prob, make_networks
from jaxvis.networks.goal import make_agent_networks, pair

ACTION_DIM = 3


def _count(tree) -> int:
    return sum(int(np.prod(leaf.shape)) for leaf in jax.tree.leaves(tree))


def _obs(stack: int = 1, seed: int = 3) -> np.ndarray:
    """Two seeded Kuka observations ``uint8 [2, (S,) 48, 48, 3]``."""
    shape = (2, stack, 48, 48, 3) if stack > 1 else (2, 48, 48, 3)
    return np.random.default_rng(seed).integers(0, 256, size=shape, dtype=np.uint8)


@functools.cache
def _jit_init(nets):
    """One compiled ``init`` per networks bundle, reused by every test."""
    return jax.jit(nets.init)


@functools.cache
def _build(**overrides):
    """Networks (as the agents build them), params, obs and a zero action for a config; obs
    are (state, goal) pairs ``[2, 2, ...]`` when goal-conditioned (goal: seed 5). Cached
    because compiling ``init`` dominates the run time of these tests on CPU."""
    nets = make_agent_networks(NetworkConfig(**overrides), ACTION_DIM)
    obs = _obs(nets.config.frame_stack)
    if nets.config.goal_conditioned:
        obs = pair(obs, _obs(nets.config.frame_stack, seed=5), nets.config.obs_rank)
    action = jnp.zeros((2, ACTION_DIM))
    return nets, _jit_init(nets)(jax.random.key(0), obs, action), obs, action


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("attention", "dot"),
        ("arch", 4),
        ("attention_form", "column"),
        ("norm", "layer"),
        ("policy", "beta"),
        ("frame_stack", 0),
        ("lstm_units", 0),
        ("num_q", True),
        ("conv_filters", [16, 32, 32]),
        ("torso_hidden", ()),
        ("heads", ("actor", "q")),
        ("action_bound", 0.0),
        ("conv_chunk", -1),
        ("conv_chunk", True),
        ("conv_chunk", 8.0),
    ],
)
def test_config_rejects_bad_field(field, value):
    with pytest.raises(ValueError, match=re.escape(f"NetworkConfig.{field}={value!r}")):
        NetworkConfig(**{field: value})


def test_config_rules():
    with pytest.raises(ValueError, match="use_lstm=True needs frame_stack"):
        NetworkConfig(use_lstm=True)
    with pytest.raises(ValueError, match="action_dim=0"):
        make_networks(NetworkConfig(), 0)
    assert NetworkConfig().resolved_norm == "affine"
    assert NetworkConfig(frame_stack=7, use_lstm=True).resolved_norm == "none"
    assert NetworkConfig(norm="batch").resolved_norm == "batch"
    assert not NetworkConfig(critic_sees_goal=True).critic_goal
    assert make_networks(NetworkConfig(conv_chunk=5), ACTION_DIM).torso.conv_chunk == 5
    assert make_networks(NetworkConfig(), ACTION_DIM).torso.conv_chunk is None  # auto


def test_default_params_layout_and_head_counts():
    _, params, _, _ = _build()
    assert set(params) == {"torso", "actor", "critic", "baseline"}
    assert _count(params["torso"]) == 212192  # see test_feature_network
    actor = (64 * 128 + 128) + (128 * 64 + 64) + (64 * 3 + 3) + 3  # + log-std
    q = (64 * 32 + 32) + (32 * 32 + 32) + (3 * 32 + 32) + (64 * 128 + 128) + (128 * 64 + 64) + 65
    value = (64 * 128 + 128) + (128 * 64 + 64) + (64 * 32 + 32) + (32 + 1)
    assert (actor, q, value) == (16774, 19905, 18689)
    assert _count(params["actor"]) == actor
    assert _count(params["critic"]) == 2 * q
    assert _count(params["baseline"]) == value


def test_heads_subset():
    nets = make_networks(NetworkConfig(heads=("actor", "baseline")), ACTION_DIM)
    shapes = jax.eval_shape(nets.init, jax.random.key(0), _obs(), jnp.zeros((2, 3)))
    assert set(shapes) == {"torso", "actor", "baseline"}


def test_actor_init_and_outputs():
    nets, params, obs, action = _build()
    mean, log_std = nets.actor(params, obs)
    assert mean.shape == log_std.shape == (2, 3)
    np.testing.assert_array_equal(log_std, 0.0)
    assert np.all(np.abs(params["actor"]["mean"]["kernel"]) <= 0.03)
    assert np.all(np.abs(mean) <= 1.0)
    q = nets.q(params, obs, action)
    assert q.shape == (2, 2) and not np.allclose(q[:, 0], q[:, 1])  # independent twins
    assert nets.value(params, obs).shape == (2,)


def test_tanh_policy_has_linear_mean():
    nets, params, obs, _ = _build(policy="tanh_gaussian")
    mean, _ = nets.actor(params, obs)
    f = nets.features(params, obs)
    # All biases are zero at init, so the head is three matmuls with ReLU and no final tanh.
    actor = params["actor"]
    h = jax.nn.relu(
        jax.nn.relu(f @ actor["mlp"]["dense_0"]["kernel"]) @ actor["mlp"]["dense_1"]["kernel"]
    )
    np.testing.assert_allclose(mean, h @ actor["mean"]["kernel"], rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize(
    ("policy", "bounds"), [("tanh_gaussian", (-20.0, 2.0)), ("clipped_gaussian", (-30.0, 5.0))]
)
def test_sac_log_std_is_clamped_to_the_usual_range(policy, bounds):
    """SAC's tanh-Gaussian log-std lives in [-20, 2]; PPO/IPG's head stays unclamped."""
    nets, params, obs, _ = _build(policy=policy)
    for raw, want in zip((-30.0, 5.0), bounds, strict=True):
        actor = {**params["actor"], "log_std": jnp.full((ACTION_DIM,), raw)}
        _, log_std = nets.actor({**params, "actor": actor}, obs)
        np.testing.assert_array_equal(log_std, want)


def test_goal_goes_through_the_same_torso():
    nets, params, pairs, action = _build(attention="bahdanau", arch=1, goal_conditioned=True)
    assert params["actor"]["mlp"]["dense_0"]["kernel"].shape == (128, 128)
    assert params["critic"]["q"]["state"]["dense_0"]["kernel"].shape == (2, 128, 32)
    obs, goal = pairs[:, 0], pairs[:, 1]
    f_s, f_g = nets.state_features(params, obs), nets.state_features(params, goal)
    mean, _ = nets.actor(params, pairs)
    want = nets.actor_apply(params, jnp.concatenate([f_s, f_g], axis=-1))[0]
    # One stacked torso call for both halves vs two calls: float32 rounding differs (~1e-8).
    np.testing.assert_allclose(mean, want, rtol=1e-5, atol=1e-6)
    other = pair(obs, _obs(seed=6), nets.obs_rank)
    assert not np.allclose(nets.q(params, pairs, action), nets.q(params, other, action))
    with pytest.raises(ValueError, match="make_agent_networks"):
        make_networks(nets.config, ACTION_DIM)


def test_original_critics_ignore_the_goal():
    nets, params, pairs, action = _build(goal_conditioned=True, critic_sees_goal=False)
    assert params["baseline"]["mlp"]["dense_0"]["kernel"].shape == (64, 128)
    other = pair(pairs[:, 0], _obs(seed=6), nets.obs_rank)
    np.testing.assert_array_equal(nets.q(params, pairs, action), nets.q(params, other, action))
    np.testing.assert_array_equal(nets.value(params, pairs), nets.value(params, other))
    assert not np.allclose(nets.actor(params, pairs)[0], nets.actor(params, other)[0])


def _all_heads_loss(nets, params, obs, action):
    """A simple loss that touches every head and the shared torso (once per image batch)."""
    f = nets.features(params, obs, train=True)
    mean, log_std = nets.actor_apply(params, f)
    loss = -gaussian_log_prob(action + 0.1, mean, log_std).mean()
    loss = loss + jnp.square(nets.q_apply(params, f, action) - 1.0).mean()
    return loss + jnp.square(nets.value_apply(params, f) - 1.0).mean()


GRAD_CONFIGS = [
    {},
    {"attention": "bahdanau", "arch": 1, "goal_conditioned": True},
    {"attention": "luong", "arch": 3, "norm": "batch", "num_q": 1, "attention_form": "spatial"},
    {"attention": "bahdanau", "arch": 2, "frame_stack": 3, "use_lstm": True},
]


@pytest.mark.parametrize("overrides", GRAD_CONFIGS)
def test_every_parameter_gets_a_gradient(overrides):
    nets, params, obs, action = _build(**overrides)
    action = action + jnp.array([0.2, -0.3, 0.5])
    grad_fn = jax.jit(jax.grad(_all_heads_loss, argnums=1), static_argnums=0)
    grads = grad_fn(nets, params, obs, action)
    mask = nets.trainable_mask(params)
    flat = jax.tree_util.tree_leaves_with_path(grads)
    assert len(flat) == len(jax.tree.leaves(params))
    for (path, g), trainable in zip(flat, jax.tree.leaves(mask), strict=True):
        if trainable:
            assert np.all(np.isfinite(g)), path
            assert np.any(g != 0), path


def test_jit_and_vmap_over_seeds_equal_a_loop():
    nets, _, obs, action = _build()
    keys = jax.random.split(jax.random.key(42), 3)
    init = _jit_init(nets)
    stacked = jax.jit(jax.vmap(nets.init, in_axes=(0, None, None)))(keys, obs, action)
    looped = [init(k, obs, action) for k in keys]
    for i, p in enumerate(looped):
        chex.assert_trees_all_close(jax.tree.map(lambda x, i=i: x[i], stacked), p, atol=1e-6)

    def heads(params):
        mean, log_std = nets.actor(params, obs)
        return mean, log_std, nets.q(params, obs, action), nets.value(params, obs)

    vmapped = jax.jit(jax.vmap(heads))(stacked)
    heads_jit = jax.jit(heads)
    for i, p in enumerate(looped):
        chex.assert_trees_all_close(
            jax.tree.map(lambda x, i=i: x[i], vmapped), heads_jit(p), atol=1e-5, rtol=1e-5
        )
    assert not np.allclose(vmapped[0][0], vmapped[0][1])  # different seeds, different nets


def test_attention_scores_are_retrievable():
    nets, params, pairs, _ = _build(attention="bahdanau", arch=1, goal_conditioned=True)
    scores = jax.jit(nets.attention_scores)(params, pairs)  # both images of each pair
    assert [s.shape for s in scores] == [(2, 2, 24, 24, 24), (2, 2, 12, 12, 12), (2, 2, 6, 6, 6)]
    for s in scores:
        np.testing.assert_allclose(s.sum(-1), 1.0, rtol=1e-5)
    nets, params, obs, _ = _build(**GRAD_CONFIGS[2])
    assert [s.shape for s in nets.attention_scores(params, obs)] == [
        (2, 576, 576),
        (2, 144, 144),
        (2, 36, 36),
    ]
    nets, params, obs, _ = _build()
    assert nets.attention_scores(params, obs) == ()
    # A chunking torso (1 frame per conv call here) still gives every frame's scores.
    nets, params, obs, _ = _build(attention="luong", conv_chunk=1)
    assert [s.shape for s in nets.attention_scores(params, obs)][0] == (2, 24, 24, 24)


def test_batch_norm_statistics_and_mask():
    nets, params, obs, _ = _build(**GRAD_CONFIGS[2])
    mask = nets.trainable_mask(params)
    assert not any(jax.tree.leaves(mask["batch_stats"])) and all(jax.tree.leaves(mask["torso"]))
    updated = nets.update_batch_stats(params, obs)
    mean = updated["batch_stats"]["block_0"]["norm"]["mean"]
    assert np.any(mean != params["batch_stats"]["block_0"]["norm"]["mean"])
    chex.assert_trees_all_equal(updated["torso"], params["torso"])
    assert not np.allclose(nets.features(params, obs, train=True), nets.features(params, obs))
    default_nets, default_params, _, _ = _build()
    assert default_nets.update_batch_stats(default_params, obs) is default_params
