"""Metric writers: CSV rows per seed, truncate-on-resume, TensorBoard files, progress line."""

import csv
import io
import math
import subprocess
import sys

import numpy as np
import pytest

from jaxvis.logging import (
    MetricsCSV,
    RunProgress,
    TensorBoardWriter,
    format_duration,
    per_seed_rows,
)

COLUMNS = ("seed", "season", "env_steps", "season_score")


def read_rows(path):
    with path.open(newline="") as file:
        return list(csv.DictReader(file))


def season_metrics(season: int) -> dict:
    """Two seeds; values worked out so each (seed, season) row is unique."""
    return {
        "env_steps": np.array([1024 * season, 1024 * season], np.int32),
        "season_score": np.array([season / 10, season / 10 + 0.5], np.float32),
    }


def test_per_seed_rows_splits_the_seed_axis_and_repeats_scalars():
    rows = per_seed_rows(3, {"loss": np.array([0.5, 1.5]), "steps_per_s": 100.0})
    assert rows == [
        {"seed": 0, "season": 3, "loss": 0.5, "steps_per_s": 100.0},
        {"seed": 1, "season": 3, "loss": 1.5, "steps_per_s": 100.0},
    ]
    assert all(type(row["loss"]) is float for row in rows)  # plain Python, not numpy
    with pytest.raises(ValueError, match="one S"):
        per_seed_rows(1, {"a": np.zeros(2), "b": np.zeros(3)})


def test_csv_writes_a_header_and_one_flushed_row_per_seed(tmp_path):
    path = tmp_path / "metrics.csv"
    writer = MetricsCSV(path, COLUMNS)
    writer.write_season(1, season_metrics(1))
    # Readable before close: each row is flushed.
    rows = read_rows(path)
    assert [(r["seed"], r["season"], r["env_steps"]) for r in rows] == [
        ("0", "1", "1024"),
        ("1", "1", "1024"),
    ]
    # float32 0.1 -> Python float repr, which parses back to the same value.
    assert np.float32(float(rows[0]["season_score"])) == np.float32(0.1)
    writer.close()


def test_csv_rejects_rows_with_missing_or_unknown_columns(tmp_path):
    writer = MetricsCSV(tmp_path / "m.csv", COLUMNS)
    with pytest.raises(ValueError, match=r"missing \['season_score'\], unknown \['loss'\]"):
        writer.write_row({"seed": 0, "season": 1, "env_steps": 5, "loss": 1.0})
    writer.close()


def test_reopening_appends_and_checks_the_header(tmp_path):
    path = tmp_path / "metrics.csv"
    first = MetricsCSV(path, COLUMNS)
    first.write_season(1, season_metrics(1))
    first.close()
    second = MetricsCSV(path, COLUMNS)
    second.write_season(2, season_metrics(2))
    second.close()
    assert [r["season"] for r in read_rows(path)] == ["1", "1", "2", "2"]
    with pytest.raises(ValueError, match="has columns"):
        MetricsCSV(path, ("seed", "season"))


def test_truncate_after_keeps_rows_up_to_the_checkpoint_season(tmp_path):
    path = tmp_path / "metrics.csv"
    writer = MetricsCSV(path, COLUMNS)
    for season in (1, 2, 3):
        writer.write_season(season, season_metrics(season))
    writer.close()
    # A resumed run: the checkpoint is from season 2, so season 3 is written again.
    resumed = MetricsCSV(path, COLUMNS)
    assert resumed.truncate_after(2) == 4
    resumed.write_season(3, season_metrics(3))
    resumed.write_season(4, season_metrics(4))
    resumed.close()
    seasons_seeds = [(r["season"], r["seed"]) for r in read_rows(path)]
    assert seasons_seeds == [(str(s), str(i)) for s in (1, 2, 3, 4) for i in (0, 1)]


