"""SAC: config validation, schedule arithmetic, the update contract, targets, and learning."""

import dataclasses
import functools
import time

import chex
import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from probe import (
    REACH,
    TRAIN_STEP_SIZE,
    Collector,
    make_reach_env,
    reach_sac_network,
    success_rate,
)

from jaxvis.agents.sac import SACConfig, make_sac, updates_due
from jaxvis.agents.sac.agent import critic_loss, soft_targets
from jaxvis.envs.vector import make_vector_env
from jaxvis.networks import NetworkConfig
from jaxvis.networks.distributions import sample_tanh_gaussian
from jaxvis.replay import buffer as replay
from jaxvis.types import Transition

IMAGE = (8, 8, 3)
ACTIONS = gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)
BATCH = 4


def small_network(**overrides) -> NetworkConfig:
    widths = dict(
        conv_filters=(4, 4),
        torso_hidden=(16, 8),
        actor_hidden=(8,),
        q_state_hidden=(8,),
        q_action_hidden=(8,),
        q_hidden=(8,),
    )
    fields = dict(policy="tanh_gaussian", heads=("actor", "critic"), **widths)
    return NetworkConfig(**{**fields, **overrides})


def small_config(**overrides) -> SACConfig:
    fields = dict(network=small_network(), batch_size=BATCH, warmup_steps=BATCH, gamma=0.9)
    return SACConfig(**{**fields, **overrides})


def make_agent(**overrides):
    obs_space = gymnasium.spaces.Box(0, 255, IMAGE, np.uint8)
    return make_sac(small_config(**overrides), obs_space, ACTIONS)


@functools.cache
def default_agent():
    return make_agent()


def make_batch(seed: int = 0, batch_size: int = BATCH) -> Transition:
    rng = np.random.default_rng(seed)
    images = lambda: rng.integers(0, 256, (batch_size, *IMAGE), dtype=np.uint8)  # noqa: E731
    return Transition(
        obs=images(),
        action=rng.uniform(-1, 1, (batch_size, 2)).astype(np.float32),
        reward=rng.uniform(0, 1, batch_size).astype(np.float32),
        next_obs=images(),
        terminated=np.arange(batch_size) % 3 == 0,
        truncated=np.arange(batch_size) % 3 == 1,
    )


@functools.cache
def jitted_update(agent):
    return jax.jit(agent.update)


# ---- config and spaces -------------------------------------------------------------------


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"network": NetworkConfig()}, r"network.policy='clipped_gaussian'"),
        ({"network": small_network(heads=("actor", "critic", "baseline"))}, r"network.heads"),
        ({"network": small_network(num_q=1)}, r"network.num_q=1 .*allowed: 2"),
        ({"network": small_network(norm="batch")}, r"network.norm='batch'"),
        ({"gamma": 1.0}, r"SACConfig.gamma=1.0 .*\(0, 1\)"),
        ({"polyak_keep": 0.0}, r"polyak_keep=0.0"),
        ({"learning_rate": -1e-3}, r"learning_rate=-0.001 .*> 0"),
        ({"initial_alpha": 0.0}, r"initial_alpha=0.0"),
        ({"batch_size": 0}, r"batch_size=0 .*int >= 1"),
        ({"schedule": "steps"}, r"schedule='steps' .*\('episodes', 'ratio'\)"),
        ({"gradient_steps": 2.5}, r"gradient_steps=2.5"),
        ({"warmup_steps": 2}, r"warmup_steps=2 .*>= batch_size=4"),
        ({"batch_size": 8, "replay_capacity": 4, "warmup_steps": 8}, r"<= replay_capacity=4"),
        ({"target_entropy": True}, r"target_entropy=True"),
    ],
)
def test_config_rejects_bad_values(overrides, match):
    with pytest.raises(ValueError, match=match):
        small_config(**overrides)


def test_defaults_and_paper_table():
    config = SACConfig()
    assert (config.gamma, config.learning_rate, config.batch_size) == (0.993, 2e-4, 128)
    assert (config.replay_capacity, config.polyak_keep, config.initial_alpha) == (20000, 0.995, 0.2)
    assert config.network.policy == "tanh_gaussian" and config.network.num_q == 2
    paper = SACConfig.paper_table(batch_size=64, warmup_steps=64)
    assert (paper.gamma, paper.learning_rate, paper.batch_size) == (0.995, 0.002, 64)
    assert config.resolved_target_entropy(3) == -3.0
    assert small_config(target_entropy=-1.5).resolved_target_entropy(3) == -1.5


