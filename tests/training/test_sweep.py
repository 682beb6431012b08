"""Sweeps (``jaxvis.sweeps``, ``jaxvis sweep``): the shipped configs expand, a grid expands as
documented, and a tiny real sweep on ImageReach runs locally and on a local Ray, resumes
unfinished points and skips finished ones."""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import shlex
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from jaxvis.checkpoint import MANIFEST
from jaxvis.commands import sweep as sweep_command
from jaxvis.sweeps import runners
from jaxvis.sweeps.driver import block_commands, block_outcome, run_sweep
from jaxvis.sweeps.process import CLAIMS_FILENAME, run_point
from jaxvis.sweeps.spec import expand, load_sweep, shipped_sweeps, sweep_path
from jaxvis.sweeps.store import SweepBook, block_name, block_status, method_dir, plan
from jaxvis.training.config import CHANCE_ALGOS, method_key, read_config, write_config

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = sorted(shipped_sweeps().values())
SWEEP_COMMAND = [sys.executable, "-m", "jaxvis", "sweep"]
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
    # The paper's 5, the chance levels, the probe mechanism study, the Kuka headline and the
    # second round (the faithful pair, SAC on Kuka, the Racecar pair).
    assert len(CONFIGS) == 11
    for path in CONFIGS:
        sweep = load_sweep(path)
        assert sweep.points, path
        assert len({p.name for p in sweep.points}) == len(sweep.points)
        for point in sweep.points:
            # The paper's points: at least 5 seeds, as the paper (docs/protocol.md §17); a
            # chance level is a fixed policy, whose 1000 episodes need no more seeds.
            chance = point.config.algo in CHANCE_ALGOS
            assert point.config.seeds >= (2 if chance else 5), (path, point.name)


def test_the_paper_grids_have_the_papers_points():
    by_file = {path.stem: load_sweep(path) for path in CONFIGS}
    attention = by_file["attention"].points
    assert {(p.config.agent.network.attention, p.config.agent.network.arch) for p in attention} == {
        ("none", 0),
        *((kind, arch) for kind in ("luong", "bahdanau") for arch in range(4)),
    }
    assert all(p.config.her_name == "future" and p.config.algo == "ipg" for p in attention)
    strategies = {p.config.her_name for p in by_file["her_strategies"].points}
    assert strategies == {"none", "success", "final", "future", "success-F", "final-F", "future-F"}
    kuka = [(p.config.algo, p.config.her_name) for p in by_file["algorithms_kuka"].points]
    assert kuka[:4] == [("sac", "none"), ("ppo", "none"), ("ipg", "none"), ("ipg", "future")]
    assert by_file["algorithms_racecar"].points[0].config.env == "jaxvis/RacecarZED40-v0"
    stacks = {
        (p.config.agent.network.frame_stack, p.config.agent.network.use_lstm)
        for p in by_file["stacking"].points
    }
    assert stacks == {(1, False), (7, False), (7, True)}


def test_the_studies_run_what_they_say():
    by_file = {path.stem: load_sweep(path) for path in CONFIGS}
    probe = {p.name: p.config for p in by_file["probe_mechanism"].points}
    her = {name: c.her and (c.her_name, c.her.threshold, c.her.threshold_scale)
           for name, c in probe.items()}  # fmt: skip
    assert her == {
        "ipg": None,
        "ppo": None,
        "sac": None,
        "ipg-her-future": ("future", 0.6, "absolute"),
        "ipg-her-final": ("final", 0.6, "absolute"),
        "ipg-her-success": ("success", 0.6, "absolute"),
        "ipg-her-future-F": ("future-F", 0.3, "absolute"),
        "ipg-her-future-F-median": ("future-F", 0.3, "median"),
    }
    # Every IPG point shares the networks and optimiser; only HER differs.
    ipg = {name: c for name, c in probe.items() if c.algo == "ipg"}
    widths = {(c.agent.network.conv_filters, c.agent.learning_rate) for c in ipg.values()}
    assert widths == {((8, 8, 8), 1e-3)}
    assert all(c.env == "jaxvis/ImageReachGoalEasy-v0" and c.seeds == 10 for c in probe.values())
    headline = by_file["kuka_headline"].points
    assert [(p.config.algo, p.config.her_name) for p in headline] == [
        ("ppo", "none"),
        ("ipg", "none"),
        ("ipg", "future"),
    ]
    shape = {
        (c.seeds, c.envs_per_seed, c.seasons, c.season_steps, c.eval_episodes)
        for c in (p.config for p in headline)
    }
    # 4 envs per seed: the calibrated layout (a sweep does not pick run.py's automatic count)
    assert shape == {(5, 4, 20, 1024, 10)}