def test_resumed_file_equals_an_uninterrupted_one(tmp_path):
    straight = MetricsCSV(tmp_path / "straight.csv", COLUMNS)
    for season in (1, 2, 3):
        straight.write_season(season, season_metrics(season))
    straight.close()
    interrupted = MetricsCSV(tmp_path / "resumed.csv", COLUMNS)
    for season in (1, 2, 3):
        interrupted.write_season(season, season_metrics(season))
    # Killed mid-row during season 4: a partial last line without its newline.
    interrupted.close()
    with (tmp_path / "resumed.csv").open("a") as file:
        file.write("0,4,40")
    resumed = MetricsCSV(tmp_path / "resumed.csv", COLUMNS)
    assert resumed.truncate_after(3) == 6
    resumed.close()
    assert (tmp_path / "resumed.csv").read_text() == (tmp_path / "straight.csv").read_text()


def test_truncate_after_zero_keeps_only_the_header(tmp_path):
    writer = MetricsCSV(tmp_path / "m.csv", COLUMNS)
    writer.write_season(1, season_metrics(1))
    assert writer.truncate_after(0) == 0
    writer.close()
    assert (tmp_path / "m.csv").read_text() == ",".join(COLUMNS) + "\n"


def test_tensorboard_writes_one_event_dir_per_seed(tmp_path):
    writer = TensorBoardWriter(tmp_path / "tb")
    writer.write_season(1, {"season_score": np.array([0.25, 0.75]), "critic/loss": 2.0})
    writer.write_season(2, {"season_score": np.array([0.5, 1.0]), "critic/loss": 1.0})
    writer.close()
    for seed, expected in ((0, [0.25, 0.5]), (1, [0.75, 1.0])):
        files = list((tmp_path / "tb" / f"seed_{seed}").glob("events.out.tfevents.*"))
        assert len(files) == 1 and files[0].stat().st_size > 0
        scalars = read_event_scalars(files[0])
        assert scalars["season_score"] == [(1, expected[0]), (2, expected[1])]
        assert scalars["critic/loss"] == [(1, 2.0), (2, 1.0)]


def test_tensorboard_resume_marks_the_purge_step(tmp_path):
    writer = TensorBoardWriter(tmp_path / "tb", purge_step=3)
    writer.write_season(3, {"season_score": np.array([0.5])})
    writer.close()
    (path,) = (tmp_path / "tb" / "seed_0").glob("events.out.tfevents.*")
    # TensorBoard hides the earlier events at steps >= 3 when it sees this START log.
    assert (3, "START") in read_session_logs(path)


def test_a_season_of_scalars_is_on_disk_when_write_season_returns(tmp_path):
    """A process killed right after ``write_season`` (as after its checkpoint) keeps every
    scalar: a queue written later by a thread (tensorboardX's SummaryWriter) lost some."""
    code = (
        "import os, sys, numpy as np; from jaxvis.logging import TensorBoardWriter; "
        "w = TensorBoardWriter(sys.argv[1], purge_step=4); "
        "w.write_season(4, {f'm{i}': np.array([i, -i]) for i in range(23)}); os._exit(0)"
    )
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "tb")], check=True)
    for seed, sign in ((0, 1), (1, -1)):
        (path,) = (tmp_path / "tb" / f"seed_{seed}").glob("events.out.tfevents.*")
        scalars = read_event_scalars(path)
        assert scalars == {f"m{i}": [(4, float(sign * i))] for i in range(23)}
        assert read_session_logs(path) == [(4, "START")]


def read_session_logs(path) -> list[tuple[int, str]]:
    from tensorboardX.proto import event_pb2

    return [
        (event.step, event_pb2.SessionLog.SessionStatus.Name(event.session_log.status))
        for event in map(event_pb2.Event.FromString, read_records(path))
        if event.HasField("session_log")
    ]


def read_records(path) -> list[bytes]:
    """The payloads of a TFRecord file: uint64 length, uint32 crc, payload, uint32 crc."""
    data, offset, records = path.read_bytes(), 0, []
    while offset < len(data):
        length = int.from_bytes(data[offset : offset + 8], "little")
        records.append(data[offset + 12 : offset + 12 + length])
        offset += 16 + length
    return records


