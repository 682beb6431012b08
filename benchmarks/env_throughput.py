"""Env throughput: our ports' speed-ups and the vector envs against the independent-process limit.

Prints Markdown tables (all rows measured in this one run, on this machine):
1. single env, same seeded work for both variants, interleaved episode by episode:
   Kuka straightforward vs fast reset, Racecar render every sub-step vs once per action;
2. vector envs with 1, 2, 4 and 8 sub-envs under random actions: gymnasium's lockstep
   AsyncVectorEnv and our EnvPool stepping ready-first, against N independent processes each
   stepping its own env (no lockstep: the ceiling on N cores);
3. pybullet's original envs as a baseline when they import (they need the retired ``gym``).

    python benchmarks/env_throughput.py                # full run (~15 min on 2 cores)
    python benchmarks/env_throughput.py --seconds 5 --episodes 4 --sizes 2   # quick look
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import platform
import time
from importlib.metadata import version

import gymnasium as gym
import numpy as np

import jaxvis  # noqa: F401  (registers the ids)
from jaxvis.envs.kuka import KukaDiverseObjectEnv
from jaxvis.envs.racecar import RacecarZEDEnv
from jaxvis.envs.vector import EnvPool, make_vector_env

KUKA, RACECAR40 = "jaxvis/KukaDiverseObject-v0", "jaxvis/RacecarZED40-v0"


def episode_timings(env: gym.Env, seed: int) -> tuple[float, float, int]:
    """(reset seconds, step seconds, steps) of one episode of seeded random actions."""
    rng = np.random.default_rng(seed)
    start = time.perf_counter()
    env.reset(seed=seed)
    reset_s = time.perf_counter() - start
    steps, start, done = 0, time.perf_counter(), False
    while not done:
        _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, env.action_space.shape))
        steps, done = steps + 1, terminated or truncated
    return reset_s, time.perf_counter() - start, steps


def compare_single(variants: dict[str, gym.Env], episodes: int) -> list[dict]:
    """Runs the same seeded episodes on every variant, alternating, and sums the times."""
    totals = {name: np.zeros(3) for name in variants}
    for seed in range(episodes):
        for name, env in variants.items():
            totals[name] += episode_timings(env, 1000 + seed)
    rows = []
    for name, (reset_s, step_s, steps) in totals.items():
        rows.append({
            "variant": name, "reset_ms": 1e3 * reset_s / episodes,
            "step_ms": 1e3 * step_s / steps, "steps_per_s": steps / (reset_s + step_s),
        })  # fmt: skip
        variants[name].close()
    return rows


def vector_rate(env_id: str, num_envs: int, backend: str, seconds: float) -> float:
    """Random-action env steps per second of a vector env (resets included)."""
    env = make_vector_env(env_id, 1, num_envs, backend=backend)
    rng = np.random.default_rng(0)
    shape = env.single_action_space.shape
    try:
        if isinstance(env, EnvPool):
            return _ready_first_rate(env, rng, shape, seconds)
        env.reset(seed=0)
        steps, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            env.step(rng.uniform(-1, 1, (num_envs, *shape)))
            steps += num_envs
        return steps / (time.perf_counter() - start)
    finally:
        env.close()


def _ready_first_rate(pool: EnvPool, rng, shape, seconds: float) -> float:
    pool.reset(seed=0)
    pool.send(rng.uniform(-1, 1, (pool.num_envs, *shape)), range(pool.num_envs))
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        *_, env_ids = pool.recv()
        steps += len(env_ids)
        pool.send(rng.uniform(-1, 1, (len(env_ids), *shape)), env_ids)
    rate = steps / (time.perf_counter() - start)
    pool.recv(pool.pending)
    return rate


def _independent_worker(env_id: str, index: int, seconds: float, barrier, results) -> None:
    env = gym.make(env_id)
    rng = np.random.default_rng(index)
    env.reset(seed=index)
    barrier.wait()
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, env.action_space.shape))
        steps += 1
        if terminated or truncated:
            env.reset()
    results[index] = steps / (time.perf_counter() - start)
    env.close()


def independent_rate(env_id: str, num_procs: int, seconds: float) -> float:
    """Summed steps/s of ``num_procs`` processes, each stepping its own env, no lockstep."""
    ctx = mp.get_context("spawn")
    barrier, results = ctx.Barrier(num_procs), ctx.Array("d", num_procs)
    procs = [
        ctx.Process(target=_independent_worker, args=(env_id, i, seconds, barrier, results))
        for i in range(num_procs)
    ]
    for proc in procs:
        proc.start()
    for proc in procs:
        proc.join()
    return float(sum(results))


def original_env_row(episodes: int) -> str:
    """A baseline row from pybullet's own envs, or why there is none."""
    try:
        from pybullet_envs.bullet.kuka_diverse_object_gym_env import KukaDiverseObjectEnv as Orig
    except Exception as error:  # noqa: BLE001  (any import failure means: no baseline)
        return f"pybullet's original envs are not importable here ({type(error).__name__}: {error})"
    env = Orig(renders=False, isDiscrete=False, maxSteps=20)
    start, steps = time.perf_counter(), 0
    for _ in range(episodes):
        env.reset()
        done = False
        while not done:
            _, _, done, _ = env.step(np.random.uniform(-1, 1, 3))
            steps += 1
    return f"original KukaDiverseObjectEnv: {steps / (time.perf_counter() - start):.2f} steps/s"


