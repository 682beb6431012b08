"""The original's code paths as switches (docs/protocol.md §16): IPG's baseline and critic
broadcasts, no target network, the diagnostics of the actor's and critic's updates, and the
season means of metrics an epoch may leave undefined. Worked numbers against the original's
formulas (the [B] x [B, 1] broadcasts of its IPG, reference/original-code-notes §3.2)."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_ipg import EPOCHS, REPLAY, make_agent, make_batch, make_transitions

from jaxvis.agents.base import q_success_gap
from jaxvis.agents.ipg import ipg_critic_loss, ipg_policy_loss
from jaxvis.agents.ipg.agent import target_subset
from jaxvis.agents.onpolicy import SeasonBatch, baseline_loss, finish_season
from jaxvis.losses import broadcast_mse_loss, broadcast_td_loss, mse_loss
from jaxvis.types import Transition


def test_the_baseline_broadcast_is_the_original_s_matrix_loss():
    """Keras' MSE of ``R [B]`` against ``V [B, 1]``: ``mean_ij (R_j - V_i)^2``."""
    v, r = jnp.array([0.0, 1.0]), jnp.array([1.0, 3.0])
    # (1-0)^2, (3-0)^2, (1-1)^2, (3-1)^2 = 1, 9, 0, 4
    np.testing.assert_allclose(broadcast_mse_loss(v, r), 14.0 / 4.0)
    np.testing.assert_allclose(broadcast_mse_loss(v, r), np.mean((r[None] - v[:, None]) ** 2))


def test_the_baseline_broadcast_pulls_every_value_to_the_block_mean():
    v = jnp.array([0.1, 0.5, -0.2, 0.3])
    r = jnp.array([1.0, 0.0, 0.5, 0.2])
    block_mean = jnp.full(4, jnp.mean(r))
    chex.assert_trees_all_close(
        jax.grad(broadcast_mse_loss)(v, r), jax.grad(mse_loss)(v, block_mean), rtol=1e-5
    )
    # The value exceeds the block-mean MSE by the targets' variance.
    np.testing.assert_allclose(broadcast_mse_loss(v, r), mse_loss(v, block_mean) + jnp.var(r))


def test_the_critic_broadcast_is_the_original_s_matrix_loss():
    """``y[i, j] = r_j + gamma (1 - d_j) Q'_i`` against ``Q_i``."""
    q, r = jnp.array([0.0, 1.0]), jnp.array([1.0, 0.0])
    done, q_next = jnp.array([False, True]), jnp.array([2.0, 4.0])
    # y = [[1 + 0.5 * 2, 0], [1 + 0.5 * 4, 0]] = [[2, 0], [3, 0]]; minus Q_i = [0, 1]:
    # 4, 0, 4, 1.
    np.testing.assert_allclose(broadcast_td_loss(q, r, done, q_next, 0.5), 9.0 / 4.0)


def test_the_critic_broadcast_averages_the_rewards_over_the_batch():
    q = jnp.array([0.1, 0.5, -0.2, 0.3])
    r = jnp.array([1.0, 0.0, 0.5, 0.2])
    done = jnp.array([True, False, False, True])
    q_next = jnp.array([0.2, 0.4, 0.6, 0.8])
    y = jnp.mean(r) + 0.9 * (1.0 - jnp.mean(done)) * q_next
    chex.assert_trees_all_close(
        jax.grad(broadcast_td_loss)(q, r, done, q_next, 0.9), jax.grad(mse_loss)(q, y), rtol=1e-5
    )


def _replay_batch(seed: int = 3) -> Transition:
    return jax.tree.map(lambda x: x[1], make_transitions(seed, (EPOCHS, REPLAY)))


def test_ipg_s_critic_broadcast_switch_gives_the_matrix_loss():
    agent = make_agent()
    state = agent.init(jax.random.key(0))
    batch = _replay_batch()
    nets, target = agent.networks, state.target_params
    loss, aux = ipg_critic_loss(state.params, nets, target, batch, 0.9, broadcast=True)
    f_next = nets.features(target, batch.next_obs)
    mu_next = jnp.clip(nets.actor_apply(target, f_next)[0], -1.0, 1.0)
    q_next = nets.q_apply(target, f_next, mu_next)[..., 0]
    q = nets.q(state.params, batch.obs, jnp.clip(batch.action, -1.0, 1.0))[..., 0]
    y = batch.reward[None, :] + 0.9 * (1.0 - batch.terminated[None, :]) * q_next[:, None]
    np.testing.assert_allclose(loss, jnp.mean((y - q[:, None]) ** 2), rtol=1e-5)
    element, _ = ipg_critic_loss(state.params, nets, target, batch, 0.9)
    assert not np.isclose(loss, element)
    np.testing.assert_allclose(aux["q_gap"], q_success_gap(q, batch.reward), rtol=1e-6)


def test_the_baseline_broadcast_switch_reaches_the_minibatch_step():
    agent = make_agent(baseline_broadcast=True)
    params = agent.init(jax.random.key(0)).params
    obs = make_transitions(0, (4,)).obs
    season = SeasonBatch(obs, jnp.zeros((4, 2)), jnp.zeros(4), jnp.zeros(4),
                         jnp.array([0.0, 1.0, 0.5, 0.2]))  # fmt: skip
    value = agent.networks.value(params, obs)
    loss, _ = baseline_loss(params, agent.networks, season, broadcast=True)
    np.testing.assert_allclose(loss, broadcast_mse_loss(value, season.target), rtol=1e-6)
    # The update runs with it, and differs from the element-wise one.
    batch, key = make_batch(), jax.random.key(1)
    a, _ = jax.jit(agent.update)(agent.init(jax.random.key(0)), batch, key)
    plain = make_agent()
    b, _ = jax.jit(plain.update)(plain.init(jax.random.key(0)), batch, key)
    assert not np.allclose(a.params["baseline"]["out"]["bias"], b.params["baseline"]["out"]["bias"])


