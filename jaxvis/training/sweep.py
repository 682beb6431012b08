"""Sweeps: a YAML grid over ``experiments/run.py``'s options, expanded into runs, each one
process with its seeds batched inside (docs/protocol.md §17), run locally one after another
or as Ray tasks, with bookkeeping that lets a re-run skip finished points and resume
unfinished ones.

A sweep file (``experiments/configs/*.yaml``)::

    name: algorithms-kuka            # default sweep directory: sweeps/<name>
    description: paper Fig. 4 ...
    base: {env: kuka, seeds: 5}      # options of every point (run.py's, '_' or '-')
    points:                          # a list of option sets (default: one empty set) ...
      - {algo: ppo}
      - {algo: ipg, her: future, name: ipg-her-future}   # 'name' names the run directory
    grid:                            # ... crossed with the product of these option lists
      attention: [luong, bahdanau]
      arch: [0, 1, 2, 3]

A point's options are ``base``, then its ``points`` entry, then its ``grid`` combination, then
the sweep command's own overrides (``--seeds``, ``--seasons``, ... and ``--set``), later ones
winning; ``set`` is a mapping ``{dotted.key: value}`` of ``run.py --set`` overrides. Every
point is built into a :class:`RunConfig` at expansion, so a bad file fails before any run.

A point's run directory is ``<sweep dir>/<name>``. It is *finished* when its checkpoint of the
last season is sealed (``jaxvis.checkpoint`` writes the manifest last), *started* when it has a
``config.json`` (it is then resumed with ``run.py --resume``), and *pending* otherwise.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from jaxvis.checkpoint import MANIFEST
from jaxvis.training.config import (
    CONFIG_FILENAME,
    NETWORK_OPTIONS,
    RUN_OPTIONS,
    RunConfig,
    build_run_config,
    config_to_dict,
    read_config,
)

# A point runs as this command plus run.py's options (jaxvis.training.run is run.py).
RUN_COMMAND = (sys.executable, "-m", "jaxvis.training.run")

POINT_OPTIONS = (*RUN_OPTIONS, *NETWORK_OPTIONS, "preset", "set")
FILE_KEYS = ("name", "description", "base", "points", "grid")
STATE_FILENAME = "sweep.json"
STATUSES = ("pending", "started", "finished")


@dataclasses.dataclass(frozen=True)
class SweepPoint:
    """One run of a sweep: its directory name, run.py options and the config they build."""

    name: str
    options: dict[str, Any]  # run.py option dests -> values; 'set' maps dotted keys
    config: RunConfig


@dataclasses.dataclass(frozen=True)
class Sweep:
    """An expanded sweep file: its name, description and points in file order."""

    name: str
    description: str
    points: tuple[SweepPoint, ...]


def _fail(source: str, message: str) -> None:
    raise ValueError(f"sweep {source}: {message}")


def normalise_options(source: str, options: Any) -> dict[str, Any]:
    """``options`` with '-' in keys read as '_'; unknown keys raise ValueError naming them."""
    if not isinstance(options, Mapping):
        _fail(source, f"expected a mapping of run.py options, got {options!r}")
    normal = {str(key).replace("-", "_"): value for key, value in options.items()}
    unknown = sorted(set(normal) - {*POINT_OPTIONS, "name"})
    if unknown:
        _fail(source, f"unknown options {unknown}; allowed: {', '.join(POINT_OPTIONS)}, name")
    if "set" in normal and not isinstance(normal["set"], Mapping):
        _fail(source, f"'set' must map dotted keys to values, got {normal['set']!r}")
    return normal


def merge_options(*layers: Mapping[str, Any]) -> dict[str, Any]:
    """Later layers win; their ``set`` mappings merge key by key."""
    merged: dict[str, Any] = {}
    for layer in layers:
        for key, value in layer.items():
            merged[key] = {**merged.get(key, {}), **value} if key == "set" else value
    return merged


def default_name(varying: Mapping[str, Any]) -> str:
    """A directory name from the options that vary between points: ``algo-ipg_her-future``."""
    parts = []
    for key, value in varying.items():
        if key == "set":
            parts += [f"{k}-{_text(v)}" for k, v in value.items()]
        else:
            parts.append(f"{key}-{_text(value)}")
    return "_".join(parts).replace("/", "-") or "default"


def _text(value: Any) -> str:
    return json.dumps(value) if isinstance(value, list | dict) else str(value)


def build_options(options: Mapping[str, Any]) -> RunConfig:
    """The RunConfig of a point's options (``run.py``'s parsing, ``set`` as a mapping)."""
    flat = {key: value for key, value in options.items() if key not in ("set", "name")}
    flat["set"] = [f"{key}={json.dumps(value)}" for key, value in options.get("set", {}).items()]
    return build_run_config(flat)


def expand(data: Mapping[str, Any], source: str, overrides: Mapping[str, Any] = ()) -> Sweep:
    """The sweep of a parsed file: ``points x grid`` over ``base`` (module docstring).

    Raises:
        ValueError: unknown keys, a malformed grid, duplicate point names, or a point whose
            options do not build a RunConfig (the message names the point).
    """
    if not isinstance(data, Mapping):
        _fail(source, f"expected a mapping at the top, got {data!r}")
    unknown = sorted(set(data) - set(FILE_KEYS))
    if unknown:
        _fail(source, f"unknown keys {unknown}; allowed: {', '.join(FILE_KEYS)}")
    base = normalise_options(f"{source} base", data.get("base") or {})
    points = data.get("points") or [{}]
    if not isinstance(points, list):
        _fail(source, f"'points' must be a list of option mappings, got {points!r}")
    entries = [normalise_options(f"{source} points[{i}]", p) for i, p in enumerate(points)]
    combos = grid_combinations(source, data.get("grid") or {})
    extra = normalise_options(f"{source} overrides", dict(overrides))
    built = [_point(source, base, entry, combo, extra) for entry in entries for combo in combos]
    names = [point.name for point in built]
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        _fail(source, f"points share the run names {repeated}; give each a distinct 'name'")
    name = data.get("name") or Path(source).stem
    return Sweep(name=str(name), description=str(data.get("description", "")), points=tuple(built))


def grid_combinations(source: str, grid: Any) -> list[dict[str, Any]]:
    """Every combination of the grid's option lists, in file order (last key fastest)."""
    grid = normalise_options(f"{source} grid", grid)
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            _fail(source, f"grid '{key}' must be a non-empty list, got {values!r}")
    keys = list(grid)
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*grid.values())]


