"""IPG: config, the off-policy weight, the update contract, the TD target with the target
network, the control variate, losses falling on a fixed batch, and learning on ImageReach."""

import dataclasses
import functools
import time

import chex
import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from probe import (
    TRAIN_STEP_SIZE,
    Collector,
    leaves_differ,
    make_reach_env,
    reach_ipg_config,
    success_rate,
)

from jaxvis import replay
from jaxvis.agents.ipg import IPGBatch, IPGConfig, ipg_critic_loss, ipg_policy_loss, make_ipg
from jaxvis.agents.ipg.agent import control_variate, target_subset
from jaxvis.agents.onpolicy import (
    clipped_mean,
    flatten_season,
    map_in_chunks,
    policy_log_prob,
    season_advantages,
)
from jaxvis.losses.policy import clipped_surrogate_loss, dpg_loss
from jaxvis.networks import NetworkConfig
from jaxvis.types import Transition

IMAGE = (8, 8, 3)
OBS = gymnasium.spaces.Box(0, 255, IMAGE, np.uint8)
ACTIONS = gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)
T, E, EPOCHS, REPLAY = 4, 2, 2, 4


def small_network(**overrides) -> NetworkConfig:
    widths = dict(
        conv_filters=(4, 4),
        torso_hidden=(16, 8),
        actor_hidden=(8,),
        value_hidden=(8,),
        q_state_hidden=(8,),
        q_action_hidden=(8,),
        q_hidden=(8,),
    )
    return NetworkConfig(**{"num_q": 1, **widths, **overrides})


def small_config(**overrides) -> IPGConfig:
    fields = dict(
        network=small_network(),
        num_epochs=EPOCHS,
        num_minibatches=2,
        replay_batch_size=REPLAY,
        gamma=0.9,
    )
    return IPGConfig(**{**fields, **overrides})


def make_agent(**overrides):
    return make_ipg(small_config(**overrides), OBS, ACTIONS)


@functools.cache
def default_agent():
    return make_agent()


def make_transitions(seed: int, lead: tuple[int, int]) -> Transition:
    """Random transitions ``[lead]``; every third (flat index) a rewarded termination, the
    next one a truncation."""
    rng = np.random.default_rng(seed)
    images = lambda: rng.integers(0, 256, (*lead, *IMAGE), dtype=np.uint8)  # noqa: E731
    flags = np.arange(np.prod(lead)).reshape(lead) % 3
    terminated, truncated = flags == 0, flags == 1
    reward = np.where(terminated, 1.0, 0.0).astype(np.float32)
    action = rng.uniform(-1, 1, (*lead, 2)).astype(np.float32)
    return Transition(images(), action, reward, images(), terminated, truncated)


def make_batch(seed: int = 0) -> IPGBatch:
    return IPGBatch(make_transitions(seed, (T, E)), make_transitions(seed + 100, (EPOCHS, REPLAY)))


# ---- config ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"nu": 1.5}, r"IPGConfig.nu=1.5 is not allowed; allowed: a float in \[0, 1\]"),
        ({"target_keep": -0.1}, r"IPGConfig.target_keep=-0.1"),
        ({"off_policy_scale": "half"}, r"IPGConfig.off_policy_scale='half'.*'correct'"),
        ({"replay_batch_size": 0}, r"IPGConfig.replay_batch_size=0"),
        ({"gamma": 2.0}, r"IPGConfig.gamma=2.0"),
        ({"joint_step": "yes"}, r"IPGConfig.joint_step='yes' .*True or False"),
        ({"baseline_coef": -1}, r"IPGConfig.baseline_coef=-1 .*a float > 0"),
        ({"nu": "0.2"}, r"IPGConfig.nu='0.2' is not allowed; allowed: a float in \[0, 1\]"),
        ({"control_variate": "no"}, r"IPGConfig.control_variate='no' .*True or False"),
        ({"network": small_network(num_q=2)}, r"IPGConfig.network.num_q=2 .*allowed: 1"),
        ({"network": small_network(heads=("actor", "baseline"))}, r"network.heads"),
        ({"network": small_network(policy="tanh_gaussian")}, r"network.policy"),
        ({"season_chunk": -1}, r"IPGConfig.season_chunk=-1 is not allowed; allowed: an int >= 0"),
        ({"season_chunk": 2.0}, r"IPGConfig.season_chunk=2.0 .*an int >= 0"),
        ({"season_chunk": True}, r"IPGConfig.season_chunk=True .*an int >= 0"),
    ],
)
def test_config_rejects_bad_values(overrides, match):
    with pytest.raises(ValueError, match=match):
        small_config(**overrides)