@pytest.mark.parametrize(
    ("obs_space", "action_space", "match"),
    [
        (gymnasium.spaces.Box(0, 1, IMAGE, np.float32), ACTIONS, r"uint8 Box"),
        (gymnasium.spaces.Box(0, 255, (2, *IMAGE), np.uint8), ACTIONS, r"allowed: \(H, W, C\)"),
        (gymnasium.spaces.Box(0, 255, IMAGE, np.uint8), gymnasium.spaces.Discrete(3), r"1-D"),
        (
            gymnasium.spaces.Box(0, 255, IMAGE, np.uint8),
            gymnasium.spaces.Box(0.0, 1.0, (2,), np.float32),
            r"symmetric",
        ),
    ],
)
def test_make_sac_rejects_bad_spaces(obs_space, action_space, match):
    with pytest.raises(ValueError, match=match):
        make_sac(small_config(), obs_space, action_space)


def test_frame_stack_must_match_the_obs_space():
    config = small_config(network=small_network(frame_stack=3))
    with pytest.raises(ValueError, match=r"\(3, H, W, C\)"):
        make_sac(config, gymnasium.spaces.Box(0, 255, (2, *IMAGE), np.uint8), ACTIONS)


# ---- schedule ----------------------------------------------------------------------------


def test_episode_schedule_owes_gradient_steps_per_block_of_episodes():
    config = SACConfig(schedule="episodes", episodes_per_update=20, gradient_steps=20)
    # Before warm-up (128 env steps) nothing is owed, whatever the episodes.
    assert updates_due(config, 100, 40, 0) == 0
    # 19 episodes: no block yet; 20: one block of 20 steps; 45: two blocks = 40.
    assert updates_due(config, 500, 19, 0) == 0
    assert updates_due(config, 500, 20, 0) == 20
    assert updates_due(config, 900, 45, 20) == 40 - 20
    assert updates_due(config, 900, 45, 40) == 0


def test_ratio_schedule_counts_env_steps_after_warm_up():
    config = SACConfig(schedule="ratio", updates_per_step=0.25, warmup_steps=128)
    assert updates_due(config, 127, 0, 0) == 0
    assert updates_due(config, 128, 0, 0) == 0  # 0.25 * (128 - 128)
    assert updates_due(config, 139, 0, 0) == 2  # floor(0.25 * 11)
    assert updates_due(config, 160, 0, 2) == 8 - 2  # 0.25 * 32 = 8
    # 0.29 * 100 is 28.999999999999996 in floats: still 29 owed.
    config = dataclasses.replace(config, updates_per_step=0.29, warmup_steps=128)
    assert updates_due(config, 228, 0, 0) == 29
    # More updates done than owed (e.g. after a config change) is never negative.
    assert updates_due(config, 228, 0, 100) == 0


def test_updates_due_rejects_negative_counters():
    with pytest.raises(ValueError, match=r"done_updates=-1"):
        updates_due(SACConfig(), 0, 0, -1)


# ---- update contract ---------------------------------------------------------------------


def test_init_is_finite_and_targets_start_equal_to_online():
    state = default_agent().init(jax.random.key(0))
    assert all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree.leaves(state))
    chex.assert_trees_all_equal(state.target_params["torso"], state.params["torso"])
    chex.assert_trees_all_equal(state.target_params["critic"], state.params["critic"])
    np.testing.assert_allclose(jnp.exp(state.log_alpha), 0.2, rtol=1e-6)
    assert state.step.dtype == jnp.int32


def test_update_keeps_structure_shapes_dtypes_and_traces_once():
    agent = default_agent()
    state = agent.init(jax.random.key(0))
    update = jax.jit(chex.assert_max_traces(agent.update, n=1))
    new = state
    for i in range(3):
        new, metrics = update(new, make_batch(i), jax.random.key(i))
    chex.assert_trees_all_equal_shapes_and_dtypes(new, state)
    assert jax.tree.structure(new) == jax.tree.structure(state)
    assert int(new.step) == 3
    expected = {"critic/loss", "critic/q_mean", "actor/loss", "actor/entropy", "critic/q_gap"}
    assert set(metrics) == expected | {"alpha/loss", "alpha"} == set(agent.metric_names)
    # Every reward of make_batch is > 0, so the batch has no failure to set against.
    assert np.isnan(metrics.pop("critic/q_gap"))
    assert all(np.isfinite(float(v)) for v in metrics.values())