def read_event_scalars(path) -> dict[str, list[tuple[int, float]]]:
    """Tag -> [(step, value)] of an event file, read with tensorboardX's own protobufs."""
    from tensorboardX.proto import event_pb2

    scalars: dict[str, list[tuple[int, float]]] = {}
    for event in map(event_pb2.Event.FromString, read_records(path)):
        for value in event.summary.value:
            scalars.setdefault(value.tag, []).append((event.step, value.simple_value))
    return scalars


def test_format_duration():
    assert [format_duration(x) for x in (None, math.inf, 5.4, 127, 3723)] == [
        "--", "--", "0:05", "2:07", "1:02:03",
    ]  # fmt: skip


class FakeClock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def test_progress_on_a_pipe_shows_eta_running_score_and_a_line_per_season():
    """Plain lines every interval with the phase, the ETA, the season's running score and the
    resident memory, and a line at each new season and phase; the ETA is extrapolated from the
    collection rate until a whole season (update and validation included) has been timed,
    then from that. A refresh (the watchdog's, every second) shows the phase that is running,
    with its elapsed time."""
    stream, clock = io.StringIO(), FakeClock()
    progress = RunProgress(3, 1000, stream=stream, interval_s=10.0, clock=clock,
                           memory=lambda: 1234.4)  # fmt: skip
    progress.start_season(0)  # shown at once: no rate yet
    clock.now = 105.0
    progress.update(300, 4, 0.5)  # 5 s < 10 s: throttled
    clock.now = 110.0
    progress.update(500, 6, 0.5)  # 50 steps/s: 10 s left in this season, 20 s per later one
    clock.now = 119.0
    progress.update(1000, 10, 0.5)  # 9 s < 10 s: throttled
    clock.now = 120.0
    progress.set_phase("updating")  # a new phase: shown at once
    clock.now = 127.0
    progress.refresh()  # 7 s < 10 s: throttled
    clock.now = 131.0
    progress.refresh()  # shown: 11 s into the update
    clock.now = 132.0  # collection ended at 120 s; the update and validation took 12 s more
    progress.finish_season(0.5, 0.25, 10)
    progress.start_season(1)  # a new season: shown at once
    progress.set_phase("collecting")  # the phase it is in: nothing new to show
    clock.now = 142.0
    progress.update(500, 3, 1.0)  # shown; seasons take 32 s: 22 s left in this one, 32 after
    clock.now = 147.0
    progress.update(700, 4, 1.0)  # 5 s < 10 s: throttled
    progress.close()
    assert stream.getvalue().splitlines() == [
        "season 1/3 | collecting 0:00 | 0/1,000 steps | 0.0 steps/s | 0 episodes, score nan | "
        "last val nan | ETA -- | 1,234 MB",
        "season 1/3 | collecting 0:10 | 500/1,000 steps | 50.0 steps/s | 6 episodes, score 0.50 "
        "| last val nan | ETA 0:50 | 1,234 MB",
        "season 1/3 | updating 0:00 | last val nan | ETA 0:40 | 1,234 MB",
        "season 1/3 | updating 0:11 | last val nan | ETA 1:02 | 1,234 MB",
        "season 1/3 done in 0:32 | 10 episodes, score 0.50 | val 0.25 | ETA 1:04",
        "season 2/3 | collecting 0:00 | 0/1,000 steps | 0.0 steps/s | 0 episodes, score nan | "
        "last val 0.25 | ETA 1:04 | 1,234 MB",
        "season 2/3 | collecting 0:10 | 500/1,000 steps | 50.0 steps/s | 3 episodes, score 1.00 "
        "| last val 0.25 | ETA 0:54 | 1,234 MB",
    ]


class FakeTTY(io.StringIO):
    def isatty(self):
        return True


def test_progress_on_a_terminal_keeps_the_season_lines():
    stream = FakeTTY()
    progress = RunProgress(2, 100, stream=stream)
    progress.start_season(0)
    progress.update(50, 2, 0.5)
    progress.finish_season(0.5, 1.0, 2)
    progress.close()
    assert "season 1/2 done in" in stream.getvalue()
