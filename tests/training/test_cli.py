"""The run.py command line: malformed invocations, good ones, --resume, exit code 2."""

import os
from pathlib import Path

import pytest

from jaxvis.agents.ipg.config import IPGConfig
from jaxvis.agents.sac.config import SACConfig
from jaxvis.envs.quiet import VERBOSE_ENV
from jaxvis.training.cli import CliError, CliPaths, main_exit_code, parse_cli
from jaxvis.training.compilation import default_cache_dir
from jaxvis.training.config import (
    CONFIG_FILENAME,
    RunConfig,
    auto_envs_per_seed,
    build_run_config,
    write_config,
)
from jaxvis.training.run import run_training


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    """A clean cwd so default ``runs/...`` directories land in tmp_path."""
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.fixture
def run_dir(workdir):
    """A run directory as the loop leaves it: config.json of a 2-seed SAC run, 5 seasons."""
    path = workdir / "old-run"
    write_config(build_run_config({"algo": "sac", "seeds": 2, "seasons": 5}), path)
    return path


def _files(workdir: Path) -> dict[str, str]:
    (workdir / "not-empty").mkdir()
    (workdir / "not-empty" / "x.txt").write_text("x")
    (workdir / "plain-file").write_text("x")
    (workdir / "bad.yaml").write_text("agent: [1, 2\n")
    (workdir / "unknown.yaml").write_text("agent:\n  gama: 0.9\n")
    (workdir / "foreign").mkdir()
    (workdir / "foreign" / CONFIG_FILENAME).write_text('{"lr": 1}')
    return {"workdir": str(workdir)}


MALFORMED = [
    (["--algo", "dqn"], r"--algo: invalid choice: 'dqn'.*'sac', 'ppo', 'ipg'"),
    (["--her", "sometimes"], r"--her: invalid choice: 'sometimes'.*'future-F'"),
    (["--env", "cartpole"], r"RunConfig.env='cartpole' is not allowed.*\(it is not registered\)"),
    (
        ["--env", "CartPole-v1"],
        r"env='CartPole-v1' is not allowed.*\(its action space Discrete\(2\) is not a 1-D",
    ),
    (["--attention", "dot"], r"--attention: invalid choice: 'dot'.*'luong'"),
    (["--arch", "4"], r"--arch: invalid choice: 4 \(choose from 0, 1, 2, 3\)"),
    (["--seed-path", "pmap"], r"--seed-path: invalid choice: 'pmap'"),
    (["--update-loop", "fast"], r"--update-loop: invalid choice: 'fast'"),
    (["--preset", "paper"], r"--preset: invalid choice: 'paper'"),
    (["--seeds", "abc"], r"--seeds: invalid int value: 'abc'"),
    (["--bogus"], r"unrecognized arguments: --bogus"),
    (["--algo", "ppo", "--her", "future"], r"RunConfig\.her='future'.*algo='ppo'"),
    (["--lstm"], r"use_lstm=True needs frame_stack >= 2, got 1"),
    (["--lstm", "--stack", "1"], r"use_lstm=True needs frame_stack >= 2"),
    (["--stack", "0"], r"NetworkConfig\.frame_stack=0 is not allowed; allowed: int >= 1"),
    (["--seeds", "0"], r"RunConfig\.seeds=0 is not allowed; allowed: int >= 1"),
    (["--envs-per-seed", "-2"], r"RunConfig\.envs_per_seed=-2 is not allowed"),
    (["--envs-per-seed", "many"], r"--envs-per-seed: 'many' is not an int or 'auto'"),
    (["--max-hours", "0"], r"--max-hours 0\.0 is not allowed; allowed: hours > 0"),
    (["--workers", "0"], r"RunConfig\.workers=0 is not allowed"),
    (["--seasons", "0"], r"RunConfig\.seasons=0 is not allowed"),
    (["--season-steps", "0"], r"season_steps=0 is not allowed"),
    (["--eval-episodes", "0"], r"RunConfig\.eval_episodes=0 is not allowed"),
    (["--checkpoint-every", "0"], r"RunConfig\.checkpoint_every=0 is not allowed"),
    (["--seed", "-1"], r"RunConfig\.seed=-1 is not allowed; allowed: int >= 0"),
    (["--set", "seedz=3"], r"unknown key 'RunConfig\.seedz'; allowed: algo, her, env"),
    (["--set", "seeds=abc"], r"RunConfig\.seeds: expected int, got 'abc'"),
    (["--set", "agent.network.attention=3"], r"agent\.network\.attention: expected str, got 3"),
    (["--set", "seeds"], r"--set 'seeds': expected key\.path=value"),
    (["--config", "{workdir}/unknown.yaml"], r"unknown key 'RunConfig\.agent\.gama'"),
    (["--config", "{workdir}/bad.yaml"], r"bad\.yaml' could not be read"),
    (["--config", "{workdir}/missing.toml"], r"missing\.toml' could not be read"),
    (["--config", "{workdir}/plain-file"], r"allowed: \.yaml, \.yml, \.toml"),
    (["--out", "{workdir}/not-empty"], r"--out '.*not-empty' is not empty"),
    (["--out", "{workdir}/plain-file"], r"--out '.*plain-file' is not a directory"),
    (["--out", "{workdir}/plain-file/sub"], r"--out '.*plain-file/sub' is not writable"),
    (["--resume", "{workdir}/nowhere"], r"--resume '.*nowhere' is not a run directory"),
    (["--resume", "{workdir}/foreign"], r"--resume '.*foreign' is not a jaxvis run"),
    (["--resume", "{workdir}/old-run", "--out", "{workdir}/x"], r"--out and --resume"),
    (["--resume", "{workdir}/old-run", "--seeds", "3"], r"differ.*seeds=3 \(run: 2\)"),
    (["--resume", "{workdir}/old-run", "--algo", "ipg"], r"algo='ipg' differs.*'sac'"),
    (["--resume", "{workdir}/old-run", "--seasons", "4"], r"seasons=4 is below the run's 5"),
    (["--resume", "{workdir}/old-run", "--preset", "code"], r"--preset cannot be combined"),
]


