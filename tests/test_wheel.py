"""The built wheel is the whole tool: installed (not editable) into a fresh venv and run from a
directory outside the checkout, ``jaxvis`` lists its subcommands, names the shipped sweeps,
prints a sweep's block commands, trains a tiny run and reports on it.

The venv reuses this interpreter's installed dependencies through a ``.pth`` file (so nothing
but the build backend is fetched, and pip caches that), and the wheel goes in with
``--no-deps``: the test is of what the wheel holds, not of dependency resolution. A ``.pth``
line only adds its directory to ``sys.path``, so the checkout's editable install (whose hook
is itself a ``.pth`` file in that directory) is not loaded.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from jaxvis.commands import COMMANDS

ROOT = Path(__file__).resolve().parents[1]
BUILD_FILES = ("pyproject.toml", "README.md", "LICENSE")
# The smallest run tests/training/tiny_runs.py trains (PPO: no replay buffer to fill).
TINY_TRAIN = [
    *("--algo", "ppo", "--env", "reach", "--seeds", "1", "--seasons", "1"),
    *("--season-steps", "32", "--eval-episodes", "2", "--workers", "1", "--envs-per-seed", "1"),
    *("--set", "agent.num_epochs=1", "--set", "agent.num_minibatches=2"),
    *("--set", "agent.network.conv_filters=[4, 4, 4]"),
    *("--set", "agent.network.torso_hidden=[16, 16, 16]"),
]


def run(command: list[str], cwd: Path, timeout: float = 300) -> str:
    """``command``'s output; asserts that it exited 0. The checkout is not on its path."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    done = subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)  # fmt: skip
    assert done.returncode == 0, f"{command}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    return done.stdout


def build_wheel(tmp: Path) -> Path:
    """The wheel built from a copy of the package's own files (no build output in the
    checkout)."""
    source = tmp / "source"
    source.mkdir()
    for name in BUILD_FILES:
        shutil.copy(ROOT / name, source / name)
    shutil.copytree(ROOT / "jaxvis", source / "jaxvis",
                    ignore=shutil.ignore_patterns("__pycache__"))  # fmt: skip
    command = [sys.executable, "-m", "pip", "wheel", str(source), "--no-deps", "-q"]
    run([*command, "-w", str(tmp / "dist")], tmp)
    (wheel,) = (tmp / "dist").glob("jaxvis-*.whl")
    return wheel


def install(wheel: Path, tmp: Path) -> Path:
    """A fresh venv holding ``wheel``, with this interpreter's packages on its path; its
    ``bin`` directory."""
    venv = tmp / "venv"
    run([sys.executable, "-m", "venv", "--without-pip", str(venv)], tmp)
    python = venv / "bin" / "python"
    purelib = run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                  tmp).strip()  # fmt: skip
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (Path(purelib) / "jaxvis-test-deps.pth").write_text("\n".join(sorted(deps)) + "\n")
    pip = [sys.executable, "-m", "pip", "--python", str(python), "install", "-q"]
    run([*pip, "--no-deps", "--no-index", str(wheel)], tmp)
    return venv / "bin"


@pytest.mark.slow
def test_the_installed_wheel_trains_sweeps_and_reports_from_anywhere(tmp_path):
    bin_dir = install(build_wheel(tmp_path), tmp_path)
    jaxvis = str(bin_dir / "jaxvis")
    work = tmp_path / "work"  # outside the checkout: nothing of it is on the path here
    work.mkdir()
    where = run([str(bin_dir / "python"), "-c", "import jaxvis; print(jaxvis.__file__)"], work)
    assert Path(where.strip()).is_relative_to(tmp_path / "venv")

    usage = run([jaxvis, "--help"], work)
    assert all(f"\n  {name} " in usage for name in COMMANDS), usage
    listed = run([jaxvis, "sweep", "kuka_headline", "--list"], work).splitlines()
    assert [line.split(":")[0] for line in listed] == ["ppo", "ipg", "ipg-her-future"]
    commands = run([jaxvis, "sweep", "probe_mechanism", "--print-commands"], work).splitlines()
    assert len(commands) == 16  # 8 points x 2 blocks of 5 seeds
    assert all(" -m jaxvis train --resume " in command for command in commands)
    assert (work / "sweeps" / "store").is_dir()  # planned: every block's config is written

    run([jaxvis, "train", *TINY_TRAIN, "--out", "run"], work)
    assert (work / "run" / "metrics.csv").read_text().count("\n") == 2  # header + 1 seed-season
    printed = run([jaxvis, "report", "run", "--out", "plots", "--reps", "100"], work)
    assert "| ppo | jaxvis/ImageReach-v0 | 1 | 1 |" in printed
    assert {p.name for p in (work / "plots").iterdir()} >= {"table.md", "curves.png"}
