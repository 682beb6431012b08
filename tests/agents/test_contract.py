"""The contract every agent keeps, for every feature net: [sac, ppo, ipg] x [plain, attention,
stack + LSTM, goal-conditioned, state vectors] (optax ``test_scalers`` style).

Small widths and 16x16 images keep the 15 combinations cheap; the maths is the same as at full
size.
"""

from __future__ import annotations

import chex
import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvis.agents.ipg import IPGConfig, make_ipg
from jaxvis.agents.ipg.agent import IPGBatch
from jaxvis.agents.ppo import PPOConfig, make_ppo
from jaxvis.agents.sac import SACConfig, make_sac
from jaxvis.networks import NetworkConfig
from jaxvis.training.seeds import over_seeds
from jaxvis.training.updates import make_update, resolve_update_loop
from jaxvis.types import Transition

SMALL = {
    "conv_filters": (4, 4, 4),
    "torso_hidden": (16, 16, 16),
    "actor_hidden": (16,),
    "q_state_hidden": (8,),
    "q_action_hidden": (8,),
    "q_hidden": (16,),
    "value_hidden": (16,),
}
FEATURE_NETS = {
    "plain": {},
    "attention": {"attention": "luong", "arch": 1},
    "stack+lstm": {"frame_stack": 3, "use_lstm": True, "lstm_units": 4},
    # HER's goal-conditioned agents take (state, goal) pairs (jaxvis.networks.goal).
    "goal": {"goal_conditioned": True},
    # State-vector observations through the MLP torso (gymnasium control tasks).
    "vector": {"torso": "mlp", "vector_hidden": (16, 16)},
}
T, E, B, EPOCHS = 8, 4, 16, 2  # season of 32 steps in 2 minibatches of 16
ACTION_SPACE = gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)


def obs_space(net: str) -> gymnasium.spaces.Box:
    if net == "vector":
        return gymnasium.spaces.Box(-5.0, 5.0, (5,), np.float32)
    shape = (3, 16, 16, 3) if FEATURE_NETS[net].get("frame_stack") else (16, 16, 3)
    if FEATURE_NETS[net].get("goal_conditioned"):
        shape = (2, *shape)
    return gymnasium.spaces.Box(0, 255, shape, np.uint8)


def make_agent(algo: str, net: str):
    """``algo`` is sac, ppo or ipg; ``ppo+joint``/``ipg+joint`` take the joint minibatch step."""
    algo, _, variant = algo.partition("+")
    joint = {"joint_step": variant == "joint"}
    fields = {**SMALL, **FEATURE_NETS[net]}
    if algo == "sac":
        network = NetworkConfig(**fields, heads=("actor", "critic"), policy="tanh_gaussian")
        config = SACConfig(network=network, batch_size=B, warmup_steps=B)
        return make_sac(config, obs_space(net), ACTION_SPACE)
    if algo == "ppo":
        network = NetworkConfig(**fields, heads=("actor", "baseline"))
        config = PPOConfig(network=network, num_epochs=EPOCHS, num_minibatches=2, **joint)
        return make_ppo(config, obs_space(net), ACTION_SPACE)
    network = NetworkConfig(**fields, heads=("actor", "critic", "baseline"), num_q=1)
    config = IPGConfig(network=network, num_epochs=EPOCHS, num_minibatches=2,
                       replay_batch_size=B, **joint)  # fmt: skip
    return make_ipg(config, obs_space(net), ACTION_SPACE)


def observations(rng: np.random.Generator, lead: tuple[int, ...], net: str) -> np.ndarray:
    """Random images (uint8), or float32 vectors for the MLP torso."""
    shape = (*lead, *obs_space(net).shape)
    if net == "vector":
        return rng.normal(size=shape).astype(np.float32)
    return rng.integers(0, 256, shape, dtype=np.uint8)


def transitions(seed: int, lead: tuple[int, ...], net: str, terminal: bool = False) -> Transition:
    """Random transitions with leading axes ``lead``; some terminate, some truncate (all
    terminate with ``terminal``, which makes every value target the reward itself)."""
    rng = np.random.default_rng(seed)
    flags = np.zeros((2, *lead)) if terminal else rng.random((2, *lead))
    return Transition(
        obs=observations(rng, lead, net),
        action=rng.uniform(-1, 1, (*lead, 2)).astype(np.float32),
        reward=(rng.random(lead) < 0.3).astype(np.float32),
        next_obs=observations(rng, lead, net),
        terminated=flags[0] < 0.1,
        truncated=(flags[0] >= 0.1) & (flags[1] < 0.1),
    )


def make_batch(algo: str, net: str, seed: int = 0, terminal: bool = False):
    algo = algo.partition("+")[0]
    if algo == "sac":
        return transitions(seed, (B,), net, terminal)
    rollout = transitions(seed, (T, E), net, terminal)
    if algo == "ppo":
        return rollout
    return IPGBatch(rollout=rollout, replay=transitions(seed + 1, (EPOCHS, B), net, terminal))


CASES = [(algo, net) for algo in ("sac", "ppo", "ipg") for net in FEATURE_NETS]
CASES += [(f"{algo}+joint", net) for algo in ("ppo", "ipg") for net in ("plain", "goal")]


@pytest.fixture(scope="module", params=CASES, ids=["-".join(case) for case in CASES])
def case(request):
    algo, net = request.param
    agent = make_agent(algo, net)
    return algo, net, agent, agent.init(jax.random.key(0)), make_batch(algo, net)