SECOND_ROUND = ("faithful_kuka", "kuka_sac", "racecar_pair")


def test_the_second_round_has_the_headline_s_layout():
    by_file = {path.stem: load_sweep(path) for path in CONFIGS}
    configs = {name: [p.config for p in by_file[name].points] for name in SECOND_ROUND}
    assert [(c.algo, c.env) for c in configs["racecar_pair"]] == [
        ("ppo", "jaxvis/RacecarZED40-v0"), ("ipg", "jaxvis/RacecarZED40-v0")]  # fmt: skip
    assert [c.algo for c in configs["kuka_sac"]] == ["sac"]
    faithful = configs["faithful_kuka"]
    assert [c.algo for c in faithful] == ["ppo", "ipg"]
    assert all(c.agent.likelihood == "clipped_action" for c in faithful)
    assert faithful[1].agent.critic_broadcast and faithful[1].eval_mode == "sampled"
    for name, seasons in (("faithful_kuka", 20), ("kuka_sac", 20), ("racecar_pair", 25)):
        shape = {(c.seeds, c.envs_per_seed, c.seasons, c.season_steps, c.eval_episodes)
                 for c in configs[name]}  # fmt: skip
        assert shape == {(5, 4, seasons, 1024, 10)}, name
        assert {p.options["seed_block"] for p in by_file[name].points} == {1}, name


def test_the_paper_files_list_26_distinct_configurations_in_32_points():
    studies = ("chance", "probe_mechanism", "kuka_headline", *SECOND_ROUND)
    paper = [path for path in CONFIGS if path.stem not in studies]
    keys = [method_key(p.config) for path in paper for p in load_sweep(path).points]
    assert (len(keys), len(set(keys))) == (32, 26)  # the store runs each of the 26 once


def test_set_seed_runs_one_block_that_pools_with_the_full_sweeps(tmp_path):
    """``--set seed=K --seeds 1`` (README, "A study in time-boxed chunks") names exactly the
    block ``seeds-K-K`` of the full sweep: the same config and the same store directory."""
    path = "kuka_headline"
    full = {p.name: p for p in load_sweep(path).points}
    store = tmp_path / "store"
    for point in load_sweep(path, {"seeds": 1, "set": {"seed": 3}}).points:
        (block,) = point.blocks()
        assert block_name(block) == "seeds-3-3"
        assert block == full[point.name].blocks()[3]
        assert method_dir(store, point) == method_dir(store, full[point.name])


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


def test_plan_writes_the_config_and_resumes_every_block_in_the_store(tmp_path):
    data = {"base": {"env": "reach", "lstm": True, "stack": 3, "seeds": 3, "seed_block": 2}}
    data["points"] = [{"algo": "ppo", "name": "p"}]
    data["base"]["set"] = {"agent.network.conv_filters": [4, 4, 4]}
    sweep = expand(data, "x")
    book = SweepBook(tmp_path / "out" / "sweep.json", "x")
    (tmp_path / "out").mkdir()
    tasks = plan(sweep, tmp_path / "out", tmp_path / "store", book)
    assert [t.name for t in tasks] == ["p/seeds-0-1", "p/seeds-2-2"]
    method = (tmp_path / "out" / "p").resolve()
    assert method.parent == (tmp_path / "store").resolve()
    first = read_config(tasks[0].run_dir)  # the config the sweep built, written as it is
    assert (first.seed, first.seeds, first.agent.network.frame_stack) == (0, 2, 3)
    assert first.agent.network.conv_filters == (4, 4, 4) and first.agent.network.use_lstm
    assert (read_config(tasks[1].run_dir).seed, read_config(tasks[1].run_dir).seeds) == (2, 1)
    assert tasks[0].argv[:4] == (sys.executable, "-m", "jaxvis", "train")
    assert tasks[0].argv[4:] == ("--resume", str(tasks[0].run_dir), "--seasons", "35")
    assert tasks[0].cpus == 3  # 2 seeds x 1 env, plus the learner


