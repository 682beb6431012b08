"""Run checkpoints: an orbax ``CheckpointManager`` (args API) holding two items per step,

- ``state``: any pytree of jax/numpy arrays, typed PRNG keys included (orbax stores their
  key data and impl), saved with ``StandardSave`` and restored into a target pytree of
  arrays or ``jax.ShapeDtypeStruct`` (``jax.eval_shape`` of the init; docs/protocol.md §4);
- ``meta``: a JSON dict of counters plus ``format_version``, checked on restore.

Saves are asynchronous: ``save`` returns once the arrays are copied off the device, and a step
only counts once orbax has finalised it (it writes into a temporary directory and renames),
so a process killed mid-save leaves the previous step restorable. Once a save has finished,
a manifest of every file's size and CRC-32 is written into the step (orbax keeps no
checksums), so restore detects truncated, missing or altered files before reading them. A
damaged step is skipped on restore with a warning, and moved aside so that the resumed run
can save that step number again. A save onto a disk without room for a step as large as the
newest one fails before writing anything (``OSError`` ENOSPC), since orbax's own failure
there comes from its background threads with pages of tracebacks.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import warnings
import zlib
from pathlib import Path
from typing import Any

import orbax.checkpoint as ocp

# Bump when the layout of saved state or meta changes; restore refuses other versions.
FORMAT_VERSION = 1
STATE, META = "state", "meta"
MANIFEST = "jaxvis_manifest.json"


class DamagedCheckpointError(OSError):
    """A step's files disagree with its manifest."""


class CheckpointFormatError(ValueError):
    """A checkpoint written with another ``FORMAT_VERSION``."""


