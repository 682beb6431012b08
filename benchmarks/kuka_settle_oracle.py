"""How far can a faithful Kuka reset be sped up? An oracle bound on early-stopped settling.

The original lets the scene settle for 500 sim steps after each of the 5 object drops, and
those 2500 steps are about 94 % of a reset (loading the URDFs is the rest). This script runs
the straightforward settle, records every pose, and finds for each drop the first step after
which no object ever again moves more than ``--tol-mm`` or turns more than ``--tol-rad`` from
its final pose: the earliest stop that any early-stopping rule, even one that knows the
future, could make without changing the scene beyond that tolerance.

    python benchmarks/kuka_settle_oracle.py --seeds 12
"""

from __future__ import annotations

import argparse

import numpy as np

from jaxvis.envs.kuka import SETTLE_STEPS, KukaDiverseObjectEnv


def earliest_faithful_stop(trajectory: np.ndarray, tol_m: float, tol_rad: float) -> int:
    """First step index after which every pose stays within tolerance of the final pose.

    Args:
        trajectory: (steps, objects, 7) base positions and quaternions after each sim step.
    """
    final = trajectory[-1]
    moved = np.linalg.norm(trajectory[..., :3] - final[:, :3], axis=-1).max(axis=1)
    cos_half = np.abs(np.sum(trajectory[..., 3:] * final[:, 3:], axis=-1)).clip(0.0, 1.0)
    turned = (2.0 * np.arccos(cos_half)).max(axis=1)
    outside = np.flatnonzero((moved >= tol_m) | (turned >= tol_rad))
    return 0 if outside.size == 0 else int(outside[-1]) + 1


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=12)
    parser.add_argument("--tol-mm", type=float, default=1.0)
    parser.add_argument("--tol-rad", type=float, default=0.02)
    args = parser.parse_args()
    env = KukaDiverseObjectEnv(fast_reset=False)
    stops: list[int] = []

    def recording_settle(uids: list[int]) -> None:
        p, poses = env.client, []
        for _ in range(SETTLE_STEPS):
            p.stepSimulation()
            poses.append([np.concatenate(p.getBasePositionAndOrientation(u)) for u in uids])
        stops.append(earliest_faithful_stop(np.asarray(poses), args.tol_mm / 1e3, args.tol_rad))

    env._settle = recording_settle  # observe the straightforward settle, step by step
    for seed in range(args.seeds):
        env.reset(seed=seed)
    env.close()
    stops_arr = np.asarray(stops)
    fraction = stops_arr.mean() / SETTLE_STEPS
    print(f"{len(stops)} drops over {args.seeds} seeds: oracle stop at {stops_arr.mean():.0f} of "
          f"{SETTLE_STEPS} steps on average (median {np.median(stops_arr):.0f}); "
          f"{np.mean(stops_arr >= 450):.0%} of drops still move after step 450")  # fmt: skip
    print(f"best possible settle speed-up within {args.tol_mm} mm / {args.tol_rad} rad: "
          f"{1 / fraction:.2f}x")  # fmt: skip


if __name__ == "__main__":
    main()
