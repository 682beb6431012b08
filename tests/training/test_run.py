"""``experiments/run.py`` end to end on the cheap ImageReach task with tiny sizes: every
algorithm with and without HER and with other feature nets, the metrics file, exact resume
after SIGKILL, deadlines, the compilation cache and divergence. Signals, dead and hung env
workers and full disks: tests/training/test_lifecycle.py."""

from __future__ import annotations

import math
import signal

import numpy as np
import pytest
from tiny_runs import (
    child,
    comparable,
    read_metrics,
    run,
    tiny_args,
    wait_for_checkpoint,
)

from jaxvis.training.build import AGENTS
from jaxvis.training.learners import PPOLearner, check_finite
from jaxvis.training.loop import metric_columns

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
    ("ppo", ["--stack", "3", "--lstm", "--eval-mode", "both"]),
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
    mode = extra[extra.index("--eval-mode") + 1] if "--eval-mode" in extra else "deterministic"
    assert tuple(rows[0]) == metric_columns(algo, her != "none", mode)
    assert ("val_sampled_score" in rows[0]) == (mode == "both")
    if her != "none":  # the fraction of relabelled copies rewarded
        assert all(0.0 <= float(r["her/relabel_reward_rate"]) <= 1.0 for r in rows)
    # A metric an update may leave undefined (IPG's critic/q_gap, when no replay batch holds
    # both a success and a failure) is NaN or finite; every other is finite.
    sparse = getattr(AGENTS[algo], "sparse_metrics", ())
    for row in rows:
        for name, value in row.items():
            ok = math.isfinite(float(value)) or (name in sparse and math.isnan(float(value)))
            assert value != "" and ok, (name, value)
        # The season's update seconds: within the run's wall time; SAC may be in warm-up.
        update_s, wall = float(row["update_s"]), float(row["wall_time"])
        assert 0.0 <= update_s <= wall and (update_s > 0.0 or algo == "sac"), row
    assert (out / "config.json").is_file() and any((out / "tensorboard").iterdir())


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["sac"])
def test_resume_after_sigkill_gives_the_uninterrupted_metrics(tmp_path, algo):
    """Kill -9 after the first checkpoint, resume, and get exactly the uninterrupted run's
    rows (seasons after the checkpoint are rewritten, none lost or duplicated). IPG's case
    is the dead env worker's below."""
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    assert run(tiny_args(algo, whole, 3, "--her", "future")) == 0
    process = child(tiny_args(algo, killed, 3, "--her", "future"))
    wait_for_checkpoint(process, killed, 1)
    process.send_signal(signal.SIGKILL)
    process.communicate()
    assert run(["--resume", str(killed)]) == 0
    assert comparable(read_metrics(killed)) == comparable(read_metrics(whole))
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
    assert comparable(read_metrics(boxed)) == comparable(read_metrics(whole))


@pytest.mark.slow
def test_a_second_run_loads_its_programs_from_the_compilation_cache(tmp_path):
    """Two runs of one config with --compile-cache DIR, each in a fresh process: the first
    fills DIR and loads nothing from it, the second loads season 0's programs from it
    (``cache_hits``). (That it then compiles for less time is a timing, which varies with the
    machine's load: a figure for ``benchmarks/``, not a test.)"""
    cache = tmp_path / "cache"
    rows, entries = [], []
    for name in ("first", "second"):
        args = tiny_args("ppo", tmp_path / name, 1, "--compile-cache", str(cache))
        process = child(args)
        output = process.communicate(timeout=300)[0].decode()
        assert process.returncode == 0, output
        rows.append(read_metrics(tmp_path / name)[0])
        entries.append(len(list(cache.glob("*-cache"))))
    hits = [int(float(r["cache_hits"])) for r in rows]
    # Programs under MIN_COMPILE_SECONDS are not written, so the second run still compiles
    # those, and may write some that compiled slower this time.
    assert hits[0] == 0 and entries[0] > 0, (hits, entries)
    assert hits[1] > 0, (hits, entries)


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
