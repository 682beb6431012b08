"""Tiny real training runs for the tests of ``run.py`` (tests/training/test_run.py) and of
the run's lifecycle (tests/training/test_lifecycle.py): their arguments, child processes
and what the tests read back."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
import time
from pathlib import Path

from jaxvis.training.cli import main_exit_code
from jaxvis.training.run import run_training

ROOT = Path(__file__).resolve().parents[2]
# One env per seed (not auto): the 32-step seasons must finish ImageReach episodes.
TINY = ["--env", "reach", "--season-steps", "32", "--eval-episodes", "2", "--workers", "1",
        "--envs-per-seed", "1",
        "--set", "agent.network.conv_filters=[4, 4, 4]",
        "--set", "agent.network.torso_hidden=[16, 16, 16]"]  # fmt: skip
ALGO_SETS = {
    "ppo": ["--set", "agent.num_epochs=2", "--set", "agent.num_minibatches=2"],
    "ipg": ["--set", "agent.num_epochs=2", "--set", "agent.num_minibatches=2",
            "--set", "agent.replay_batch_size=16"],
    "sac": ["--set", "agent.batch_size=16", "--set", "agent.warmup_steps=16",
            "--set", "agent.episodes_per_update=1", "--set", "agent.gradient_steps=2"],
}  # fmt: skip
# Timings and memory, which differ between runs.
VOLATILE = {"steps_per_s", "update_s", "compile_s", "cache_hits", "wall_time", "max_rss_mb"}


def train(config, paths) -> int:
    return run_training(config, paths.out, paths.resume, paths.max_hours, paths.compile_cache,
                        paths.env_timeout_s)  # fmt: skip


def run(args: list[str]) -> int:
    """``run.py ARGS`` in this process; its exit status."""
    return main_exit_code(train, args)


def read_metrics(run_dir: Path) -> list[dict[str, str]]:
    with open(run_dir / "metrics.csv", newline="") as handle:
        return list(csv.DictReader(handle))


def tiny_args(algo: str, out: Path, seasons: int, *extra: str) -> list[str]:
    return ["--algo", algo, *TINY, *ALGO_SETS[algo], "--seasons", str(seasons),
            "--out", str(out), *extra]  # fmt: skip


def pooled(args: list[str], workers: int = 2) -> list[str]:
    """``args`` with ``workers`` env worker processes of one sub-env each, per pool."""
    args = [*args, "--envs-per-seed", str(workers)]
    args[args.index("--workers") + 1] = str(workers)
    return args


# Every child() process, so that a test that fails before it waits for one does not leave it
# running, or its pipe for the garbage collector to report in a later test (reap_children).
CHILDREN: list[subprocess.Popen] = []


def child(args: list[str], script: Path | None = None, **popen) -> subprocess.Popen:
    """``run.py ARGS`` (or ``script ARGS``) in a child process, its output on a pipe."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    script = script or ROOT / "experiments" / "run.py"
    command = [sys.executable, str(script), *args]
    process = subprocess.Popen(command, env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, **popen)  # fmt: skip
    CHILDREN.append(process)
    return process


def reap_children() -> None:
    """Kills every :func:`child` still running and closes every pipe."""
    while CHILDREN:
        process = CHILDREN.pop()
        if process.poll() is None:
            process.kill()
            process.wait()
        if process.stdout is not None:
            process.stdout.close()


def wait_for_checkpoint(process: subprocess.Popen, run_dir: Path, step: int) -> None:
    marker = run_dir / "checkpoints" / str(step)
    deadline = time.monotonic() + 300
    while not (marker / "jaxvis_manifest.json").exists():
        assert process.poll() is None, process.stdout.read().decode()
        assert time.monotonic() < deadline, "no checkpoint within 300 s"
        time.sleep(0.2)


def comparable(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if k not in VOLATILE} for r in rows]


def env_workers(pid: int) -> list[int]:
    """The spawned multiprocessing children of ``pid`` (env workers, not the resource
    tracker), oldest first: the training pool's, then validation's."""
    children = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        children += [int(c) for c in _proc_text(task / "children").split()]
    workers = [c for c in children if "spawn_main" in _proc_text(Path(f"/proc/{c}/cmdline"))]
    return sorted(workers, key=lambda c: int(Path(f"/proc/{c}/stat").read_text().split()[21]))


def _proc_text(path: Path) -> str:
    """A /proc file's text, empty when its thread or process ended since it was listed (XLA
    and the pools start and end threads all the time)."""
    try:
        return path.read_bytes().decode(errors="replace")
    except (FileNotFoundError, ProcessLookupError):
        return ""


def wait_until_idle(pid: int, seconds: float = 1.5, limit: float = 120.0) -> None:
    """Waits until process ``pid`` has used no CPU for ``seconds`` (it waits on something)."""

    def cpu() -> int:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return int(fields[11]) + int(fields[12])  # utime + stime, in clock ticks

    deadline, last, since = time.monotonic() + limit, cpu(), time.monotonic()
    while time.monotonic() - since < seconds:
        assert time.monotonic() < deadline, f"process {pid} never went idle"
        time.sleep(0.25)
        now = cpu()
        if now != last:
            last, since = now, time.monotonic()
