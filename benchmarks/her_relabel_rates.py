"""How often HER's relabelled copies count as reached, by distance and threshold, on a run's
replay buffer: pixels and features with the absolute threshold (the paper's h), features with
the median-scaled one (``jaxvis.replay.her``), under the untrained torso and the torso of the
run's latest checkpoint.

    python benchmarks/her_relabel_rates.py RUN_DIR [--thresholds 0.3] [--median 0.1 0.2 0.3]

The run must be an IPG or SAC run with HER (any strategy; its strategy and k are used) whose
checkpoints are still on disk. Seed 0's buffer is sampled; every row averages ``--batches``
HER batches of the agent's replay batch size.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import jax
import numpy as np

from jaxvis.replay.her import relabel_reward_rate
from jaxvis.training.config import read_config
from jaxvis.training.learners import sample_batches
from jaxvis.training.loop import Trainer
from jaxvis.training.seeds import seed_slice


def rate(trainer: Trainer, learner, params, her, batches: int) -> float:
    """Mean fraction of relabelled copies rewarded over ``batches`` HER batches of seed 0."""
    agent = trainer.agent
    size = getattr(agent.config, "replay_batch_size", getattr(agent.config, "batch_size", 128))
    sample = jax.jit(
        lambda key: sample_batches(
            her, agent.networks, learner.buffer, learner.success, params, key, batches, size
        )
    )
    return float(np.mean(relabel_reward_rate(sample(jax.random.key(0)).reward, her.k)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument(
        "--thresholds",
        type=float,
        nargs="+",
        default=[0.3],
        help="absolute h for pixels and features (default: the paper's 0.3)",
    )
    parser.add_argument(
        "--median",
        type=float,
        nargs="+",
        default=[0.1, 0.2, 0.3, 0.5],
        help="median-scaled h for features",
    )
    parser.add_argument("--batches", type=int, default=20)
    args = parser.parse_args()
    config = read_config(args.run_dir)
    if config.her is None:
        parser.error(f"{args.run_dir} is not a HER run (her='none')")
    trainer = Trainer(config, args.run_dir)
    try:
        state = seed_slice(trainer.restore(), 0)
        fresh = seed_slice(trainer.initial_state(), 0).agent.params
        season = trainer.counters.season
        rows = [(False, "absolute", h) for h in args.thresholds]
        rows += [(True, "absolute", h) for h in args.thresholds]
        rows += [(True, "median", h) for h in args.median]
        print(f"{config.algo} her={config.her_name} on {config.env}, buffer after season "
              f"{season} (seed 0); fraction of relabelled copies rewarded")  # fmt: skip
        print(
            "| distance | threshold | untrained torso | torso after season "
            f"{season} |\n|---|---|---|---|"
        )
        for feature, scale, h in rows:
            her = dataclasses.replace(trainer.her, feature_distance=feature, threshold=h,
                                    threshold_scale=scale)  # fmt: skip
            rates = [rate(trainer, state, p, her, args.batches)
                     for p in (fresh, state.agent.params)]  # fmt: skip
            name = "features" if feature else "pixels"
            print(f"| {name} | {h} ({scale}) | {rates[0]:.3f} | {rates[1]:.3f} |")
    finally:
        trainer.close()


if __name__ == "__main__":
    main()
