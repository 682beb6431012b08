"""How a run ends (``jaxvis/training/lifecycle.py``): SIGINT/SIGTERM in every phase, dead and
hung env workers of either pool, a full disk mid-checkpoint, and what ``--resume`` continues
with after each. Real tiny ImageReach runs in child processes; the watchdog's guarantees for
every way the main thread can be stuck run in a small JAX-free child
(tests/training/guard_child.py)."""

from __future__ import annotations

import contextlib
import errno
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from tiny_runs import (
    child,
    comparable,
    env_workers,
    pooled,
    read_metrics,
    run,
    tiny_args,
    wait_for_checkpoint,
    wait_until_idle,
)

from jaxvis.training.lifecycle import STOP_LIMIT_S, WriteFailed, failure_message, stop_message

HERE = Path(__file__).resolve().parent
STOP_WITHIN_S = 10.0  # the promise for a stop in any phase
STUCK_KINDS = ["event", "select", "sleep", "busy", "checked", "slow-checkpoint",
               "hung-checkpoint"]  # fmt: skip


def _stop(process: subprocess.Popen, signum: int) -> tuple[str, float]:
    """Sends ``signum``; returns the process's output and seconds until it ended."""
    start = time.monotonic()
    process.send_signal(signum)
    output = process.communicate(timeout=60)[0].decode()
    return output, time.monotonic() - start


def _checkpoints(run_dir: Path) -> list[int]:
    return sorted(int(p.name) for p in (run_dir / "checkpoints").iterdir() if p.name.isdigit())


def test_a_signal_ends_a_stuck_main_thread_within_the_limit():
    """Every way the main thread can be stuck, with either signal: the run ends with 128 +
    signal within the limit; the watchdog waits for a checkpoint being written (locked=True)
    unless the write hangs past the limit (locked=False); a main thread that checks stops by
    itself. All children run side by side (most of the time is the watchdog's grace)."""
    cases = [(kind, signum) for kind in STUCK_KINDS for signum in (signal.SIGINT, signal.SIGTERM)]
    children = [child([kind], script=HERE / "guard_child.py") for kind, _ in cases]
    for process in children:
        assert process.stdout.readline() == b"READY\n"
    start = {id(p): time.monotonic() for p in children}
    for process, (_, signum) in zip(children, cases, strict=True):
        process.send_signal(signum)
    for process, (kind, signum) in zip(children, cases, strict=True):
        output = process.communicate(timeout=60)[0].decode()
        elapsed = time.monotonic() - start[id(process)]
        assert process.returncode == 128 + signum, (kind, output)
        assert elapsed < STOP_WITHIN_S, (kind, elapsed)
        expected = {"checked": "stopped by itself", "hung-checkpoint": "locked=False"}
        assert expected.get(kind, "locked=True") in output, (kind, output)
        assert "Traceback" not in output, (kind, output)
    assert time.monotonic() - start[id(children[-1])] > STOP_LIMIT_S - 1  # the hung write


@pytest.mark.slow
def test_sigterm_saves_a_checkpoint_and_exits_cleanly(tmp_path):
    out = tmp_path / "run"
    process = child(tiny_args("ppo", out, 50, "--season-steps", "256"))
    wait_for_checkpoint(process, out, 1)
    output, elapsed = _stop(process, signal.SIGTERM)
    assert process.returncode == 128 + signal.SIGTERM, output
    assert "--resume" in output and "Traceback" not in output and elapsed < STOP_WITHIN_S
    seasons = {int(r["season"]) for r in read_metrics(out)}
    assert _checkpoints(out)[-1] == max(seasons) + 1  # the last finished season is saved
    assert f"season {_checkpoints(out)[-1]} (the last finished) is saved" in output


@pytest.mark.slow
def test_a_stop_in_the_first_season_says_nothing_was_saved(tmp_path):
    """The progress line comes at the season's start; SIGTERM then, in a season far too long
    to finish, leaves no checkpoint, and the message says so."""
    out = tmp_path / "run"
    process = child(tiny_args("ppo", out, 2, "--season-steps", "100000"))
    for line in process.stdout:
        if line.startswith(b"season 1/2 | collecting"):
            assert b"ETA" in line and b" MB" in line
            break
    output, _ = _stop(process, signal.SIGTERM)
    assert process.returncode == 128 + signal.SIGTERM, output
    assert "before any season finished: nothing was saved" in output, output
    assert not (out / "checkpoints").exists() or not any((out / "checkpoints").iterdir())


