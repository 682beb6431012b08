"""Checkpointer: exact round trip (typed keys too), latest step, corrupt fallback, SIGKILL."""

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from jaxvis.checkpoint import (
    FORMAT_VERSION,
    MANIFEST,
    Checkpointer,
    CheckpointFormatError,
    DamagedCheckpointError,
    check_manifest,
    write_manifest,
)

REPO = Path(__file__).resolve().parents[1]


@struct.dataclass
class Inner:
    counts: jax.Array  # int32 [S]
    frames: jax.Array  # uint8 [S, 2, 3]


@struct.dataclass
class RunState:
    params: dict  # float32 leaves
    inner: Inner
    key: jax.Array  # typed PRNG keys [S]
    step: jax.Array  # int32 []


def make_state(offset: int, width: int = 3) -> RunState:
    """Deterministic per-``offset`` state: every leaf differs between offsets."""
    keys = jax.random.split(jax.random.key(offset), 2)
    return RunState(
        params={"w": jnp.arange(2 * width, dtype=jnp.float32).reshape(2, width) / 7 + offset},
        inner=Inner(
            counts=jnp.array([offset, -offset], jnp.int32),
            frames=(np.arange(12, dtype=np.uint8).reshape(2, 2, 3) + offset),
        ),
        key=keys,
        step=jnp.asarray(offset, jnp.int32),
    )


def assert_states_equal(actual: RunState, expected: RunState) -> None:
    assert jax.tree.structure(actual) == jax.tree.structure(expected)
    np.testing.assert_array_equal(
        jax.random.key_data(actual.key), jax.random.key_data(expected.key)
    )
    assert actual.key.dtype == expected.key.dtype
    plain = lambda s: s.replace(key=jnp.zeros(()))  # noqa: E731
    for a, e in zip(jax.tree.leaves(plain(actual)), jax.tree.leaves(plain(expected)), strict=True):
        assert a.dtype == e.dtype and a.shape == e.shape
        np.testing.assert_array_equal(np.asarray(a), np.asarray(e))


def target(width: int = 3) -> RunState:
    return jax.eval_shape(lambda: make_state(0, width))


def test_round_trip_is_exact_into_an_eval_shape_target(tmp_path):
    state = make_state(3)
    with Checkpointer(tmp_path / "ckpt") as checkpointer:
        assert checkpointer.latest_step() is None
        checkpointer.save(1, state, {"season": 1, "env_steps": 1024})
        checkpointer.wait()
        step, restored, meta = checkpointer.restore(target())
    assert step == 1
    assert meta == {"season": 1, "env_steps": 1024, "format_version": FORMAT_VERSION}
    assert_states_equal(restored, state)
    # The restored key works as a key: same draws as the original.
    np.testing.assert_array_equal(
        jax.random.uniform(restored.key[1]), jax.random.uniform(state.key[1])
    )


def test_restore_into_concrete_arrays(tmp_path):
    with Checkpointer(tmp_path) as checkpointer:
        checkpointer.save(2, make_state(2), {})
        _, restored, _ = checkpointer.restore(make_state(0))
    assert_states_equal(restored, make_state(2))


def test_latest_step_and_max_to_keep(tmp_path):
    with Checkpointer(tmp_path, max_to_keep=2) as checkpointer:
        for step in (1, 2, 3):
            checkpointer.save(step, make_state(step), {"season": step})
        checkpointer.wait()
        assert checkpointer.latest_step() == 3
        assert checkpointer.all_steps() == [2, 3]
        step, restored, meta = checkpointer.restore(target())
    assert (step, meta["season"]) == (3, 3)
    assert_states_equal(restored, make_state(3))
    # A new Checkpointer on the same directory (a resumed process) sees the same steps.
    with Checkpointer(tmp_path, max_to_keep=2) as again:
        assert again.latest_step() == 3


def test_restore_a_given_step(tmp_path):
    with Checkpointer(tmp_path) as checkpointer:
        for step in (1, 2, 3):
            checkpointer.save(step, make_state(step), {"season": step})
        step, restored, meta = checkpointer.restore(target(), step=2)
        assert (step, meta["season"]) == (2, 2)
        assert_states_equal(restored, make_state(2))
        with pytest.raises(FileNotFoundError, match=r"step=5 .*allowed: \[1, 2, 3\]"):
            checkpointer.restore(target(), step=5)
        # A damaged given step raises; it is not skipped for another nor moved aside.
        _flip_a_byte(tmp_path / "2")
        with pytest.raises(FileNotFoundError, match="step 2"):
            checkpointer.restore(target(), step=2)
        assert checkpointer.all_steps() == [1, 2, 3]


def test_no_checkpoint_raises(tmp_path):
    with Checkpointer(tmp_path) as checkpointer, pytest.raises(FileNotFoundError):
        checkpointer.restore(target())


def _truncate_array_files(step_dir: Path) -> None:
    data_files = [
        p for p in (step_dir / "state").rglob("*") if p.is_file() and p.parent.name == "d"
    ]
    assert data_files
    for path in data_files:
        with path.open("r+b") as file:
            file.truncate(8)


def _delete_meta(step_dir: Path) -> None:
    (step_dir / "meta" / "metadata").unlink()