def test_a_directory_of_another_config_is_refused(tmp_path):
    (ppo,) = expand({"base": {"env": "reach", "algo": "ppo"}}, "x").points
    (ipg,) = expand({"base": {"env": "reach", "algo": "ipg"}}, "x").points
    assert block_status(ppo.config, tmp_path / "run") == "pending"
    write_config(ppo.config, tmp_path / "run")
    assert block_status(ppo.config, tmp_path / "run") == "started"
    with pytest.raises(ValueError, match="another config"):
        block_status(ipg.config, tmp_path / "run")
    (tmp_path / "out" / "p").mkdir(parents=True)  # a plain directory where the link goes
    with pytest.raises(ValueError, match="not a link into the point store"):
        plan(expand({"points": [{"name": "p", "env": "reach"}]}, "x"), tmp_path / "out",
             tmp_path / "store", SweepBook(tmp_path / "out" / "sweep.json", "x"))  # fmt: skip


class FakeRuns:
    """run_point stand-in: records each started block and seals its last checkpoint."""

    def __init__(self, code: int = 0, signum: int = 0):
        self.started, self.calls, self.code, self.signum = [], [], code, signum

    def __call__(self, argv, log_path, stop_path, deadline=None, cpus=None):
        self.calls.append({"argv": argv, "deadline": deadline, "stop": stop_path})
        if deadline is not None and deadline <= time.time():
            return None, 0.0, 0
        run_dir = Path(argv[argv.index("--resume") + 1])
        self.started.append(f"{run_dir.parent.name.rsplit('-', 1)[0]}/{run_dir.name}")
        if self.code == 0:
            sealed = run_dir / "checkpoints" / argv[argv.index("--seasons") + 1] / MANIFEST
            sealed.parent.mkdir(parents=True)
            sealed.write_text("{}")
        return self.code, 1.0, self.signum


def test_identical_points_across_sweep_files_run_once_and_history_grows(tmp_path, monkeypatch):
    fake = FakeRuns()
    monkeypatch.setattr(runners, "run_point", fake)
    first = expand({**TINY, "name": "a"}, "a.yaml")
    # Another file: the same PPO config under another name (and other workers, which do
    # not make another method), plus a duplicate of it inside the file.
    other = {"name": "b", "base": {**TINY["base"], "workers": 2}, "points": [
        {"name": "ppo-again", "algo": "ppo"}, {"name": "ppo-twice", "algo": "ppo"}]}  # fmt: skip
    second = expand(other, "b.yaml")
    assert run_sweep(first, tmp_path / "a") == 0
    assert fake.started == ["ppo/seeds-0-0", "ipg/seeds-0-0"]
    assert run_sweep(second, tmp_path / "b") == 0
    assert len(fake.started) == 2  # both of b's points were a's ppo, finished
    assert (tmp_path / "b" / "ppo-again").resolve() == (tmp_path / "a" / "ppo").resolve()
    assert (tmp_path / "b" / "ppo-twice").resolve() == (tmp_path / "a" / "ppo").resolve()
    assert statuses(tmp_path / "b") == {"ppo-again": "finished", "ppo-twice": "finished"}
    # A longer protocol extends the finished blocks; sweep.json keeps both attempts.
    longer = expand({**TINY, "name": "a"}, "a.yaml", {"seasons": 3})
    assert run_sweep(longer, tmp_path / "a") == 0
    attempts = json.loads((tmp_path / "a" / "sweep.json").read_text())["blocks"]
    assert [a["exit_code"] for a in attempts["ppo/seeds-0-0"]["attempts"]] == [0, 0]
    assert fake.calls[-1]["argv"][-2:] == ("--seasons", "3")