def test_critic_q_gap_is_the_success_gap_of_the_two_critics_mean():
    agent = default_agent()
    state = agent.init(jax.random.key(0))
    batch = make_batch()._replace(reward=np.array([1.0, 0.0, 0.0, 1.0], np.float32))
    _, aux = critic_loss(state.params, agent.networks, batch, jnp.zeros(BATCH))
    q = np.asarray(agent.networks.q(state.params, batch.obs, batch.action)).mean(axis=1)
    expected = q[[0, 3]].mean() - q[[1, 2]].mean()
    np.testing.assert_allclose(aux["q_gap"], expected, rtol=1e-5, atol=1e-7)
    assert abs(expected) > 0  # the critics differ on the four states


def test_state_structure_does_not_depend_on_learn_alpha():
    fixed = make_agent(learn_alpha=False).init(jax.random.key(0))
    learned = default_agent().init(jax.random.key(0))
    chex.assert_trees_all_equal_shapes_and_dtypes(fixed, learned)


def test_same_key_same_state_different_key_different_state():
    agent = default_agent()
    update = jitted_update(agent)
    state, batch = agent.init(jax.random.key(0)), make_batch()
    a, _ = update(state, batch, jax.random.key(1))
    b, _ = update(state, batch, jax.random.key(1))
    c, _ = update(state, batch, jax.random.key(2))
    chex.assert_trees_all_equal(a, b)
    different = jax.tree.map(lambda x, y: bool(jnp.any(x != y)), a.params, c.params)
    assert any(jax.tree.leaves(different))


def test_critic_loss_falls_on_a_fixed_batch():
    agent = make_agent(learning_rate=3e-3)
    state, batch = agent.init(jax.random.key(0)), make_batch()
    update = jitted_update(agent)
    losses = []
    for i in range(30):
        state, metrics = update(state, batch, jax.random.key(i))
        losses.append(float(metrics["critic/loss"]))
    # The targets move (fresh a' samples, polyak), so the fall is a factor, not to zero.
    assert np.mean(losses[-5:]) < 0.5 * np.mean(losses[:5])


def test_fixed_alpha_stays_at_its_initial_value():
    agent = make_agent(learn_alpha=False, initial_alpha=0.5)
    state = agent.init(jax.random.key(0))
    update = jax.jit(agent.update)
    for i in range(3):
        state, metrics = update(state, make_batch(i), jax.random.key(i))
    np.testing.assert_array_equal(state.log_alpha, jnp.log(jnp.float32(0.5)))
    np.testing.assert_allclose(metrics["alpha"], 0.5, rtol=1e-6)
    learned = default_agent()
    moved, _ = jitted_update(learned)(
        learned.init(jax.random.key(0)), make_batch(), jax.random.key(0)
    )
    assert float(moved.log_alpha) != float(jnp.log(jnp.float32(0.2)))


def test_detached_actor_leaves_the_torso_to_the_critic():
    # Default actor_trains_torso=False: after a full update the torso is exactly what the
    # critic step alone made of it; with True the actor step moves it further (the original).
    batch, key = make_batch(), jax.random.key(4)
    for trains_torso, same in ((False, True), (True, False)):
        agent = make_agent(actor_trains_torso=trains_torso)
        state = agent.init(jax.random.key(0))
        updated, _ = agent.update(state, batch, key)
        alpha, critic_key = jnp.exp(state.log_alpha), jax.random.split(key)[0]
        critic_only, _, _ = agent._critic_step(state, batch, alpha, critic_key)
        equal = jax.tree.map(np.array_equal, updated.params["torso"], critic_only["torso"])
        assert all(jax.tree.leaves(equal)) == same
        assert jax.tree.structure(state) == jax.tree.structure(default_agent().init(key))


def _shift_out_bias(critic, delta):
    """The critic params with ``delta [2]`` added to each Q member's output bias."""
    out = critic["q"]["out"]
    return {"q": {**critic["q"], "out": {**out, "bias": out["bias"] + delta[:, None]}}}


