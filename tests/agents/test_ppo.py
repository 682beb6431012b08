"""PPO and the shared on-policy pieces: config, spaces, season targets, the update contract,
losses falling on a fixed season, and learning on ImageReach."""

import functools
import time

import chex
import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from probe import TRAIN_STEP_SIZE, Collector, leaves_differ, make_reach_env, success_rate

from jaxvis.agents.onpolicy import (
    make_season_batch,
    minibatch_indices,
    policy_log_prob,
    season_advantages,
)
from jaxvis.agents.ppo import PPOConfig, make_ppo, ppo_actor_loss
from jaxvis.networks import NetworkConfig, gaussian_log_prob_per_dim
from jaxvis.training.seeds import stack_seeds
from jaxvis.training.updates import make_update
from jaxvis.types import Transition

IMAGE = (8, 8, 3)
OBS = gymnasium.spaces.Box(0, 255, IMAGE, np.uint8)
ACTIONS = gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)
T, E = 4, 2


def small_network(**overrides) -> NetworkConfig:
    widths = dict(conv_filters=(4, 4), torso_hidden=(16, 8), actor_hidden=(8,), value_hidden=(8,))
    return NetworkConfig(**{"heads": ("actor", "baseline"), **widths, **overrides})


def small_config(**overrides) -> PPOConfig:
    fields = dict(network=small_network(), num_epochs=2, num_minibatches=2, gamma=0.9)
    return PPOConfig(**{**fields, **overrides})


def make_agent(**overrides):
    return make_ppo(small_config(**overrides), OBS, ACTIONS)


@functools.cache
def default_agent():
    return make_agent()


@functools.cache
def jitted_update(agent):
    return jax.jit(agent.update)


def make_rollout(seed: int = 0, steps: int = T, envs: int = E) -> Transition:
    """A fixed random season: env 0 truncates at t=1, env 1 terminates at t=2 with reward 1."""
    rng = np.random.default_rng(seed)
    images = lambda: rng.integers(0, 256, (steps, envs, *IMAGE), dtype=np.uint8)  # noqa: E731
    terminated = np.zeros((steps, envs), bool)
    truncated = np.zeros((steps, envs), bool)
    truncated[1, 0] = terminated[2, 1 % envs] = True
    reward = np.where(terminated, 1.0, 0.0).astype(np.float32)
    action = rng.uniform(-1, 1, (steps, envs, 2)).astype(np.float32)
    return Transition(images(), action, reward, images(), terminated, truncated)


# ---- config and spaces -------------------------------------------------------------------


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"gamma": 1.5}, r"PPOConfig.gamma=1.5 is not allowed; allowed: a float in \(0, 1\)"),
        ({"gae_lambda": -0.1}, r"PPOConfig.gae_lambda=-0.1"),
        ({"learning_rate": 0.0}, r"PPOConfig.learning_rate=0.0"),
        ({"clip_epsilon": -0.2}, r"PPOConfig.clip_epsilon=-0.2"),
        ({"entropy_coef": -1.0}, r"PPOConfig.entropy_coef=-1.0"),
        ({"joint_step": 1}, r"PPOConfig.joint_step=1 is not allowed; allowed: True or False"),
        ({"baseline_coef": 0.0}, r"PPOConfig.baseline_coef=0.0 .*a float > 0"),
        ({"num_epochs": 0}, r"PPOConfig.num_epochs=0 .*an int >= 1"),
        ({"per_dimension_ratio": 1}, r"PPOConfig.per_dimension_ratio=1 .*True or False"),
        ({"network": small_network(policy="tanh_gaussian")}, r"network.policy='tanh_gaussian'"),
        ({"network": small_network(heads=("actor",))}, r"network.heads=\('actor',\)"),
        ({"network": small_network(norm="batch")}, r"network.norm='batch'"),
        ({"season_chunk": -8}, r"PPOConfig.season_chunk=-8 is not allowed; allowed: an int >= 0"),
    ],
)
def test_config_rejects_bad_values(overrides, match):
    with pytest.raises(ValueError, match=match):
        small_config(**overrides)