def test_defaults_paper_table_and_off_policy_weight():
    config = IPGConfig()
    assert (config.gamma, config.learning_rate, config.nu, config.target_keep) == (
        0.993,
        2e-4,
        0.2,
        0.95,
    )
    assert (config.num_epochs, config.num_minibatches, config.replay_batch_size) == (20, 8, 128)
    assert config.network.num_q == 1 and config.off_policy_weight == 0.2
    assert IPGConfig(off_policy_scale="original").off_policy_weight == 0.2 / 128
    assert IPGConfig(control_variate=True).off_policy_weight == 1.0  # Gu et al. Alg. 1: b = 1
    paper = IPGConfig.paper_table()
    assert (paper.gamma, paper.learning_rate) == (0.995, 0.002)
    assert config.season_chunk == 64  # benchmarks/memory.py


def test_make_ipg_rejects_bad_spaces():
    with pytest.raises(ValueError, match="symmetric"):
        make_ipg(small_config(), OBS, gymnasium.spaces.Box(0.0, 1.0, (2,), np.float32))


# ---- the season's passes in chunks -----------------------------------------------------------

# Every torso kind: plain CNN, attention, a frame stack, the CNN-LSTM, and (state, goal) pairs.
TORSOS = {
    "plain": {},
    "luong-0": {"attention": "luong", "arch": 0},
    "bahdanau-2": {"attention": "bahdanau", "arch": 2},
    "stack-3": {"frame_stack": 3},
    "stack-3-lstm": {"frame_stack": 3, "use_lstm": True},
    "goal-pairs": {"goal_conditioned": True},
}


def torso_agent(kind: str, **overrides):
    """An IPG agent with the control variate (every chunked pass) on the torso ``kind``, and
    the shape of one observation."""
    network = small_network(**TORSOS[kind])
    shape = IMAGE if network.frame_stack == 1 else (network.frame_stack, *IMAGE)
    shape = (2, *shape) if network.goal_conditioned else shape
    space = gymnasium.spaces.Box(0, 255, shape, np.uint8)
    config = small_config(network=network, control_variate=True, **overrides)
    return make_ipg(config, space, ACTIONS), shape


def torso_rollout(shape: tuple[int, ...], lead: tuple[int, int], seed: int = 0) -> Transition:
    """:func:`make_transitions` ``[lead]`` with observations of ``shape``."""
    rows = make_transitions(seed, lead)
    rng = np.random.default_rng(seed + 1)
    images = lambda: rng.integers(0, 256, (*lead, *shape), dtype=np.uint8)  # noqa: E731
    return rows._replace(obs=images(), next_obs=images())


def with_chunk(agent, chunk: int):
    """``agent`` with ``season_chunk=chunk`` (same networks and optimisers)."""
    return dataclasses.replace(agent, config=dataclasses.replace(agent.config, season_chunk=chunk))


@pytest.mark.parametrize("kind", list(TORSOS))
@pytest.mark.parametrize("chunk", [3, 4])  # with a remainder (10 = 3 + 3 + 3 + 1), and without
def test_the_season_passes_in_chunks_equal_one_pass(kind, chunk):
    """Values, behaviour log-probs, control variate and DPG scale of a 10-step season, in
    chunks against one batch: equal to float32 rounding, for every torso."""
    whole, shape = torso_agent(kind, season_chunk=0)
    params = whole.init(jax.random.key(1)).params
    rollout = torso_rollout(shape, (5, E))
    expected = jax.jit(whole._season_batch)(params, rollout)
    got = jax.jit(with_chunk(whole, chunk)._season_batch)(params, rollout)
    chex.assert_trees_all_close(got, expected, rtol=1e-5, atol=1e-6)


