"""The runners: the unfinished blocks one after another in this process's node, or as Ray
tasks across a cluster. Both hand each block to :func:`~jaxvis.sweeps.process.run_point` and
report every ending to the driver's ``on_done``.
"""

from __future__ import annotations

import contextlib
import os
import signal
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from jaxvis.sweeps.process import run_point
from jaxvis.sweeps.store import Task

OnDone = Callable[[Task, int | None, float, int], bool]  # (task, code, wall, signal) -> go on?
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def run_local(tasks: list[Task], on_done: OnDone, stop: Path, deadline: float | None) -> None:
    """Runs the blocks one after another; stops when ``on_done`` returns False."""
    for task in tasks:
        outcome = run_point(task.argv, str(task.log), str(stop), deadline)
        if not on_done(task, *outcome):
            return


# Ray runs a block again when the worker process running it (or its node) dies; the block's
# command resumes from its last sealed checkpoint, so a retry loses at most a season's work.
MAX_RETRIES = 3


def node_capacity(nodes: list[dict[str, Any]]) -> tuple[int, float]:
    """The CPUs and GPUs of the largest live node of ``ray.nodes()``: no task can use more
    than one node has."""
    alive = [node.get("Resources", {}) for node in nodes if node.get("Alive")]
    cpus = max((int(r.get("CPU", 0)) for r in alive), default=0)
    return max(cpus, 1), max((float(r.get("GPU", 0)) for r in alive), default=0.0)


def task_options(task: Task, node_cpus: int, node_gpus: float) -> dict[str, Any]:
    """The ``ray.remote`` options of a block: its CPUs (at most one node's), its GPUs
    (without them Ray hides every GPU from the task, which then trains on the CPU) and its
    retries.

    Raises:
        ValueError: the block asks for more GPUs than any node has (it would never start).
    """
    if task.gpus > node_gpus:
        raise ValueError(
            f"{task.name} asks for {task.gpus:g} GPUs; the largest node has {node_gpus:g}"
        )
    return {"num_cpus": min(task.cpus, node_cpus), "num_gpus": task.gpus,
            "max_retries": MAX_RETRIES, "retry_exceptions": False}  # fmt: skip


def run_ray(
    tasks: list[Task], on_done: OnDone, stop: Path, deadline: float | None, address: str
) -> None:
    """Runs every block as a Ray task with :func:`task_options`, pinned to its CPUs;
    ``address='local'`` starts a local Ray instance (unless this process has initialised
    Ray already, whose cluster it then uses). The run directories must be on a
    filesystem every node shares. A block whose worker dies is retried (``MAX_RETRIES``)
    and resumes; its run dies with the worker, so two never write one directory. After a
    stop request it waits for the running blocks to save and exit; the queued ones return
    without starting."""
    import ray

    owned = not ray.is_initialized()  # else the caller's Ray (``ray.init`` before the sweep)
    if owned and address == "local":
        ray.init(num_cpus=os.cpu_count(), include_dashboard=False, log_to_driver=False)
    elif owned:
        ray.init(address=address, log_to_driver=False)
    for sig in STOP_SIGNALS:  # after ray.init, which sets its own
        signal.signal(sig, request_stop(stop))
    try:
        node_cpus, node_gpus = node_capacity(ray.nodes())
        options = [task_options(task, node_cpus, node_gpus) for task in tasks]  # all, first
        remote = ray.remote(run_point)
        pending = {}
        for task, option in zip(tasks, options, strict=True):
            point = (task.argv, str(task.log), str(stop), deadline, option["num_cpus"], True)
            pending[remote.options(**option).remote(*point)] = task
        while pending:  # every block ends by itself, at its end, the deadline or the stop file
            (done,), _ = ray.wait(list(pending), num_returns=1)
            on_done(pending.pop(done), *_ray_outcome(ray, done))
    finally:
        if owned:
            ray.shutdown()


def _ray_outcome(ray: Any, ref: Any) -> tuple[int | None, float, int]:
    """``run_point``'s outcome, or a block killed by SIGKILL when its worker died more often
    than it may be retried."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayError:
        return -signal.SIGKILL, 0.0, 0


def request_stop(stop: Path) -> Callable[[int, Any], None]:
    """A SIGINT/SIGTERM handler that writes the signal number to the stop file."""

    def handler(signum: int, _frame: Any) -> None:
        if not stop.exists():
            stop.write_text(str(signum))

    return handler


@contextlib.contextmanager
def stop_requests(stop: Path) -> Iterator[None]:
    """SIGINT/SIGTERM write the stop file (:func:`request_stop`) while inside; the previous
    handlers come back after."""
    handlers = {sig: signal.signal(sig, request_stop(stop)) for sig in STOP_SIGNALS}
    try:
        yield
    finally:
        for sig, previous in handlers.items():
            signal.signal(sig, previous)
