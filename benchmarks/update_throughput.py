"""Update throughput per algorithm on the Kuka feature net: 1 seed, 5 seeds vmapped, 5 seeds on
the sequential path, and 5 separate per-seed calls, side by side in one run.

One "update" is what the host calls once per schedule tick: SAC's ``update_many`` over
``--sac-steps`` replay batches of 128 (the original does 20 gradient steps), and for PPO and
IPG one season of 1024 steps with ``--epochs`` epochs of 8 minibatches (20 in the SPEC).
Fewer steps and epochs keep the run short and scale every row of an algorithm alike.

    python benchmarks/update_throughput.py --reps 1     # about 8 min on 2 cores
    python benchmarks/update_throughput.py --sac-steps 20 --epochs 20 --reps 3   # full size
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import gymnasium
import jax
import numpy as np

from jaxvis.agents import IPGBatch, IPGConfig, PPOConfig, SACConfig, make_ipg, make_ppo, make_sac
from jaxvis.training.seeds import over_seeds, resolve_seed_path, seed_slice
from jaxvis.types import Transition

OBS = gymnasium.spaces.Box(0, 255, (48, 48, 3), np.uint8)
ACTION = gymnasium.spaces.Box(-1.0, 1.0, (3,), np.float32)
SEASON, BATCH, SEEDS = 1024, 128, 5


def transitions(rng: np.random.Generator, lead: tuple[int, ...]) -> Transition:
    return Transition(
        obs=rng.integers(0, 256, (*lead, *OBS.shape), dtype=np.uint8),
        action=rng.uniform(-1, 1, (*lead, 3)).astype(np.float32),
        reward=(rng.random(lead) < 0.4).astype(np.float32),
        next_obs=rng.integers(0, 256, (*lead, *OBS.shape), dtype=np.uint8),
        terminated=rng.random(lead) < 0.12,
        truncated=np.zeros(lead, bool),
    )


def build(
    algo: str, epochs: int, sac_steps: int, rng: np.random.Generator
) -> tuple[Callable, Callable, object]:
    """(init, update, one seed's batch) for ``algo`` with the default (paper) network."""
    if algo == "sac":
        agent = make_sac(SACConfig(), OBS, ACTION)
        return agent.init, agent.update_many, transitions(rng, (sac_steps, BATCH))
    rollout = transitions(rng, (SEASON, 1))
    if algo == "ppo":
        agent = make_ppo(PPOConfig(num_epochs=epochs), OBS, ACTION)
        return agent.init, agent.update, rollout
    agent = make_ipg(IPGConfig(num_epochs=epochs), OBS, ACTION)
    batch = IPGBatch(rollout=rollout, replay=transitions(rng, (epochs, BATCH)))
    return agent.init, agent.update, batch


def timed(call: Callable, reps: int) -> float:
    """Median seconds of ``call()`` (blocked until ready) after one warm-up call."""
    jax.block_until_ready(call())
    times = []
    for _ in range(reps):
        start = time.perf_counter()
        jax.block_until_ready(call())
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def measure(algo: str, epochs: int, sac_steps: int, reps: int) -> dict[str, float]:
    rng = np.random.default_rng(0)
    init, update, batch = build(algo, epochs, sac_steps, rng)
    keys = jax.random.split(jax.random.key(0), SEEDS)
    stacked_batch = jax.tree.map(lambda x: np.stack([x] * SEEDS), batch)
    states = jax.vmap(init)(keys)
    single = jax.jit(update)
    per_seed = [(seed_slice(states, i), keys[i]) for i in range(SEEDS)]
    paths = {path: over_seeds(update, path) for path in ("vmap", "sequential")}
    return {
        "1 seed": timed(lambda: single(per_seed[0][0], batch, keys[0]), reps),
        "5 separate calls": timed(lambda: [single(s, batch, k) for s, k in per_seed], reps),
        "5 seeds sequential": timed(lambda: paths["sequential"](states, stacked_batch, keys), reps),
        "5 seeds vmap": timed(lambda: paths["vmap"](states, stacked_batch, keys), reps),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", nargs="+", default=["sac", "ppo", "ipg"])
    parser.add_argument("--epochs", type=int, default=1, help="PPO/IPG epochs per season")
    parser.add_argument("--sac-steps", type=int, default=5, help="SAC gradient steps per call")
    parser.add_argument("--reps", type=int, default=2)
    args = parser.parse_args()
    default = resolve_seed_path("auto")
    print(f"jax {jax.__version__}, backend {jax.default_backend()}, devices {jax.devices()}; "
          f"default seed path here: {default}\n")  # fmt: skip
    print("| algo | 1 seed (s) | 5 separate (s) | 5 sequential (s) | 5 vmap (s) | "
          "vmap / separate | sequential / separate | default / separate |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for algo in args.algos:
        t = measure(algo, args.epochs, args.sac_steps, args.reps)
        separate = t["5 separate calls"]
        chosen = t[f"5 seeds {default}"]
        print(f"| {algo} | {t['1 seed']:.2f} | {separate:.2f} | {t['5 seeds sequential']:.2f} | "
              f"{t['5 seeds vmap']:.2f} | {t['5 seeds vmap'] / separate:.2f} | "
              f"{t['5 seeds sequential'] / separate:.2f} | {chosen / separate:.2f} |",
              flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