class Checkpointer:
    """Saves and restores ``(step, state, meta)`` under ``directory``, keeping the newest
    ``max_to_keep`` steps."""

    def __init__(self, directory: str | Path, max_to_keep: int = 3) -> None:
        if isinstance(max_to_keep, bool) or not isinstance(max_to_keep, int) or max_to_keep < 1:
            raise ValueError(f"max_to_keep={max_to_keep!r} is not allowed; allowed: int >= 1")
        self.directory = Path(directory).absolute()
        options = ocp.CheckpointManagerOptions(
            max_to_keep=max_to_keep, create=True, cleanup_tmp_directories=True
        )
        self._manager = ocp.CheckpointManager(
            self.directory, options=options, item_names=(STATE, META)
        )
        self._unsealed: list[int] = []  # steps saved here whose manifest is not written yet

    def save(self, step: int, state: Any, meta: dict[str, Any]) -> None:
        """Starts an asynchronous save of ``state`` and ``meta`` (JSON-able) as ``step``.

        First waits for the previous save (orbax would too) to write its manifest.

        Raises:
            OSError: ENOSPC, when the disk has less room than the newest step takes.
        """
        self.wait()
        self._check_room()
        full_meta = {**meta, "format_version": FORMAT_VERSION}
        args = ocp.args.Composite(
            **{STATE: ocp.args.StandardSave(state), META: ocp.args.JsonSave(full_meta)}
        )
        self._manager.save(step, args=args)
        self._unsealed.append(step)

    def wait(self) -> None:
        """Blocks until every started save is on disk, finalised and has its manifest."""
        self._manager.wait_until_finished()
        for step in self._unsealed:
            step_dir = self._step_dir(step)
            if step_dir.is_dir():  # max_to_keep may have deleted it already
                write_manifest(step_dir)
        self._unsealed.clear()

    def _check_room(self) -> None:
        newest = self.latest_step()
        if newest is None:
            return
        needed = sum(p.stat().st_size for p in self._step_dir(newest).rglob("*") if p.is_file())
        free = shutil.disk_usage(self.directory).free
        if free < needed:
            raise OSError(
                errno.ENOSPC,
                f"{os.strerror(errno.ENOSPC)}: {free:,} bytes free, the newest checkpoint "
                f"(step {newest}) takes {needed:,}",
                str(self.directory),
            )

    def latest_step(self) -> int | None:
        """The newest finalised step, or None when there is none."""
        return self._manager.latest_step()

    def all_steps(self) -> list[int]:
        """Every finalised step, oldest first."""
        return sorted(self._manager.all_steps())

    def restore(self, target_like: Any, step: int | None = None) -> tuple[int, Any, dict[str, Any]]:
        """``(step, state, meta)`` of the newest step that restores into ``target_like``, or
        of ``step`` alone when it is given.

        Without ``step``, a step that fails to load (truncated or missing files) is skipped
        for the previous one; once an older step restores, each skipped step is reported
        with a ``UserWarning`` and moved aside to ``<directory>/corrupt-<step>``. A given
        ``step`` that fails to load raises instead (nothing is moved aside).

        Raises:
            FileNotFoundError: no step restores, or ``step`` is not a finalised step or does
                not restore (the last error is chained).
            CheckpointFormatError: the step read has another ``FORMAT_VERSION``.
        """
        self.wait()
        if step is not None:
            return self._restore_given(step, target_like)
        error: Exception | None = None
        damaged: list[tuple[int, Exception]] = []
        for step in reversed(self.all_steps()):
            try:
                state, meta = self._restore_step(step, target_like)
            except (OSError, ValueError, KeyError, RuntimeError) as caught:
                error = caught
                damaged.append((step, caught))
                continue
            _check_format(step, meta)
            # Only now: a target that fits no step is the caller's bug, not damage.
            for bad_step, bad_error in damaged:
                self._set_aside(bad_step, bad_error)
            return step, state, meta
        raise FileNotFoundError(f"no restorable checkpoint in {self.directory}") from error

    def _restore_given(self, step: int, target_like: Any) -> tuple[int, Any, dict[str, Any]]:
        steps = self.all_steps()
        if step not in steps:
            raise FileNotFoundError(
                f"step={step!r} is not a checkpoint in {self.directory}; allowed: {steps}"
            )
        try:
            state, meta = self._restore_step(step, target_like)
        except (OSError, ValueError, KeyError, RuntimeError) as caught:
            raise FileNotFoundError(
                f"checkpoint step {step} in {self.directory} does not restore"
            ) from caught
        _check_format(step, meta)
        return step, state, meta

    def _step_dir(self, step: int) -> Path:
        return self.directory / str(step)

    def _restore_step(self, step: int, target_like: Any) -> tuple[Any, dict[str, Any]]:
        check_manifest(self._step_dir(step))
        args = ocp.args.Composite(
            **{STATE: ocp.args.StandardRestore(target_like), META: ocp.args.JsonRestore()}
        )
        restored = self._manager.restore(step, args=args)
        return restored[STATE], restored[META]

    def _set_aside(self, step: int, error: Exception) -> None:
        """Renames a damaged step out of orbax's view so its number can be saved again."""
        destination = self.directory / f"corrupt-{step}"
        warnings.warn(
            f"checkpoint step {step} in {self.directory} is damaged and was moved to "
            f"{destination.name}; falling back to the previous step "
            f"({type(error).__name__}: {' '.join(str(error).split())[:300]})",
            stacklevel=3,
        )
        self._step_dir(step).rename(destination)
        self._manager.reload()

    def close(self) -> None:
        """Waits for pending saves and releases the manager's threads."""
        self.wait()
        self._manager.close()

    def __enter__(self) -> Checkpointer:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def _check_format(step: int, meta: dict[str, Any]) -> None:
    version = meta.get("format_version")
    if version != FORMAT_VERSION:
        raise CheckpointFormatError(
            f"checkpoint step {step} has format_version={version!r}; this code reads "
            f"format_version={FORMAT_VERSION}"
        )


def _crc32(path: Path) -> int:
    crc = 0
    with path.open("rb") as file:
        while chunk := file.read(1 << 20):
            crc = zlib.crc32(chunk, crc)
    return crc


def write_manifest(step_dir: Path) -> None:
    """Writes ``step_dir/MANIFEST``: relative path -> [size in bytes, CRC-32] of every file."""
    files = sorted(p for p in step_dir.rglob("*") if p.is_file() and p.name != MANIFEST)
    entries = {str(p.relative_to(step_dir)): [p.stat().st_size, _crc32(p)] for p in files}
    temporary = step_dir / (MANIFEST + ".tmp")
    temporary.write_text(json.dumps(entries, indent=0))
    os.replace(temporary, step_dir / MANIFEST)


def check_manifest(step_dir: Path) -> None:
    """Raises DamagedCheckpointError if a file in the manifest is missing or changed.

    A step without a manifest (its process died between finalising and sealing) passes;
    orbax's own read errors then decide.
    """
    path = step_dir / MANIFEST
    if not path.exists():
        return
    for name, (size, crc) in json.loads(path.read_text()).items():
        file = step_dir / name
        if not file.is_file():
            raise DamagedCheckpointError(f"{file} is missing")
        if file.stat().st_size != size or _crc32(file) != crc:
            raise DamagedCheckpointError(f"{file} changed since it was saved (size or CRC-32)")
