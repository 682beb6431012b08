"""The point store and seed blocks: where a sweep's runs live, which of them are finished,
and the command that runs (or resumes) each unfinished block (``jaxvis/sweeps/__init__.py``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import sys
from pathlib import Path
from typing import Any

from jaxvis.checkpoint import MANIFEST
from jaxvis.sweeps.spec import Sweep, SweepPoint
from jaxvis.training.config import (
    CONFIG_FILENAME,
    RunConfig,
    method_key,
    read_config,
    write_config,
)

# A block runs as this command plus the train command's options: the installed package's
# own entry point, so a sweep needs no checkout.
RUN_COMMAND = (sys.executable, "-m", "jaxvis", "train")
STATE_FILENAME = "sweep.json"
STATUSES = ("pending", "started", "finished")


def block_name(config: RunConfig) -> str:
    """``seeds-A-Z``: the run directory name of the block of global seeds A..Z."""
    return f"seeds-{config.seed}-{config.seed + config.seeds - 1}"


def method_dir(store: Path, point: SweepPoint) -> Path:
    """The store directory of the point's method: ``<store>/<first point name>-<digest>``,
    found by the digest of ``method_key`` whichever point or sweep file made it first."""
    digest = hashlib.sha256(method_key(point.config).encode()).hexdigest()[:12]
    found = sorted(store.glob(f"*-{digest}"))
    return found[0] if found else store / f"{point.name}-{digest}"


def link_point(directory: Path, point: SweepPoint, method: Path) -> None:
    """Makes ``<directory>/<point>`` a relative symlink to ``method`` (re-pointing a link of
    an earlier config of the point; that run stays in the store)."""
    link = directory / point.name
    target = os.path.relpath(method, directory)
    if link.is_symlink():
        if os.readlink(link) == target:
            return
        link.unlink()
    elif link.exists():
        raise ValueError(
            f"{str(link)!r} is a run directory, not a link into the point store; move it away "
            "or give the sweep another --out"
        )
    link.symlink_to(target, target_is_directory=True)


def sealed_seasons(run_dir: Path) -> int:
    """The last season with a sealed checkpoint in ``run_dir`` (0: none)."""
    steps = [int(p.parent.name) for p in (run_dir / "checkpoints").glob(f"*/{MANIFEST}")
             if p.parent.name.isdigit()]  # fmt: skip
    return max(steps, default=0)


def block_status(config: RunConfig, run_dir: Path) -> str:
    """``'finished'``, ``'started'`` or ``'pending'`` (``jaxvis/sweeps/__init__.py``).

    Raises:
        ValueError: the directory holds a run of another config (only seasons may differ).
    """
    if not (run_dir / CONFIG_FILENAME).is_file():
        return "pending"
    saved = read_config(run_dir)
    same_seeds = (saved.seed, saved.seeds) == (config.seed, config.seeds)
    if method_key(saved) != method_key(config) or not same_seeds:
        raise ValueError(
            f"{str(run_dir)!r} holds a run of another config; move it away or give the sweep "
            "another --store"
        )
    return "finished" if sealed_seasons(run_dir) >= config.seasons else "started"


def cpus_needed(config: RunConfig) -> int:
    """CPUs a point occupies: the workers of one vector env (training and validation take
    turns) plus the learner."""
    envs = config.seeds * config.envs_per_seed
    workers = envs if config.workers is None else min(config.workers, envs)
    return workers + 1


@dataclasses.dataclass(frozen=True)
class Task:
    """One block to run: ``name`` is ``<point>/<block>``."""

    name: str
    run_dir: Path
    argv: tuple[str, ...]  # RUN_COMMAND --resume DIR --seasons N (the deadline added at start)
    log: Path
    cpus: int
    gpus: float = 0.0  # the sweep's GPUs per point (Ray's num_gpus)


@dataclasses.dataclass
class SweepBook:
    """``<sweep dir>/sweep.json``: per block its method directory, status and every attempt
    (a report that grows across invocations; the run directories are the truth a re-run
    reads)."""

    path: Path
    sweep_name: str

    def __post_init__(self) -> None:
        try:
            self.blocks = json.loads(self.path.read_text())["blocks"]
        except (OSError, ValueError, KeyError, TypeError):
            self.blocks = {}  # none yet (or unreadable: it is only a report)

    def record(self, name: str, **fields: Any) -> None:
        self.blocks.setdefault(name, {"attempts": []}).update(fields)
        self._write()

    def attempt(self, name: str, **fields: Any) -> None:
        self.blocks[name]["attempts"].append(fields)
        self._write()

    def _write(self) -> None:
        temporary = self.path.with_suffix(".json.tmp")
        temporary.write_text(
            json.dumps({"sweep": self.sweep_name, "blocks": self.blocks}, indent=1)
        )
        os.replace(temporary, self.path)  # atomic: an interrupted sweep never leaves half a file


def plan(sweep: Sweep, directory: Path, store: Path, book: SweepBook) -> list[Task]:
    """Links every point into the store and returns the unfinished blocks, each once, with
    its command; writes a pending block's config.json and records every block's status."""
    tasks: dict[Path, Task] = {}
    for point in sweep.points:
        method = method_dir(store, point)
        link_point(directory, point, method)
        for config in point.blocks():
            run_dir = method / block_name(config)
            name = f"{point.name}/{run_dir.name}"
            status = block_status(config, run_dir)
            book.record(name, status=status, run_dir=os.path.relpath(run_dir, directory))
            if status == "finished" or run_dir in tasks:
                continue
            if status == "pending":
                write_config(config, run_dir)
            argv = (*RUN_COMMAND, "--resume", str(run_dir), "--seasons", str(config.seasons))
            log = method / f"{run_dir.name}.log"
            tasks[run_dir] = Task(name, run_dir, argv, log, cpus_needed(config), sweep.gpus)
    return list(tasks.values())


def prepare(sweep: Sweep, directory: Path, store: Path) -> tuple[SweepBook, list[Task]]:
    """Makes the sweep directory and the store, and :func:`plan` s the sweep into them."""
    directory.mkdir(parents=True, exist_ok=True)
    store.mkdir(parents=True, exist_ok=True)
    book = SweepBook(directory / STATE_FILENAME, sweep.name)
    return book, plan(sweep, directory, store, book)
