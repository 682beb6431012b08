"""IPG on the ImageReach probe task with different target-network keep-fractions: the IPG
learning test's settings (tests/agents/test_ipg.py: 32 envs x 16 steps a season, 100 seasons,
4 epochs and so 4 critic steps a season), scored deterministically over 200 episodes of the
default task (uniform random actions: 0.095). The measurement behind IPGConfig.target_keep.

    python benchmarks/ipg_target_lag.py --keeps 0.995 0.78 0 --seeds 0 1

At 4 critic steps a season, keep 0.78 is a one-season lag (0.78 ** 4 = 0.37 left), 0.995
about 50 seasons. Each run takes about a minute on 2 cores.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import jax

from jaxvis.agents import make_ipg
from jaxvis.agents.ipg.agent import IPGBatch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "agents"))
import test_ipg as ipg_test  # noqa: E402  (the learning test's sizes and replay helpers)
from probe import (  # noqa: E402
    TRAIN_STEP_SIZE,
    Collector,
    make_reach_env,
    reach_ipg_config,
    success_rate,
)


def train_and_score(keep: float, seed: int) -> tuple[float, float]:
    """(success rate, seconds) of one learning-test run with ``target_keep=keep``."""
    env = make_reach_env(ipg_test.REACH_ENVS, {"step_size": TRAIN_STEP_SIZE})
    config = reach_ipg_config(ipg_test.REACH_ENVS, ipg_test.REACH_STEPS, ipg_test.REACH_EPOCHS,
                              ipg_test.REACH_REPLAY)  # fmt: skip
    agent = make_ipg(dataclasses.replace(config, target_keep=keep), env.single_observation_space,
                     env.single_action_space)  # fmt: skip
    key, init_key = jax.random.split(jax.random.key(seed))
    state = agent.init(init_key)
    collector, update = Collector(env, agent.act, seed=seed), jax.jit(agent.update)
    buffer = add_season = sample_epochs = None
    start = time.perf_counter()
    for _ in range(ipg_test.REACH_SEASONS):
        rollout, key = collector.collect(state, key, ipg_test.REACH_STEPS)
        if buffer is None:
            example = jax.tree.map(lambda x: x[0, 0], rollout)
            buffer, add_season, sample_epochs = ipg_test.replay_functions(example)
        buffer = add_season(buffer, rollout)
        key, sample_key, update_key = jax.random.split(key, 3)
        state, _ = update(state, IPGBatch(rollout, sample_epochs(buffer, sample_key)), update_key)
    env.close()
    rate = success_rate(agent, state, episodes=ipg_test.IPG_REACH_EPISODES)
    return rate, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--keeps", type=float, nargs="+", default=[0.995, 0.78, 0.0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    args = parser.parse_args()
    print("| target_keep | seed | success | seconds |\n|---|---|---|---|")
    for seed in args.seeds:
        for keep in args.keeps:
            rate, seconds = train_and_score(keep, seed)
            print(f"| {keep} | {seed} | {rate:.3f} | {seconds:.0f} |", flush=True)


if __name__ == "__main__":
    main()
