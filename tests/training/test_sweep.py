"""Sweeps: the shipped configs expand, a grid expands as documented, and a tiny real sweep on
ImageReach runs locally and on a local Ray, resumes unfinished points and skips finished ones."""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

import jaxvis.training.sweep as sweep_module
from jaxvis.training.sweep import (
    expand,
    load_sweep,
    point_status,
    run_argv,
)

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = sorted((ROOT / "experiments" / "configs").glob("*.yaml"))
SWEEP_SCRIPT = ROOT / "experiments" / "sweep.py"
TINY_SET = {
    "agent.num_epochs": 1,
    "agent.num_minibatches": 2,
    "agent.network.conv_filters": [4, 4, 4],
    "agent.network.torso_hidden": [16, 16, 16],
}
TINY = {
    "name": "tiny",
    "base": {
        "env": "reach",
        "seeds": 1,
        "seasons": 1,
        "season-steps": 16,
        "eval-episodes": 1,
        "workers": 1,
        "set": TINY_SET,
    },
    "points": [
        {"name": "ppo", "algo": "ppo"},
        {"name": "ipg", "algo": "ipg", "set": {"agent.replay_batch_size": 8}},
    ],
}


def test_every_shipped_config_loads_and_expands():
    assert len(CONFIGS) == 5
    for path in CONFIGS:
        sweep = load_sweep(path)
        assert sweep.points, path
        assert len({p.name for p in sweep.points}) == len(sweep.points)
        for point in sweep.points:
            # At least 5 seeds, as the paper (docs/protocol.md §17).
            assert point.config.seeds >= 5, (path, point.name)


def test_the_paper_grids_have_the_papers_points():
    by_file = {path.stem: load_sweep(path) for path in CONFIGS}
    attention = by_file["attention"].points
    assert {(p.config.agent.network.attention, p.config.agent.network.arch) for p in attention} == {
        ("none", 0),
        *((kind, arch) for kind in ("luong", "bahdanau") for arch in range(4)),
    }
    assert all(p.config.her == "future" and p.config.algo == "ipg" for p in attention)
    strategies = {p.config.her for p in by_file["her_strategies"].points}
    assert strategies == {"none", "success", "final", "future", "success-F", "final-F", "future-F"}
    kuka = [(p.config.algo, p.config.her) for p in by_file["algorithms_kuka"].points]
    assert kuka[:4] == [("sac", "none"), ("ppo", "none"), ("ipg", "none"), ("ipg", "future")]
    assert by_file["algorithms_racecar"].points[0].config.env == "jaxvis/RacecarZED40-v0"
    stacks = {
        (p.config.agent.network.frame_stack, p.config.agent.network.use_lstm)
        for p in by_file["stacking"].points
    }
    assert stacks == {(1, False), (7, False), (7, True)}


def test_grid_crosses_points_in_order_and_later_layers_win():
    data = {
        "base": {"env": "reach", "seeds": 2},
        "points": [{"algo": "ppo"}, {"algo": "ipg", "seeds": 3}],
        "grid": {"season-steps": [32, 64]},
    }
    points = expand(data, "test.yaml").points
    assert [p.name for p in points] == [
        "algo-ppo_season_steps-32",
        "algo-ppo_season_steps-64",
        "algo-ipg_seeds-3_season_steps-32",
        "algo-ipg_seeds-3_season_steps-64",
    ]
    assert [p.config.season_steps for p in points] == [32, 64, 32, 64]
    assert [p.config.seeds for p in points] == [2, 2, 3, 3]  # the point beats the base ...
    overridden = expand(data, "test.yaml", {"seeds": 4}).points
    assert [p.config.seeds for p in overridden] == [4, 4, 4, 4]  # ... the command beats both