def test_update_traces_once_and_keeps_structure(case):
    _, _, agent, state, batch = case
    traces = []

    def counted(*args):
        traces.append(1)  # runs only while tracing
        return agent.update(*args)

    update = jax.jit(counted)
    new = state
    for i in range(3):
        new, metrics = update(new, batch, jax.random.key(i))
    assert len(traces) == 1
    chex.assert_trees_all_equal_shapes_and_dtypes(new, state)
    assert jax.tree.structure(new) == jax.tree.structure(state)
    assert all(bool(jnp.all(jnp.isfinite(leaf))) for leaf in jax.tree.leaves(new)
               if jnp.issubdtype(leaf.dtype, jnp.floating))  # fmt: skip
    assert metrics and all(np.isfinite(float(v)) for v in metrics.values())
    # The metric columns of metrics.csv are the agent's metric_names (training.loop).
    assert tuple(sorted(metrics)) == tuple(sorted(agent.metric_names))


def test_same_key_same_result_other_key_differs(case):
    _, _, agent, state, batch = case
    update = jax.jit(agent.update)
    a, _ = update(state, batch, jax.random.key(7))
    b, _ = update(state, batch, jax.random.key(7))
    c, _ = update(state, batch, jax.random.key(8))
    chex.assert_trees_all_equal(a, b)
    differs = jax.tree.leaves(jax.tree.map(lambda x, y: bool(jnp.any(x != y)), a, c))
    assert any(differs)


def test_act_gives_bounded_actions(case):
    _, net, agent, state, _ = case
    obs = transitions(3, (5,), net).obs
    for deterministic in (False, True):
        action, _ = jax.jit(agent.act, static_argnames="deterministic")(
            state, obs, jax.random.key(1), deterministic=deterministic
        )
        assert action.shape == (5, 2) and bool(jnp.all(jnp.abs(action) <= 1.0))


SEED_NETS = ("plain", "attention", "stack+lstm")  # the matrix
SEED_CASES = [(algo, net) for algo in ("sac", "ppo", "ipg") for net in SEED_NETS]


@pytest.mark.parametrize(("algo", "net"), SEED_CASES, ids=["-".join(c) for c in SEED_CASES])
def test_three_seeds_in_one_call_equal_separate_runs(algo, net):
    """Both seed paths against the same three separate runs. The seed axis is added outside
    the agent, so the issue's nets stand for the goal and vector ones too."""
    agent = make_agent(algo, net)
    keys = jax.random.split(jax.random.key(3), 3)
    batches = [make_batch(algo, net, seed=10 * i) for i in range(3)]
    stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *batches)
    update = jax.jit(agent.update)
    alone = [update(agent.init(keys[i]), batches[i], keys[i]) for i in range(3)]
    for path in ("vmap", "sequential"):
        states = over_seeds(agent.init, path)(keys)
        together, metrics = over_seeds(agent.update, path)(states, stacked, keys)
        for i, (alone_state, alone_metrics) in enumerate(alone):
            chex.assert_trees_all_close(jax.tree.map(lambda x, i=i: x[i], together), alone_state,
                                        rtol=2e-4, atol=2e-5)  # fmt: skip
            for name, value in alone_metrics.items():
                np.testing.assert_allclose(metrics[name][i], value, rtol=2e-3, atol=1e-5,
                                           err_msg=f"{path} {name}")  # fmt: skip


LOSS_NAME = {"sac": "critic/loss", "ppo": "baseline/loss", "ipg": "baseline/loss"}


def test_value_loss_falls_on_a_fixed_batch(case):
    """On terminal transitions every value target is the reward, a fixed regression target
    (bootstrapped targets move with the net and need not fall on random data)."""
    algo, net, agent, state, _ = case
    batch = make_batch(algo, net, seed=5, terminal=True)
    update = jax.jit(agent.update)
    losses = []
    for i in range(8):
        state, metrics = update(state, batch, jax.random.key(i))
        losses.append(float(metrics[LOSS_NAME[algo.partition("+")[0]]]))
    assert np.mean(losses[-3:]) < losses[0], losses


@pytest.mark.parametrize("loop", ["host", "minibatch"])
@pytest.mark.parametrize("path", ["vmap", "sequential"])
@pytest.mark.parametrize("algo", ["ppo", "ipg"])
def test_host_driven_epochs_equal_the_scanned_update(algo, path, loop):
    """``make_update(loop='host')`` (jitted prepare, unrolled epochs looped in Python, finish)
    and ``loop='minibatch'`` (each epoch's minibatch steps and end as host-driven calls too)
    give the scanned ``update``'s states and metrics, for 2 seeds on either seed path. The
    stages are per agent, not per feature net, so the plain net stands for all."""
    net = "plain"
    agent = make_agent(algo, net)
    keys = jax.random.split(jax.random.key(4), 2)
    batches = [make_batch(algo, net, seed=10 * i + 1) for i in range(2)]
    stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *batches)
    states = over_seeds(agent.init, path)(keys)
    scanned, scanned_metrics = make_update(agent, path, loop="scan")(states, stacked, keys)
    hosted, hosted_metrics = make_update(agent, path, loop=loop)(states, stacked, keys)
    chex.assert_trees_all_close(hosted, scanned, rtol=2e-4, atol=2e-5)
    chex.assert_trees_all_close(hosted_metrics, scanned_metrics, rtol=2e-3, atol=1e-5)


def test_auto_update_loop_drives_minibatches_from_the_host_for_stacked_frames():
    """On the CPU a stacked-frame torso gets host-driven minibatches (its unrolled epoch
    compiles for minutes), any other the host loop; off the CPU the scan."""
    assert resolve_update_loop("auto", "cpu", frame_stack=7) == "minibatch"
    assert resolve_update_loop("auto", "cpu", frame_stack=1) == "host"
    assert resolve_update_loop("auto", "gpu", frame_stack=7) == "scan"
    assert resolve_update_loop("host", "cpu", frame_stack=7) == "host"
    with pytest.raises(ValueError, match="update_loop='while' is not allowed"):
        resolve_update_loop("while")