def _flip_a_byte(step_dir: Path) -> None:
    # Orbax alone would read this back without complaint: only the manifest's CRC sees it.
    path = max((p for p in (step_dir / "state").rglob("*") if p.parent.name == "d"), key=str)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("damage", [_truncate_array_files, _delete_meta, _flip_a_byte])
def test_corrupt_latest_falls_back_with_a_warning(tmp_path, damage):
    with Checkpointer(tmp_path) as checkpointer:
        for step in (1, 2):
            checkpointer.save(step, make_state(step), {"season": step})
        checkpointer.wait()
        damage(tmp_path / "2")
        with pytest.warns(UserWarning, match=r"checkpoint step 2 .* is damaged .*corrupt-2"):
            step, restored, meta = checkpointer.restore(target())
        assert (step, meta["season"]) == (1, 1)
        assert_states_equal(restored, make_state(1))
        # The damaged step is out of the way: the resumed run saves step 2 again.
        assert (tmp_path / "corrupt-2").is_dir() and checkpointer.all_steps() == [1]
        checkpointer.save(2, make_state(20), {"season": 2})
        step, restored, _ = checkpointer.restore(target())
    assert step == 2
    assert_states_equal(restored, make_state(20))


def test_a_step_without_manifest_relies_on_orbax_errors(tmp_path):
    with Checkpointer(tmp_path) as checkpointer:
        for step in (1, 2):
            checkpointer.save(step, make_state(step), {"season": step})
        checkpointer.wait()
    # As if killed between finalising step 2 and sealing it, and then damaged.
    (tmp_path / "2" / MANIFEST).unlink()
    _delete_meta(tmp_path / "2")
    with Checkpointer(tmp_path) as checkpointer:
        with pytest.warns(UserWarning, match="FileNotFoundError"):
            step, _, _ = checkpointer.restore(target())
    assert step == 1


def test_manifest_lists_every_file_of_the_step(tmp_path):
    with Checkpointer(tmp_path) as checkpointer:
        checkpointer.save(1, make_state(1), {})
    entries = json.loads((tmp_path / "1" / MANIFEST).read_text())
    files = {str(p.relative_to(tmp_path / "1")) for p in (tmp_path / "1").rglob("*")}
    assert set(entries) == {f for f in files if (tmp_path / "1" / f).is_file()} - {MANIFEST}
    assert "meta/metadata" in entries
    check_manifest(tmp_path / "1")  # intact: no error
    with (tmp_path / "1" / "meta" / "metadata").open("a") as file:
        file.write(" ")
    with pytest.raises(DamagedCheckpointError, match="changed since it was saved"):
        check_manifest(tmp_path / "1")


def test_a_target_that_fits_no_step_renames_nothing(tmp_path):
    with Checkpointer(tmp_path) as checkpointer:
        checkpointer.save(1, make_state(1), {})
        wrong = {"only": jax.ShapeDtypeStruct((5,), jnp.float32)}
        with pytest.raises(FileNotFoundError, match="no restorable checkpoint"):
            checkpointer.restore(wrong)
        assert checkpointer.all_steps() == [1]


def test_other_format_version_is_refused(tmp_path):
    with Checkpointer(tmp_path) as checkpointer:
        checkpointer.save(1, make_state(1), {})
        checkpointer.wait()
        meta_file = tmp_path / "1" / "meta" / "metadata"
        meta_file.write_text(json.dumps({"format_version": FORMAT_VERSION + 1}))
        write_manifest(tmp_path / "1")  # as a future version would have sealed it
        with pytest.raises(CheckpointFormatError, match="format_version=2"):
            checkpointer.restore(target())


WIDTH = 1 << 18  # 2 MiB of float32 params, so a save takes a moment

CHILD = textwrap.dedent(
    f"""
    import sys, time
    sys.path.insert(0, sys.argv[2])
    from jaxvis.checkpoint import Checkpointer
    from test_checkpoint import make_state

    checkpointer = Checkpointer(sys.argv[1])
    for step in (1, 2):
        checkpointer.save(step, make_state(step, {WIDTH}), {{"season": step}})
    checkpointer.wait()
    print("saved 2", flush=True)
    # Still in flight when the parent kills us: step 3 may or may not be finalised.
    checkpointer.save(3, make_state(3, {WIDTH}), {{"season": 3}})
    time.sleep(60)
    """
)


def test_sigkill_after_a_save_restores_the_latest_complete_save(tmp_path):
    directory = tmp_path / "ckpt"
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(directory), str(Path(__file__).parent)],
        stdout=subprocess.PIPE,
        text=True,
        cwd=REPO,
        env={**os.environ, "JAX_PLATFORMS": "cpu"},
    )
    try:
        assert child.stdout.readline().strip() == "saved 2"
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
        child.stdout.close()
    assert child.returncode == -signal.SIGKILL
    with Checkpointer(directory) as checkpointer:
        # Step 3 counts only if orbax finalised it before the kill; a half-written step 3
        # stays a temporary directory that orbax ignores and cleans up.
        latest = checkpointer.latest_step()
        assert latest in (2, 3)
        step, restored, meta = checkpointer.restore(target(WIDTH))
    assert (step, meta["season"]) == (latest, latest)
    assert_states_equal(restored, make_state(latest, WIDTH))
