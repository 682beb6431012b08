"""The ``jaxvis`` dispatcher: its help lists every subcommand without importing JAX or
PyBullet, a bad or missing command exits 2, a command whose module is not installed says so,
and ``python -m jaxvis`` and the checkout's ``experiments/*.py`` wrappers are the same
command."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import jaxvis.commands as commands

ROOT = Path(__file__).resolve().parents[1]
WRAPPERS = {"run": "train", "sweep": "sweep", "plot": "report", "visualize": "visualize",
            "policy_modes": "eval", "chance_levels": "chance"}  # fmt: skip


def test_help_lists_every_command_and_imports_neither_jax_nor_pybullet():
    code = (
        "import sys; from jaxvis.commands import main; main(['--help']);"
        " print(sorted(m for m in sys.modules if m.split('.')[0] in ('jax', 'pybullet')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    *usage, imported = out.stdout.strip().splitlines()
    assert imported == "[]"
    for name, command in commands.COMMANDS.items():
        assert f"  {name:<9}  {command.summary}" in usage


@pytest.mark.parametrize(("argv", "problem"), [([], "no command given"),
                                               (["trian"], "unknown command 'trian'")])  # fmt: skip
def test_a_missing_or_unknown_command_exits_2(capsys, argv, problem):
    assert commands.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: jaxvis COMMAND") and f"jaxvis: error: {problem}" in err


def test_a_command_whose_module_is_not_installed_exits_2(capsys, monkeypatch):
    missing = commands.Command("jaxvis.no_such_module", "a command not in this installation")
    monkeypatch.setitem(commands.COMMANDS, "record", missing)
    assert commands.main(["record", "RUN"]) == 2
    assert "jaxvis record: error: this installation has no jaxvis.no_such_module module" in (
        capsys.readouterr().err
    )


def test_the_command_passes_its_arguments_and_exit_status_on(capsys):
    assert commands.main(["sweep", "no_such_sweep", "--list"]) == 2
    assert "jaxvis sweep: error: sweep file 'no_such_sweep' could not be read" in (
        capsys.readouterr().err
    )


@pytest.mark.parametrize("script", sorted(WRAPPERS))
def test_the_checkout_scripts_are_the_command(script):
    """Each wrapper's --help is its subcommand's (``python -m jaxvis`` runs in the sweep
    tests, the installed ``jaxvis`` in tests/test_wheel.py)."""
    command = [sys.executable, str(ROOT / "experiments" / f"{script}.py"), "--help"]
    out = subprocess.run(command, capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.startswith(f"usage: jaxvis {WRAPPERS[script]} ")