def test_target_uses_the_min_of_both_target_critics_and_the_target_torso():
    agent = default_agent()
    state, batch = agent.init(jax.random.key(0)), make_batch()
    # Target critic 2 sits 10 below target critic 1 (output bias -10), so it is the min; the
    # online critics sit 10 above, so any use of them (the original's bug) would show.
    target = {
        "torso": state.params["torso"],
        "critic": _shift_out_bias(state.params["critic"], jnp.array([0.0, -10.0])),
    }
    online = {
        **state.params,
        "critic": _shift_out_bias(state.params["critic"], jnp.array([10.0, 10.0])),
    }
    alpha, key, gamma = jnp.float32(0.2), jax.random.key(3), 0.9
    y = soft_targets(agent.networks, online, target, batch, alpha, key, gamma)
    # By hand: a' and log pi' from the online torso and actor (same key), Q' from the target
    # params, y = r + gamma (1 - terminated) (min(Q1', Q2') - alpha log pi').
    mean, log_std = agent.networks.actor(online, batch.next_obs)
    a_t, log_pi_t = sample_tanh_gaussian(key, mean, log_std)
    q_t = agent.networks.q(target, batch.next_obs, a_t)
    assert bool(jnp.all(q_t[:, 1] < q_t[:, 0]))  # the members differ by far less than 10
    not_terminated = 1.0 - batch.terminated
    expected = batch.reward + gamma * not_terminated * (q_t[:, 1] - alpha * log_pi_t)
    assert float(jnp.max(q_t[:, 1])) < -5.0
    np.testing.assert_allclose(y, expected, rtol=1e-5, atol=1e-5)
    # Terminated rows (0 and 3) give y = r; truncated row 1 still bootstraps (about -9).
    np.testing.assert_allclose(y[np.array([0, 3])], batch.reward[np.array([0, 3])], rtol=1e-6)
    assert float(y[1]) < -5.0
    # Moving only the target torso changes y: Q' is evaluated on the target torso.
    moved_torso = jax.tree.map(lambda x: x + 0.1, target["torso"])
    y_moved = soft_targets(
        agent.networks, online, {**target, "torso": moved_torso}, batch, alpha, key, gamma
    )
    assert not np.allclose(y_moved[1], y[1])


def test_act_shapes_bounds_and_deterministic_mode():
    agent = default_agent()
    state, obs = agent.init(jax.random.key(0)), make_batch().obs
    action, extras = agent.act(state, obs, jax.random.key(1))
    chex.assert_shape(action, (BATCH, 2))
    chex.assert_shape(extras["log_prob"], (BATCH,))
    assert bool(jnp.all(jnp.abs(action) <= 1.0))
    mode, _ = agent.act(state, obs, jax.random.key(1), deterministic=True)
    mean, _ = agent.networks.actor(state.params, obs)
    np.testing.assert_allclose(mode, jnp.tanh(mean), rtol=1e-6)


# ---- learning ------------------------------------------------------------------------------


def bandit_step(agent, target: jax.Array, batch_size: int):
    """One jitted act-then-update step on a one-step bandit with ``r = -||a - target||^2``."""
    obs = jnp.zeros((batch_size, *IMAGE), jnp.uint8)

    def step(state, key):
        act_key, update_key = jax.random.split(key)
        action, _ = agent.act(state, obs, act_key)
        reward = -jnp.sum(jnp.square(action - target), axis=-1)
        done = jnp.ones(batch_size, bool)
        batch = Transition(obs, action, reward, obs, done, jnp.zeros(batch_size, bool))
        return agent.update(state, batch, update_key)

    return jax.jit(step), obs


def test_actor_follows_the_critic_on_a_bandit():
    # Every step terminates, so Q(s, a) must learn r(a) = -||a - (0.5, -0.5)||^2 and the
    # reparameterised actor must climb it: the deterministic action ends near the optimum.
    agent = make_agent(batch_size=32, warmup_steps=32, learning_rate=3e-3)
    target = jnp.array([0.5, -0.5])
    step, obs = bandit_step(agent, target, 32)
    state = agent.init(jax.random.key(0))
    for i in range(300):
        state, metrics = step(state, jax.random.key(i))
    action, _ = agent.act(state, obs[:1], jax.random.key(0), deterministic=True)
    np.testing.assert_allclose(action[0], target, atol=0.15)
    assert float(metrics["actor/entropy"]) < 1.0  # sharpened from the initial ~1.38


