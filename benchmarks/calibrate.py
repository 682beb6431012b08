"""What a seed-season costs on this machine, per cost class, and from it every sweep point.

``run`` trains one season of each cost class with ``experiments/run.py`` (the user's command,
2 seeds, the default env count, 10 validation episodes) into ``DIR/<class>/``, sampling the
resident memory of the run's whole process tree (main process and env workers) every second
into ``DIR/<class>/memory.json``, per phase of the run (the phase its progress line last
named); ``costs`` reads those runs and prints, per class, the seconds of one seed-season split
into collection and update (``steps_per_s`` of ``metrics.csv`` covers both), validation per
episode (the rest of the season's wall time) and compilation, the peak resident memory of the
main process (``max_rss_mb``) and of the process tree, then the predicted wall time of every
point of the given sweep files at 5 and 10 seeds, and of each file's grid:

    point (s) = seeds * seasons * (train + eval_episodes * validation per episode)
                + blocks * compile          (blocks: the point's seed blocks, one process each)

    python benchmarks/calibrate.py run docs/runs/calibration              # > 2 h on 2 cores
    python benchmarks/calibrate.py run DIR --classes kuka-ipg reach-ipg   # some classes
    python benchmarks/calibrate.py run DIR --seeds 1      # the layout of seed_block 1 points
    python benchmarks/calibrate.py costs docs/runs/calibration jaxvis/sweeps/configs/*.yaml

A point takes the class of its env, algorithm, HER goal kind (pixels or ``-F``), attention
type, frame stack and LSTM; a point with no class of its own takes the nearest costlier one,
marked ``~`` in the table (for example stack 7 + Luong-0 without the LSTM takes stack 7 +
Luong-0 + LSTM); ``*`` marks a point whose agent settings (network widths, epochs, ...) differ
from its class's run, and ``!`` one whose processes run another layout (seeds per block x envs
per seed) than its class's run, whose cost is then no prediction either. Run it alone: other
work on the cores inflates every figure.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterable
from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from jaxvis.report.metrics import read_metrics  # noqa: E402
from jaxvis.sweeps import load_sweep  # noqa: E402
from jaxvis.training.config import RunConfig, config_to_dict, read_config  # noqa: E402

KUKA_HER = ("--algo", "ipg", "--her", "future")
# class -> run.py options. The cost classes of the shipped sweep files (docs/protocol.md §17).
CLASSES = {
    "kuka-ppo": ("--env", "kuka", "--algo", "ppo"),
    "kuka-ipg": ("--env", "kuka", "--algo", "ipg"),
    "kuka-sac": ("--env", "kuka", "--algo", "sac"),
    "kuka-ipg-her": ("--env", "kuka", *KUKA_HER),
    "kuka-ipg-her-F": ("--env", "kuka", "--algo", "ipg", "--her", "future-F"),
    "kuka-luong-2": ("--env", "kuka", *KUKA_HER, "--attention", "luong", "--arch", "2"),
    "kuka-bahdanau-0": ("--env", "kuka", *KUKA_HER, "--attention", "bahdanau", "--arch", "0"),
    "kuka-stack-7": ("--env", "kuka", *KUKA_HER, "--stack", "7"),
    "kuka-stack-7-luong-0-lstm": (
        *("--env", "kuka", *KUKA_HER, "--stack", "7"),
        *("--attention", "luong", "--arch", "0", "--lstm"),
    ),
    "kuka-stack-7-luong-0": (
        "--env",
        "kuka",
        *KUKA_HER,
        "--stack",
        "7",
        "--attention",
        "luong",
        "--arch",
        "0",
    ),  # fmt: skip
    "kuka-stack-7-lstm": ("--env", "kuka", *KUKA_HER, "--stack", "7", "--lstm"),
    "racecar-ppo": ("--env", "racecar", "--algo", "ppo"),
    "racecar-ipg": ("--env", "racecar", "--algo", "ipg"),
    "reach-ipg": ("--env", "reach", "--algo", "ipg"),
}
# A class's fallbacks, costliest-nearest first, for points with no class of their own.
NEAREST = {
    "kuka-stack-7-luong-0": "kuka-stack-7-luong-0-lstm",
    "kuka-stack-7-lstm": "kuka-stack-7-luong-0-lstm",
    "kuka-luong-0": "kuka-luong-2",
    "kuka-luong-1": "kuka-luong-2",
    "kuka-luong-3": "kuka-luong-2",
    "kuka-bahdanau-1": "kuka-bahdanau-0",
    "kuka-bahdanau-2": "kuka-bahdanau-0",
    "kuka-bahdanau-3": "kuka-bahdanau-0",
    "racecar-sac": "racecar-ipg",
    "racecar-ipg-her": "racecar-ipg",
    "racecar-luong-2": "racecar-ipg",
    "kuka-random": "kuka-ppo",
    "kuka-zero": "kuka-ppo",
}
ENV_FAMILIES = {"KukaDiverseObject": "kuka", "Racecar": "racecar", "ImageReach": "reach"}


class ClassCost(NamedTuple):
    """One class's measured seconds per seed-season (its run's last season)."""

    label: str
    train_s: float  # collection + update of one seed's season
    val_per_episode_s: float  # validation, per episode of one seed
    compile_s: float  # the first season's compilation (once per run)
    season_steps: int
    seeds: int  # seeds in the run's process: the layout, with envs_per_seed, it was measured in
    envs_per_seed: int
    agent: dict  # the run's agent config, which a point must share to take its cost as is
    main_mb: float | None  # the main process's peak resident MB (max_rss_mb; older runs: None)
    tree_mb: float | None  # the process tree's peak resident MB (memory.json; None: unsampled)


def class_of(config: RunConfig) -> str:
    """The cost class of a run config (module docstring), before the nearest-class fallback."""
    env = next((short for key, short in ENV_FAMILIES.items() if key in config.env), config.env)
    net = config.agent.network
    if config.algo != "ipg" or config.her is None:
        name = config.algo
    else:
        name = "ipg-her-F" if config.her.feature_distance else "ipg-her"
    parts = [env]
    if net.frame_stack > 1:
        parts.append(f"stack-{net.frame_stack}")
    if net.attention != "none":
        parts.append(f"{net.attention}-{net.arch}")
    if net.use_lstm:
        parts.append("lstm")
    return "-".join(parts) if len(parts) > 1 else f"{env}-{name}"


def read_rows(run_dir: Path) -> list[dict[str, float]]:
    """The rows of ``run_dir/metrics.csv`` as floats, each without its empty cells."""
    _, rows = read_metrics(run_dir)
    return [{k: float(v) for k, v in row.items() if v != ""} for row in rows]


def measure(run_dir: Path) -> ClassCost:
    """The seed-season cost of a calibration run: its last season, per seed."""
    config = read_config(run_dir)
    rows = read_rows(run_dir)
    last = max(int(r["season"]) for r in rows)
    season = [r for r in rows if int(r["season"]) == last][0]
    first = [r for r in rows if int(r["season"]) == 0][0]
    before = [r for r in rows if int(r["season"]) == last - 1]
    wall = season["wall_time"] - (before[0]["wall_time"] if before else 0.0)
    # The first season's wall time counts its compilation; take it out of a one-season run.
    wall -= season["compile_s"] if last == 0 else 0.0
    steps = config.season_steps * config.seeds  # all envs' steps this season
    train = steps / season["steps_per_s"] - (season["compile_s"] if last == 0 else 0.0)
    validation = wall - train
    return ClassCost(
        label=run_dir.name,
        train_s=train / config.seeds,
        val_per_episode_s=validation / (config.seeds * config.eval_episodes),
        compile_s=first["compile_s"],
        season_steps=config.season_steps,
        seeds=config.seeds,
        envs_per_seed=config.envs_per_seed,
        agent=agent_fields(config),
        main_mb=max((r["max_rss_mb"] for r in rows if "max_rss_mb" in r), default=None),
        tree_mb=read_memory(run_dir).get("peak_mb"),
    )


def agent_fields(config: RunConfig) -> dict:
    """The agent config as a dict, without its copy of the season length."""
    agent = config_to_dict(config)["agent"]
    agent.pop("season_steps", None)
    return agent


def seed_season_s(cost: ClassCost, season_steps: int, eval_episodes: int) -> float:
    """Seconds of one seed's season of ``season_steps`` with ``eval_episodes`` validation."""
    return cost.train_s * season_steps / cost.season_steps + eval_episodes * cost.val_per_episode_s