def test_duplicate_names_unknown_keys_and_bad_points_are_refused():
    with pytest.raises(ValueError, match="share the run names"):
        expand({"points": [{"name": "a", "env": "reach"}, {"name": "a", "env": "reach"}]}, "x")
    with pytest.raises(ValueError, match="unknown keys \\['grids'\\]"):
        expand({"grids": {}}, "x")
    with pytest.raises(ValueError, match="unknown options \\['algorithm'\\]"):
        expand({"base": {"algorithm": "ppo"}}, "x")
    with pytest.raises(ValueError, match="grid 'algo' must be a non-empty list"):
        expand({"grid": {"algo": "ppo"}}, "x")
    with pytest.raises(ValueError, match="point 'algo-ppo_her-future'.*her"):
        expand({"base": {"env": "reach"}, "points": [{"algo": "ppo", "her": "future"}]}, "x")


def test_overrides_and_set_mappings_merge():
    data = {
        "base": {"env": "reach", "seeds": 2, "set": {"agent.gamma": 0.9}},
        "points": [{"algo": "ppo", "set": {"agent.gae_lambda": 0.5}}],
    }
    (point,) = expand(data, "x", {"seeds": 4, "set": {"agent.learning_rate": 1e-3}}).points
    assert point.config.seeds == 4
    assert (point.config.agent.gamma, point.config.agent.gae_lambda) == (0.9, 0.5)
    assert point.config.agent.learning_rate == 1e-3
    assert point.name == "algo-ppo_agent.gae_lambda-0.5"


def test_run_argv_builds_new_runs_and_resumes(tmp_path):
    data = {"base": {"env": "reach", "lstm": True, "stack": 3}, "points": [{"algo": "ppo"}]}
    data["base"]["set"] = {"agent.network.conv_filters": [4, 4, 4]}
    (point,) = expand(data, "x").points
    argv = run_argv(point, tmp_path / "run", "pending")
    assert argv[:3] == [sys.executable, "-m", "jaxvis.training.run"]
    assert "--lstm" in argv and argv[argv.index("--stack") + 1] == "3"
    assert argv[argv.index("--set") + 1] == "agent.network.conv_filters=[4, 4, 4]"
    assert argv[-2:] == ["--out", str(tmp_path / "run")]
    # The point's envs per seed, not run.py's auto count (points may share the machine).
    assert argv[argv.index("--envs-per-seed") + 1] == "1"
    resume = run_argv(point, tmp_path / "run", "started")
    assert resume[3:] == ["--resume", str(tmp_path / "run"), "--seasons", "35"]


def test_a_directory_of_another_config_is_refused(tmp_path):
    from jaxvis.training.config import write_config

    (ppo,) = expand({"base": {"env": "reach", "algo": "ppo"}}, "x").points
    (ipg,) = expand({"base": {"env": "reach", "algo": "ipg"}}, "x").points
    assert point_status(ppo, tmp_path / "run") == "pending"
    write_config(ppo.config, tmp_path / "run")
    assert point_status(ppo, tmp_path / "run") == "started"
    with pytest.raises(ValueError, match="another config"):
        point_status(ipg, tmp_path / "run")


def sweep(config: Path, out: Path, *extra: str, timeout: float = 600):
    return subprocess.run(
        [sys.executable, str(SWEEP_SCRIPT), str(config), "--out", str(out), *extra],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def seasons_per_seed(run_dir: Path) -> list[tuple[int, int]]:
    with open(run_dir / "metrics.csv", newline="") as handle:
        return sorted((int(r["seed"]), int(r["season"])) for r in csv.DictReader(handle))


def statuses(out: Path) -> dict[str, str]:
    points = json.loads((out / "sweep.json").read_text())["points"]
    return {name: entry["status"] for name, entry in points.items()}


@pytest.mark.slow
def test_tiny_sweep_runs_locally_resumes_on_ray_and_skips_finished_points(tmp_path):
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(TINY))
    out = tmp_path / "sweep"
    first = sweep(config, out)
    assert first.returncode == 0, first.stdout + first.stderr
    names = ["ppo", "ipg"]
    assert statuses(out) == dict.fromkeys(names, "finished")
    for name in names:
        assert seasons_per_seed(out / name) == [(0, 0)]

    if importlib.util.find_spec("ray") is None:
        pytest.skip("ray is not installed (pip install -e '.[ray]')")
    extended = sweep(config, out, "--seasons", "2", "--ray", "local")
    assert extended.returncode == 0, extended.stdout + extended.stderr
    for name in names:  # resumed from season 1, not restarted: one row per seed per season
        assert seasons_per_seed(out / name) == [(0, 0), (0, 1)]
        assert (out / name / "checkpoints" / "2").is_dir()

    logs = {name: (out / f"{name}.log").stat().st_mtime for name in names}
    again = sweep(config, out, "--seasons", "2")
    assert again.returncode == 0, again.stdout + again.stderr
    assert "finished (exit" not in again.stdout  # nothing ran
    assert {name: (out / f"{name}.log").stat().st_mtime for name in names} == logs
    assert statuses(out) == dict.fromkeys(names, "finished")