def make_reach_learner(config: SACConfig, num_envs: int, seed: int):
    """SAC, collector and a jitted ``train(state, buffer_state, key, n)`` on ImageReach: ``n``
    replay batches sampled from the buffer, then ``n`` updates in one scan."""
    env = make_reach_env(num_envs)
    agent = make_sac(config, env.single_observation_space, env.single_action_space)

    @functools.partial(jax.jit, static_argnums=3)
    def train(state, buffer_state, key, num_updates):
        sample_key, update_key = jax.random.split(key)
        keys = jax.random.split(sample_key, num_updates)
        sample = functools.partial(replay.sample, buffer_state, batch_size=config.batch_size)
        steps = (jax.vmap(sample)(keys), jax.random.split(update_key, num_updates))
        state, metrics = jax.lax.scan(lambda s, x: agent.update(s, *x), state, steps)
        return state, jax.tree.map(lambda m: m[-1], metrics)  # the last step's

    return agent, Collector(env, agent.act, seed=seed), train


def run_reach(config: SACConfig, iterations: int, num_envs: int = 8, steps: int = 4, seed: int = 0):
    """Collect ``steps`` vector steps, add them, run the updates the schedule owes; repeat."""
    agent, collector, train = make_reach_learner(config, num_envs, seed)
    key, init_key = jax.random.split(jax.random.key(seed))
    state = agent.init(init_key)
    rollout, key = collector.collect(state, key, steps)
    example = jax.tree.map(lambda x: x[0, 0], rollout)
    buffer_state = replay.init(example, config.replay_capacity, num_envs)
    add, env_steps, done, metrics = jax.jit(replay.add), 0, 0, {}
    for _ in range(iterations):
        for t in range(steps):
            buffer_state = add(buffer_state, jax.tree.map(lambda x, t=t: x[t], rollout))
        env_steps += steps * num_envs
        due = updates_due(config, env_steps, len(collector.finished), done)
        if due:
            key, train_key = jax.random.split(key)
            state, metrics = train(state, buffer_state, train_key, due)
            done += due
        rollout, key = collector.collect(state, key, steps)
    return agent, state, done, metrics


def reach_config(**overrides) -> SACConfig:
    fields = dict(
        network=reach_sac_network(),
        learning_rate=1e-3,
        gamma=0.9,
        batch_size=64,
        replay_capacity=5000,
        schedule="ratio",
        updates_per_step=1.0,
        warmup_steps=256,
    )
    return SACConfig(**{**fields, **overrides})


@pytest.mark.slow
def test_image_reach_smoke_with_replay_and_schedule():
    # 12 iterations x 32 env steps = 384 steps; the ratio schedule owes 384 - 256 = 128
    # updates, run as 4 train calls of 32 (the first three iterations are warm-up).
    agent, state, done, metrics = run_reach(reach_config(), iterations=12)
    assert done == 128 and int(state.step) == 128
    # A sparse metric (critic/q_gap) is NaN on a last batch without a success.
    dense = {k: v for k, v in metrics.items() if k not in agent.sparse_metrics}
    assert dense and all(np.isfinite(float(v)) for v in dense.values())
    assert all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree.leaves(state.params))


class ProgressReward(gymnasium.Wrapper):
    """Adds ``scale * (d_t - d_{t+1})``, the step's progress in dot-target distance, to
    ImageReach's sparse reward: a dense signal whose greedy best move is ``optimal_action``."""

    def __init__(self, env: gymnasium.Env, scale: float) -> None:
        super().__init__(env)
        self.scale, self._distance = scale, 0.0

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._distance = info["distance"]
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        progress, self._distance = self._distance - info["distance"], info["distance"]
        return obs, reward + self.scale * progress, terminated, truncated, info


def run_reach_per_step(config: SACConfig, env, total_steps: int, seed: int = 0):
    """Collect one vector step, add it, then run the updates the schedule owes one jitted
    ``update`` call at a time (on XLA:CPU a scan of CNN updates is ~20x slower than this)."""
    agent = make_sac(config, env.single_observation_space, env.single_action_space)

    @jax.jit
    def train(state, buffer_state, key):
        sample_key, update_key = jax.random.split(key)
        batch = replay.sample(buffer_state, sample_key, config.batch_size)
        return agent.update(state, batch, update_key)

    collector, add = Collector(env, agent.act, seed=seed), jax.jit(replay.add)
    key, init_key = jax.random.split(jax.random.key(seed))
    state, buffer_state, env_steps, done = agent.init(init_key), None, 0, 0
    while env_steps < total_steps:
        rollout, key = collector.collect(state, key, 1)
        step = jax.tree.map(lambda x: x[0], rollout)
        if buffer_state is None:
            example = jax.tree.map(lambda x: x[0], step)
            buffer_state = replay.init(example, config.replay_capacity, env.num_envs)
        buffer_state = add(buffer_state, step)
        env_steps += env.num_envs
        for _ in range(updates_due(config, env_steps, len(collector.finished), done)):
            key, train_key = jax.random.split(key)
            state, _ = train(state, buffer_state, train_key)
            done += 1
    return agent, state, done


