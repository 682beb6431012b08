"""Env demo: steps one of the jaxvis envs in a vector env and prints what happened.

Until the training CLI (``experiments/run.py``) lands, this is the README's "run" command:

    python experiments/env_demo.py                       # Kuka, straight-down grasps, 2 envs
    python experiments/env_demo.py --env racecar --policy random --episodes 4
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from jaxvis.envs.vector import make_vector_env

ALIASES = {
    "kuka": "jaxvis/KukaDiverseObject-v0",
    "kuka-test": "jaxvis/KukaDiverseObjectTest-v0",
    "racecar": "jaxvis/RacecarZED40-v0",
    "racecar-raw": "jaxvis/RacecarZED-v0",
    "reach": "jaxvis/ImageReach-v0",
}
POLICIES = ("down", "random")


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="kuka", help=f"one of {sorted(ALIASES)} or an env id")
    parser.add_argument(
        "--policy", default="down", help=f"one of {POLICIES}: zero or random actions"
    )
    parser.add_argument("--envs", type=int, default=2, help="sub-envs (one worker process each)")
    parser.add_argument("--episodes", type=int, default=6, help="episodes to finish in total")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.policy not in POLICIES:
        parser.error(f"--policy must be one of {POLICIES}, got {args.policy!r}")
    for name in ("envs", "episodes"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    env_id = ALIASES.get(args.env, args.env)
    import jaxvis.envs  # noqa: F401  (registers the ids)

    if env_id not in jaxvis.envs.ENV_IDS:
        choices = [*sorted(ALIASES), *jaxvis.envs.ENV_IDS]
        print(f"unknown --env {args.env!r}; choose from {choices}", file=sys.stderr)
        return 2
    env = make_vector_env(env_id, 1, args.envs)
    rng = np.random.default_rng(args.seed)
    obs, _ = env.reset(seed=args.seed)
    print(f"{env_id}: {args.envs} sub-envs, observations {obs.shape[1:]} {obs.dtype}, "
          f"actions {env.single_action_space.shape}, policy {args.policy!r}")  # fmt: skip
    returns, lengths = np.zeros(args.envs), np.zeros(args.envs, int)
    finished, steps, start = 0, 0, time.perf_counter()
    while finished < args.episodes:
        shape = (args.envs, *env.single_action_space.shape)
        action = np.zeros(shape) if args.policy == "down" else rng.uniform(-1, 1, shape)
        obs, reward, terminated, truncated, _ = env.step(action.astype(np.float32))
        returns, lengths, steps = returns + reward, lengths + 1, steps + args.envs
        for i in np.flatnonzero(terminated | truncated):
            end = "terminated" if terminated[i] else "truncated"
            print(f"  env {i}: episode return {returns[i]:8.2f}, {lengths[i]:3d} steps, {end}")
            returns[i], lengths[i], finished = 0.0, 0, finished + 1
    elapsed = time.perf_counter() - start
    print(
        f"{finished} episodes, {steps} env steps in {elapsed:.1f} s ({steps / elapsed:.2f} steps/s)"
    )
    env.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