def test_map_in_chunks_keeps_the_rows_of_trees_in_order():
    xs = (jnp.arange(7.0), {"b": jnp.arange(14.0).reshape(7, 2)})
    fn = lambda a, tree: {"sum": a[:, None] + tree["b"], "a": 2 * a}  # noqa: E731
    for chunk in (0, 1, 2, 3, 7, 8):
        chex.assert_trees_all_equal(map_in_chunks(fn, chunk, *xs), fn(*xs))


def prepare_convs(agent, shape: tuple[int, ...], steps: int) -> int:
    """Convolutions in the jaxpr of ``prepare`` on a season of ``steps x E`` steps."""
    state = agent.init(jax.random.key(0))
    batch = IPGBatch(torso_rollout(shape, (steps, E)), torso_rollout(shape, (EPOCHS, REPLAY)))
    return str(jax.make_jaxpr(agent.prepare)(state, batch, jax.random.key(1))).count("conv_gen")


def test_the_prepare_program_holds_one_chunk_whatever_the_season_length():
    """In chunks the program of the season's passes holds one chunk's torso (the lax.map
    body): its size does not grow with the season. In one pass it does, as the torso's conv
    chunks (2 frames here) unroll."""
    agent, shape = torso_agent("stack-3", season_chunk=4)
    agent = make_ipg(dataclasses.replace(agent.config, network=dataclasses.replace(
        agent.config.network, conv_chunk=2)), gymnasium.spaces.Box(0, 255, shape, np.uint8),
        ACTIONS)  # fmt: skip
    assert prepare_convs(agent, shape, 4) == prepare_convs(agent, shape, 16)
    whole = with_chunk(agent, 0)
    assert prepare_convs(whole, shape, 16) > prepare_convs(whole, shape, 4)


# ---- update contract -------------------------------------------------------------------------


def test_init_is_finite_and_the_target_is_a_copy():
    state = default_agent().init(jax.random.key(0))
    assert all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree.leaves(state))
    assert set(state.target_params) == {"torso", "actor", "critic"}
    chex.assert_trees_all_equal(state.target_params, target_subset(state.params))


def test_update_keeps_structure_shapes_dtypes_and_traces_once():
    agent = default_agent()
    update = jax.jit(chex.assert_max_traces(agent.update, n=1))
    state = agent.init(jax.random.key(0))
    new = state
    for i in range(3):
        new, metrics = update(new, make_batch(i), jax.random.key(i))
    chex.assert_trees_all_equal_shapes_and_dtypes(state, new)
    assert int(new.step) == 3
    assert {"actor/loss", "actor/approx_kl", "actor/q_mu", "baseline/loss", "critic/loss"} <= set(
        metrics
    )
    assert all(m.shape == () and bool(jnp.isfinite(m)) for m in metrics.values())
    # The target moved towards the online params, but only by polyak steps.
    assert leaves_differ(new.target_params, state.target_params)
    assert leaves_differ(new.target_params, target_subset(new.params))


def test_replay_must_have_one_batch_per_epoch():
    agent = default_agent()
    batch = IPGBatch(make_transitions(0, (T, E)), make_transitions(1, (EPOCHS + 1, REPLAY)))
    with pytest.raises(AssertionError):
        agent.update(agent.init(jax.random.key(0)), batch, jax.random.key(0))


def test_the_season_length_comes_from_the_rollout():
    agent = default_agent()
    state, replay = agent.init(jax.random.key(0)), make_transitions(1, (EPOCHS, REPLAY))
    update = jax.jit(agent.update)
    season = make_transitions(0, (2 * T, E))
    new, metrics = update(state, IPGBatch(season, replay), jax.random.key(0))
    assert leaves_differ(state.params, new.params) and np.isfinite(metrics["critic/loss"])
    with pytest.raises(ValueError, match=r"T \* E = 3 steps, not divisible by num_minibatches=2"):
        update(state, IPGBatch(make_transitions(0, (3, 1)), replay), jax.random.key(0))


def test_same_key_same_state_different_key_different_state():
    agent = default_agent()
    update = jax.jit(agent.update)
    state, batch = agent.init(jax.random.key(0)), make_batch()
    a, _ = update(state, batch, jax.random.key(1))
    b, _ = update(state, batch, jax.random.key(1))
    c, _ = update(state, batch, jax.random.key(2))
    chex.assert_trees_all_equal(a, b)
    assert leaves_differ(a, c)


