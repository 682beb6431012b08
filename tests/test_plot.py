"""experiments/plot.py turns two tiny real runs into curves.png and table.md, and refuses bad
input with exit status 2."""

from __future__ import annotations

import importlib.util
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "experiments" / "plot.py"
spec = importlib.util.spec_from_file_location("plot", SCRIPT)
plot = importlib.util.module_from_spec(spec)
spec.loader.exec_module(plot)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def runs(tiny_runs) -> tuple[Path, Path]:
    return tiny_runs["plain"], tiny_runs["luong"]


def table_rows(table: str) -> list[list[str]]:
    """The body cells of every Markdown table in ``table``."""
    rows = [line.strip("|").split("|") for line in table.splitlines() if line.startswith("|")]
    return [[cell.strip() for cell in row] for row in rows if not set(row[0]) <= {"-"}]


def numbers(cells: list[str]) -> list[float]:
    return [float(n) for cell in cells for n in re.findall(r"-?\d+\.\d+", cell)]


def test_writes_a_png_and_a_table_with_both_runs(runs, tmp_path, capsys):
    out = tmp_path / "plots"
    assert plot.main([*map(str, runs), "--out", str(out), "--reps", "200"]) == 0
    assert (out / "curves.png").read_bytes()[:8] == PNG_MAGIC
    table = (out / "table.md").read_text()
    assert table in capsys.readouterr().out
    results, improvement = table.split("## Probability of improvement")
    rows = {row[0]: row for row in table_rows(results)[1:]}
    assert set(rows) == {"ipg", "ipg+luong-1"}
    assert rows["ipg"][1:4] == ["jaxvis/ImageReach-v0", "2", "3"]
    assert rows["ipg+luong-1"][2:4] == ["3", "2"]
    for row in rows.values():
        values = numbers(row[4:])
        assert len(values) == 8 and all(map(math.isfinite, values))
    pairs = table_rows(improvement)[1:]
    assert {(row[1], row[2]) for row in pairs} == {("ipg", "ipg+luong-1"), ("ipg+luong-1", "ipg")}
    for row in pairs:
        point, low, high = numbers(row[3:])
        assert 0.0 <= low <= point <= high <= 1.0


def test_labels_and_last_are_used(runs, tmp_path, capsys):
    out = tmp_path / "plots"
    args = [*map(str, runs), "--out", str(out), "--labels", "A,B", "--last", "1", "--reps", "20"]
    assert plot.main(args) == 0
    table = (out / "table.md").read_text()
    assert "| A |" in table and "| B |" in table and "last 1 seasons" in table


def test_read_curves_fills_missing_cells_with_nan(tmp_path):
    # Seed 1 stopped after season 0; seed 0's season 1 was repeated on resume (last row wins).
    header = "seed,season,season_score,mean_season_score,val_score"
    rows = [header, "0,0,1,1,0.5", "1,0,0,0,0.25", "0,1,0,0.5,0.1", "0,1,1,1,0.75"]
    (tmp_path / "metrics.csv").write_text("\n".join(rows) + "\n")
    curves = plot.read_curves(tmp_path)
    np.testing.assert_array_equal(curves["val_score"], [[0.5, 0.75], [0.25, np.nan]])
    np.testing.assert_array_equal(curves["mean_season_score"], [[1, 1], [0, np.nan]])


@pytest.mark.parametrize("broken", ["no config.json", "header-only metrics.csv"])
def test_a_broken_run_directory_exits_2(runs, tmp_path, capsys, broken):
    bare = tmp_path / "bare"
    bare.mkdir()
    if broken == "no config.json":
        shutil.copy(runs[0] / "metrics.csv", bare)
    else:
        shutil.copy(runs[0] / "config.json", bare)
        header = (runs[0] / "metrics.csv").read_text().splitlines()[0]
        (bare / "metrics.csv").write_text(header + "\n")
    with pytest.raises(SystemExit) as exit_info:
        plot.main([str(bare), "--out", str(tmp_path)])
    assert exit_info.value.code == 2
    assert "plot.py: error:" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("extra", "message"),
    [(["--labels", "only-one"], "--labels has 1 labels"), (["--last", "0"], "--last=0")],
)
def test_bad_options_exit_2(runs, tmp_path, capsys, extra, message):
    with pytest.raises(SystemExit) as exit_info:
        plot.main([*map(str, runs), "--out", str(tmp_path), *extra])
    assert exit_info.value.code == 2
    assert f"plot.py: error: {message}" in capsys.readouterr().err


def test_the_script_refuses_a_non_run_directory(tmp_path):
    result = subprocess.run(
        [sys.executable, str(SCRIPT), str(tmp_path / "nothing"), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2
    assert "plot.py: error:" in result.stderr and "no metrics.csv" in result.stderr


def test_the_committed_kuka_results_are_run_directories():
    """The README's reduced-protocol table is plot.py's output on these directories."""
    dirs = sorted((ROOT / "docs" / "runs").glob("kuka_*/*"))
    assert len(dirs) == 7
    for run_dir in dirs:
        curves = plot.read_curves(run_dir)
        assert curves["val_score"].shape == (3, 3), run_dir
        assert plot.read_config(run_dir).env == "jaxvis/KukaDiverseObject-v0"
