"""Update throughput per algorithm on the Kuka feature net: 1 seed, 5 seeds vmapped, 5 seeds on
the sequential path, and 5 separate per-seed calls, side by side in one run.

One "update" is what the host calls once per schedule tick: for SAC the trainer's burst
(``SACLearner.burst``: ``--sac-steps`` gradient steps, each on a replay batch of 128 sampled
from a buffer of one season; the original does 20 steps), and for PPO and IPG one season of
1024 steps with ``--epochs`` epochs of 8 minibatches (20 in the paper's protocol,
docs/protocol.md §7). Fewer steps and epochs keep the run short and scale every row of an
algorithm alike. PPO and IPG go through ``jaxvis.training.updates.make_update`` with
``--loop`` (default ``auto``: the host-driven epoch loop on the CPU, one scanned call
elsewhere); SAC's burst is always a host loop of jitted steps. The 5 separate calls and the
sequential path are timed in alternation; "paired" is the median of their per-rep ratios.

    python benchmarks/update_throughput.py --reps 1     # a few minutes on 2 cores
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

from jaxvis.agents import IPGBatch, IPGConfig, PPOConfig, SACConfig, make_ipg, make_ppo
from jaxvis.training.build import build_run
from jaxvis.training.config import RunConfig
from jaxvis.training.learners import store_rows
from jaxvis.training.seeds import resolve_seed_path
from jaxvis.training.updates import UPDATE_LOOPS, make_update, resolve_update_loop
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


def build(algo: str, epochs: int, rng: np.random.Generator):
    """(agent, one seed's batch) of PPO or IPG with the default (paper) network."""
    rollout = transitions(rng, (SEASON, 1))
    if algo == "ppo":
        return make_ppo(PPOConfig(num_epochs=epochs), OBS, ACTION), rollout
    batch = IPGBatch(rollout=rollout, replay=transitions(rng, (epochs, BATCH)))
    return make_ipg(IPGConfig(num_epochs=epochs), OBS, ACTION), batch


def timed(call: Callable, reps: int) -> float:
    """Median seconds of ``call()`` (blocked until ready) after one warm-up call."""
    jax.block_until_ready(call())
    times = []
    for _ in range(reps):
        start = time.perf_counter()
        jax.block_until_ready(call())
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def timed_pair(first: Callable, second: Callable, reps: int) -> tuple[float, float, float]:
    """Medians of ``first`` and ``second`` timed in alternation (the order swapped every rep,
    so machine drift hits both alike), and the median of the per-rep ratios second/first."""
    jax.block_until_ready((first(), second()))
    times: list[tuple[float, float]] = []
    for rep in range(reps):
        pair = {}
        for name, call in ((0, first), (1, second))[:: 1 if rep % 2 == 0 else -1]:
            start = time.perf_counter()
            jax.block_until_ready(call())
            pair[name] = time.perf_counter() - start
        times.append((pair[0], pair[1]))
    firsts, seconds = zip(*times, strict=True)
    ratio = statistics.median(b / a for a, b in times)
    return statistics.median(firsts), statistics.median(seconds), ratio


def sac_burst(seeds: int, seed_path: str, steps: int) -> Callable:
    """The trainer's SAC burst of ``steps`` gradient steps for ``seeds`` seeds (built as a
    run builds it, ``jaxvis.training.build``), on buffers holding one season each."""
    agent_config = SACConfig(batch_size=BATCH, replay_capacity=SEASON)
    config = RunConfig(algo="sac", agent=agent_config, seeds=seeds, seed_path=seed_path,
                       season_steps=SEASON)  # fmt: skip
    run = build_run(config, OBS, ACTION)
    rows = transitions(np.random.default_rng(0), (seeds, SEASON, 1))
    state = store_rows(run.initial_state(), rows, None)
    owed = np.full(seeds, steps)
    return lambda: run.learner.burst(state, owed)


def measure_sac(steps: int, reps: int, vmap_reps: int) -> dict[str, float]:
    """The rows of :func:`measure` for SAC's burst."""
    one = [sac_burst(1, "sequential", steps) for _ in range(SEEDS)]
    sequential = sac_burst(SEEDS, "sequential", steps)
    separate, sequential_s, ratio = timed_pair(lambda: [burst() for burst in one], sequential, reps)
    return {
        "1 seed": timed(one[0], reps),
        "5 separate calls": separate,
        "5 seeds sequential": sequential_s,
        "paired sequential / separate": ratio,
        "5 seeds vmap": timed(sac_burst(SEEDS, "vmap", steps), vmap_reps),
    }


def measure(
    algo: str, epochs: int, sac_steps: int, reps: int, vmap_reps: int, loop: str
) -> dict[str, float]:
    if algo == "sac":
        return measure_sac(sac_steps, reps, vmap_reps)
    rng = np.random.default_rng(0)
    agent, batch = build(algo, epochs, rng)
    keys = jax.random.split(jax.random.key(0), SEEDS)
    stacked_batch = jax.tree.map(lambda x: np.stack([x] * SEEDS), batch)
    states = jax.vmap(agent.init)(keys)
    one = make_update(agent, "sequential", loop)  # one seed as a stacked axis of 1
    per_seed = [(jax.tree.map(lambda x, i=i: x[i : i + 1], states), keys[i : i + 1])
                for i in range(SEEDS)]  # fmt: skip
    one_batch = jax.tree.map(lambda x: x[None], batch)
    paths = {path: make_update(agent, path, loop) for path in ("vmap", "sequential")}
    separate, sequential, ratio = timed_pair(
        lambda: [one(s, one_batch, k) for s, k in per_seed],
        lambda: paths["sequential"](states, stacked_batch, keys),
        reps,
    )
    return {
        "1 seed": timed(lambda: one(per_seed[0][0], one_batch, per_seed[0][1]), reps),
        "5 separate calls": separate,
        "5 seeds sequential": sequential,
        "paired sequential / separate": ratio,
        "5 seeds vmap": timed(lambda: paths["vmap"](states, stacked_batch, keys), vmap_reps),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", nargs="+", default=["sac", "ppo", "ipg"])
    parser.add_argument("--epochs", type=int, default=1, help="PPO/IPG epochs per season")
    parser.add_argument("--sac-steps", type=int, default=5, help="SAC gradient steps per call")
    parser.add_argument("--reps", type=int, default=2, help="timed calls per row")
    parser.add_argument("--vmap-reps", type=int, default=1, help="timed vmap calls (slow)")
    parser.add_argument("--loop", default="auto", choices=UPDATE_LOOPS)
    args = parser.parse_args()
    default = resolve_seed_path("auto")
    print(f"jax {jax.__version__}, backend {jax.default_backend()}, devices {jax.devices()}; "
          f"default seed path here: {default}, update loop: "
          f"{resolve_update_loop(args.loop)}\n")  # fmt: skip
    print("| algo | 1 seed (s) | 5 separate (s) | 5 sequential (s) | 5 vmap (s) | "
          "vmap / separate | sequential / separate | paired | default / separate |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|")
    for algo in args.algos:
        t = measure(algo, args.epochs, args.sac_steps, args.reps, args.vmap_reps, args.loop)
        separate, paired = t["5 separate calls"], t["paired sequential / separate"]
        chosen = paired if default == "sequential" else t["5 seeds vmap"] / separate
        print(f"| {algo} | {t['1 seed']:.2f} | {separate:.2f} | {t['5 seeds sequential']:.2f} | "
              f"{t['5 seeds vmap']:.2f} | {t['5 seeds vmap'] / separate:.2f} | "
              f"{t['5 seeds sequential'] / separate:.2f} | {paired:.2f} | {chosen:.2f} |",
              flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