def test_td_target_uses_the_target_network_and_bootstraps_truncation():
    agent = default_agent()
    state = agent.init(jax.random.key(0))
    replay_batch = make_transitions(3, (EPOCHS, REPLAY))
    replay_batch = jax.tree.map(lambda x: x[1], replay_batch)  # one [B] batch, both flags set
    assert replay_batch.terminated.any() and replay_batch.truncated.any()
    online = agent.init(jax.random.key(5)).params  # a different online network
    loss, _ = ipg_critic_loss(online, agent.networks, state.target_params, replay_batch, 0.9)
    nets, target = agent.networks, state.target_params
    f_next = nets.features(target, replay_batch.next_obs)
    q_next = nets.q_apply(target, f_next, clipped_mean(nets, target, f_next))[..., 0]
    # y = r + 0.9 (1 - terminated) Q'(s', mu'(s')): terminated rows do not bootstrap,
    # truncated ones do.
    y = replay_batch.reward + 0.9 * (1.0 - replay_batch.terminated) * q_next
    q = nets.q(online, replay_batch.obs, replay_batch.action)[..., 0]
    np.testing.assert_allclose(loss, jnp.mean(jnp.square(y - q)), rtol=1e-5)


def test_the_critic_takes_the_env_action_of_a_raw_sample():
    """The buffer stores PPO-style raw samples; the env (and so Q) saw them clipped."""
    agent = default_agent()
    state = agent.init(jax.random.key(0))
    batch = jax.tree.map(lambda x: x[0], make_transitions(3, (EPOCHS, REPLAY)))
    raw = batch._replace(action=batch.action * 3.0)  # mostly beyond the bound
    assert np.abs(raw.action).max() > 1.0
    clipped = raw._replace(action=jnp.clip(raw.action, -1.0, 1.0))
    losses = [ipg_critic_loss(state.params, agent.networks, state.target_params, b, 0.9)[0]
              for b in (raw, clipped)]  # fmt: skip
    np.testing.assert_allclose(*losses, rtol=1e-6)


def test_the_default_target_lags_at_most_about_one_season():
    """One critic step and one polyak step per epoch: the target keeps ``keep ** num_epochs``
    of its old value over a season (0.995 ** 20 = 0.90 before, about 10 seasons of lag)."""
    config = IPGConfig()
    assert config.target_keep**config.num_epochs <= np.exp(-1.0)


@pytest.mark.parametrize("nu", [0.0, 1.0])
def test_control_variate_loss_is_gu_s_estimator_on_one_scale(nu):
    """With ``l = A - A_w``: the loss is ``((1 - nu) L_clip(l - mean l) + L_DPG) / std l``, so
    the normalised on-policy part and the DPG part keep Gu et al.'s relative weights; nu = 0
    gives Q-Prop's form, nu = 1 the DPG term alone."""
    agent = make_agent(control_variate=True, nu=nu)
    params, batch = agent.init(jax.random.key(0)).params, make_batch()
    season, scale = agent._season_batch(params, batch.rollout)
    nets, cfg = agent.networks, agent.config
    adv, _ = season_advantages(nets, params, batch.rollout, cfg.gamma, cfg.gae_lambda, False)
    obs, action = flatten_season((batch.rollout.obs, batch.rollout.action))
    signal = adv.reshape(-1) - control_variate(nets, params, obs, action)
    np.testing.assert_allclose(scale, 1.0 / jnp.std(signal), rtol=1e-4)
    replay_obs = batch.replay.obs[0]

    def loss(p):
        f_s = nets.features(p, season.obs)
        return ipg_policy_loss(p, f_s, nets, season, replay_obs, cfg, scale)[0]

    def gu_estimator(p):
        f_s = nets.features(p, season.obs)
        log_pi, _ = policy_log_prob(nets, p, f_s, season.action, False)
        on = clipped_surrogate_loss(log_pi, season.log_pi_old, signal - jnp.mean(signal),
                                    cfg.clip_epsilon)  # fmt: skip
        f_r = jax.lax.stop_gradient(nets.features(p, replay_obs))
        q_mu = nets.q_apply(p, f_r, clipped_mean(nets, p, nets.features(p, replay_obs)))[..., 0]
        return ((1.0 - nu) * on + dpg_loss(q_mu)) / jnp.std(signal)

    np.testing.assert_allclose(loss(params), gu_estimator(params), rtol=1e-4, atol=1e-7)
    chex.assert_trees_all_close(
        jax.grad(loss)(params)["actor"],
        jax.grad(gu_estimator)(params)["actor"],
        rtol=1e-3,
        atol=1e-7,
    )