def _point(
    source: str, base: dict, entry: dict, combo: dict, extra: Mapping[str, Any]
) -> SweepPoint:
    varying = merge_options({k: v for k, v in entry.items() if k != "name"}, combo)
    name = str(entry.get("name") or default_name(varying))
    options = merge_options(base, varying, extra)
    try:
        config = build_options(options)
    except ValueError as error:
        raise ValueError(f"sweep {source} point {name!r}: {error}") from None
    return SweepPoint(name=name, options=options, config=config)


def load_sweep(path: str | Path, overrides: Mapping[str, Any] = ()) -> Sweep:
    """The expanded sweep of a YAML file, with ``overrides`` applied to every point."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as error:
        raise ValueError(f"sweep file {str(path)!r} could not be read: {error}") from None
    return expand(data, str(path), overrides)


def point_status(point: SweepPoint, run_dir: Path) -> str:
    """``'finished'``, ``'started'`` or ``'pending'`` (module docstring).

    Raises:
        ValueError: the directory holds a run of another config (seasons may differ: a
            larger ``seasons`` extends a finished run).
    """
    if not (run_dir / CONFIG_FILENAME).is_file():
        return "pending"
    saved = config_to_dict(read_config(run_dir))
    wanted = config_to_dict(point.config)
    if {**saved, "seasons": None} != {**wanted, "seasons": None}:
        raise ValueError(
            f"{str(run_dir)!r} holds a run of another config than point {point.name!r}; "
            "move it away or give the sweep another --out"
        )
    sealed = run_dir / "checkpoints" / str(point.config.seasons) / MANIFEST
    return "finished" if sealed.is_file() else "started"


def run_argv(point: SweepPoint, run_dir: Path, status: str) -> list[str]:
    """The ``run.py`` command of a point: a new run, or ``--resume`` of a started one (with
    ``--seasons``, which may extend a finished one)."""
    command = list(RUN_COMMAND)
    if status != "pending":
        return [*command, "--resume", str(run_dir), "--seasons", str(point.config.seasons)]
    for key, value in point.options.items():
        flag = "--" + key.replace("_", "-")
        if key == "set":
            command += [arg for k, v in value.items() for arg in ("--set", f"{k}={json.dumps(v)}")]
        elif key == "lstm":
            command += [flag] if value else []
        elif key != "name":
            command += [flag, str(value)]
    if "envs_per_seed" not in point.options:
        # The point's config (RunConfig's 1 unless the file sets it), not run.py's auto count,
        # which assumes the whole machine while points may run side by side.
        command += ["--envs-per-seed", str(point.config.envs_per_seed)]
    return [*command, "--out", str(run_dir)]


def cpus_needed(config: RunConfig) -> int:
    """CPUs a point occupies: the workers of one vector env (training and validation take
    turns) plus the learner."""
    envs = config.seeds * config.envs_per_seed
    workers = envs if config.workers is None else min(config.workers, envs)
    return workers + 1


@dataclasses.dataclass
class SweepBook:
    """``<sweep dir>/sweep.json``: each point's status, exit code and wall time (a report;
    the run directories are the truth a re-run reads)."""

    directory: Path
    sweep: Sweep

    def __post_init__(self) -> None:
        self.entries = {
            p.name: {"options": p.options, "status": None, "exit_code": None, "wall_s": None}
            for p in self.sweep.points
        }

    def record(self, name: str, **fields: Any) -> None:
        self.entries[name].update(fields)
        path = self.directory / STATE_FILENAME
        temporary = path.with_suffix(".json.tmp")
        temporary.write_text(
            json.dumps({"sweep": self.sweep.name, "points": self.entries}, indent=1)
        )
        os.replace(temporary, path)  # atomic: an interrupted sweep never leaves half a file


Todo = list[tuple[SweepPoint, list[str], str]]  # (point, run.py argv, log path)
OnDone = Callable[[str, int, float, int], bool]  # (name, exit code, wall s, signal) -> go on?


def plan(sweep: Sweep, directory: Path, book: SweepBook) -> Todo:
    """The unfinished points with their commands; records every point's status."""
    todo = []
    for point in sweep.points:
        run_dir = directory / point.name
        status = point_status(point, run_dir)
        book.record(point.name, status=status)
        if status != "finished":
            log = str(directory / f"{point.name}.log")
            todo.append((point, run_argv(point, run_dir, status), log))
    return todo