# (phase, signal, the last saved season in the message): the checkpoint write of season 2
# finishes, and the run stops at the start of season 3.
STUCK_PHASES = [("updating", signal.SIGTERM, 1), ("compiling", signal.SIGINT, 1),
                ("checkpointing", signal.SIGTERM, 2)]  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("phase, signum, saved", STUCK_PHASES, ids=[p[0] for p in STUCK_PHASES])
def test_a_signal_in_a_phase_without_env_steps_stops_the_run(tmp_path, phase, signum, saved):
    """The second season stuck where the main thread makes no env step (a blocked update, a
    long XLA compile, a slow checkpoint write): the run stops within the limit, keeps the
    last finished season and says so."""
    out = tmp_path / "run"
    process = child([phase, *tiny_args("ppo", out, 3)], script=HERE / "stuck_run.py")
    for line in process.stdout:
        if line.startswith(b"STUCK"):
            break
    output, elapsed = _stop(process, signum)
    assert process.returncode == 128 + signum and elapsed < STOP_WITHIN_S, (elapsed, output)
    assert f"season {saved} (the last finished) is saved" in output, output
    assert _checkpoints(out)[-1] == saved and "Traceback" not in output


@pytest.mark.slow
def test_a_signal_while_validation_waits_on_a_stopped_worker_stops_the_run(tmp_path):
    """A validation worker that stops answering (SIGSTOP) after season 1: the run waits on it
    in validation, and SIGINT still ends it within the limit (a wait on a training worker is
    the same wait, in collection; tests/training/guard_child.py's ``select``)."""
    out = tmp_path / "run"
    args = tiny_args("ppo", out, 50, "--season-steps", "256", "--env-timeout", "0")
    process = child(pooled(args))
    wait_for_checkpoint(process, out, 1)
    worker = env_workers(process.pid)[2]  # the validation pool's first
    os.kill(worker, signal.SIGSTOP)
    try:
        wait_until_idle(process.pid)
        output, elapsed = _stop(process, signal.SIGINT)
    finally:
        with contextlib.suppress(ProcessLookupError):  # the run killed it when closing
            os.kill(worker, signal.SIGCONT)
    assert process.returncode == 128 + signal.SIGINT and elapsed < STOP_WITHIN_S, (elapsed, output)
    assert f"season {_checkpoints(out)[-1]} (the last finished) is saved" in output, output


@pytest.mark.slow
def test_a_hung_env_worker_ends_the_run_naming_it(tmp_path):
    """A validation worker that stops answering, with --env-timeout 2: exit 1 naming the
    worker, the sub-env and what it was asked, and the last finished season kept."""
    out = tmp_path / "run"
    args = tiny_args("ppo", out, 50, "--season-steps", "256", "--env-timeout", "2")
    process = child(pooled(args))
    wait_for_checkpoint(process, out, 1)
    worker = env_workers(process.pid)[2]
    os.kill(worker, signal.SIGSTOP)
    try:
        output = process.communicate(timeout=60)[0].decode()
    finally:
        with contextlib.suppress(ProcessLookupError):  # the run killed it when closing
            os.kill(worker, signal.SIGCONT)
    assert process.returncode == 1, output
    assert f"(pid {worker}) hung: sub-env 0 did not answer its " in output, output
    assert "within 2 s (--env-timeout)" in output, output
    assert f"season {_checkpoints(out)[-1]} is saved" in output, output
    assert "Traceback" not in output


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory) -> Path:
    """The reference run of the dead-worker tests: IPG+HER, 2 workers a pool, 3 seasons."""
    out = tmp_path_factory.mktemp("whole") / "run"
    assert run(pooled(tiny_args("ipg", out, 3, "--her", "future"))) == 0
    return out