def test_control_variate_is_the_action_gradient_taylor_term():
    agent = default_agent()
    params = agent.init(jax.random.key(0)).params
    obs = make_transitions(0, (T, E)).obs[0]
    f_s = agent.networks.features(params, obs)
    mu = clipped_mean(agent.networks, params, f_s)
    action = jnp.array([[0.5, -0.5], [-1.0, 1.0]])
    cv = control_variate(agent.networks, params, obs, action)
    # Row by row: grad_a Q(s_b, a) at mu_b, dotted with (a_b - mu_b).
    for b in range(E):
        q_b = lambda a, b=b: agent.networks.q_apply(params, f_s[b], a)[0]  # noqa: E731
        expected = jnp.dot(jax.grad(q_b)(mu[b]), action[b] - mu[b])
        np.testing.assert_allclose(cv[b], expected, rtol=1e-5, atol=1e-7)


def test_dpg_term_trains_the_torso_through_mu_only_by_default():
    batch = make_batch()
    grads = {}
    for through_state in (False, True):
        agent = make_agent(nu=1.0, dpg_through_critic_state=through_state)
        params = agent.init(jax.random.key(0)).params
        season, _ = agent._season_batch(params, batch.rollout)

        def loss(p, agent=agent, season=season):
            f_s = agent.networks.features(p, season.obs)
            return ipg_policy_loss(p, f_s, agent.networks, season, batch.replay.obs[0],
                                   agent.config)  # fmt: skip

        grads[through_state], _ = jax.grad(loss, has_aux=True)(params)
    # Same actor-head gradient (it only enters through mu), different torso gradient.
    chex.assert_trees_all_close(grads[False]["actor"], grads[True]["actor"], rtol=1e-5)
    assert leaves_differ(grads[False]["torso"], grads[True]["torso"])


def test_joint_step_adds_the_weighted_baseline_loss_and_leaves_the_critic_alone():
    """One on-policy minibatch step with ``joint_step``: Adam's update of
    ``grad(L_IPG + 0.5 L_V)`` (written with the image-level baseline) on torso, actor and
    baseline; the critic and its Adam state only move in the per-epoch critic step."""
    agent = make_agent(joint_step=True, num_minibatches=1)
    state, batch = agent.init(jax.random.key(0)), make_batch()
    season, scale = agent._season_batch(state.params, batch.rollout)
    replay_obs = batch.replay.obs[0]

    def reference_loss(params):
        f_s = agent.networks.features(params, season.obs)
        actor, _ = ipg_policy_loss(params, f_s, agent.networks, season, replay_obs, agent.config)
        value = jnp.mean(jnp.square(season.target - agent.networks.value(params, season.obs)))
        return actor + 0.5 * value

    grads = jax.grad(reference_loss)(state.params)
    # The DPG term reaches the critic's params through Q(s, mu(s)); only its own loss trains it.
    grads["critic"] = jax.tree.map(jnp.zeros_like, grads["critic"])
    adam = optax.adam(agent.config.learning_rate, eps=agent.config.adam_eps)
    updates, _ = adam.update(grads, adam.init(state.params), state.params)
    expected = optax.apply_updates(state.params, updates)
    new, _ = jax.jit(agent._onpolicy_step)(replay_obs, scale, state, season)
    chex.assert_trees_all_close(new.params, expected, rtol=1e-5, atol=1e-7)
    chex.assert_trees_all_equal(new.critic_opt_state, state.critic_opt_state)