def test_the_deadline_stops_the_sweep_with_exit_75_before_the_next_block(tmp_path, monkeypatch):
    fake = FakeRuns(code=75)  # the first block stops at its deadline
    monkeypatch.setattr(runners, "run_point", fake)
    assert run_sweep(expand(TINY, "t.yaml"), tmp_path, max_hours=0.5) == 75
    assert fake.started == ["ppo/seeds-0-0"]
    assert 0 < fake.calls[0]["deadline"] - time.time() <= 1800
    assert statuses(tmp_path) == {"ppo": "out of time", "ipg": "pending"}
    fake.code = 0
    assert run_sweep(expand(TINY, "t.yaml"), tmp_path, max_hours=1e-9) == 75
    assert len(fake.started) == 1  # the deadline had passed: nothing started


def test_run_point_passes_the_deadline_pins_cpus_and_forwards_the_stop_file(tmp_path):
    log, stop = tmp_path / "log", tmp_path / ".stop"
    show = "import os, sys; print(sys.argv[1:], sorted(os.sched_getaffinity(0)))"
    code, _, signum = run_point([sys.executable, "-c", show], str(log), str(stop),
                                time.time() + 360.0, cpus=1)  # fmt: skip
    arguments, cpus = log.read_text().rsplit("]", 2)[:2]
    assert (code, signum) == (0, 0) and "'--max-hours', '0.1" in arguments
    assert len(cpus.strip(" [").split(",")) == 1  # one core claimed, and given back:
    assert json.loads((Path(os.environ.get("TMPDIR", "/tmp")) / CLAIMS_FILENAME).read_text()) == {}
    wait = "import signal, sys, time; signal.signal(15, lambda *a: sys.exit(7)); time.sleep(60)"
    stop.write_text("15")
    assert run_point([sys.executable, "-c", wait], str(log), str(stop)) == (None, 0.0, 0)
    stop.unlink()
    writer = threading.Timer(1.0, stop.write_text, ("15",))
    writer.start()
    code, wall, signum = run_point([sys.executable, "-c", wait], str(log), str(stop))
    assert (code, signum) == (7, 15) and wall < 30


def test_a_run_killed_without_a_word_is_recorded_as_killed_by_its_signal(tmp_path):
    """The OOM killer's SIGKILL leaves the run no chance to speak: Popen's -9 is recorded as
    such, apart from the run's own failures and stops."""
    log, stop = tmp_path / "log", tmp_path / ".stop"
    code, _, _ = run_point([sys.executable, "-c", "import os; os.kill(os.getpid(), 9)"],
                           str(log), str(stop))  # fmt: skip
    assert code == -signal.SIGKILL and block_outcome(code) == "killed by SIGKILL"
    outcomes = {c: block_outcome(c) for c in (0, 1, 75, 130, 143, -15)}
    assert outcomes == {0: "finished", 1: "failed", 75: "out of time", 130: "interrupted",
                        143: "interrupted", -15: "killed by SIGTERM"}  # fmt: skip


