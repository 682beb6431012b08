"""The README's run command (env demo) works and rejects bad input with exit code 2."""

import subprocess
import sys
from pathlib import Path

DEMO = Path(__file__).resolve().parents[1] / "experiments" / "env_demo.py"


def run_demo(*args):
    return subprocess.run(
        [sys.executable, str(DEMO), *args], capture_output=True, text=True, timeout=120
    )


def test_demo_finishes_the_requested_episodes():
    result = run_demo("--env", "reach", "--policy", "random", "--envs", "2", "--episodes", "3")
    assert result.returncode == 0, result.stderr
    assert "jaxvis/ImageReach-v0: 2 sub-envs, observations (16, 16, 3) uint8" in result.stdout
    assert result.stdout.count("episode return") >= 3
    assert "episodes," in result.stdout.splitlines()[-1]


def test_demo_bad_input_exits_2():
    unknown = run_demo("--env", "cartpole")
    assert unknown.returncode == 2 and "unknown --env 'cartpole'" in unknown.stderr
    bad_policy = run_demo("--policy", "smart")
    assert bad_policy.returncode == 2 and "--policy must be one of" in bad_policy.stderr
    bad_count = run_demo("--episodes", "0")
    assert bad_count.returncode == 2 and "--episodes must be >= 1" in bad_count.stderr