@pytest.mark.parametrize("control", [False, True])
def test_losses_fall_on_a_fixed_batch(control):
    agent = make_agent(control_variate=control, learning_rate=1e-3)
    update = jax.jit(agent.update)
    state, batch = agent.init(jax.random.key(0)), make_batch()
    history = []
    for i in range(3):
        state, metrics = update(state, batch, jax.random.key(i))
        history.append(metrics)
    assert history[-1]["baseline/loss"] < history[0]["baseline/loss"]
    assert history[-1]["critic/loss"] < history[0]["critic/loss"]
    assert history[-1]["actor/loss"] < history[0]["actor/loss"]


def test_act_deterministic_is_the_clipped_mean():
    agent = default_agent()
    state = agent.init(jax.random.key(0))
    obs = make_transitions(0, (T, E)).obs[0]
    mode, _ = agent.act(state, obs, jax.random.key(1), deterministic=True)
    mean, _ = agent.networks.actor(state.params, obs)
    np.testing.assert_allclose(mode, jnp.clip(mean, -1.0, 1.0))
    action, _ = agent.act(state, obs, jax.random.key(1))
    assert action.shape == (E, 2) and bool(jnp.all(jnp.abs(action) <= 1.0))


# ---- learning --------------------------------------------------------------------------------

REACH_ENVS, REACH_STEPS, REACH_SEASONS, REACH_EPOCHS, REACH_REPLAY = 32, 16, 100, 4, 64
# Scored over 200 episodes on the default ImageReach (step 0.15), where uniform random actions
# succeed in 9.5 % of episodes (400 episodes; 22 % at the training step 0.3, which is why the
# score uses the default env). Measured 0.38 with this seed, then 0.28 once the replay buffer
# stopped sampling transitions whose episode start was overwritten (HER); 0.27 over 200
# episodes (seed 0) and 0.29 (seed 1). The same maths summed in another order (the torso's
# conv blocks forced into chunks of 32 frames) gave 0.25 and 0.46: one run moves this much
# with float rounding alone, hence 200 episodes and a threshold of about twice random.
IPG_REACH_THRESHOLD, IPG_REACH_EPISODES = 0.2, 200


def replay_functions(example: Transition):
    """Jitted host helpers: add a season ``[T, E]`` step by step; sample ``[epochs, B]``."""

    def add_season(buffer, rollout):
        return jax.lax.scan(lambda b, step: (replay.add(b, step), None), buffer, rollout)[0]

    def sample_epochs(buffer, key):
        keys = jax.random.split(key, REACH_EPOCHS)
        return jax.vmap(lambda k: replay.sample(buffer, k, REACH_REPLAY))(keys)

    buffer = replay.init(example, capacity=20_000, num_envs=REACH_ENVS)
    return buffer, jax.jit(add_season), jax.jit(sample_epochs)


@pytest.mark.slow
@pytest.mark.learning
def test_ipg_learns_image_reach():
    """Budget: 100 seasons of 32 envs x 16 steps (51 200 env steps), about 60 s of CPU."""
    env = make_reach_env(REACH_ENVS, {"step_size": TRAIN_STEP_SIZE})
    config = reach_ipg_config(REACH_ENVS, REACH_STEPS, REACH_EPOCHS, REACH_REPLAY)
    agent = make_ipg(config, env.single_observation_space, env.single_action_space)
    key, init_key = jax.random.split(jax.random.key(0))
    state = agent.init(init_key)
    collector, update = Collector(env, agent.act, seed=0), jax.jit(agent.update)
    buffer = add_season = sample_epochs = None
    start = time.perf_counter()
    for _ in range(REACH_SEASONS):
        rollout, key = collector.collect(state, key, REACH_STEPS)
        if buffer is None:
            buffer, add_season, sample_epochs = replay_functions(
                jax.tree.map(lambda x: x[0, 0], rollout)
            )
        buffer = add_season(buffer, rollout)
        key, sample_key, update_key = jax.random.split(key, 3)
        batch = IPGBatch(rollout, sample_epochs(buffer, sample_key))
        state, _ = update(state, batch, update_key)
    rate = success_rate(agent, state, episodes=IPG_REACH_EPISODES)
    print(f"IPG ImageReach: success {rate:.2f} after {time.perf_counter() - start:.0f} s")
    assert rate >= IPG_REACH_THRESHOLD
