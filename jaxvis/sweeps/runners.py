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


def run_ray(
    tasks: list[Task], on_done: OnDone, stop: Path, deadline: float | None, address: str
) -> None:
    """Runs every block as a Ray task declaring :func:`~jaxvis.sweeps.store.cpus_needed`
    CPUs (capped at the cluster's) and pinned to as many; ``address='local'`` starts a local
    Ray instance. The run directories must be on a filesystem every node shares. After a
    stop request it waits for the running blocks to save and exit; the queued ones return
    without starting."""
    import ray

    if address == "local":
        ray.init(num_cpus=os.cpu_count(), include_dashboard=False, log_to_driver=False)
    else:
        ray.init(address=address, log_to_driver=False)
    for sig in STOP_SIGNALS:  # after ray.init, which sets its own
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
