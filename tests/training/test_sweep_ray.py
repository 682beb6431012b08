"""The Ray runner (``jaxvis.sweeps.runners.run_ray``): each block's resources and retries in
its ``ray.remote`` options, and tiny points on a local Ray cluster of 2 CPUs."""

from __future__ import annotations

import os
import signal
import threading
import time
import warnings
from pathlib import Path

import pytest
from test_sweep import TINY, seasons_per_seed, statuses

from jaxvis.sweeps import expand, run_sweep
from jaxvis.sweeps.runners import MAX_RETRIES, node_capacity, task_options
from jaxvis.sweeps.store import Task

# One local Ray per xdist worker at most: the tests of this module run on one.
pytestmark = pytest.mark.xdist_group("ray")


def task(cpus: int, gpus: float = 0.0) -> Task:
    return Task("p/seeds-0-0", Path("run"), ("train",), Path("log"), cpus, gpus)


def test_a_block_asks_for_its_cpus_gpus_and_retries_and_never_more_than_a_node_has():
    nodes = [
        {"Alive": True, "Resources": {"CPU": 8.0, "GPU": 1.0}},
        {"Alive": True, "Resources": {"CPU": 16.0}},
        {"Alive": False, "Resources": {"CPU": 64.0, "GPU": 8.0}},  # gone: not counted
    ]
    assert node_capacity(nodes) == (16, 1.0)
    assert task_options(task(5, 1.0), 16, 1.0) == {
        "num_cpus": 5, "num_gpus": 1.0, "max_retries": MAX_RETRIES, "retry_exceptions": False
    }  # fmt: skip
    # 33 CPUs (32 sub-envs and the learner) on 16-CPU nodes: one node's worth, so it schedules.
    assert task_options(task(33), 16, 1.0)["num_cpus"] == 16
    assert task_options(task(2), 16, 1.0)["num_gpus"] == 0.0  # Ray then hides the GPUs
    with pytest.raises(ValueError, match="asks for 2 GPUs; the largest node has 1"):
        task_options(task(2, 2.0), 16, 1.0)


def test_the_sweep_files_gpus_reach_every_block():
    sweep = expand({**TINY, "gpus": 1}, "tiny.yaml")
    assert sweep.gpus == 1
    with pytest.raises(ValueError, match="gpus=-1 is not allowed"):
        expand({**TINY, "gpus": -1}, "tiny.yaml")


@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray", reason="ray is not installed (pip install -e '.[ray]')")
    with warnings.catch_warnings():
        # Ray forks its services, each exec'd at once; JAX warns about any fork once it has
        # run in this process (other tests of the same worker).
        warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def test_two_tiny_points_run_as_ray_tasks(tmp_path, local_ray):
    out = tmp_path / "sweep"
    assert run_sweep(expand(TINY, "tiny.yaml"), out, ray_address="local") == 0
    assert statuses(out) == {"ppo": "finished", "ipg": "finished"}
    for point in ("ppo", "ipg"):
        assert seasons_per_seed(out / point / "seeds-0-0") == [(0, 0)]


def _train_process(run_dir: Path) -> int | None:
    """The pid of the train process of ``run_dir`` (``--resume`` and its path in the store,
    where ``run_dir``'s link leads), if one runs."""
    for entry in Path("/proc").iterdir():
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except (OSError, ValueError):
            continue
        if b"--resume" in argv and str(run_dir.resolve()).encode() in argv:
            return int(entry.name)
    return None


def _parent(pid: int) -> int:
    return int((Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[1])


def _kill_worker_after_first_season(run_dir: Path, killed: list[int]) -> None:
    """Once ``run_dir`` sealed season 1, SIGKILLs the Ray worker running its block and notes
    ``[worker, run]`` and whether the run died with it."""
    deadline = time.time() + 600
    while time.time() < deadline and not (run_dir / "checkpoints" / "1").is_dir():
        time.sleep(0.02)
    pid = _train_process(run_dir)
    if pid is None:
        return
    killed += [_parent(pid), pid]
    os.kill(killed[0], signal.SIGKILL)
    gone = time.time() + 30
    while time.time() < gone and Path(f"/proc/{pid}").exists():
        time.sleep(0.05)
    killed.append(not Path(f"/proc/{pid}").exists())


@pytest.mark.slow
def test_a_block_whose_worker_dies_is_retried_and_resumes_from_its_checkpoint(tmp_path, local_ray):
    """The worker's death kills its run too (no second writer), Ray runs the task again and
    the block resumes after its last checkpoint: every season once."""
    # Enough seasons that the run is still going when its first checkpoint appears.
    tiny = {**TINY, "base": {**TINY["base"], "seasons": 12}, "points": TINY["points"][:1]}
    out = tmp_path / "sweep"
    run_dir = out / "ppo" / "seeds-0-0"
    killed: list[int] = []
    killer = threading.Thread(target=_kill_worker_after_first_season, args=(run_dir, killed))
    killer.start()
    code = run_sweep(expand(tiny, "tiny.yaml"), out, ray_address="local")
    killer.join()
    assert killed, "the block's run was not found to kill its worker"
    assert killed[2], "the run outlived its worker"
    assert code == 0 and statuses(out) == {"ppo": "finished"}
    assert seasons_per_seed(run_dir) == [(0, s) for s in range(12)]