def test_defaults_and_paper_table():
    config = PPOConfig()
    assert (config.gamma, config.learning_rate, config.gae_lambda) == (0.993, 2e-4, 0.7)
    assert (config.num_epochs, config.num_minibatches) == (20, 8)
    assert not hasattr(config, "season_steps")  # the run's; the update reads T * E
    assert (config.clip_epsilon, config.entropy_coef, config.adam_eps) == (0.2, 0.0, 1e-7)
    assert (config.joint_step, config.baseline_coef) == (False, 0.5)  # the original's two steps
    assert config.network.heads == ("actor", "baseline")
    paper = PPOConfig.paper_table(num_epochs=5)
    assert (paper.gamma, paper.learning_rate, paper.num_epochs) == (0.995, 0.002, 5)


@pytest.mark.parametrize(
    ("obs_space", "action_space", "match"),
    [
        (gymnasium.spaces.Box(0, 1, IMAGE, np.float32), ACTIONS, "uint8 Box"),
        (gymnasium.spaces.Box(0, 255, (2, *IMAGE), np.uint8), ACTIONS, "frame_stack=1"),
        (OBS, gymnasium.spaces.Box(-1, 2, (2,), np.float32), "symmetric"),
        (OBS, gymnasium.spaces.Discrete(3), "1-D Box"),
    ],
)
def test_make_ppo_rejects_bad_spaces(obs_space, action_space, match):
    with pytest.raises(ValueError, match=match):
        make_ppo(small_config(), obs_space, action_space)


def test_minibatches_must_divide_the_season():
    with pytest.raises(ValueError, match=r"T \* E = 3 steps, not divisible by num_minibatches"):
        agent = default_agent()
        agent.update(
            agent.init(jax.random.key(0)), make_rollout(steps=3, envs=1), jax.random.key(0)
        )


def test_the_season_length_comes_from_the_rollout():
    agent = default_agent()
    state, update = agent.init(jax.random.key(0)), jitted_update(agent)
    for steps, envs in ((T, E), (2 * T, E), (T, 1)):
        new, metrics = update(state, make_rollout(steps=steps, envs=envs), jax.random.key(1))
        assert leaves_differ(state.params, new.params) and np.isfinite(metrics["baseline/loss"])


def test_minibatch_indices_are_a_permutation():
    idx = minibatch_indices(jax.random.key(0), 12, 3)
    assert idx.shape == (3, 4) and idx.dtype == jnp.int32
    np.testing.assert_array_equal(np.sort(np.asarray(idx).ravel()), np.arange(12))


# ---- season targets ------------------------------------------------------------------------


def test_truncation_bootstraps_unless_time_limit_is_terminal():
    agent = default_agent()
    params = agent.init(jax.random.key(0)).params
    rollout = make_rollout()
    v_tm1 = agent.networks.value(params, rollout.obs)
    v_t = agent.networks.value(params, rollout.next_obs)
    adv, target = season_advantages(agent.networks, params, rollout, 0.9, 0.7, False)
    adv_term, _ = season_advantages(agent.networks, params, rollout, 0.9, 0.7, True)
    # env 0 truncates at t = 1: A = r + gamma V(s'_1) - V(s_1) (the trace is cut), and with
    # time limits as terminal the bootstrap goes: A = r - V(s_1) = -V(s_1).
    np.testing.assert_allclose(adv[1, 0], 0.9 * v_t[1, 0] - v_tm1[1, 0], rtol=1e-5)
    np.testing.assert_allclose(adv_term[1, 0], -v_tm1[1, 0], rtol=1e-5)
    # env 1 terminates at t = 2 with reward 1: A = 1 - V(s_2) either way.
    np.testing.assert_allclose(adv[2, 1], 1.0 - v_tm1[2, 1], rtol=1e-5)
    np.testing.assert_allclose(target, adv + v_tm1, rtol=1e-5, atol=1e-6)


