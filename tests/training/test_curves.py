"""write_curves: a PNG from metrics.csv (NaN gaps included), and None without rows or matplotlib."""

import csv
import json
import sys

from jaxvis.training.curves import write_curves

COLUMNS = (
    "seed",
    "season",
    "env_steps",
    "season_score",
    "mean_season_score",
    "val_score",
    "mean_val_score",
)


def write_metrics(run_dir, scores):
    """``scores``: ``{(seed, season): (season_score, val_score)}``; the running means, which
    write_curves does not draw, repeat the scores."""
    with open(run_dir / "metrics.csv", "w", newline="") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(COLUMNS)
        for (seed, season), (train, val) in scores.items():
            steps = 1024 * (season + 1)
            writer.writerow([seed, season, steps, repr(train), repr(train), repr(val), repr(val)])


def make_run(tmp_path):
    scores = {
        (0, 0): (0.2, 0.1),
        (0, 1): (0.4, float("nan")),
        (0, 2): (0.7, 0.6),
        (1, 0): (0.1, 0.0),
        (1, 1): (0.3, 0.4),
        (1, 2): (0.5, 0.5),
    }
    write_metrics(tmp_path, scores)
    config = {
        "algo": "ipg",
        "her": "future",
        "env": "jaxvis/KukaDiverseObject-v0",
        "seeds": 2,
        "season_steps": 1024,
        "eval_episodes": 10,
    }
    (tmp_path / "config.json").write_text(json.dumps(config))
    return tmp_path


def test_writes_png(tmp_path):
    run_dir = make_run(tmp_path)
    path = write_curves(run_dir)
    assert path == run_dir / "curves.png"
    assert path.read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
    assert sorted(p.name for p in run_dir.iterdir()) == ["config.json", "curves.png", "metrics.csv"]


def test_rewrites_and_needs_no_config(tmp_path):
    run_dir = make_run(tmp_path)
    (run_dir / "config.json").unlink()
    first = write_curves(run_dir).read_bytes()
    write_metrics(run_dir, {(0, 0): (0.2, 0.1)})
    second = write_curves(run_dir).read_bytes()
    assert second.startswith(b"\x89PNG") and second != first


def test_no_rows_returns_none(tmp_path):
    (tmp_path / "metrics.csv").write_text(",".join(COLUMNS) + "\n")
    assert write_curves(tmp_path) is None
    assert not (tmp_path / "curves.png").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.csv"]


def test_no_matplotlib_returns_none(tmp_path, monkeypatch):
    run_dir = make_run(tmp_path)
    # Submodules too: a cached ``matplotlib.figure`` is imported without its parent.
    for name in [n for n in sys.modules if n == "matplotlib" or n.startswith("matplotlib.")]:
        monkeypatch.setitem(sys.modules, name, None)
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    assert write_curves(run_dir) is None
    assert not (run_dir / "curves.png").exists()
