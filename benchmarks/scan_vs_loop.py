"""XLA:CPU runs a CNN update inside a ``lax.scan`` (a while loop) far slower than the same steps
unrolled or called one by one. Measures PPO's 8 minibatch steps of one epoch on the Kuka net
four ways, side by side.

    python benchmarks/scan_vs_loop.py
"""

from __future__ import annotations

import time
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from update_throughput import ACTION, OBS, transitions

from jaxvis.agents import PPOConfig, make_ppo
from jaxvis.agents.onpolicy import make_season_batch, minibatch_indices, season_advantages
from jaxvis.agents.onpolicy.season import _take_step

MINIBATCHES, SIZE = 8, 128


def seconds(fn, *args, reps: int = 2) -> float:
    """Mean seconds per call after a warm-up (compile) call."""
    jax.block_until_ready(fn(*args))
    start = time.perf_counter()
    for _ in range(reps):
        jax.block_until_ready(fn(*args))
    return (time.perf_counter() - start) / reps


def main() -> None:
    agent = make_ppo(PPOConfig(num_epochs=1), OBS, ACTION)
    state = agent.init(jax.random.key(0))
    rollout = transitions(np.random.default_rng(0), (MINIBATCHES * SIZE, 1))
    cfg = agent.config
    adv, target = season_advantages(agent.networks, state.params, rollout, cfg.gamma,
                                    cfg.gae_lambda, False)  # fmt: skip
    batch = make_season_batch(agent.networks, state.params, rollout, adv, target, False)
    batch = jax.tree.map(jnp.asarray, batch)  # device arrays, so scan can index them
    step = jax.jit(agent._minibatch_step)
    take = partial(_take_step, agent._minibatch_step, batch)
    idx = minibatch_indices(jax.random.key(1), MINIBATCHES * SIZE, MINIBATCHES)

    def loop(s):
        for i in range(MINIBATCHES):
            s, _ = step(s, jax.tree.map(lambda x, i=i: x[i * SIZE : (i + 1) * SIZE], batch))
        return s

    rows = {
        "one jitted minibatch step": seconds(step, state, jax.tree.map(lambda x: x[:SIZE], batch)),
        "Python loop of 8 jitted steps": seconds(loop, state),
        "lax.scan of 8 steps, unroll=True": seconds(
            jax.jit(lambda s: jax.lax.scan(take, s, idx, unroll=True)), state
        ),
        "lax.scan of 8 steps (while loop)": seconds(
            jax.jit(lambda s: jax.lax.scan(take, s, idx)), state, reps=1
        ),
    }
    print(f"jax {jax.__version__}, backend {jax.default_backend()}\n")
    print("| PPO epoch on the Kuka net (8 x 128) | seconds |\n|---|---|")
    for name, value in rows.items():
        print(f"| {name} | {value:.2f} |")


if __name__ == "__main__":
    main()