@pytest.mark.slow
@pytest.mark.parametrize("pool", [0, 1], ids=["training", "validation"])
def test_a_dead_env_worker_ends_the_run_and_resume_continues_exactly(tmp_path, uninterrupted, pool):
    """SIGKILL to one env worker of either pool after the first checkpoint (validation's
    idles during collection, so only the watchdog sees it): the run exits 1 within seconds
    naming the worker and its envs, and --resume gives the uninterrupted run's rows."""
    broken = tmp_path / "broken"
    process = child(pooled(tiny_args("ipg", broken, 3, "--her", "future")))
    wait_for_checkpoint(process, broken, 1)
    worker = env_workers(process.pid)[2 * pool]
    os.kill(worker, signal.SIGKILL)
    start = time.monotonic()
    output = process.communicate(timeout=60)[0].decode()
    assert time.monotonic() - start < STOP_WITHIN_S and process.returncode == 1, output
    assert f"(pid {worker}) died (killed by signal 9, SIGKILL)" in output and "sub-envs" in output
    assert "Traceback" not in output
    assert run(["--resume", str(broken)]) == 0
    assert comparable(read_metrics(broken)) == comparable(read_metrics(uninterrupted))


@pytest.mark.slow
def test_sigint_to_the_whole_process_group_saves_and_exits(tmp_path):
    """Ctrl-C signals every process of the group, env workers included: they must survive
    so the trainer can save and close them (2 workers: the env pool, not in-process envs)."""
    out = tmp_path / "run"
    process = child(pooled(tiny_args("ppo", out, 50, "--season-steps", "256")), process_group=0)
    wait_for_checkpoint(process, out, 1)
    os.killpg(process.pid, signal.SIGINT)
    output = process.communicate(timeout=300)[0].decode()
    assert process.returncode == 128 + signal.SIGINT, output
    assert "Traceback" not in output


@pytest.fixture
def small_disk(tmp_path):
    """A 4 MB tmpfs, mounted for the test and unmounted after it (needs root)."""
    mount = tmp_path / "disk"
    mount.mkdir()
    made = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mount)],
                          capture_output=True, text=True)  # fmt: skip
    if made.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {made.stderr.strip()}")
    yield mount
    subprocess.run(["umount", "-l", str(mount)], check=False)


@pytest.mark.slow
def test_a_full_disk_mid_run_keeps_the_last_checkpoint_and_resume_continues(
    tmp_path, small_disk, capsys
):
    """The disk fills up after season 1's checkpoint: season 2's checkpoint cannot be
    written, the run exits 1 naming the path and ENOSPC, season 1's checkpoint still
    restores, and after space is freed --resume gives the uninterrupted run's rows."""
    whole, out = tmp_path / "whole", small_disk / "run"
    assert run(tiny_args("ppo", whole, 3)) == 0
    assert run(tiny_args("ppo", out, 1)) == 0
    filler = small_disk / "filler"
    free = os.statvfs(small_disk).f_bavail * os.statvfs(small_disk).f_frsize
    filler.write_bytes(bytes(free - 64 * 1024))  # room for the metrics rows, not a checkpoint
    capsys.readouterr()
    assert run(["--resume", str(out), "--seasons", "3"]) == 1
    output = capsys.readouterr().out
    assert f"cannot write {out / 'checkpoints' / '2'}: ENOSPC" in output, output
    assert "season 1 is saved" in output and _checkpoints(out) == [1]
    filler.unlink()
    assert run(["--resume", str(out), "--seasons", "3"]) == 0
    assert comparable(read_metrics(out)) == comparable(read_metrics(whole))


def test_a_write_error_is_named_by_its_errno_wherever_the_library_wrapped_it():
    """TensorStore (under orbax) keeps only the text of the OS error; Python keeps errno."""
    tensorstore = ValueError(
        'RESOURCE_EXHAUSTED: Error writing local file "x/_sharding": Failed to write 24027 '
        "bytes to file 11: No space left on device [os_error_code='28']"
    )
    assert str(WriteFailed("x", tensorstore)) == "cannot write x: ENOSPC (No space left on device)"
    try:
        try:
            raise OSError(errno.EROFS, os.strerror(errno.EROFS))
        except OSError as cause:
            raise RuntimeError("orbax: save failed") from cause
    except RuntimeError as wrapped:
        assert WriteFailed("y", wrapped).reason == "EROFS (Read-only file system)"
    assert WriteFailed("z", KeyError("k")).reason == "KeyError: 'k'"


def test_the_stop_messages_name_the_installed_command():
    """A user with only the wheel has ``jaxvis train``, not the checkout's experiments/run.py."""
    run_dir = Path("runs/x")
    for message in (stop_message(15, 2, run_dir), failure_message(OSError("disk"), 2, run_dir)):
        assert message.endswith("continue with: jaxvis train --resume runs/x"), message