REACH_ENVS = 8
SHAPED_STEPS, SPARSE_STEPS = 6000, 16000
# Deterministic success on the default ImageReach (step 0.15, sparse); random ~0.08.
SHAPED_THRESHOLD, SPARSE_THRESHOLD = 0.6, 0.2
SPARSE_TRAIN_RADIUS, SPARSE_EPISODES = 0.2, 100  # the sparse test's target radius in training


@pytest.mark.slow
@pytest.mark.learning
def test_learns_image_reach_with_a_progress_reward():
    """Budget: 6000 env steps (8 envs), 2872 updates of batch 64, about 30 s of one core.

    With a dense progress reward the critic learns how Q depends on the action, and the actor
    follows it: this covers the whole SAC update on images (targets, actor, alpha, polyak)."""
    progress = functools.partial(ProgressReward, scale=2.0)
    kwargs = {"step_size": TRAIN_STEP_SIZE}
    env = make_vector_env(REACH, 1, REACH_ENVS, workers=1, env_kwargs=kwargs, wrappers=(progress,))
    config = reach_config(updates_per_step=0.5)
    start = time.perf_counter()
    agent, state, done = run_reach_per_step(config, env, SHAPED_STEPS)
    rate = success_rate(agent, state, episodes=50)
    print(f"SAC shaped ImageReach: success {rate:.2f} after {time.perf_counter() - start:.0f} s")
    assert done == (SHAPED_STEPS - 256) // 2
    assert rate >= SHAPED_THRESHOLD


@pytest.mark.long
@pytest.mark.learning
def test_learns_sparse_image_reach_with_a_wider_target():
    """Budget per seed: 16000 env steps (8 envs), 7872 updates of batch 64, about 80 s on 2
    cores; 3 training seeds, whose mean success must reach the threshold. Marked ``long``
    (``pytest -m long``; 242 s of the suite's 19 min): ``test_learns_image_reach_with_a_
    progress_reward`` is the SAC learning test CI runs.

    Sparse reward, trained with ``success_radius=0.2`` and scored on the default task (0.1).
    At the default radius SAC does not learn in this budget: random play earns the reward on
    1.2 % of transitions (2.1 % at 0.15, 2.9 % at 0.2), and regressing only those one-step
    rewards, the critic ranks rewarded above unrewarded actions from near-target states at
    AUC 0.57 after 8000 batches (0.74 at radius 0.15, 0.81 at 0.2; `benchmarks/critic_probe.py`),
    so SAC's Q stays flat in the action. Measured at radius 0.1 (success 0.00-0.10, random 0.08):
    16k-48k env steps, batch 64/128/256, updates per step 0.25-1, initial alpha 0.2/0.05/0.01,
    fixed alpha 0.01-0.05, target entropy 0, polyak 0.99, log_std_init 0, the original's Q
    widths, and SAC+HER future on ImageReachGoal; ``actor_trains_torso=True`` diverges
    (Q ~ -400). With this test's settings over 100 episodes, seeds 0/1/2: radius 0.2 gave
    0.38/0.26/0.33, radius 0.15 gave 0.34/0.16/0.06. Clipping SAC's log-std to [-20, 2],
    which never binds here (the learned log-std stays near -1 to -0.2), changed the compiled
    program and with it seed 0's run from 0.38 to 0.16 (seeds 1/2: 0.24/0.48): one seed of
    this test moves that far with float rounding alone, hence the mean of three."""
    kwargs = {"step_size": TRAIN_STEP_SIZE, "success_radius": SPARSE_TRAIN_RADIUS}
    rates = []
    for seed in range(3):
        env = make_reach_env(REACH_ENVS, kwargs)
        config = reach_config(updates_per_step=0.5)
        agent, state, done = run_reach_per_step(config, env, SPARSE_STEPS, seed=seed)
        env.close()
        assert done == (SPARSE_STEPS - 256) // 2
        rates.append(success_rate(agent, state, episodes=SPARSE_EPISODES))
    print(f"SAC sparse ImageReach (trained at radius {SPARSE_TRAIN_RADIUS}): success per seed "
          f"{np.round(rates, 2).tolist()}, mean {np.mean(rates):.2f}")  # fmt: skip
    assert np.mean(rates) >= SPARSE_THRESHOLD
