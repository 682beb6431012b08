"""A real ``run.py`` season against the bare env, in one script: how much longer than the env
alone a user's seasons take, and where the time goes (collect, update, validate).

Runs ``experiments/run.py`` as a user would (its defaults: ``--envs-per-seed auto``, the
persistent compilation cache on), 1 seed, ``--seasons`` seasons with ``--eval-episodes``
validation episodes each, then times the bare ready-first env (``EnvPool``, random actions)
on the run's training sub-env count, before the run and again after it (the fractions use
the mean of both, since a shared machine's speed drifts). For each season it prints the
trainer's own split, read from ``metrics.csv``:

- collect s = ``season_steps / steps_per_s - update_s`` (env stepping and acting);
- update s = ``update_s``;
- validate s = this season's ``wall_time`` increase less collect and update (validation
  ends a season's ``wall_time``; logging and the checkpoint write are outside it);

and the bare env's time for the same env steps (training, plus validation's
``eval_episodes x val_episode_length``) at the bare ready-first rate, and the ratio of the
two. Season 0 compiles, so the later seasons are the measurement.

    python benchmarks/real_season.py --env kuka --algo ipg --seasons 4   # ~25 min on 2 cores
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
from env_throughput import vector_rate
from training_vs_env import season_split

from jaxvis.training.config import ENV_ALIASES, RunConfig, auto_envs_per_seed

RUN_PY = Path(__file__).resolve().parent.parent / "experiments" / "run.py"


def user_run(args: argparse.Namespace, out: Path) -> tuple[dict, list[dict[str, str]]]:
    """``run.py`` with the user-facing flags; returns (its config.json, metrics rows)."""
    command = [sys.executable, str(RUN_PY), "--algo", args.algo, "--env", args.env,
               "--seeds", "1", "--seasons", str(args.seasons),
               "--eval-episodes", str(args.eval_episodes), "--out", str(out)]  # fmt: skip
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
    config = json.loads((out / "config.json").read_text())
    with open(out / "metrics.csv", newline="") as handle:
        return config, list(csv.DictReader(handle))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="kuka", help="env id or alias (default kuka)")
    parser.add_argument("--algo", default="ipg", choices=("ppo", "ipg", "sac"))
    parser.add_argument("--seasons", type=int, default=4, help="seasons (>= 2; 0 compiles)")
    parser.add_argument("--eval-episodes", type=int, default=10, help="validation episodes")
    parser.add_argument("--seconds", type=float, default=60.0, help="bare-env timing window")
    args = parser.parse_args()
    if args.seasons < 2:
        parser.error(f"--seasons {args.seasons} is not allowed; allowed: 2 or more")
    env_id = ENV_ALIASES.get(args.env, args.env)
    print(f"# {env_id}, {args.algo}, 1 seed, run.py defaults; {platform.machine()}, "
          f"{os.cpu_count()} cores; jax {jax.__version__} ({jax.default_backend()})\n")  # fmt: skip
    # The first bare row comes before the run, on the count run.py's `auto` will pick (it
    # depends only on the seeds, the season and the cores); the run's config confirms it.
    envs = auto_envs_per_seed(1, RunConfig().season_steps)
    before = vector_rate(env_id, envs, "pool", args.seconds)
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        config, rows = user_run(args, Path(out))
        run_wall = time.perf_counter() - start
    after = vector_rate(env_id, envs, "pool", args.seconds)
    if config["envs_per_seed"] != envs:
        raise RuntimeError(f"run.py used {config['envs_per_seed']} envs, the bare rows {envs}")
    limit = (before + after) / 2
    print(f"bare ready-first, {envs} envs: {before:.2f} steps/s before the run, {after:.2f} "
          f"after (mean {limit:.2f}); run.py's whole wall time {run_wall:.0f} s\n")  # fmt: skip
    print("| season | collect s | update s | validate s | season s | env steps (train + val) | "
          "bare ready-first s for them | season / bare |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for season, t in enumerate(season_split(rows, config["season_steps"], args.eval_episodes)):
        bare = t["steps"] / limit
        print(
            f"| {season} | {t['collect']:.1f} | {t['update']:.1f} | {t['validate']:.1f} | "
            f"{t['total']:.1f} | {t['steps']:.0f} | {bare:.1f} | {t['total'] / bare:.2f} |"
        )


if __name__ == "__main__":
    main()
