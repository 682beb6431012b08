"""Training speed against the env limit: jaxvis training steps/s (PPO, IPG, SAC) as a fraction
of the bare vector env's random-action steps/s on the same envs, measured in one run.

Training steps/s is the trainer's own ``steps_per_s`` (env steps of a season over the time of
its collection and update, validation excluded) of the last of ``--seasons`` seasons, so the
first season's compilation is left out. The trainer's ``update_s`` splits that time: seconds of
gradient updates, and the steps/s of the rest (env stepping and acting); ``compile_s`` is what
the season still compiled (inside either part). The bare env is the
same number of sub-envs stepped with random actions, lockstep (gymnasium's ``AsyncVectorEnv``)
and ready-first (``EnvPool``, what the trainer uses: PPO and IPG all season, SAC with the
original schedule between its update bursts); "in seasons" is the trainer's own ready-first
collection with random actions (``season_rate``), which adds the season structure to the
ready-first row. The ready-first row is measured again after the training rows and every
fraction is against the mean of the two, since a shared machine's speed drifts.
``ppo-joint`` and ``ipg-joint`` are PPO and IPG with ``agent.joint_step=true`` (one Adam step
per minibatch on the summed actor and baseline losses, as Stable-Baselines3 takes, instead of
the original's two). Each training row has a second row with validation included: the env
steps of training and of ``--eval-episodes`` validation episodes (the deterministic policy,
ready-first) over the season's whole time.

    python benchmarks/training_vs_env.py --env kuka --envs 2              # ~30 min on 2 cores
    python benchmarks/training_vs_env.py --env racecar --envs 2 --season-steps 256
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import tempfile
import time
from pathlib import Path

import jax
import numpy as np
from env_throughput import vector_rate

from jaxvis.envs.vector import make_vector_env
from jaxvis.training.collect import Collector
from jaxvis.training.config import ENV_ALIASES, build_run_config
from jaxvis.training.run import run_training

ALGOS = ("ppo", "ppo-joint", "ipg", "ipg-joint", "sac")


def train_jaxvis(
    algo: str,
    env: str,
    envs: int,
    season_steps: int,
    seasons: int,
    sets: tuple[str, ...] = (),
    compile_cache: Path | None = None,
    eval_episodes: int = 1,
) -> tuple[float, list[dict[str, str]]]:
    """Trains 1 seed on ``envs`` sub-envs for ``seasons`` seasons of ``season_steps`` steps per
    sub-env (``eval_episodes`` validation episodes a season, one checkpoint at the end), with
    ``sets`` applied as run.py's ``--set`` and JAX's persistent cache in ``compile_cache``
    (None: off, every program compiled); returns (wall seconds of the whole run, metrics
    rows)."""
    options = {
        "algo": algo,
        "env": env,
        "envs_per_seed": envs,
        "season_steps": season_steps * envs,
        "seasons": seasons,
        "eval_episodes": eval_episodes,
        "checkpoint_every": seasons,
        "set": list(sets),
    }
    config = build_run_config(options)
    with tempfile.TemporaryDirectory() as run_dir:
        start = time.perf_counter()
        code = run_training(config, Path(run_dir), resume=False, compile_cache=compile_cache)
        wall = time.perf_counter() - start
        if code != 0:
            raise RuntimeError(f"{algo} training exited {code}")
        with open(Path(run_dir) / "metrics.csv", newline="") as handle:
            rows = list(csv.DictReader(handle))
    return wall, rows


def season_rate(env_id: str, envs: int, season_steps: int, seconds: float) -> float:
    """Random-action steps/s of the trainer's own ready-first collection, for at least
    ``seconds``: seasons of ``season_steps`` steps per sub-env, every sub-env reset at the
    season start and done after its last step while the others finish theirs. The env limit
    under the season structure, without a policy."""
    env = make_vector_env(env_id, 1, envs, backend="pool")
    rng, shape = np.random.default_rng(0), env.single_action_space.shape

    def random_act(states, obs, keys, steps):  # Collector's ActFn: actions [S, E, A]
        return rng.uniform(-1, 1, (*obs.shape[:2], *shape)).astype(np.float32)

    collector = Collector(env, random_act, num_seeds=1)
    try:
        steps, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            collector.collect_ready_first(None, None, season_steps, seed=steps)
            steps += season_steps * envs
        return steps / (time.perf_counter() - start)
    finally:
        env.close()


def season_split(
    rows: list[dict[str, str]], season_steps: int, eval_episodes: int
) -> list[dict[str, float]]:
    """Per season, from the trainer's metrics rows (``season_steps`` over all sub-envs):
    collect s ``season_steps / steps_per_s - update_s``, update s, validate s (the rest of
    the season's ``wall_time`` increase), their total, and the env steps of training and
    validation (``eval_episodes x val_episode_length``)."""
    split, wall_before = [], 0.0
    for row in rows:
        wall = float(row["wall_time"])
        update = float(row["update_s"])
        train = season_steps / float(row["steps_per_s"])
        val_steps = eval_episodes * float(row["val_episode_length"])
        split.append({
            "collect": train - update, "update": update, "validate": wall - wall_before - train,
            "total": wall - wall_before, "steps": season_steps + val_steps,
        })  # fmt: skip
        wall_before = wall
    return split


def training_rate(
    algo: str, env: str, envs: int, season_steps: int, seasons: int, eval_episodes: int
) -> dict[str, float]:
    """The trainer's last season (1 seed, ``envs`` sub-envs): ``rate`` its ``steps_per_s``
    (collection and update), ``update`` its ``update_s`` (seconds of gradient updates),
    ``compile`` its ``compile_s`` (seconds of XLA compilation), and ``with_validation`` the
    env steps of training and of its ``eval_episodes`` validation episodes over the season's
    whole time (the ``wall_time`` difference: collection, update and validation). ``algo`` is
    ``sac``, ``ppo``, ``ipg``, or ``ppo-joint``/``ipg-joint`` (module docstring)."""
    name, _, variant = algo.partition("-")
    sets = ("agent.joint_step=true",) if variant == "joint" else ()
    _, rows = train_jaxvis(name, env, envs, season_steps, seasons, sets, None, eval_episodes)
    last, split = rows[-1], season_split(rows, season_steps * envs, eval_episodes)[-1]
    return {
        "rate": float(last["steps_per_s"]),
        "update": float(last["update_s"]),
        "compile": float(last["compile_s"]),
        "with_validation": split["steps"] / split["total"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="kuka", help="env id or alias (default kuka)")
    parser.add_argument("--envs", type=int, default=2, help="sub-envs (1 seed)")
    parser.add_argument("--season-steps", type=int, default=512, help="steps per env per season")
    parser.add_argument("--seasons", type=int, default=2, help="seasons per algorithm (>= 2)")
    parser.add_argument("--seconds", type=float, default=120.0, help="bare-env timing window")
    parser.add_argument("--algos", default=",".join(ALGOS), help="comma-separated algorithms")
    parser.add_argument("--eval-episodes", type=int, default=10,
                        help="validation episodes a season (the headline: 10)")  # fmt: skip
    args = parser.parse_args()
    algos = args.algos.split(",")
    unknown = [algo for algo in algos if algo not in ALGOS]
    if unknown:
        parser.error(f"--algos {','.join(unknown)} is not allowed; allowed: {', '.join(ALGOS)}")
    env_id = ENV_ALIASES.get(args.env, args.env)
    machine = f"{platform.machine()}, {os.cpu_count()} cores"
    print(f"# {env_id}, {args.envs} sub-envs, 1 seed; {machine}; jax {jax.__version__} "
          f"({jax.default_backend()})\n")  # fmt: skip
    start = time.perf_counter()
    bare = {
        "lockstep": vector_rate(env_id, args.envs, "gymnasium", args.seconds),
        "ready-first": vector_rate(env_id, args.envs, "pool", args.seconds),
        "ready-first in seasons": season_rate(env_id, args.envs, args.season_steps, args.seconds),
    }
    steps = args.season_steps * args.envs
    trained = []
    for algo in algos:
        t = training_rate(
            algo, env_id, args.envs, args.season_steps, args.seasons, args.eval_episodes
        )
        rest = steps / (steps / t["rate"] - t["update"])  # steps/s while not updating
        trained.append((f"{algo} training", t["rate"], f"{t['update']:.1f}", f"{rest:.2f}",
                        f"{t['compile']:.1f}"))  # fmt: skip
        trained.append((f"{algo} training and {args.eval_episodes} validation episodes",
                        t["with_validation"], "", "", ""))  # fmt: skip
    # The machine's speed can drift between the bare rows and the training rows, so the
    # ready-first row is measured again after them and the fractions use the mean of both.
    bare["ready-first, again after the training"] = vector_rate(
        env_id, args.envs, "pool", args.seconds
    )
    limit = (bare["ready-first"] + bare["ready-first, again after the training"]) / 2
    rows = [(f"bare env, {name}", rate, "", "", "") for name, rate in bare.items()] + trained
    print("| what | env steps/s | fraction of bare ready-first (mean of both) | update s per "
          "season | steps/s outside the update | compile s in the season |\n"
          "|---|---|---|---|---|---|")  # fmt: skip
    for name, rate, update, rest, compile_s in rows:
        print(f"| {name} | {rate:.2f} | {rate / limit:.2f} | {update} | {rest} | {compile_s} |")
    print(f"\n(measured in {time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()