def run_point(argv: Sequence[str], log_path: str) -> tuple[int, float, int]:
    """Runs one point's ``run.py`` command, its output appended to ``log_path``; returns
    ``(exit status, wall seconds, signal received or 0)``. SIGINT and SIGTERM received
    meanwhile are passed on to the run, which saves its last season and exits 128 + signal
    (``training/loop.py``); waiting for it instead of killing it is what keeps the interrupted
    season's checkpoint. The signal is returned as well because a run signalled in its last
    season finishes it and exits 0, and the sweep must still stop there.
    Module-level so that Ray can ship it to a worker."""
    start = time.time()
    received = [0]
    with open(log_path, "a") as log:
        child = subprocess.Popen(list(argv), stdout=log, stderr=subprocess.STDOUT)

        def forward(signum: int, _frame: Any) -> None:
            received[0] = signum
            child.send_signal(signum)

        # Handlers can only be set from the main thread (a Ray worker may run tasks elsewhere).
        on_main = threading.current_thread() is threading.main_thread()
        signals = (signal.SIGINT, signal.SIGTERM) if on_main else ()
        previous = {sig: signal.signal(sig, forward) for sig in signals}
        try:
            code = child.wait()
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
    return code, time.time() - start, received[0]


def run_local(todo: Todo, on_done: OnDone) -> None:
    """Runs the points one after another; stops when ``on_done`` returns False."""
    for point, argv, log in todo:
        if not on_done(point.name, *run_point(argv, log)):
            return


def run_ray(todo: Todo, on_done: OnDone, address: str) -> None:
    """Runs every point as a Ray task declaring :func:`cpus_needed` CPUs (capped at the
    cluster's); ``address='local'`` starts a local Ray instance. The run directories must be on
    a filesystem every node shares. An interrupted Ray sweep resumes each point from its last
    checkpoint on the next invocation."""
    import ray

    if address == "local":
        ray.init(num_cpus=os.cpu_count(), include_dashboard=False, log_to_driver=False)
    else:
        ray.init(address=address, log_to_driver=False)
    try:
        cluster_cpus = int(ray.cluster_resources().get("CPU", 1))
        remote = ray.remote(run_point)
        pending = {
            remote.options(num_cpus=min(cpus_needed(p.config), cluster_cpus)).remote(argv, log): (
                p.name
            )
            for p, argv, log in todo
        }
        while pending:
            (done,), _ = ray.wait(list(pending), num_returns=1)
            if not on_done(pending.pop(done), *ray.get(done)):
                for ref in pending:
                    ray.cancel(ref)
                return
    finally:
        ray.shutdown()


def run_sweep(sweep: Sweep, directory: Path, ray_address: str | None = None) -> int:
    """Runs the unfinished points of ``sweep`` under ``directory``; returns the exit status:
    0 all finished, 1 some run failed (the others still ran), 128 + signal when a run was
    interrupted (the sweep stops; a re-run resumes it)."""
    directory.mkdir(parents=True, exist_ok=True)
    book = SweepBook(directory, sweep)
    todo = plan(sweep, directory, book)
    outcome = {"failed": [], "interrupted": 0}

    def on_done(name: str, code: int, wall: float, signum: int) -> bool:
        status = "finished" if code == 0 else "interrupted" if code >= 128 else "failed"
        book.record(name, status=status, exit_code=code, wall_s=round(wall, 1))
        print(f"sweep {sweep.name}: {name} {status} (exit {code}) in {wall:.0f} s", flush=True)
        if status == "failed":
            outcome["failed"].append(name)
        if status == "interrupted" or signum:
            outcome["interrupted"] = code if status == "interrupted" else 128 + signum
            return False
        return True

    if ray_address is None:
        run_local(todo, on_done)
    else:
        run_ray(todo, on_done, ray_address)
    if outcome["interrupted"]:
        return outcome["interrupted"]
    return 1 if outcome["failed"] else 0
