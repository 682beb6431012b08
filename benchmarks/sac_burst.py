"""Where a SAC update burst's time goes on Kuka-shaped data, host shell included: the agent's
update alone on a fixed batch, the learner's gradient step (keys, replay sample, update,
metric sums) and the burst as the season loop runs it (the rows since the last burst into the
buffer, then ``gradient_steps`` steps and one host sync), each timed to completion; and the
rows stored with a number of rows not stored before, as every ready-first segment leaves.

    python benchmarks/sac_burst.py                  # 1 seed, a full 20000-slot buffer
    python benchmarks/sac_burst.py --rows 150 --reps 5
"""

from __future__ import annotations

import argparse
import platform

import gymnasium
import jax
import numpy as np
from update_throughput import timed

from jaxvis.training.build import build_run
from jaxvis.training.config import build_run_config
from jaxvis.training.learners import _add_metrics, add_rows, store_seed_rows
from jaxvis.types import Transition

OBS = gymnasium.spaces.Box(0, 255, (48, 48, 3), np.uint8)
ACTION = gymnasium.spaces.Box(-1.0, 1.0, (3,), np.float32)


def random_rows(rng: np.random.Generator, steps: int, envs: int) -> Transition:
    """Host rows ``[T, E]`` of Kuka-shaped transitions (episodes of 8 steps)."""
    obs = rng.integers(0, 256, (steps, envs, *OBS.shape), np.uint8)
    nxt = rng.integers(0, 256, (steps, envs, *OBS.shape), np.uint8)
    ends = (np.arange(steps) % 8 == 7)[:, None].repeat(envs, 1)
    return Transition(obs, rng.uniform(-1, 1, (steps, envs, 3)).astype(np.float32),
                      (rng.random((steps, envs)) < 0.4).astype(np.float32) * ends, nxt,
                      ends, np.zeros((steps, envs), bool))  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, default=2, help="buffer streams (envs per seed)")
    parser.add_argument("--rows", type=int, default=75, help="steps per env between bursts")
    parser.add_argument("--reps", type=int, default=5)
    args = parser.parse_args()
    config = build_run_config({"algo": "sac", "env": "kuka", "envs_per_seed": args.envs,
                               "season_steps": 1024})  # fmt: skip
    run = build_run(config, OBS, ACTION)
    learner, sac = run.initial_state(), run.learner
    rng = np.random.default_rng(0)
    fill = 20000 // args.envs
    for _ in range(0, fill, 1000):  # fill the buffer in chunks (host memory)
        learner = store_seed_rows(learner, [random_rows(rng, 1000, args.envs)], None)
    active = np.ones(1, bool)
    steps = config.agent.gradient_steps

    batches = sac.sample(learner.buffer, learner.success, learner.agent.params, learner.key)
    batch = jax.tree.map(lambda x: x[:, 0], batches)
    update = timed(lambda: sac.update(learner.agent, batch, learner.key), args.reps)
    sample = timed(lambda: sac.sample(learner.buffer, learner.success, learner.agent.params,
                                      learner.key), args.reps)  # fmt: skip
    step = timed(lambda: sac._gradient_step(learner, active)[0].agent, args.reps)
    rows = random_rows(rng, args.rows, args.envs)
    store = timed(lambda: store_seed_rows(learner, [rows], None).buffer, args.reps)
    # Ready-first segments leave a different number of rows each burst: each call here stores
    # a length not stored before (the warm-up call's included).
    fresh = iter([random_rows(rng, args.rows + 1 + i, args.envs) for i in range(args.reps + 1)])
    ragged = timed(lambda: store_seed_rows(learner, [next(fresh)], None).buffer, args.reps)
    # Baseline: the same in one scan over all rows, as before the time chunks.
    lengths = range(args.rows + args.reps + 2, args.rows + 2 * args.reps + 3)
    whole_fresh = iter([jax.tree.map(lambda x: x[None], random_rows(rng, n, args.envs))
                        for n in lengths])  # fmt: skip
    unchunked = timed(lambda: add_rows(learner.buffer, next(whole_fresh)), args.reps)

    def burst():
        state, sums = store_seed_rows(learner, [rows], None), {}
        for _ in range(steps):
            state, metrics = sac._gradient_step(state, active)
            sums = _add_metrics(sums, metrics, jax.numpy.asarray(active))
        jax.device_get(sums)
        return state.agent

    whole = timed(burst, args.reps)
    print(f"{platform.processor() or platform.machine()}, {jax.devices()[0].platform}, "
          f"{args.envs} buffer streams, {args.rows} rows per env per burst, batch "
          f"{config.agent.batch_size}, {steps} gradient steps per burst")  # fmt: skip
    print("| piece | ms |\n|---|---|")
    for name, seconds in (("agent.update (fixed batch)", update), ("replay sample", sample),
                          ("learner gradient step (keys, sample, update)", step),
                          ("rows into the buffer", store),
                          ("rows into the buffer, a new number of rows", ragged),
                          ("the same in one scan (before the time chunks)", unchunked),
                          (f"burst: rows + {steps} steps + sync", whole),
                          ("burst per gradient step", whole / steps)):  # fmt: skip
        print(f"| {name} | {1000 * seconds:.1f} |")


if __name__ == "__main__":
    main()
