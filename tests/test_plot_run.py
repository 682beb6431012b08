"""experiments/plot_run.py draws a PNG from run directories and refuses non-runs."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "plot_run.py"
spec = importlib.util.spec_from_file_location("plot_run", SCRIPT)
plot_run = importlib.util.module_from_spec(spec)
spec.loader.exec_module(plot_run)


def write_metrics(run_dir: Path) -> None:
    run_dir.mkdir()
    rows = ["seed,season,season_score,val_score"]
    rows += [
        f"{seed},{season},{season + seed},{2 * season}" for season in range(3) for seed in (0, 1)
    ]
    (run_dir / "metrics.csv").write_text("\n".join(rows) + "\n")


def test_reads_seed_by_season_curves(tmp_path):
    write_metrics(tmp_path / "run")
    curves = plot_run.read_curves(tmp_path / "run")
    np.testing.assert_array_equal(curves["season_score"], [[0, 1, 2], [1, 2, 3]])
    np.testing.assert_array_equal(curves["val_score"], [[0, 2, 4], [0, 2, 4]])


def test_writes_a_png_and_refuses_a_directory_without_metrics(tmp_path):
    write_metrics(tmp_path / "run")
    out = tmp_path / "curves.png"
    assert plot_run.main([str(tmp_path / "run"), "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert plot_run.main([str(tmp_path / "nothing"), "--out", str(out)]) == 2
