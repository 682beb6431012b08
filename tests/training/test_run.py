"""``experiments/run.py`` end to end on the cheap ImageReach task with tiny sizes: every
algorithm with and without HER and with other feature nets, the metrics file, exact resume
after SIGKILL, and SIGTERM saving a checkpoint."""

from __future__ import annotations

import csv
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from jaxvis.training.cli import main_exit_code
from jaxvis.training.learners import PPOLearner, check_finite
from jaxvis.training.loop import metric_columns, run_training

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
# Timings, which differ between runs.
VOLATILE = {"steps_per_s", "update_s", "compile_s", "cache_hits", "wall_time"}


def train(config, paths) -> int:
    return run_training(config, paths.out, paths.resume, paths.max_hours, paths.compile_cache)


def run(args: list[str]) -> int:
    return main_exit_code(train, args)


def read_metrics(run_dir: Path) -> list[dict[str, str]]:
    with open(run_dir / "metrics.csv", newline="") as handle:
        return list(csv.DictReader(handle))


def tiny_args(algo: str, out: Path, seasons: int, *extra: str) -> list[str]:
    return ["--algo", algo, *TINY, *ALGO_SETS[algo], "--seasons", str(seasons),
            "--out", str(out), *extra]  # fmt: skip


SMOKE = [
    ("ppo", []),
    ("ipg", []),
    ("sac", []),
    ("ipg", ["--her", "future"]),
    (
        "ipg",
        [
            "--her",
            "final-F",
            "--attention",
            "luong",
            "--arch",
            "1",
            "--set",
            "her_threshold_scale=median",
        ],
    ),
    ("sac", ["--her", "success"]),
    ("ppo", ["--stack", "3", "--lstm"]),
    # A state-vector gymnasium task (the MLP torso); 200 steps finish one episode a season.
    ("ipg", ["--env", "Pendulum-v1", "--season-steps", "200"]),
]


@pytest.mark.slow
@pytest.mark.parametrize("algo, extra", SMOKE, ids=[" ".join([a, *e]) for a, e in SMOKE])
def test_cli_trains_two_seeds_and_writes_finite_metrics(tmp_path, algo, extra):
    out = tmp_path / "run"
    assert run(tiny_args(algo, out, 2, "--seeds", "2", *extra)) == 0
    rows = read_metrics(out)
    assert [(r["seed"], r["season"]) for r in rows] == [("0", "0"), ("1", "0"), ("0", "1"),
                                                        ("1", "1")]  # fmt: skip
    her = extra[extra.index("--her") + 1] if "--her" in extra else "none"
    assert tuple(rows[0]) == metric_columns(algo, her)
    if her != "none":  # the fraction of relabelled copies rewarded
        assert all(0.0 <= float(r["her/relabel_reward_rate"]) <= 1.0 for r in rows)
    for row in rows:
        for name, value in row.items():
            assert value != "" and math.isfinite(float(value)), (name, value)
        # The season's update seconds: within the run's wall time; SAC may be in warm-up.
        update_s, wall = float(row["update_s"]), float(row["wall_time"])
        assert 0.0 <= update_s <= wall and (update_s > 0.0 or algo == "sac"), row
    assert (out / "config.json").is_file() and any((out / "tensorboard").iterdir())


def _child(args: list[str]) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, str(ROOT / "experiments" / "run.py"), *args],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)  # fmt: skip


def _wait_for_checkpoint(child: subprocess.Popen, run_dir: Path, step: int) -> None:
    marker = run_dir / "checkpoints" / str(step)
    deadline = time.monotonic() + 300
    while not (marker / "jaxvis_manifest.json").exists():
        assert child.poll() is None, child.stdout.read().decode()
        assert time.monotonic() < deadline, "no checkpoint within 300 s"
        time.sleep(0.2)


