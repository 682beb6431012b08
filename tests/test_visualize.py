"""``jaxvis visualize`` and ``jaxvis eval`` on tiny real runs: maps.png, episodes.gif, both
policy modes, bad input."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from jaxvis.commands import eval as policy_modes
from jaxvis.commands import visualize

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "experiments" / "visualize.py"  # the checkout's wrapper of jaxvis visualize

PNG_MAGIC, GIF_MAGIC = b"\x89PNG\r\n\x1a\n", (b"GIF87a", b"GIF89a")


@pytest.fixture(scope="module")
def run_dir(tiny_runs) -> Path:
    """The tiny luong arch-1 run (3 seeds, 2 seasons: checkpoints 1 and 2)."""
    return tiny_runs["luong"]


def _assert_outputs(out: Path) -> None:
    assert (out / "maps.png").read_bytes()[:8] == PNG_MAGIC
    assert (out / "episodes.gif").read_bytes()[:6] in GIF_MAGIC


def test_script_writes_maps_and_gif_into_the_run(run_dir):
    command = [sys.executable, str(SCRIPT), str(run_dir), "--frames", "2", "--episodes", "1"]
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    out = run_dir / "visualize"
    # pybullet prints its own lines to stdout too.
    lines = done.stdout.splitlines()
    assert str(out / "maps.png") in lines and str(out / "episodes.gif") in lines
    _assert_outputs(out)


def test_a_checkpoint_step_directory(run_dir, tmp_path, capsys):
    step_dir = run_dir / "checkpoints" / "1"
    argv = [str(step_dir), "--frames", "1", "--episodes", "1", "--out", str(tmp_path)]
    assert visualize.main(argv) == 0
    assert str(tmp_path / "maps.png") in capsys.readouterr().out
    _assert_outputs(tmp_path)


def test_bad_paths_and_seed_index_exit_2(run_dir, tmp_path, capsys):
    assert visualize.main([str(tmp_path)]) == 2
    assert "jaxvis visualize: error:" in capsys.readouterr().err
    assert visualize.main([str(run_dir / "checkpoints" / "7")]) == 2
    assert "season=7 is not allowed" in capsys.readouterr().err
    assert visualize.main([str(run_dir), "--seed-index", "3"]) == 2
    assert "--seed-index=3 is not allowed" in capsys.readouterr().err


def test_frames_below_one_exit_2(run_dir, capsys):
    with pytest.raises(SystemExit) as exit_info:
        visualize.main([str(run_dir), "--frames", "0"])
    assert exit_info.value.code == 2
    assert "jaxvis visualize: error: --frames=0 is not allowed" in capsys.readouterr().err


def test_policy_modes_scores_each_seed_sampled_and_deterministic(tiny_runs, capsys):
    assert policy_modes.main([str(tiny_runs["plain"]), "--episodes", "2"]) == 0
    rows = [line.split("|")[1:-1] for line in capsys.readouterr().out.splitlines()[4:]]
    assert [(r[0].strip(), r[1].strip()) for r in rows] == [
        (seed, mode) for seed in ("0", "1") for mode in ("sampled", "deterministic")
    ]
    for _, mode, success, mu, sigma, clipped in rows:
        assert 0 <= float(success) <= 1 and float(mu) >= 0 and float(sigma) > 0
        assert (
            clipped.strip() == "-" if mode.strip() == "deterministic" else 0 <= float(clipped) <= 1
        )


def test_policy_modes_reads_an_export_where_the_checkpoints_are_gone(tiny_runs, tmp_path, capsys):
    """A committed run keeps config.json and policy/ only: both modes score from the export
    as from the checkpoint."""
    source = tiny_runs["plain"]
    assert policy_modes.main([str(source), "--episodes", "2"]) == 0
    from_checkpoint = capsys.readouterr().out.splitlines()[2:]
    committed = tmp_path / "committed"
    committed.mkdir()
    for name in ("config.json", "policy"):
        copy = shutil.copytree if (source / name).is_dir() else shutil.copy
        copy(source / name, committed / name)
    assert policy_modes.main([str(committed), "--episodes", "2"]) == 0
    assert capsys.readouterr().out.splitlines()[2:] == from_checkpoint


def test_policy_modes_refuses_what_it_cannot_read(tmp_path, capsys):
    assert policy_modes.main([str(tmp_path)]) == 2
    assert "jaxvis eval: error:" in capsys.readouterr().err