def test_no_target_network_takes_the_online_params_at_the_critic_step():
    """``target_keep=0``: the TD target uses the params as the actor steps left them (the
    original's online critic and actor), not a copy from the last critic step."""
    agent = make_agent(target_keep=0.0)
    state = agent.init(jax.random.key(0))
    moved = agent.init(jax.random.key(7)).params  # as if actor steps had moved everything
    state = state.replace(params=moved)  # target_params still the old copy
    replay = _replay_batch()
    new, metrics = agent._critic_step(state, replay)
    expected, _ = ipg_critic_loss(moved, agent.networks, target_subset(moved), replay, 0.9)
    np.testing.assert_allclose(metrics["critic/loss"], expected, rtol=1e-6)
    chex.assert_trees_all_equal(new.target_params, target_subset(new.params))


def test_q_success_gap_worked_numbers():
    q = jnp.array([1.0, 3.0, 0.0, 2.0])
    reward = jnp.array([1.0, 1.0, 0.0, 0.0])
    np.testing.assert_allclose(q_success_gap(q, reward), 2.0 - 1.0)
    assert np.isnan(q_success_gap(q, jnp.zeros(4)))
    assert np.isnan(q_success_gap(q, jnp.ones(4)))


@pytest.mark.parametrize(("nu", "share"), [(0.0, 0.0), (1.0, 1.0)])
def test_dpg_grad_share_is_zero_without_and_one_with_only_the_dpg_term(nu, share):
    agent = make_agent(nu=nu)
    params = agent.init(jax.random.key(0)).params
    batch = make_batch()
    season, _ = agent._season_batch(params, batch.rollout)
    f_s = agent.networks.features(params, season.obs)
    loss, metrics = ipg_policy_loss(params, f_s, agent.networks, season, batch.replay.obs[0],
                                    agent.config)  # fmt: skip
    np.testing.assert_allclose(metrics["dpg_grad_share"], share, atol=1e-6)
    np.testing.assert_allclose(metrics["clip_term"] + metrics["dpg_term"], loss, rtol=1e-6)
    np.testing.assert_allclose(metrics["dpg_term"], -nu * metrics["q_mu"], rtol=1e-6)


def test_dpg_grad_share_matches_separate_head_gradients():
    agent = make_agent(nu=0.5)
    params = agent.init(jax.random.key(0)).params
    batch = make_batch()
    season, _ = agent._season_batch(params, batch.rollout)
    f_s = agent.networks.features(params, season.obs)
    replay_obs = batch.replay.obs[0]

    def head_loss(actor, keep_clip, keep_dpg):
        p = {**params, "actor": actor}
        _, m = ipg_policy_loss(p, f_s, agent.networks, season, replay_obs, agent.config)
        return keep_clip * m["clip_term"] + keep_dpg * m["dpg_term"]

    total = jax.grad(head_loss)(params["actor"], 1.0, 1.0)
    dpg = jax.grad(head_loss)(params["actor"], 0.0, 1.0)
    norm = lambda tree: jnp.sqrt(sum(jnp.sum(x**2) for x in jax.tree.leaves(tree)))  # noqa: E731
    _, metrics = ipg_policy_loss(params, f_s, agent.networks, season, replay_obs, agent.config)
    np.testing.assert_allclose(metrics["dpg_grad_share"], norm(dpg) / norm(total), rtol=1e-4)
    assert 0.0 < float(metrics["dpg_grad_share"]) < 1.0


def test_sparse_metrics_average_where_defined_and_a_nan_loss_stays():
    class State:
        step = jnp.zeros((), jnp.int32)

        def replace(self, step):
            return self

    metrics = {"critic/q_gap": jnp.array([1.0, jnp.nan, 3.0]),
               "critic/loss": jnp.array([1.0, jnp.nan, 3.0])}  # fmt: skip
    _, means = finish_season(State(), metrics, sparse=("critic/q_gap",))
    np.testing.assert_allclose(means["critic/q_gap"], 2.0)
    assert np.isnan(means["critic/loss"])
    _, none = finish_season(State(), {"critic/q_gap": jnp.full(2, jnp.nan)}, ("critic/q_gap",))
    assert np.isnan(none["critic/q_gap"])


def test_an_update_reports_the_diagnostics():
    agent = make_agent()
    _, metrics = jax.jit(agent.update)(
        agent.init(jax.random.key(0)), make_batch(), jax.random.key(0)
    )
    for name in ("actor/clip_term", "actor/dpg_term", "actor/dpg_grad_share", "critic/q_gap"):
        assert name in agent.metric_names and np.isfinite(metrics[name]), name


def test_only_the_training_envs_mark_first_observations():
    """The preset's missing /255 is the training loop's (validation scales every frame)."""
    from jaxvis.envs.vector import make_env
    from jaxvis.training.config import build_run_config
    from jaxvis.training.loop import env_wrappers

    config = build_run_config({"algo": "ppo", "env": "reach", "preset": "original"})
    for training, mark in ((True, 255), (False, 0)):
        env = make_env(config.env, None, env_wrappers(config, training))
        obs, _ = env.reset(seed=0)
        assert obs.shape[-1] == 4 and int(obs[..., -1].max()) == mark
        obs, *_ = env.step(np.zeros(2, np.float32))
        assert int(obs[..., -1].max()) == 0
        env.close()
    plain = build_run_config({"algo": "ppo", "env": "reach"})
    assert make_env(plain.env, None, env_wrappers(plain, True)).reset(seed=0)[0].shape[-1] == 3