@pytest.mark.slow
def test_sigterm_stops_the_sweep_after_the_run_saves_and_a_rerun_finishes_it(tmp_path):
    config = tmp_path / "tiny.yaml"
    tiny = {**TINY, "base": {**TINY["base"], "seasons": 8}, "points": TINY["points"][:1]}
    config.write_text(yaml.safe_dump(tiny))
    out = tmp_path / "sweep"
    command = [sys.executable, str(SWEEP_SCRIPT), str(config), "--out", str(out)]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    first_season = out / "ppo" / "checkpoints" / "1"
    deadline = time.time() + 300
    while not first_season.is_dir() and time.time() < deadline and process.poll() is None:
        time.sleep(0.1)
    assert first_season.is_dir(), process.communicate()[0]
    os.kill(process.pid, signal.SIGTERM)
    output, _ = process.communicate(timeout=300)
    assert process.returncode == 128 + signal.SIGTERM, output
    done = len(seasons_per_seed(out / "ppo"))
    assert seasons_per_seed(out / "ppo") == [(0, s) for s in range(done)]
    assert (out / "ppo" / "checkpoints" / str(done)).is_dir()  # the season it stopped in saved
    # Normally the signal lands seasons before the end; a run signalled in its last season
    # finishes it (the sweep still exits 143, as test_a_signal_in_a_runs_last_season...).
    assert statuses(out) == {"ppo": "interrupted" if done < 8 else "finished"}
    rerun = sweep(config, out)
    assert rerun.returncode == 0, rerun.stdout + rerun.stderr
    # Resumed after the saved season: nothing lost, nothing run twice.
    assert seasons_per_seed(out / "ppo") == [(0, s) for s in range(8)]


def test_a_signal_in_a_runs_last_season_still_stops_the_sweep(tmp_path, monkeypatch):
    """The run finishes its last season and exits 0; the sweep must not start the next point."""
    started = []

    def fake_run_point(argv, log_path):
        started.append(Path(log_path).stem)
        return 0, 1.0, signal.SIGTERM

    monkeypatch.setattr(sweep_module, "run_point", fake_run_point)
    code = sweep_module.run_sweep(expand(TINY, "tiny.yaml"), tmp_path)
    assert code == 128 + signal.SIGTERM
    assert started == ["ppo"]
    assert statuses(tmp_path) == {"ppo": "finished", "ipg": "pending"}


def test_cli_errors_give_exit_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("base: {algorithm: ppo}\n")
    result = sweep(bad, tmp_path / "out", timeout=120)
    assert result.returncode == 2 and "unknown options ['algorithm']" in result.stderr
    result = sweep(tmp_path / "missing.yaml", tmp_path / "out", timeout=120)
    assert result.returncode == 2 and "could not be read" in result.stderr
    good = CONFIGS[0]
    result = sweep(good, tmp_path / "out", "--only", "nope", timeout=120)
    assert result.returncode == 2 and "no such points" in result.stderr
    result = sweep(good, tmp_path / "out", "--seeds", "0", timeout=120)
    assert result.returncode == 2 and "seeds=0" in result.stderr