def test_the_season_end_cut_bootstraps_even_with_time_limits_as_terminal():
    """The harness cuts every env at the season's last row (``truncated``); only the env's
    own time limits follow ``time_limit_as_terminal``."""
    agent = default_agent()
    params = agent.init(jax.random.key(0)).params
    rollout = make_rollout()
    rollout = rollout._replace(truncated=rollout.truncated | (np.arange(T) == T - 1)[:, None])
    v_tm1 = agent.networks.value(params, rollout.obs)
    v_t = agent.networks.value(params, rollout.next_obs)
    for faithful in (False, True):
        adv, _ = season_advantages(agent.networks, params, rollout, 0.9, 0.7, faithful)
        np.testing.assert_allclose(adv[-1], 0.9 * v_t[-1] - v_tm1[-1], rtol=1e-5, atol=1e-6)
    # The env's time limit at t = 1 still loses its bootstrap under the faithful switch.
    np.testing.assert_allclose(adv[1, 0], -v_tm1[1, 0], rtol=1e-5)


def test_season_batch_is_flat_normalised_and_per_dimension_on_request():
    agent = default_agent()
    params = agent.init(jax.random.key(0)).params
    rollout = make_rollout()
    adv = jnp.arange(T * E, dtype=jnp.float32).reshape(T, E)
    batch = make_season_batch(agent.networks, params, rollout, adv, adv, per_dimension=True)
    assert batch.obs.shape == (T * E, *IMAGE) and batch.log_pi_old.shape == (T * E, 2)
    np.testing.assert_allclose([jnp.mean(batch.signal), jnp.std(batch.signal)], [0, 1], atol=1e-5)
    np.testing.assert_array_equal(batch.target, np.arange(T * E))  # time-major flattening


@pytest.mark.parametrize("per_dimension", [False, True])
def test_prepare_in_chunks_equals_one_pass(per_dimension):
    """PPO's season batch with its passes in chunks of 3 steps (10 = 3 + 3 + 3 + 1), and in
    one pass, equals the one built by season_advantages and make_season_batch (every torso
    kind: tests/agents/test_ipg.py)."""
    whole = make_agent(season_chunk=0, per_dimension_ratio=per_dimension)
    chunked = make_agent(season_chunk=3, per_dimension_ratio=per_dimension)
    state, rollout, key = whole.init(jax.random.key(0)), make_rollout(steps=5), jax.random.key(1)
    adv, target = season_advantages(whole.networks, state.params, rollout, 0.9, 0.7, False)
    expected = make_season_batch(whole.networks, state.params, rollout, adv, target,
                                 per_dimension)  # fmt: skip
    for agent in (whole, chunked):
        got, keys = jax.jit(agent.prepare)(state, rollout, key)
        chex.assert_trees_all_close(got, expected, rtol=1e-5, atol=1e-6)
        chex.assert_trees_all_equal(*map(jax.random.key_data, (keys, jax.random.split(key, 2))))


# ---- update contract -----------------------------------------------------------------------


def test_init_is_finite():
    state = default_agent().init(jax.random.key(0))
    assert all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree.leaves(state))
    assert state.step.dtype == jnp.int32
    assert set(state.params) == {"torso", "actor", "baseline"}


def test_update_keeps_structure_shapes_dtypes_and_traces_once():
    agent = default_agent()
    update = jax.jit(chex.assert_max_traces(agent.update, n=1))
    state = agent.init(jax.random.key(0))
    new = state
    for i in range(3):
        new, metrics = update(new, make_rollout(i), jax.random.key(i))
    chex.assert_trees_all_equal_shapes_and_dtypes(state, new)
    assert int(new.step) == 3
    assert set(metrics) == {
        "actor/loss",
        "baseline/loss",
        "actor/approx_kl",
        "actor/clip_fraction",
        "actor/entropy",
        "update/epochs",
    }
    assert all(m.shape == () and bool(jnp.isfinite(m)) for m in metrics.values())
    assert int(metrics["update/epochs"]) == agent.config.num_epochs


