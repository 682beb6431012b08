"""Where a PPO minibatch step's time goes on XLA:CPU: its pieces timed alone, each as one
jitted call on the same Kuka-shaped data (1 seed, the default network, minibatch 128 of a
1024-step season), beside the step itself, the unrolled epoch and the full season update.

The pieces nest: the torso's forward and backward is inside each loss gradient, the loss
gradient and one Adam step make a gradient step, and the default minibatch step is the
actor's gradient step then the baseline's (``joint_step``: one on the summed loss). What is
left of a step once its pieces are taken out is what neither the torso nor the optimiser
explains.

    python benchmarks/minibatch_profile.py               # about 2 minutes on 2 cores
    python benchmarks/minibatch_profile.py --reps 20
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import optax
from update_throughput import ACTION, BATCH, OBS, SEASON, timed, transitions

from jaxvis.agents import PPOConfig, make_ppo
from jaxvis.agents.base import gradient_step
from jaxvis.agents.onpolicy import baseline_loss
from jaxvis.agents.onpolicy.steps import _actor_loss_on_images, _joint_loss
from jaxvis.agents.ppo.agent import ppo_actor_loss
from jaxvis.training.updates import make_update


def actor_loss(agent, batch):
    """The PPO actor loss on ``batch`` from torso features: ``(params, f_s) -> (loss, aux)``."""
    return partial(ppo_actor_loss, networks=agent.networks, batch=batch, config=agent.config)


def actor_on_images(params, agent, batch):
    """The PPO actor loss from images (torso, heads, log-probs, surrogate)."""
    return _actor_loss_on_images(params, actor_loss(agent, batch), agent.networks, batch.obs)


def pieces(agent, joint_agent, state, joint_state, rollout, season, minibatch, idx, key):
    """name -> (call, gradient steps it covers) for one seed's PPO minibatch and season."""
    nets, params = agent.networks, state.params
    grads = jax.tree.map(jnp.ones_like, params)

    def torso_sum(p, obs):
        return jnp.sum(nets.features(p, obs))

    def adam(g, opt_state, p):
        updates, opt_state = agent.actor_optimizer.update(g, opt_state, p)
        return optax.apply_updates(p, updates), opt_state

    def actor_step(s, b):
        return gradient_step(actor_on_images, agent.actor_optimizer, s.params,
                             s.actor_opt_state, agent, b)  # fmt: skip

    def baseline_step(s, b):
        return gradient_step(baseline_loss, agent.baseline_optimizer, s.params,
                             s.baseline_opt_state, nets, b)  # fmt: skip

    def joint_loss(p, b):
        return _joint_loss(p, actor_loss(agent, b), nets, b, joint_agent.config.baseline_coef)

    jit, grad = jax.jit, partial(jax.value_and_grad, has_aux=True)
    f = {
        "gather": jit(lambda b, i: jax.tree.map(lambda x: x[i], b)),
        "forward": jit(nets.features),
        "torso": jit(jax.grad(torso_sum)),
        "actor": jit(grad(lambda p, b: actor_on_images(p, agent, b))),
        "baseline": jit(grad(lambda p, b: baseline_loss(p, nets, b))),
        "joint": jit(grad(joint_loss)),
        "adam": jit(adam),
        "actor_step": jit(actor_step),
        "baseline_step": jit(baseline_step),
        "step": jit(agent._minibatch_step),
        "joint_step": jit(joint_agent._minibatch_step),
        "epoch": jit(partial(agent.epoch, unroll=True)),
        "joint_epoch": jit(partial(joint_agent.epoch, unroll=True)),
        "prepare": jit(agent.prepare),
    }
    update = make_update(agent, "sequential", "auto")
    stacked = jax.tree.map(lambda x: x[None], (state, rollout, key))
    m = agent.config.num_minibatches
    per_season = m * agent.config.num_epochs
    return {
        "minibatch gather (128 of 1024 frames)": (lambda: f["gather"](season, idx), 1),
        "torso forward": (lambda: f["forward"](params, minibatch.obs), 1),
        "torso forward + backward": (lambda: f["torso"](params, minibatch.obs), 1),
        "actor loss, value and gradient": (lambda: f["actor"](params, minibatch), 1),
        "baseline loss, value and gradient": (lambda: f["baseline"](params, minibatch), 1),
        "joint loss, value and gradient": (lambda: f["joint"](params, minibatch), 1),
        "Adam step (multi_transform over all params)": (
            lambda: f["adam"](grads, state.actor_opt_state, params), 1),
        "actor gradient step": (lambda: f["actor_step"](state, minibatch), 1),
        "baseline gradient step": (lambda: f["baseline_step"](state, minibatch), 1),
        "minibatch step (actor then baseline)": (lambda: f["step"](state, minibatch), 1),
        "minibatch step (joint_step)": (lambda: f["joint_step"](joint_state, minibatch), 1),
        "epoch of 8, unrolled (actor then baseline)": (lambda: f["epoch"](state, season, key), m),
        "epoch of 8, unrolled (joint_step)": (
            lambda: f["joint_epoch"](joint_state, season, key), m),
        "season preparation (values, log-probs of 1024)": (
            lambda: f["prepare"](state, rollout, key), per_season),
        "season update, host loop (20 epochs)": (lambda: update(*stacked), per_season),
    }  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=10, help="timed calls per piece (median)")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    config = PPOConfig()
    agent = make_ppo(config, OBS, ACTION)
    joint_agent = make_ppo(dataclasses.replace(config, joint_step=True), OBS, ACTION)
    key = jax.random.key(0)
    state, joint_state = agent.init(key), joint_agent.init(key)
    rollout = transitions(rng, (SEASON, 1))
    keys = jax.random.split(jax.random.key(1), 2)
    season, _ = jax.jit(agent.prepare)(state, rollout, keys[0])
    idx = jnp.asarray(rng.permutation(SEASON)[:BATCH], jnp.int32)
    minibatch = jax.tree.map(lambda x: x[idx], season)
    table = pieces(agent, joint_agent, state, joint_state, rollout, season, minibatch, idx,
                   keys[1])  # fmt: skip
    print(f"jax {jax.__version__}, {jax.devices()[0].device_kind}, {platform.processor() or ''}"
          f" {jax.local_device_count()} device(s); median of {args.reps}")  # fmt: skip
    print("| piece | ms per call | gradient steps | ms per gradient step |")
    print("|---|---|---|---|")
    for name, (call, steps) in table.items():
        seconds = timed(call, args.reps if steps < 100 else max(1, args.reps // 5))
        print(f"| {name} | {1e3 * seconds:.1f} | {steps} | {1e3 * seconds / steps:.1f} |",
              flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
