"""quiet.py: PyBullet's C-level start-up lines are silenced unless JAXVIS_VERBOSE is set.

The checks run in fresh subprocesses, because the lines come from C (invisible to pytest's
``capsys``) and ``pybullet build time`` only on the first import in a process.
"""

import os
import subprocess
import sys
import textwrap

import pytest

from jaxvis.envs.quiet import VERBOSE_ENV, verbose

PYBULLET_LINES = ("pybullet build time", "argv[0]=")

KUKA_ENV = """
import gymnasium, jaxvis
env = gymnasium.make("jaxvis/KukaDiverseObject-v0")
env.reset(seed=0)
env.step(env.action_space.sample())
env.close()
"""
# Spawned workers import jaxvis.envs (so pybullet) afresh and connect there.
KUKA_WORKERS = """
from jaxvis.envs.vector import make_vector_env
envs = make_vector_env("jaxvis/KukaDiverseObject-v0", 1, 2, workers=2)
envs.reset(seed=0)
envs.step(envs.action_space.sample())
envs.close()
"""


def run_python(code: str, verbose_value: str | None = None) -> str:
    """stdout + stderr of ``python -c code``, with C stdout block-buffered as in a pipe."""
    env = dict(os.environ)
    # Unbuffered Python also unbuffers C stdio; without it, C text that is buffered while the
    # descriptors are silenced must not leak out after they are restored.
    env.pop("PYTHONUNBUFFERED", None)
    env.pop(VERBOSE_ENV, None)
    if verbose_value is not None:
        env[VERBOSE_ENV] = verbose_value
    result = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        timeout=120,
    )
    output = result.stdout.decode(errors="replace")
    assert result.returncode == 0, output
    return output


@pytest.mark.parametrize(
    ("value", "expected"),
    [(None, False), ("", False), ("0", False), ("1", True), ("yes", True)],
)
def test_verbose_reads_the_env_var(monkeypatch, value, expected):
    if value is None:
        monkeypatch.delenv(VERBOSE_ENV, raising=False)
    else:
        monkeypatch.setenv(VERBOSE_ENV, value)
    assert verbose() is expected


def test_silenced_fds_hides_fd_writes_and_restores_them():
    output = run_python(
        """
        import ctypes, os, sys
        from jaxvis.envs.quiet import silenced_fds

        def next_fd():
            fd = os.dup(0)
            os.close(fd)
            return fd

        free = next_fd()
        os.write(1, b"fd1 before\\n")
        print("python before")  # buffered: written out on entry, not lost
        with silenced_fds():
            os.write(1, b"hidden fd1\\n")
            os.write(2, b"hidden fd2\\n")
            ctypes.CDLL(None).printf(b"hidden C printf\\n")  # sits in C's stdout buffer
            print("hidden python")
        os.write(1, b"fd1 after\\n")
        os.write(2, b"fd2 after\\n")
        assert next_fd() == free, "the saved descriptors were not closed"
        """
    )
    assert output.splitlines() == ["fd1 before", "python before", "fd1 after", "fd2 after"]


@pytest.mark.parametrize("code", [KUKA_ENV, KUKA_WORKERS], ids=["gym_make", "two_workers"])
def test_kuka_start_up_lines_are_silenced(code):
    output = run_python(code)
    for line in PYBULLET_LINES:
        assert line not in output, output


@pytest.mark.parametrize(
    ("code", "processes"), [(KUKA_ENV, 1), (KUKA_WORKERS, 2)], ids=["gym_make", "two_workers"]
)
def test_jaxvis_verbose_shows_start_up_lines(code, processes):
    output = run_python(code, verbose_value="1")
    # Once per process that imports pybullet, once per connect (one env per worker here).
    for line in PYBULLET_LINES:
        assert output.count(line) == processes, output