def test_same_key_same_state_different_key_different_state():
    agent, update = default_agent(), jitted_update(default_agent())
    state, rollout = agent.init(jax.random.key(0)), make_rollout()
    a, _ = update(state, rollout, jax.random.key(1))
    b, _ = update(state, rollout, jax.random.key(1))
    c, _ = update(state, rollout, jax.random.key(2))
    chex.assert_trees_all_equal(a, b)
    pairs = zip(jax.tree.leaves(a), jax.tree.leaves(c), strict=True)
    assert not all(bool(jnp.all(x == y)) for x, y in pairs)


@pytest.mark.parametrize("per_dimension", [False, True])
def test_losses_fall_on_a_fixed_season(per_dimension):
    agent = make_agent(per_dimension_ratio=per_dimension, learning_rate=1e-3)
    update = jax.jit(agent.update)
    state, rollout = agent.init(jax.random.key(0)), make_rollout()
    adv, target = season_advantages(agent.networks, state.params, rollout, 0.9, 0.7, False)
    season = make_season_batch(agent.networks, state.params, rollout, adv, target, per_dimension)

    def actor_loss(params):
        f_s = agent.networks.features(params, season.obs)
        return ppo_actor_loss(params, f_s, agent.networks, season, agent.config)[0]

    actor_before = actor_loss(state.params)
    value_losses = []
    for i in range(3):
        state, metrics = update(state, rollout, jax.random.key(i))
        value_losses.append(float(metrics["baseline/loss"]))
    # The surrogate starts at -mean(normalised A) = 0 and falls as the ratios move with A.
    actor_after = actor_loss(state.params)
    assert float(actor_after) < float(actor_before) - 1e-3
    assert value_losses[-1] < value_losses[0]


def test_joint_step_is_one_adam_step_on_actor_plus_weighted_baseline_loss():
    """Cross-check against the sum written with the image-level heads (torso run twice) and
    a fresh ``optax.adam``: one step moves torso, actor and baseline by Adam's update of
    ``grad(L_actor + 0.5 L_V)``, and the default two-step update lands elsewhere."""
    agent = make_agent(joint_step=True, num_minibatches=1, num_epochs=1)
    state, rollout = agent.init(jax.random.key(0)), make_rollout()
    season, _ = agent.prepare(state, rollout, jax.random.key(1))

    def reference_loss(params):
        f_s = agent.networks.features(params, season.obs)
        actor, _ = ppo_actor_loss(params, f_s, agent.networks, season, agent.config)
        value = jnp.mean(jnp.square(season.target - agent.networks.value(params, season.obs)))
        return actor + 0.5 * value

    grads = jax.grad(reference_loss)(state.params)
    adam = optax.adam(agent.config.learning_rate, eps=agent.config.adam_eps)
    updates, _ = adam.update(grads, adam.init(state.params), state.params)
    expected = optax.apply_updates(state.params, updates)
    new, metrics = jax.jit(agent._minibatch_step)(state, season)
    chex.assert_trees_all_close(new.params, expected, rtol=1e-5, atol=1e-7)
    assert jax.tree.leaves(new.baseline_opt_state) == []  # no second optimiser
    two_step = make_agent(num_minibatches=1, num_epochs=1)
    old, _ = jax.jit(two_step._minibatch_step)(two_step.init(jax.random.key(0)), season)
    assert leaves_differ(old.params["torso"], new.params["torso"])
    assert set(metrics) >= {"actor/loss", "baseline/loss"}


