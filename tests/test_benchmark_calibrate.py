"""``benchmarks/calibrate.py costs`` on a hand-made calibration run: the seed-season split
(collection + update, validation per episode, compile) and a sweep point's predicted hours,
with worked numbers."""

from __future__ import annotations

import io
import sys
from pathlib import Path

import pytest

from jaxvis.training.config import build_run_config, write_config

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import calibrate  # noqa: E402

# One season of 2 seeds x 1024 steps: 2048 steps at 8 steps/s = 256 s, 200 s of it compiling;
# the season's wall time 300 s, so validation (2 seeds x 10 episodes) took 300 - 256 = 44 s.
ROW = {"season": 0, "steps_per_s": 8.0, "compile_s": 200.0, "wall_time": 300.0}
TRAIN_S = (256.0 - 200.0) / 2  # per seed
VAL_PER_EPISODE_S = 44.0 / 20
SEED_SEASON_S = TRAIN_S + 10 * VAL_PER_EPISODE_S  # 28 + 22 = 50 s at 10 eval episodes


@pytest.fixture
def calibration(tmp_path) -> Path:
    run = tmp_path / "runs" / "kuka-ipg"
    options = {"algo": "ipg", "env": "kuka", "seeds": 2, "seasons": 1, "season_steps": 1024}
    write_config(build_run_config({**options, "eval_episodes": 10, "envs_per_seed": 2}), run)
    header = ",".join(ROW)
    (run / "metrics.csv").write_text(f"{header}\n{','.join(str(v) for v in ROW.values())}\n")
    return tmp_path / "runs"


def test_a_class_costs_its_season_per_seed_split_into_train_and_validation(calibration):
    cost = calibrate.measure(calibration / "kuka-ipg")
    assert cost.train_s == pytest.approx(TRAIN_S)
    assert cost.val_per_episode_s == pytest.approx(VAL_PER_EPISODE_S)
    assert cost.compile_s == 200.0 and (cost.seeds, cost.envs_per_seed) == (2, 2)
    assert calibrate.seed_season_s(cost, 1024, 10) == pytest.approx(SEED_SEASON_S)
    assert calibrate.seed_season_s(cost, 512, 50) == pytest.approx(TRAIN_S / 2 + 50 * 2.2)


def test_a_point_costs_its_seed_seasons_and_one_compile_per_seed_block(
    calibration, tmp_path, capsys
):
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text(
        "name: s\ndescription: d\n"
        "base: {env: kuka, algo: ipg, seeds: 5, seasons: 20, season_steps: 1024, "
        "eval_episodes: 10}\n"
        "points:\n  - {name: one-process}\n  - {name: blocks-of-1, seed_block: 1}\n"
        "  - {name: its-layout, seed_block: 2, envs_per_seed: 2}\n"
        "  - {name: luong, attention: luong, arch: 2}\n"
    )
    running = calibration / "kuka-ppo"  # a class whose season has not ended: left out
    running.mkdir()
    (running / "metrics.csv").write_text(",".join(ROW) + "\n")
    calibrate.print_costs(calibration, [sweep], [5])
    printed = capsys.readouterr()
    assert "has no finished season; left out" in printed.err
    rows = {line.split("|")[1].strip(): line for line in printed.out.splitlines()
            if line.startswith("| ")}  # fmt: skip
    hours = {name: float(rows[name].split("|")[5]) for name in ("one-process", "blocks-of-1")}
    # 5 seeds x 20 seasons x 50 s = 5000 s, plus 1 compile (1.44 h) or 5 (1.67 h)
    assert hours["one-process"] == pytest.approx((5000 + 200) / 3600, abs=0.05)
    assert hours["blocks-of-1"] == pytest.approx((5000 + 5 * 200) / 3600, abs=0.05)
    assert rows["kuka-ipg"].split("|")[2].strip() == "2 x 2"  # the layout it was measured in
    # '!': a layout (seeds per process x envs per seed) other than the class's 2 x 2
    cells = {name: [c.strip() for c in rows[name].split("|")[2:5]] for name in rows}
    assert cells["one-process"] == ["!kuka-ipg", "20 x 1024, 10", "5 x 1"]
    assert cells["blocks-of-1"] == ["!kuka-ipg", "20 x 1024, 10", "1 x 1"]
    assert cells["its-layout"] == ["kuka-ipg", "20 x 1024, 10", "2 x 2"]
    assert "kuka-luong-2: not calibrated" in rows["luong"]
    assert "without 1 uncalibrated" in rows["**grid** (without 1 uncalibrated)"]
    tables = printed.out.split("\n\n")
    for table in (t for t in tables if t.startswith("| ")):  # every row has the header's cells
        assert len({line.count("|") for line in table.splitlines()}) == 1, table


@pytest.mark.parametrize("flag", ["--seeds", "--seasons", "--eval-episodes"])
def test_run_refuses_a_count_below_one(tmp_path, capsys, flag):
    with pytest.raises(SystemExit) as exit_info:
        calibrate.main(["run", str(tmp_path), flag, "0"])
    assert exit_info.value.code == 2
    assert f"{flag}=0 is not allowed; allowed: int >= 1" in capsys.readouterr().err


def test_a_run_is_sampled_for_its_process_trees_memory_per_phase(monkeypatch):
    """``run_sampled`` books each second's resident memory of the command and its children
    under the phase its progress line last named; a child holding 200 MB shows in its phase."""
    code = (
        "import subprocess, sys, time\n"
        "print('season 1/1 | collecting 0:00 | ...', flush=True); time.sleep(1.5)\n"
        "child = subprocess.Popen([sys.executable, '-c', "
        "'b = bytearray(200_000_000); import time; time.sleep(3)'])\n"
        "print('season 1/1 | updating 0:00 | ...', flush=True); child.wait()\n"
    )
    monkeypatch.setattr(calibrate.sys, "stdout", io.StringIO())  # the echo
    status, memory = calibrate.run_sampled([sys.executable, "-c", code])
    assert status == 0 and set(memory["by_phase"]) <= {"starting", "collecting", "updating"}
    assert memory["by_phase"]["updating"] > memory["by_phase"]["collecting"] + 150
    assert memory["peak_mb"] == max(memory["by_phase"].values())
