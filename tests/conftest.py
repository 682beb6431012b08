"""Shared fixtures: tiny real training runs that several script tests read."""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import jax
import pytest

# Most of this suite's time is XLA compiling many small programs that then run for
# milliseconds; without most optimisations they compile about 30 % faster. Tests marked
# ``learning`` run long jitted training loops (about 14x slower unoptimised) and get full
# optimisation. The flag is read at compile time; subprocesses inherit it from here.
os.environ["JAX_DISABLE_MOST_OPTIMIZATIONS"] = "1"
# The runs the suite starts (run.py and sweeps, in subprocesses and in-process through
# run_training, which turns it on for the rest of its process) share one persistent
# compilation cache of the suite's own, empty when it starts and removed when it ends: many of
# them compile the same programs, which then load from disk, while every program still
# compiles once per suite, so compile-time regressions still show. The user's cache is never
# touched. xdist workers inherit the controller's directory; tests/training/test_run.py tests
# the cache itself with directories of its own.
if "PYTEST_XDIST_WORKER" not in os.environ:
    os.environ["JAXVIS_COMPILE_CACHE"] = tempfile.mkdtemp(prefix="jaxvis-test-compile-cache-")
    _OWN_CACHE = True
else:
    os.environ.setdefault("JAXVIS_COMPILE_CACHE", "off")
    _OWN_CACHE = False


def pytest_unconfigure(config):
    if _OWN_CACHE:
        shutil.rmtree(os.environ["JAXVIS_COMPILE_CACHE"], ignore_errors=True)


@pytest.fixture(autouse=True)
def xla_optimisation(request):
    learning = request.node.get_closest_marker("learning") is not None
    jax.config.update("jax_disable_most_optimizations", not learning)
    yield
    jax.config.update("jax_disable_most_optimizations", True)


ROOT = Path(__file__).resolve().parents[1]
TINY_RUN = [
    *("--algo", "ipg", "--env", "reach", "--season-steps", "32"),
    *("--eval-episodes", "2", "--workers", "1", "--set", "agent.num_epochs=1"),
    *("--set", "agent.replay_batch_size=8", "--set", "agent.network.conv_filters=[4,4,4]"),
    *("--set", "agent.network.torso_hidden=[16,16,16]"),
]


@pytest.fixture(scope="session")
def tiny_runs(tmp_path_factory) -> dict[str, Path]:
    """A plain 2-seed, 3-season run and a 3-seed, 2-season luong arch-1 run, trained side by
    side (different seed and season counts on purpose)."""
    root = tmp_path_factory.mktemp("runs")
    extras = {
        "plain": ["--seeds", "2", "--seasons", "3"],
        "luong": ["--seeds", "3", "--seasons", "2", "--attention", "luong", "--arch", "1"],
    }
    with contextlib.ExitStack() as stack:
        # Log files, not pipes: a full pipe would block one run while we wait on the other.
        logs = {name: stack.enter_context(open(root / f"{name}.log", "w")) for name in extras}
        processes = {
            name: subprocess.Popen(
                [sys.executable, str(ROOT / "experiments" / "run.py"), *TINY_RUN, *extra]
                + ["--out", str(root / name)],
                stdout=logs[name],
                stderr=subprocess.STDOUT,
            )
            for name, extra in extras.items()
        }
        codes = {name: process.wait(timeout=300) for name, process in processes.items()}
    for name, code in codes.items():
        assert code == 0, (root / f"{name}.log").read_text()[-3000:]
    return {name: root / name for name in extras}


def pytest_collection_modifyitems(config, items):
    """pytest-xdist groups (``--dist loadgroup`` in pyproject.toml): one group per test file,
    so a file's module fixtures are built once, except that every test reading the tiny runs
    joins one group, so the session fixture trains them once rather than once per worker.
    Those tests are marked ``slow``: the fixture trains for a minute before the first of them.

    xdist hands groups out in the order they first appear here (``--no-loadscope-reorder``),
    so the items are sorted longest-first by a proxy: groups holding the most ``slow`` tests
    (the learning tests and long rollouts), then the most tests. A long group handed out last
    would leave the other worker idle until it ends; short groups last fill the gaps.
    """
    groups: dict[str, list[pytest.Item]] = {}
    for item in items:
        shared = "tiny_runs" in item.fixturenames
        group = "tiny_runs" if shared else item.path.name
        item.add_marker(pytest.mark.xdist_group(group))
        if shared:
            item.add_marker(pytest.mark.slow)
        groups.setdefault(group, []).append(item)

    def longest_first(group: str) -> tuple[int, int, str]:
        members = groups[group]
        slow = sum(item.get_closest_marker("slow") is not None for item in members)
        return -slow, -len(members), group

    items[:] = [item for group in sorted(groups, key=longest_first) for item in groups[group]]