def test_act_shapes_bounds_and_deterministic_mode():
    agent = default_agent()
    state = agent.init(jax.random.key(0))
    obs = make_rollout().obs[0]
    action, extras = agent.act(state, obs, jax.random.key(1))
    assert action.shape == (E, 2) and bool(jnp.all(jnp.abs(action) <= 1.0))
    np.testing.assert_allclose(action, jnp.clip(extras["raw_action"], -1.0, 1.0))
    mode, _ = agent.act(state, obs, jax.random.key(1), deterministic=True)
    mean, _ = agent.networks.actor(state.params, obs)
    np.testing.assert_allclose(mode, jnp.clip(mean, -1.0, 1.0))


def test_log_sigma_gradient_of_a_boundary_action_worked_numbers():
    """mu 0.5, sigma 1, raw sample u = 1.7, env action clip(u) = 1: d log pi / d log sigma =
    z^2 - 1 is +0.44 at the sample but -0.75 at the clipped action."""
    grad = jax.grad(lambda log_std, x: gaussian_log_prob_per_dim(x, 0.5, log_std).sum())
    np.testing.assert_allclose(grad(0.0, jnp.float32(1.7)), 0.44, rtol=1e-5)
    np.testing.assert_allclose(grad(0.0, jnp.float32(1.0)), -0.75, rtol=1e-5)


@pytest.mark.parametrize(("likelihood", "sign"), [("raw_sample", 1.0), ("clipped_action", -1.0)])
def test_a_good_boundary_action_widens_sigma_only_on_the_raw_sample(likelihood, sign):
    """What the agent has the collector store for an action past the bound: the raw sample
    (d log pi / d log sigma > 0, so a positive advantage widens sigma) or the clipped action
    (< 0: the original's sign error)."""
    agent = make_agent(likelihood=likelihood)
    state = agent.init(jax.random.key(0))
    # The mean near 0.5 (bound * tanh of the bias; the kernel is near 0), sigma 1.
    actor = state.params["actor"]
    mean_layer = {**actor["mean"], "bias": jnp.full((2,), jnp.arctanh(0.5))}
    state = state.replace(params={**state.params, "actor": {**actor, "mean": mean_layer}})
    obs = np.repeat(make_rollout().obs[0], 8, axis=0)
    action, extras = agent.act(state, obs, jax.random.key(3))
    raw = np.asarray(extras["raw_action"])
    expected = raw if likelihood == "raw_sample" else np.asarray(action)
    np.testing.assert_array_equal(extras["stored_action"], expected)
    f_s = agent.networks.features(state.params, obs)
    mean = np.asarray(agent.networks.actor_apply(state.params, f_s)[0])
    boundary = raw - mean > 1.0  # past the upper bound and past z = 1
    assert boundary.any(), "pick a key that samples a boundary action"

    def log_pi(log_std_param):
        params = {**state.params, "actor": {**state.params["actor"], "log_std": log_std_param}}
        return policy_log_prob(agent.networks, params, f_s, extras["stored_action"], True)[0]

    log_std = state.params["actor"]["log_std"]
    for b, d in zip(*np.nonzero(boundary), strict=True):
        slope = jax.grad(lambda p, b=b, d=d: log_pi(p)[b, d])(log_std)[d]
        assert sign * float(slope) > 0, (b, d, float(slope))


def test_target_kl_stops_the_epochs_at_the_first_epoch_past_it():
    """A target below any epoch's KL stops after epoch 1: the state is prepare, one epoch,
    finish; a target above every epoch's KL runs them all, as no target does."""
    rollout, key = make_rollout(), jax.random.key(4)
    plain = make_agent(num_epochs=4)
    state = plain.init(jax.random.key(0))
    context, keys = jax.jit(plain.prepare)(state, rollout, key)
    one, metrics = jax.jit(plain.epoch)(state, context, keys[0])
    assert float(metrics["actor/approx_kl"]) > 0
    full, full_metrics = jax.jit(plain.update)(state, rollout, key)
    assert int(full_metrics["update/epochs"]) == 4
    for target, want in ((1e-12, one), (1e6, full)):
        agent = make_agent(num_epochs=4, target_kl=target)
        new, new_metrics = jax.jit(agent.update)(state, rollout, key)
        chex.assert_trees_all_close(new.params, want.params, rtol=1e-5, atol=1e-7)
        assert int(new_metrics["update/epochs"]) == (1 if target < 1 else 4)


