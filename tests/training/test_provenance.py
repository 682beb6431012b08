"""``run.json`` (``jaxvis/training/provenance.py``): what made a run, one entry per
invocation, from a real tiny run that a deadline stops and ``--resume`` finishes and from
one the watchdog stops; the git revision of checkouts made here and of directories that
are none; the exit meanings."""

from __future__ import annotations

import json
import re
import shutil
import signal
import subprocess
import sys
from datetime import datetime
from pathlib import Path

import pytest
from tiny_runs import child, run, tiny_args

import jaxvis
from jaxvis.training import provenance
from jaxvis.training.lifecycle import Interrupted, exit_meaning

HERE = Path(__file__).resolve().parent
GIT = shutil.which("git")
RUN_PY = "experiments/run.py"


@pytest.fixture(scope="module")
def boxed_then_resumed(tmp_path_factory) -> tuple[list[list[str]], list[dict]]:
    """A 2-season PPO run that ``--max-hours`` stops after season 1 (exit 75), then resumed
    to its end (exit 0): the two command lines and the ``run.json`` entries."""
    out = tmp_path_factory.mktemp("provenance") / "run"
    commands = [tiny_args("ppo", out, 2, "--max-hours", "1e-6"), ["--resume", str(out)]]
    for args, status in zip(commands, (75, 0), strict=True):
        with pytest.MonkeyPatch.context() as patch:  # sys.argv as in run.py's process
            patch.setattr(sys, "argv", [RUN_PY, *args])
            assert run(args) == status
    return commands, json.loads((out / "run.json").read_text())["invocations"]


@pytest.mark.slow
def test_an_entry_says_what_made_the_run(boxed_then_resumed):
    entry = boxed_then_resumed[1][0]
    assert entry["jaxvis_version"] == jaxvis.__version__
    commit, dirty = entry["git_commit"], entry["git_dirty"]
    assert (commit is None and dirty is None) or (
        re.fullmatch(r"[0-9a-f]{40}", commit) and isinstance(dirty, bool)
    )
    assert re.fullmatch(r"3\.\d+\.\d+.*", entry["python"])
    assert set(entry["libraries"]) == set(provenance.LIBRARIES)
    assert all(isinstance(entry["libraries"][name], str) for name in ("jax", "flax", "pybullet"))
    assert entry["devices"] and all(isinstance(d, str) for d in entry["devices"])
    assert entry["device_kinds"] and all(isinstance(k, str) for k in entry["device_kinds"])
    assert isinstance(entry["hostname"], str) and entry["hostname"]
    start, end = (datetime.fromisoformat(entry[key]) for key in ("start", "end"))
    assert start.utcoffset().total_seconds() == 0 and start <= end
    assert isinstance(entry["wall_s"], float) and 0 < entry["wall_s"] < 600


@pytest.mark.slow
def test_a_resume_appends_its_invocation_and_each_says_how_it_ended(boxed_then_resumed):
    commands, (first, second) = boxed_then_resumed
    assert (first["exit_status"], first["exit_meaning"]) == (75, "out of time")
    assert (second["exit_status"], second["exit_meaning"]) == (0, "done")
    assert first["end"] <= second["start"]
    assert [first["argv"], second["argv"]] == [[RUN_PY, *args] for args in commands]


@pytest.mark.slow
def test_a_run_the_watchdog_stops_records_its_status(tmp_path):
    """SIGTERM while the update blocks: the watchdog, not the main thread, ends the process
    (``os._exit``, no ``finally``), and the entry still gets the stop's status."""
    out = tmp_path / "run"
    process = child(["updating", *tiny_args("ppo", out, 3)], script=HERE / "stuck_run.py")
    for line in process.stdout:
        if line.startswith(b"STUCK"):
            break
    process.send_signal(signal.SIGTERM)
    output = process.communicate(timeout=60)[0].decode()
    assert process.returncode == 128 + signal.SIGTERM, output
    (entry,) = json.loads((out / "run.json").read_text())["invocations"]
    assert (entry["exit_status"], entry["exit_meaning"]) == (143, "stopped by signal 15 (SIGTERM)")
    assert entry["argv"][1:] == ["updating", *tiny_args("ppo", out, 3)]


def test_the_watchdogs_hard_stop_ends_the_entry_with_its_status(tmp_path):
    invocation = provenance.begin(tmp_path)
    hard_stop = invocation.ending(lambda reason, locked: (128 + reason.args[0], "stopped"))
    assert hard_stop(Interrupted(signal.SIGTERM), True) == (143, "stopped")
    (entry,) = json.loads((tmp_path / "run.json").read_text())["invocations"]
    assert (entry["exit_status"], entry["exit_meaning"]) == (143, "stopped by signal 15 (SIGTERM)")
    assert entry["end"] is not None and entry["wall_s"] >= 0


def test_an_unreadable_record_is_kept_aside_and_a_new_one_started(tmp_path, capsys):
    (tmp_path / "run.json").write_text("{half a fi")
    assert provenance.read_record(tmp_path) == {"invocations": []}
    assert (tmp_path / "run.json.unreadable").read_text() == "{half a fi"
    assert "could not be read" in capsys.readouterr().err


def test_a_directory_outside_git_has_no_revision(tmp_path):
    assert provenance.source_revision(tmp_path) == {"git_commit": None, "git_dirty": None}


def test_a_missing_git_gives_no_revision(monkeypatch):
    monkeypatch.setenv("PATH", "")
    assert provenance.source_revision() == {"git_commit": None, "git_dirty": None}


def _git(directory: Path, *args: str) -> str:
    command = ["git", "-C", str(directory), "-c", "user.name=t", "-c", "user.email=t@t", *args]
    return subprocess.run(command, check=True, capture_output=True, text=True).stdout.strip()


@pytest.mark.skipif(GIT is None, reason="needs git")
def test_a_checkout_gives_its_commit_and_whether_it_has_changes(tmp_path):
    package = tmp_path / "jaxvis"
    package.mkdir()
    (package / "__init__.py").write_text("")
    _git(tmp_path, "init", "-q")
    _git(tmp_path, "add", ".")
    _git(tmp_path, "commit", "-q", "-m", "first")
    head = _git(tmp_path, "rev-parse", "HEAD")
    assert provenance.source_revision(package) == {"git_commit": head, "git_dirty": False}
    (package / "__init__.py").write_text("x = 1\n")
    assert provenance.source_revision(package) == {"git_commit": head, "git_dirty": True}


@pytest.mark.skipif(GIT is None, reason="needs git")
def test_a_package_untracked_in_an_enclosing_checkout_has_no_revision(tmp_path):
    """A wheel installed into a virtual environment inside another project's checkout."""
    _git(tmp_path, "init", "-q")
    (tmp_path / "README").write_text("another project\n")
    _git(tmp_path, "add", "README")
    _git(tmp_path, "commit", "-q", "-m", "first")
    package = tmp_path / ".venv" / "site-packages" / "jaxvis"
    package.mkdir(parents=True)
    (package / "__init__.py").write_text("")
    assert provenance.source_revision(package) == {"git_commit": None, "git_dirty": None}


@pytest.mark.parametrize(
    ("code", "meaning"),
    [
        (0, "done"),
        (1, "failed"),
        (2, "bad input or an unwritable run directory"),
        (75, "out of time"),
        (130, "stopped by signal 2 (SIGINT)"),
        (143, "stopped by signal 15 (SIGTERM)"),
        (3, "unknown exit status 3"),
    ],
)
def test_exit_meaning(code, meaning):
    assert exit_meaning(code) == meaning