def sweep(config: Path, out: Path, *extra: str, timeout: float = 600):
    return subprocess.run(
        [*SWEEP_COMMAND, str(config), "--out", str(out), *extra],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def seasons_per_seed(run_dir: Path) -> list[tuple[int, int]]:
    with open(run_dir / "metrics.csv", newline="") as handle:
        return sorted((int(r["seed"]), int(r["season"])) for r in csv.DictReader(handle))


def statuses(out: Path) -> dict[str, str]:
    """``{point: status}`` of a sweep whose points are one block each."""
    blocks = json.loads((out / "sweep.json").read_text())["blocks"]
    return {name.split("/")[0]: entry["status"] for name, entry in blocks.items()}


@pytest.mark.slow
def test_tiny_sweep_runs_seed_blocks_and_skips_finished_ones(tmp_path):
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump({**TINY, "points": TINY["points"][:1]}))
    out = tmp_path / "sweep"
    first = sweep(config, out, "--seeds", "2", "--seed-block", "1")
    assert first.returncode == 0, first.stdout + first.stderr
    blocks = ["seeds-0-0", "seeds-1-1"]
    assert sorted(p.name for p in (out / "ppo").iterdir() if p.is_dir()) == blocks
    for seed, block in enumerate(blocks):  # each block one seed, its own global seed
        assert seasons_per_seed(out / "ppo" / block) == [(0, 0)]
        assert read_config(out / "ppo" / block).seed == seed
    rows = [(out / "ppo" / b / "metrics.csv").read_text().splitlines()[1] for b in blocks]
    assert rows[0] != rows[1]

    logs = {b: (out / "ppo" / f"{b}.log").stat().st_mtime for b in blocks}
    again = sweep(config, out, "--seeds", "2", "--seed-block", "1")
    assert again.returncode == 0, again.stdout + again.stderr
    assert "finished (exit" not in again.stdout  # nothing ran
    assert {b: (out / "ppo" / f"{b}.log").stat().st_mtime for b in blocks} == logs


def interrupt_after_first_season(command: list[str], run_dir: Path, signum: int):
    """Starts ``command``, sends it ``signum`` once ``run_dir`` saved season 1, and returns
    the finished process and its output."""
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    first_season = run_dir / "checkpoints" / "1"
    # Generous: with other work on the 2 cores a local Ray and the run's first season have
    # taken over 300 s (alone: about 20 s).
    deadline = time.time() + 900
    while not first_season.is_dir() and time.time() < deadline and process.poll() is None:
        time.sleep(0.1)
    assert first_season.is_dir(), process.communicate()[0]
    os.kill(process.pid, signum)
    output, _ = process.communicate(timeout=900)
    return process, output


@pytest.mark.slow
@pytest.mark.parametrize("ray", [False, True], ids=["local", "ray"])
def test_a_signal_stops_the_sweep_after_the_run_saves_and_a_rerun_finishes_it(tmp_path, ray):
    if ray and importlib.util.find_spec("ray") is None:
        pytest.skip("ray is not installed (pip install -e '.[ray]')")
    config = tmp_path / "tiny.yaml"
    tiny = {**TINY, "base": {**TINY["base"], "seasons": 8}, "points": TINY["points"][:1]}
    config.write_text(yaml.safe_dump(tiny))
    out = tmp_path / "sweep"
    run_dir = out / "ppo" / "seeds-0-0"
    command = [*SWEEP_COMMAND, str(config), "--out", str(out)]
    signum = signal.SIGINT if ray else signal.SIGTERM
    process, output = interrupt_after_first_season(
        command + (["--ray", "local"] if ray else []), run_dir, signum
    )
    assert process.returncode == 128 + signum, output
    done = len(seasons_per_seed(run_dir))
    assert seasons_per_seed(run_dir) == [(0, s) for s in range(done)]
    assert (run_dir / "checkpoints" / str(done)).is_dir()  # the season it stopped in saved
    # Normally the signal lands seasons before the end; a run signalled in its last season
    # finishes it (the sweep still exits 128 + signal, as test_a_signal_in_a_runs_last_season...).
    assert statuses(out) == {"ppo": "interrupted" if done < 8 else "finished"}
    rerun = sweep(config, out)
    assert rerun.returncode == 0, rerun.stdout + rerun.stderr
    # Resumed after the saved season: nothing lost, nothing run twice.
    assert seasons_per_seed(run_dir) == [(0, s) for s in range(8)]