@pytest.mark.parametrize(
    ("path", "loop"), [("vmap", "host"), ("sequential", "scan"), ("sequential", "minibatch")]
)
def test_target_kl_is_per_seed_on_every_update_path(path, loop):
    """Two seeds that stop at different epochs: each seed's result is its own single-seed
    update's, on both loops and both seed paths (vmap + host keeps a stopped seed's state
    while the other goes on; the scanned update skips with lax.cond)."""
    agent = make_agent(num_epochs=4, target_kl=1e-4, learning_rate=3e-3)
    states = [agent.init(jax.random.key(s)) for s in (0, 1)]
    rollouts = [make_rollout(s) for s in (0, 1)]
    keys = [jax.random.key(10 + s) for s in (0, 1)]
    singles = [jax.jit(agent.update)(*args) for args in zip(states, rollouts, keys, strict=True)]
    epochs = [int(m["update/epochs"]) for _, m in singles]
    assert len(set(epochs)) == 2, f"the seeds should stop at different epochs, got {epochs}"
    update = make_update(agent, path, loop)
    new, metrics = update(stack_seeds(states), stack_seeds(rollouts), jnp.stack(keys))
    np.testing.assert_array_equal(metrics["update/epochs"], epochs)
    chex.assert_trees_all_close(new.params, stack_seeds([s.params for s, _ in singles]),
                                rtol=1e-5, atol=1e-6)  # fmt: skip


# ---- learning ------------------------------------------------------------------------------

REACH_ENVS, REACH_STEPS, REACH_SEASONS = 32, 16, 100
# Scored on the default ImageReach (step 0.15): uniform random actions succeed in 9.5 % of
# episodes there (400 episodes). Measured with this seed: 0.26 with the original's two steps
# per minibatch (33 s), 0.54 with joint_step (21 s); with the raw-sample likelihood 0.30 and
# 0.56.
PPO_REACH_THRESHOLD = 0.2


@pytest.mark.slow
@pytest.mark.learning
@pytest.mark.parametrize("joint_step", [False, True], ids=["two-steps", "joint-step"])
def test_ppo_learns_image_reach(joint_step):
    """Budget: 100 seasons of 32 envs x 16 steps (51 200 env steps), about 60 s of CPU."""
    env = make_reach_env(REACH_ENVS, {"step_size": TRAIN_STEP_SIZE})
    network = NetworkConfig(
        heads=("actor", "baseline"),
        conv_filters=(8, 8, 8),
        torso_hidden=(32, 32),
        actor_hidden=(32,),
        value_hidden=(32,),
        log_std_init=-0.5,
    )
    config = PPOConfig(
        network=network,
        num_epochs=4,
        num_minibatches=4,
        learning_rate=1e-3,
        gamma=0.9,
        gae_lambda=0.9,
        joint_step=joint_step,
    )
    agent = make_ppo(config, env.single_observation_space, env.single_action_space)
    key, init_key = jax.random.split(jax.random.key(0))
    state = agent.init(init_key)
    collector, update = Collector(env, agent.act, seed=0), jax.jit(agent.update)
    start = time.perf_counter()
    for _ in range(REACH_SEASONS):
        rollout, key = collector.collect(state, key, REACH_STEPS)
        key, update_key = jax.random.split(key)
        state, _ = update(state, rollout, update_key)
    rate = success_rate(agent, state, episodes=50)
    print(f"PPO ({joint_step=}) ImageReach: success {rate:.2f} after "
          f"{time.perf_counter() - start:.0f} s")  # fmt: skip
    assert rate >= PPO_REACH_THRESHOLD