def run_classes(
    out: Path, classes: Iterable[str], seasons: int, eval_episodes: int, seeds: int
) -> int:
    """Trains each class with run.py into ``out/<class>`` (one process each, in turn),
    sampling its process tree's memory (module docstring)."""
    failed = 0
    for label in classes:
        command = [sys.executable, str(ROOT / "experiments" / "run.py"), *CLASSES[label],
                   "--seeds", str(seeds), "--seasons", str(seasons), "--eval-episodes",
                   str(eval_episodes), "--out", str(out / label)]  # fmt: skip
        print(f"{label}: {' '.join(command[1:])}", flush=True)
        code, memory = run_sampled(command)
        (out / label).mkdir(parents=True, exist_ok=True)
        (out / label / MEMORY_FILENAME).write_text(json.dumps(memory, indent=1) + "\n")
        failed += code != 0
    return 1 if failed else 0


MEMORY_FILENAME = "memory.json"


def run_sampled(command: list[str]) -> tuple[int, dict]:
    """Runs ``command``, echoing its output, and samples its process tree's resident memory
    every second; returns its exit status and ``{"peak_mb", "by_phase": {phase: peak MB}}``,
    the phase being the last one its progress line named (``starting`` before any)."""
    child = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, text=True, bufsize=1)
    phase, peaks = ["starting"], {}
    echo = threading.Thread(target=_echo_phases, args=(child.stdout, phase), daemon=True)
    echo.start()
    while child.poll() is None:
        mb = tree_resident_mb(child.pid)
        peaks[phase[0]] = max(peaks.get(phase[0], 0.0), mb)
        time.sleep(1.0)
    echo.join(timeout=5)
    child.stdout.close()
    by_phase = {name: round(mb, 1) for name, mb in peaks.items()}
    return child.returncode, {"peak_mb": max(by_phase.values(), default=None), "by_phase": by_phase}


