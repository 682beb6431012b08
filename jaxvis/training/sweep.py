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

**Seed blocks.** ``seed_block: B`` (or ``sweep.py --seed-block B``) runs a point's ``seeds``
as blocks of B seeds (the last may be smaller), each its own run directory ``seeds-A-Z``
(global seeds A..Z), so one block fits a time box and its metrics can be kept as soon as it
ends; ``experiments/plot.py`` pools the blocks of a method again. Without it a point is one
block of all its seeds.

**The point store.** Run directories live in a store (default ``<sweep dir>/../store``, that
is ``sweeps/store``) under one directory per *method*: the resolved config without the fields
that only say how much of it ran or how (``config.method_key``), so the same configuration
listed by several points or sweep files runs once. ``<sweep dir>/<name>`` is a relative
symlink to the point's method directory, which holds its blocks and their logs
(``seeds-A-Z.log``).

A block is *finished* when its sealed checkpoints (``jaxvis.checkpoint`` writes the manifest
last) reach the point's ``seasons``, *started* when it has a ``config.json`` and *pending*
otherwise. The sweep writes a pending block's ``config.json`` and always runs
``run.py --resume DIR --seasons N`` (a resume without a checkpoint starts from scratch), so the
run gets the exact config the sweep built, not options re-parsed from a command line; a larger
``seasons`` extends a finished block. ``<sweep dir>/sweep.json`` keeps every block's attempts
(start time, exit code, wall seconds) across invocations.

**Deadlines and signals.** ``max_hours`` gives each started run the time left until the
sweep's deadline (``run.py --max-hours``: it stops before a season that would not finish, after
saving, with exit 75), and no run starts after it; the sweep then exits 75. SIGINT/SIGTERM
write ``<sweep dir>/.stop``; every running point's :func:`run_point` polls it and passes the
signal to its run, which saves its season (local and Ray alike, on any node that shares the
directory); points not yet started do not start, and the sweep exits 128 + signal.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import fcntl
import hashlib
import itertools
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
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
    method_key,
    read_config,
    write_config,
)
from jaxvis.training.lifecycle import EX_TEMPFAIL

# A point runs as this command plus run.py's options (jaxvis.training.run is run.py).
RUN_COMMAND = (sys.executable, "-m", "jaxvis.training.run")

POINT_OPTIONS = (*RUN_OPTIONS, *NETWORK_OPTIONS, "preset", "set", "seed_block")
FILE_KEYS = ("name", "description", "base", "points", "grid")
STATE_FILENAME = "sweep.json"
STOP_FILENAME = ".stop"
STATUSES = ("pending", "started", "finished")
POLL_S = 0.5  # how often a running point looks for the stop file