@pytest.mark.parametrize(("argv", "pattern"), MALFORMED, ids=[" ".join(a) for a, _ in MALFORMED])
def test_malformed_invocation_raises_one_line_cli_error(run_dir, argv, pattern):
    names = _files(run_dir.parent)
    with pytest.raises(CliError, match=pattern) as info:
        parse_cli([arg.format(**names) for arg in argv])
    assert "\n" not in str(info.value)


def test_main_exit_code_prints_one_line_and_returns_2(workdir, capsys):
    def never(config, paths):
        raise AssertionError("main must not run on a bad command line")

    assert main_exit_code(never, ["--algo", "dqn"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith("run.py: error: argument --algo: invalid choice: 'dqn'")
    assert captured.err.count("\n") == 1 and "Traceback" not in captured.err


def test_main_exit_code_runs_main_on_a_good_command_line(workdir):
    seen = []
    assert main_exit_code(lambda c, p: seen.append((c, p)) or 0, ["--seeds", "2"]) == 0
    assert seen[0][0].seeds == 2


def test_help_names_every_choice(capsys):
    with pytest.raises(SystemExit) as info:
        parse_cli(["--help"])
    assert info.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    for choice in (
        "{sac,ppo,ipg,random,zero}",
        "{none,future,final,success,future-F,final-F,success-F}",  # replay.her.HER_NAMES
        "{none,luong,bahdanau}",
        "{0,1,2,3}",
        "{auto,vmap,sequential}",
        "{auto,scan,host,minibatch}",
        "{code,paper-table,original}",
        "kuka-test",
        "racecar = jaxvis/RacecarZED40-v0",
        "reach",
        "jaxvis/RacecarZED-v0",
    ):
        assert choice in text, choice


def test_defaults_and_default_out_dir(workdir):
    config, paths = parse_cli([])
    assert config == RunConfig(envs_per_seed=auto_envs_per_seed(1, 1024))
    assert paths.resume is False
    assert paths.out.parent == Path("runs") and paths.out.name.startswith("ipg-none-")
    assert not paths.out.exists()  # parsing creates nothing


def test_options_aliases_and_out(workdir):
    argv = "--algo sac --env kuka-test --attention luong --arch 3 --seeds 4 --envs-per-seed 2"
    argv += " --workers 4 --seasons 3 --season-steps 64 --eval-episodes 5 --checkpoint-every 2"
    argv += " --seed-path vmap --update-loop host --seed 7 --out fresh"
    config, paths = parse_cli(argv.split())
    assert type(config.agent) is SACConfig
    assert config.env == "jaxvis/KukaDiverseObjectTest-v0"
    assert (config.agent.network.attention, config.agent.network.arch) == ("luong", 3)
    assert (config.seeds, config.envs_per_seed, config.workers, config.seasons) == (4, 2, 4, 3)
    assert (config.season_steps, config.eval_episodes, config.checkpoint_every) == (64, 5, 2)
    assert (config.seed_path, config.update_loop, config.seed) == ("vmap", "host", 7)
    # The compilation cache defaults to $JAXVIS_COMPILE_CACHE (the suite's own, tests/conftest.py).
    assert paths == CliPaths(out=Path("fresh"), resume=False, compile_cache=default_cache_dir())


def test_an_existing_empty_out_dir_is_fine(workdir):
    (workdir / "empty").mkdir()
    assert parse_cli(["--out", "empty"])[1].out == Path("empty")


def test_stack_lstm_and_paper_table(workdir):
    config, _ = parse_cli(["--algo", "ppo", "--stack", "7", "--lstm", "--preset", "paper-table"])
    assert (config.agent.network.frame_stack, config.agent.network.use_lstm) == (7, True)
    assert (config.agent.gamma, config.agent.learning_rate) == (0.995, 0.002)


def test_config_file_then_set_override_order(workdir):
    (workdir / "over.toml").write_text("seeds = 3\n[agent]\ngamma = 0.9\nlearning_rate = 1e-3\n")
    argv = ["--seeds", "5", "--config", "over.toml", "--set", "agent.gamma=0.8"]
    config, _ = parse_cli(argv)
    assert (config.seeds, config.agent.gamma, config.agent.learning_rate) == (3, 0.8, 1e-3)
    assert type(config.agent) is IPGConfig


def test_resume_loads_the_config_and_may_raise_seasons(run_dir):
    config, paths = parse_cli(["--resume", str(run_dir)])
    assert paths == CliPaths(out=run_dir, resume=True, compile_cache=default_cache_dir())
    assert (config.algo, config.seeds, config.seasons) == ("sac", 2, 5)
    # Options that agree with the run are accepted; --seasons may extend it.
    config, _ = parse_cli(["--resume", str(run_dir), "--algo", "sac", "--seeds", "2"])
    assert config.seasons == 5
    config, _ = parse_cli(["--resume", str(run_dir), "--seasons", "9"])
    assert config.seasons == 9
    assert config == build_run_config({"algo": "sac", "seeds": 2, "seasons": 9})


def test_resume_names_every_changed_field(run_dir):
    argv = ["--resume", str(run_dir), "--attention", "luong", "--set", "agent.gamma=0.5"]
    with pytest.raises(CliError, match=r"agent\.gamma=0\.5 \(run: 0\.993\)") as info:
        parse_cli(argv)
    assert "agent.network.attention='luong' (run: 'none')" in str(info.value)


@pytest.mark.parametrize(
    ("cpus", "seeds", "envs"),
    [(2, 1, 4), (2, 2, 2), (2, 5, 1), (16, 1, 8), (16, 2, 8), (16, 5, 4)],
)
def test_auto_envs_per_seed_uses_the_cores(cpus, seeds, envs):
    """Two sub-envs per core over the seeds, at most 8, dividing the 1024-step season."""
    assert auto_envs_per_seed(seeds, 1024, cpus=cpus) == envs


def test_envs_per_seed_auto_is_the_default_and_an_int_or_a_config_file_wins(workdir, capsys):
    auto = auto_envs_per_seed(2, 1024)
    assert parse_cli(["--seeds", "2"])[0].envs_per_seed == auto
    assert f"--envs-per-seed auto: {auto} envs per seed" in capsys.readouterr().out
    assert parse_cli(["--seeds", "2", "--envs-per-seed", "auto"])[0].envs_per_seed == auto
    assert parse_cli(["--envs-per-seed", "3", "--season-steps", "96"])[0].envs_per_seed == 3
    assert parse_cli(["--set", "envs_per_seed=2"])[0].envs_per_seed == 2


def test_verbose_lets_pybullet_print(workdir, monkeypatch):
    monkeypatch.delenv(VERBOSE_ENV, raising=False)
    parse_cli([])
    assert VERBOSE_ENV not in os.environ
    parse_cli(["--verbose"])
    assert os.environ[VERBOSE_ENV] == "1"


def test_an_unwritable_run_dir_is_a_one_line_error_before_any_env(capsys):
    config = build_run_config({"env": "reach", "seasons": 1})
    assert run_training(config, Path("/proc/forbidden/run"), resume=False) == 2
    err = capsys.readouterr().err
    assert err.startswith("run.py: error: cannot write the run directory '/proc/forbidden/run'")
    assert err.count("\n") == 1 and "Traceback" not in err