PHASE_WORDS = ("collecting", "updating", "validating", "checkpointing", "stopping")


def _echo_phases(stream, phase: list[str]) -> None:
    for line in stream:
        sys.stdout.write(line)
        sys.stdout.flush()
        parts = line.split(" | ")
        named = [w for w in PHASE_WORDS if len(parts) > 1 and parts[1].startswith(w)]
        phase[0] = named[0] if named else phase[0]


def tree_resident_mb(pid: int) -> float:
    """Resident MB of ``pid`` and all its descendants now (``/proc``; 0 for a gone process)."""
    total, pending = 0.0, [pid]
    while pending:
        current = pending.pop()
        try:
            pages = int(Path(f"/proc/{current}/statm").read_text().split()[1])
            for task in Path(f"/proc/{current}/task").iterdir():
                pending += [int(c) for c in (task / "children").read_text().split()]
        except (OSError, ValueError, IndexError):
            continue
        total += pages * PAGE_BYTES / 1e6
    return total


PAGE_BYTES = os.sysconf("SC_PAGE_SIZE")


def read_memory(run_dir: Path) -> dict:
    """``memory.json`` of a calibration run, ``{}`` when it was not sampled."""
    try:
        return json.loads((run_dir / MEMORY_FILENAME).read_text())
    except (OSError, ValueError):
        return {}


def print_class_table(costs: dict[str, ClassCost]) -> None:
    """One row per calibrated class: its seed-season split, compile and peak memory."""
    print("| class | seeds x envs / seed | train s / seed-season | validation s / episode | "
          "seed-season s (10 eval) | seed-season s (50 eval) | compile s | peak MB, main | "
          "peak MB, tree |")  # fmt: skip
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for c in costs.values():
        cells = (f"{c.seeds} x {c.envs_per_seed}", f"{c.train_s:.0f}", f"{c.val_per_episode_s:.1f}",
                 f"{seed_season_s(c, 1024, 10):.0f}", f"{seed_season_s(c, 1024, 50):.0f}",
                 f"{c.compile_s:.0f}", _mb(c.main_mb), _mb(c.tree_mb))  # fmt: skip
        print(f"| {c.label} | " + " | ".join(cells) + " |")