def print_single(title: str, rows: list[dict]) -> None:
    print(f"\n### {title}\n\n| variant | reset (ms) | step (ms) | steps/s (incl. reset) |")
    print("|---|---|---|---|")
    for row in rows:
        print(f"| {row['variant']} | {row['reset_ms']:.0f} | {row['step_ms']:.1f} | "
              f"{row['steps_per_s']:.2f} |")  # fmt: skip
    base, fast = rows
    print(f"\nspeed-up: reset {base['reset_ms'] / fast['reset_ms']:.2f}x, "
          f"steps/s {fast['steps_per_s'] / base['steps_per_s']:.2f}x")  # fmt: skip


def print_vector(env_id: str, sizes: list[int], seconds: float) -> None:
    cores = os.cpu_count() or 1
    limit = independent_rate(env_id, cores, seconds)
    print(f"\n### {env_id}: vector envs (random actions, {seconds:.0f} s each)\n")
    print(f"independent-process limit ({cores} processes, one env each): {limit:.2f} steps/s\n")
    print("| sub-envs | gymnasium AsyncVectorEnv (lockstep) | EnvPool ready-first | "
          "pool / limit |\n|---|---|---|---|")  # fmt: skip
    for n in sizes:
        lockstep = vector_rate(env_id, n, "gymnasium", seconds) if n > 1 else float("nan")
        ready = vector_rate(env_id, n, "pool", seconds)
        print(f"| {n} | {lockstep:.2f} | {ready:.2f} | {ready / limit:.0%} |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=12, help="episodes per single-env row")
    parser.add_argument("--seconds", type=float, default=20.0, help="seconds per vector row")
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 2, 4, 8])
    args = parser.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
          f"pybullet {version('pybullet')}, "
          f"gymnasium {gym.__version__}")  # fmt: skip
    kuka = {"straightforward reset": KukaDiverseObjectEnv(fast_reset=False),
            "fast reset": KukaDiverseObjectEnv(fast_reset=True)}  # fmt: skip
    print_single("Kuka, single env", compare_single(kuka, args.episodes))
    racecar = {"render every sub-step": RacecarZEDEnv(render_every_substep=True),
               "render once per action": RacecarZEDEnv()}  # fmt: skip
    print_single("RacecarZED (raw 10x100x4, native episodes)", compare_single(racecar, 1))
    for env_id in (KUKA, RACECAR40):
        print_vector(env_id, args.sizes, args.seconds)
    print("\n" + original_env_row(args.episodes))


if __name__ == "__main__":
    main()