def _comparable(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if k not in VOLATILE} for r in rows]


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["sac"])
def test_resume_after_sigkill_gives_the_uninterrupted_metrics(tmp_path, algo):
    """Kill -9 after the first checkpoint, resume, and get exactly the uninterrupted run's
    rows (seasons after the checkpoint are rewritten, none lost or duplicated). IPG's case
    is the dead env worker's below."""
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    assert run(tiny_args(algo, whole, 3, "--her", "future")) == 0
    child = _child(tiny_args(algo, killed, 3, "--her", "future"))
    _wait_for_checkpoint(child, killed, 1)
    child.send_signal(signal.SIGKILL)
    child.communicate()
    assert run(["--resume", str(killed)]) == 0
    assert _comparable(read_metrics(killed)) == _comparable(read_metrics(whole))
    # The figure of the run, redrawn after the resumed run.
    assert (whole / "curves.png").is_file() and (killed / "curves.png").is_file()


@pytest.mark.slow
def test_a_deadline_stops_at_a_season_boundary_and_resume_continues_exactly(tmp_path, capsys):
    """--max-hours too short for a second season: the first runs (nothing to estimate the
    next from), then the run saves and exits 75; --resume gives the uninterrupted rows."""
    whole, boxed = tmp_path / "whole", tmp_path / "boxed"
    assert run(tiny_args("ppo", whole, 3)) == 0
    assert run(tiny_args("ppo", boxed, 3, "--max-hours", "1e-6")) == 75
    assert "stopped before season 2" in capsys.readouterr().out
    assert [r["season"] for r in read_metrics(boxed)] == ["0"]
    assert (boxed / "checkpoints" / "1").is_dir()
    assert run(["--resume", str(boxed)]) == 0
    assert _comparable(read_metrics(boxed)) == _comparable(read_metrics(whole))


@pytest.mark.slow
def test_a_second_run_loads_its_programs_from_the_compilation_cache(tmp_path):
    """Two runs of one config with --compile-cache DIR, each in a fresh process: the first
    fills DIR and loads nothing from it, the second loads season 0's programs from it
    (``cache_hits``) and compiles for less time (``compile_s``)."""
    cache = tmp_path / "cache"
    rows, entries = [], []
    for name in ("first", "second"):
        args = tiny_args("ppo", tmp_path / name, 1, "--compile-cache", str(cache))
        child = _child(args)
        output = child.communicate(timeout=300)[0].decode()
        assert child.returncode == 0, output
        rows.append(read_metrics(tmp_path / name)[0])
        entries.append(len(list(cache.glob("*-cache"))))
    hits = [int(float(r["cache_hits"])) for r in rows]
    compile_s = [float(r["compile_s"]) for r in rows]
    # Programs under MIN_COMPILE_SECONDS are not written, so the second run still compiles
    # those (the ratio of compile seconds varies around 0.5 on this config).
    assert hits[0] == 0 and entries[0] > 0, (hits, entries)
    assert hits[1] > 0, (hits, entries)
    assert 0 < compile_s[1] < compile_s[0], compile_s


@pytest.mark.slow
def test_sigterm_saves_a_checkpoint_and_exits_cleanly(tmp_path):
    out = tmp_path / "run"
    child = _child(tiny_args("ppo", out, 50, "--season-steps", "256"))
    _wait_for_checkpoint(child, out, 1)
    child.send_signal(signal.SIGTERM)
    output = child.communicate(timeout=300)[0].decode()
    assert child.returncode == 128 + signal.SIGTERM, output
    assert "--resume" in output and "Traceback" not in output
    steps = sorted(int(p.name) for p in (out / "checkpoints").iterdir() if p.name.isdigit())
    seasons = {int(r["season"]) for r in read_metrics(out)}
    assert steps[-1] == max(seasons) + 1  # the last finished season is checkpointed
    assert f"season {steps[-1]} (the last finished) is saved" in output


@pytest.mark.slow
def test_a_stop_in_the_first_season_says_nothing_was_saved(tmp_path):
    """The progress line comes at the season's start; SIGTERM then, in a season far too long
    to finish, leaves no checkpoint, and the message says so."""
    out = tmp_path / "run"
    child = _child(tiny_args("ppo", out, 2, "--season-steps", "100000"))
    for line in child.stdout:
        if line.startswith(b"season 1/2 |"):
            assert b"ETA" in line
            break
    child.send_signal(signal.SIGTERM)
    output = child.communicate(timeout=300)[0].decode()
    assert child.returncode == 128 + signal.SIGTERM, output
    assert "before any season finished: nothing was saved" in output, output
    assert not (out / "checkpoints").exists() or not any((out / "checkpoints").iterdir())