def print_costs(run_root: Path, sweep_files: list[Path], seeds: list[int]) -> None:
    costs = {}
    for run in sorted(d for d in run_root.iterdir() if (d / "metrics.csv").exists()):
        if read_rows(run):
            costs[run.name] = measure(run)
        else:  # a class still running, or one that failed before its season ended
            print(f"calibrate.py: {run} has no finished season; left out", file=sys.stderr)
    print_class_table(costs)
    for path in sweep_files:
        sweep = load_sweep(path)
        print(f"\n{path} ({sweep.name})\n")
        heads = " | ".join(f"{n} seeds (h)" for n in seeds)
        print(f"| point | class | seasons x steps, eval | seeds x envs / seed | {heads} |")
        print("|---|---|---|---:|" + "---:|" * len(seeds))
        totals, missing = [0.0] * len(seeds), 0
        for point in sweep.points:
            config = point.config
            label = class_of(config)
            used = label if label in costs else NEAREST.get(label)
            if used not in costs:
                print(f"| {point.name} | {label}: not calibrated |" + " |" * (2 + len(seeds)))
                missing += 1
                continue
            per = seed_season_s(costs[used], config.season_steps, config.eval_episodes)
            # Each seed block is its own run.py process and compiles once.
            blocks = [-(-n // (point.options.get("seed_block") or n)) for n in seeds]
            hours = [(n * config.seasons * per + b * costs[used].compile_s) / 3600
                     for n, b in zip(seeds, blocks, strict=True)]  # fmt: skip
            totals = [t + h for t, h in zip(totals, hours, strict=True)]
            # '~': another class's cost; '*': this class, but other agent settings (widths,
            # epochs, ...) than its calibration run; '!': its processes run another number of
            # seeds or envs than the calibration's, which changes the steps/s. The cost is a
            # guess in each case.
            cost = costs[used]
            layout = (point.options.get("seed_block") or config.seeds, config.envs_per_seed)
            mark = "" if used == label else "~"
            mark += "" if agent_fields(config) == cost.agent else "*"
            mark += "" if layout == (cost.seeds, cost.envs_per_seed) else "!"
            shape = f"{config.seasons} x {config.season_steps}, {config.eval_episodes}"
            cells = " | ".join(f"{h:.1f}" for h in hours)
            print(f"| {point.name} | {mark}{used} | {shape} | {layout[0]} x {layout[1]} | "
                  f"{cells} |")  # fmt: skip
        partial = f" (without {missing} uncalibrated)" if missing else ""
        print(f"| **grid**{partial} | | | | " + " | ".join(f"**{t:.1f}**" for t in totals) + " |")


def _mb(value: float | None) -> str:
    return "n/a" if value is None else f"{value:,.0f}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="train one season of each class")
    run.add_argument("out", type=Path)
    run.add_argument("--classes", nargs="+", default=list(CLASSES), choices=list(CLASSES))
    run.add_argument("--seasons", type=int, default=1, help="seasons per class (the last is used)")
    run.add_argument("--eval-episodes", type=int, default=10)
    run.add_argument("--seeds", type=int, default=2, help="seeds in each class's process")
    costs = sub.add_parser("costs", help="the class table and the sweep points' costs")
    costs.add_argument("runs", type=Path, help="the directory 'run' wrote")
    costs.add_argument("sweeps", type=Path, nargs="*", help="sweep files to cost")
    costs.add_argument("--seeds", type=int, nargs="+", default=[5, 10])
    args = parser.parse_args(argv)
    if args.command == "run":
        for name in ("seasons", "eval_episodes", "seeds"):
            if getattr(args, name) < 1:
                flag = "--" + name.replace("_", "-")
                parser.error(f"{flag}={getattr(args, name)} is not allowed; allowed: int >= 1")
        return run_classes(args.out, args.classes, args.seasons, args.eval_episodes, args.seeds)
    if not args.runs.is_dir():
        parser.error(f"{args.runs} is not a directory of calibration runs")
    print_costs(args.runs, args.sweeps, args.seeds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