def test_a_signal_in_a_runs_last_season_still_stops_the_sweep(tmp_path, monkeypatch):
    """The run finishes its last season and exits 0; the sweep must not start the next point."""
    fake = FakeRuns(signum=signal.SIGTERM)
    monkeypatch.setattr(runners, "run_point", fake)
    code = run_sweep(expand(TINY, "tiny.yaml"), tmp_path / "out")
    assert code == 128 + signal.SIGTERM
    assert fake.started == ["ppo/seeds-0-0"]
    assert statuses(tmp_path / "out") == {"ppo": "finished", "ipg": "pending"}


def test_cli_errors_give_exit_2(tmp_path, capsys):
    def error_of(*argv) -> str:  # in-process: the command's main, as jaxvis calls it
        try:
            code = sweep_command.main([str(a) for a in argv])
        except SystemExit as exit_info:  # argparse's own errors
            code = exit_info.code
        assert code == 2
        return capsys.readouterr().err

    bad = tmp_path / "bad.yaml"
    bad.write_text("base: {algorithm: ppo}\n")
    out = ("--out", tmp_path / "out")
    assert "unknown options ['algorithm']" in error_of(bad, *out)
    assert "could not be read" in error_of(tmp_path / "missing.yaml", *out)
    good = CONFIGS[0]
    assert "no such points" in error_of(good, *out, "--only", "nope")
    assert "seeds=0" in error_of(good, *out, "--seeds", "0")
    assert "seed_block=0" in error_of(good, *out, "--seed-block", "0")
    assert "--max-hours -1.0" in error_of(good, *out, "--max-hours", "-1")
    assert "invalid int value" in error_of(good, *out, "--seeds", "x")


def test_a_shipped_sweep_is_named_by_its_stem_or_its_checkout_path(tmp_path, monkeypatch):
    shipped = shipped_sweeps()["kuka_headline"]
    assert shipped.parent.parts[-3:] == ("jaxvis", "sweeps", "configs")
    monkeypatch.chdir(tmp_path)  # no checkout here: the names still resolve to the package
    for name in ("kuka_headline", "kuka_headline.yaml", "experiments/configs/kuka_headline.yaml"):
        assert sweep_path(name) == shipped
    assert (ROOT / "experiments" / "configs" / "kuka_headline.yaml").resolve() == shipped
    with pytest.raises(
        ValueError, match="no shipped sweep has that name; shipped: .*kuka_headline"
    ):
        sweep_path("kuka_headlines")


def test_print_commands_gives_one_resumable_command_per_unfinished_block(tmp_path, capsys):
    out, store = tmp_path / "sweep", tmp_path / "store"
    data = {**TINY, "base": {**TINY["base"], "seeds": 3, "seed_block": 2}}
    sweep = expand(data, "tiny.yaml")
    commands = block_commands(sweep, out, store, max_hours=1.5)
    assert len(commands) == 4  # 2 points x blocks seeds-0-1, seeds-2-2
    argv, redirect = commands[0].split(" >> ")
    words = shlex.split(argv)
    run_dir = Path(words[words.index("--resume") + 1])
    assert words[:4] == [sys.executable, "-m", "jaxvis", "train"] and run_dir.is_absolute()
    assert words[-4:] == ["--seasons", "1", "--max-hours", "1.5"]
    assert read_config(run_dir).seeds == 2  # planned: the run gets the config the sweep built
    assert redirect == f"{run_dir.parent / 'seeds-0-1.log'} 2>&1"
    sealed = run_dir / "checkpoints" / "1" / MANIFEST  # that block finishes ...
    sealed.parent.mkdir(parents=True)
    sealed.write_text("{}")
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(data))
    argv = [str(config), "--out", str(out), "--store", str(store), "--print-commands"]
    assert sweep_command.main(argv) == 0
    printed = capsys.readouterr().out.splitlines()  # ... and is no longer printed
    assert printed == [c.replace(" --max-hours 1.5", "") for c in commands[1:]]


def test_the_old_module_still_exports_the_sweep_api():
    from jaxvis.training import sweep as old

    assert old.run_sweep is run_sweep and old.load_sweep is load_sweep
    assert old.run_point is run_point and old.SweepBook is SweepBook