def _env_workers(pid: int) -> list[int]:
    """The spawned multiprocessing children of ``pid`` (env workers, not the resource tracker)."""
    children = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        children += [int(c) for c in (task / "children").read_text().split()]
    return [c for c in children
            if b"spawn_main" in Path(f"/proc/{c}/cmdline").read_bytes()]  # fmt: skip


@pytest.mark.slow
def test_a_dead_env_worker_ends_the_run_and_resume_continues_exactly(tmp_path):
    """SIGKILL to one env worker of an IPG+HER run after the first checkpoint: the run exits 1
    within 10 s naming the worker and its envs, and --resume gives the uninterrupted run's
    rows."""
    whole, broken = tmp_path / "whole", tmp_path / "broken"

    def pooled(out: Path) -> list[str]:  # 2 env worker processes, 1 sub-env each
        args = tiny_args("ipg", out, 3, "--her", "future", "--envs-per-seed", "2")
        args[args.index("--workers") + 1] = "2"
        return args

    assert run(pooled(whole)) == 0
    child = _child(pooled(broken))
    _wait_for_checkpoint(child, broken, 1)
    os.kill(min(_env_workers(child.pid)), signal.SIGKILL)  # the training envs' first worker
    start = time.monotonic()
    output = child.communicate(timeout=60)[0].decode()
    assert time.monotonic() - start < 10 and child.returncode == 1, output
    assert "env worker" in output and "died (killed by signal 9" in output and "sub-envs" in output
    assert "Traceback" not in output
    assert run(["--resume", str(broken)]) == 0
    assert _comparable(read_metrics(broken)) == _comparable(read_metrics(whole))


@pytest.mark.slow
def test_sigint_to_the_whole_process_group_saves_and_exits(tmp_path):
    """Ctrl-C signals every process of the group, env workers included: they must survive
    so the trainer can save and close them (2 workers: the env pool, not in-process envs)."""
    out = tmp_path / "run"
    args = tiny_args("ppo", out, 50, "--season-steps", "256", "--envs-per-seed", "2")
    args[args.index("--workers") + 1] = "2"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    child = subprocess.Popen([sys.executable, str(ROOT / "experiments" / "run.py"), *args],
                             env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                             process_group=0)  # fmt: skip
    _wait_for_checkpoint(child, out, 1)
    os.killpg(child.pid, signal.SIGINT)
    output = child.communicate(timeout=300)[0].decode()
    assert child.returncode == 128 + signal.SIGINT, output
    assert "Traceback" not in output


@pytest.mark.slow
def test_a_diverging_loss_stops_the_run_with_a_message(tmp_path, capsys):
    """A learning rate of 1e30 blows the losses up in the first update: exit status 1 and a
    message naming the loss."""
    assert run(tiny_args("ppo", tmp_path / "run", 3, "--set", "agent.learning_rate=1e30")) == 1
    assert "is not finite" in capsys.readouterr().out


@pytest.mark.slow
def test_divergence_keeps_the_last_good_checkpoint(tmp_path, monkeypatch):
    """A NaN loss in season 2 stops the run; season 1's checkpoint and row stay."""
    original = PPOLearner.season_update
    calls = []

    def nan_in_second_season(self, learner, rows, counters):
        calls.append(1)
        learner, metrics = original(self, learner, rows, counters)
        if len(calls) == 2:
            check_finite({"baseline/loss": np.array([np.nan])}, np.array([True]))
        return learner, metrics

    monkeypatch.setattr(PPOLearner, "season_update", nan_in_second_season)
    out = tmp_path / "run"
    assert run(tiny_args("ppo", out, 3)) == 1
    steps = sorted(int(p.name) for p in (out / "checkpoints").iterdir() if p.name.isdigit())
    assert steps == [1] and [r["season"] for r in read_metrics(out)] == ["0"]