@dataclasses.dataclass(frozen=True)
class SweepPoint:
    """One run of a sweep: its directory name, run.py options and the config they build."""

    name: str
    options: dict[str, Any]  # run.py option dests -> values; 'set' maps dotted keys
    config: RunConfig

    def blocks(self) -> tuple[RunConfig, ...]:
        """The point's seed blocks: ``config`` with ``seed``/``seeds`` of each block of
        ``seed_block`` seeds (all of them when it is not given), in seed order."""
        config = self.config
        size = self.options.get("seed_block") or config.seeds
        return tuple(
            dataclasses.replace(
                config, seed=config.seed + start, seeds=min(size, config.seeds - start)
            )
            for start in range(0, config.seeds, size)
        )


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
    block = normal.get("seed_block")
    if block is not None and (isinstance(block, bool) or not isinstance(block, int) or block < 1):
        _fail(source, f"seed_block={block!r} is not allowed; allowed: an int >= 1")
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
    """The RunConfig of a point's options (``run.py``'s parsing, ``set`` as parsed values)."""
    flat = {k: v for k, v in options.items() if k not in ("set", "name", "seed_block")}
    return build_run_config({**flat, "set_values": options.get("set", {})})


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
    """``'finished'``, ``'started'`` or ``'pending'`` (module docstring).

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
    argv: tuple[str, ...]  # run.py --resume DIR --seasons N (the deadline is added at start)
    log: Path
    cpus: int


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
            tasks[run_dir] = Task(name, run_dir, argv, log, cpus_needed(config))
    return list(tasks.values())


CLAIMS_FILENAME = "jaxvis-cpu-claims.json"


@contextlib.contextmanager
def claimed_cpus(count: int) -> Iterator[list[int] | None]:
    """Claims ``count`` of this node's allowed CPUs for the calling process, so points that
    share a node (Ray tasks) do not share cores; yields their ids, or None (no pinning) when
    fewer are free. Claims live in ``jaxvis-cpu-claims.json`` in the system's temporary
    directory, guarded by ``flock``; the claims of dead processes lapse."""
    path = Path(os.environ.get("TMPDIR", "/tmp")) / CLAIMS_FILENAME
    me = os.getpid()

    def update(change: Callable[[dict[str, int]], Any]) -> Any:
        with open(path.with_suffix(".lock"), "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                claims = {k: v for k, v in json.loads(path.read_text()).items() if _alive(v)}
            except (OSError, ValueError):
                claims = {}
            result = change(claims)
            path.write_text(json.dumps(claims))
            return result

    def take(claims: dict[str, int]) -> list[int] | None:
        free = [cpu for cpu in sorted(os.sched_getaffinity(0)) if str(cpu) not in claims]
        if len(free) < count:
            return None
        claims.update({str(cpu): me for cpu in free[:count]})
        return free[:count]

    def give_back(claims: dict[str, int]) -> None:
        for cpu in cpus or ():
            claims.pop(str(cpu), None)

    cpus = update(take)
    try:
        yield cpus
    finally:
        update(give_back)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)  # PermissionError: alive, another user's
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    return True


def run_point(
    argv: Sequence[str],
    log_path: str,
    stop_path: str,
    deadline: float | None = None,
    cpus: int | None = None,
) -> tuple[int | None, float, int]:
    """Runs one block's ``run.py`` command, its output appended to ``log_path``; returns
    ``(exit status, wall seconds, signal or 0)``, the status None when it did not start (the
    stop file was there, or the ``deadline``, a ``time.time()``, had passed).

    It passes the run the hours left until ``deadline`` (``--max-hours``) and, every
    ``POLL_S``, looks for the stop file that the sweep's SIGINT/SIGTERM handler writes (it
    holds the signal number) and passes that signal on: the run saves its last season and
    exits 128 + signal (``training/lifecycle.py``); waiting for it instead of killing it is what
    keeps the interrupted season's checkpoint. The signal is returned as well because a run
    signalled in its last season finishes it and exits 0, and the sweep must still stop
    there. With ``cpus``, the run and its env workers are pinned to that many claimed cores
    (:func:`claimed_cpus`), which XLA's thread pool also sizes itself to. Module-level so that
    Ray can ship it to a worker."""
    start = time.time()
    if Path(stop_path).exists() or (deadline is not None and deadline <= start):
        return None, 0.0, 0
    command = list(argv)
    if deadline is not None:
        command += ["--max-hours", f"{(deadline - start) / 3600.0:.6f}"]
    with claimed_cpus(cpus) if cpus else contextlib.nullcontext() as pinned:
        with open(log_path, "a") as log:
            child = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT)
            if pinned:  # before the run starts its threads and env workers, which inherit it
                os.sched_setaffinity(child.pid, pinned)
            received = 0
            while (code := _wait(child)) is None:
                if not received and Path(stop_path).exists():
                    received = int(Path(stop_path).read_text() or signal.SIGTERM)
                    child.send_signal(received)
    return code, time.time() - start, received


def _wait(child: subprocess.Popen) -> int | None:
    try:
        return child.wait(timeout=POLL_S)
    except subprocess.TimeoutExpired:
        return None


OnDone = Callable[[Task, int | None, float, int], bool]  # (task, code, wall, signal) -> go on?


def run_local(tasks: list[Task], on_done: OnDone, stop: Path, deadline: float | None) -> None:
    """Runs the blocks one after another; stops when ``on_done`` returns False."""
    for task in tasks:
        outcome = run_point(task.argv, str(task.log), str(stop), deadline)
        if not on_done(task, *outcome):
            return


def run_ray(
    tasks: list[Task], on_done: OnDone, stop: Path, deadline: float | None, address: str
) -> None:
    """Runs every block as a Ray task declaring :func:`cpus_needed` CPUs (capped at the
    cluster's) and pinned to as many; ``address='local'`` starts a local Ray instance. The
    run directories must be on a filesystem every node shares. After a stop request it waits
    for the running blocks to save and exit; the queued ones return without starting."""
    import ray

    if address == "local":
        ray.init(num_cpus=os.cpu_count(), include_dashboard=False, log_to_driver=False)
    else:
        ray.init(address=address, log_to_driver=False)
    for sig in (signal.SIGINT, signal.SIGTERM):  # after ray.init, which sets its own
        signal.signal(sig, request_stop(stop))
    try:
        cluster_cpus = int(ray.cluster_resources().get("CPU", 1))
        remote = ray.remote(run_point)
        pending = {}
        for task in tasks:
            cpus = min(task.cpus, cluster_cpus)
            ref = remote.options(num_cpus=cpus).remote(
                task.argv, str(task.log), str(stop), deadline, cpus
            )
            pending[ref] = task
        while pending:  # every block ends by itself, at its end, the deadline or the stop file
            (done,), _ = ray.wait(list(pending), num_returns=1)
            on_done(pending.pop(done), *ray.get(done))
    finally:
        ray.shutdown()


def request_stop(stop: Path) -> Callable[[int, Any], None]:
    """A SIGINT/SIGTERM handler that writes the signal number to the stop file."""

    def handler(signum: int, _frame: Any) -> None:
        if not stop.exists():
            stop.write_text(str(signum))

    return handler


def run_sweep(
    sweep: Sweep,
    directory: Path,
    ray_address: str | None = None,
    max_hours: float | None = None,
    store: Path | None = None,
) -> int:
    """Runs the unfinished blocks of ``sweep`` (module docstring); returns the exit status:
    0 all finished, 1 some run failed (the others still ran), 75 (EX_TEMPFAIL) the deadline
    came first (a re-run continues), 128 + signal when SIGINT/SIGTERM stopped it."""
    directory.mkdir(parents=True, exist_ok=True)
    store = store or directory.parent / "store"
    store.mkdir(parents=True, exist_ok=True)
    stop = directory / STOP_FILENAME
    stop.unlink(missing_ok=True)
    book = SweepBook(directory / STATE_FILENAME, sweep.name)
    tasks = plan(sweep, directory, store, book)
    deadline = None if max_hours is None else time.time() + 3600.0 * max_hours
    outcome = {"failed": [], "stopped": 0}

    def on_done(task: Task, code: int | None, wall: float, signum: int) -> bool:
        if code is None:  # never started: stopped or out of time before its turn
            outcome["stopped"] = outcome["stopped"] or _stop_code(stop)
            return False
        status = block_outcome(code)
        book.record(task.name, status=status)
        book.attempt(task.name, started=_iso(time.time() - wall), exit_code=code,
                     wall_s=round(wall, 1), **_killed_by(code))  # fmt: skip
        print(f"sweep {sweep.name}: {task.name} {status} (exit {code}) in {wall:.0f} s",
              flush=True)  # fmt: skip
        if status == "failed" or status.startswith("killed"):
            outcome["failed"].append(task.name)
            return True
        if status in ("interrupted", "out of time") or signum:
            outcome["stopped"] = outcome["stopped"] or (128 + signum if signum else code)
            return False
        return True

    handlers = {
        sig: signal.signal(sig, request_stop(stop)) for sig in (signal.SIGINT, signal.SIGTERM)
    }
    try:
        if ray_address is None:
            run_local(tasks, on_done, stop, deadline)
        else:
            run_ray(tasks, on_done, stop, deadline, ray_address)
    finally:
        for sig, previous in handlers.items():
            signal.signal(sig, previous)
    if outcome["stopped"]:
        return outcome["stopped"]
    return 1 if outcome["failed"] else 0


def block_outcome(code: int) -> str:
    """A block's status from its run's exit status: ``Popen``'s ``-N`` is a run that signal
    N ended without a word (SIGKILL: the OOM killer, or a person), recorded as such."""
    if code < 0:
        return f"killed by {_signal_name(-code)}"
    return ("finished" if code == 0 else "out of time" if code == EX_TEMPFAIL
            else "interrupted" if code >= 128 else "failed")  # fmt: skip


def _killed_by(code: int) -> dict[str, str]:
    return {"killed_by": _signal_name(-code)} if code < 0 else {}


def _signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def _stop_code(stop: Path) -> int:
    """128 + the signal in the stop file, or EX_TEMPFAIL when there is none (the deadline)."""
    try:
        return 128 + int(stop.read_text())
    except (OSError, ValueError):
        return EX_TEMPFAIL


def _iso(seconds: float) -> str:
    return datetime.datetime.fromtimestamp(seconds, datetime.UTC).isoformat(timespec="seconds")
