"""Vector envs: shapes, seeding, SAME_STEP autoreset, ready-first stepping, (S, E) reshapes,
dead and hung workers."""

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from jaxvis.envs.image_reach import ImageReachEnv
from jaxvis.envs.vector import (
    EnvPool,
    EnvWorkerDied,
    EnvWorkerHung,
    InProcessPool,
    flatten_seeds,
    make_vector_env,
    next_observations,
    unflatten_seeds,
)

ROOT = Path(__file__).resolve().parents[2]
REACH = "jaxvis/ImageReach-v0"
# Big moves and a short limit, so both terminations and truncations occur within 12 steps.
FAST_EPISODES = {"max_steps": 4, "step_size": 0.5}


def reference_rollout(seed, actions):
    """What one ImageReach env does with these actions, resetting itself as SAME_STEP does."""
    env = ImageReachEnv(**FAST_EPISODES)
    obs, _ = env.reset(seed=seed)
    rows = []
    for action in actions:
        next_obs, reward, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            obs_after, _ = env.reset()
        else:
            obs_after = next_obs
        rows.append((next_obs, reward, terminated, truncated, obs_after))
    return obs, rows


# "in-process": the pool's interface without worker processes; "sync": gymnasium's in-process.
@pytest.fixture(params=["pool", "gymnasium", "in-process", "sync"])
def vector_env(request):
    backend = "pool" if request.param in ("pool", "in-process") else "gymnasium"
    workers = 1 if request.param in ("in-process", "sync") else 2
    env = make_vector_env(
        REACH, num_seeds=2, envs_per_seed=2, workers=workers, backend=backend,
        env_kwargs=FAST_EPISODES,
    )  # fmt: skip
    yield env
    env.close()


def test_lockstep_matches_independent_envs_with_same_step_autoreset(vector_env):
    actions = np.random.default_rng(0).uniform(-1, 1, (12, 4, 2)).astype(np.float32)
    obs, _ = vector_env.reset(seed=10)
    assert obs.shape == (4, 16, 16, 3) and obs.dtype == np.uint8
    references = [reference_rollout(10 + i, actions[:, i]) for i in range(4)]
    for i, (first_obs, _) in enumerate(references):
        np.testing.assert_array_equal(obs[i], first_obs)  # sub-env i is seeded base + i
    ended = {"terminated": 0, "truncated": 0}
    for t in range(12):
        obs, reward, terminated, truncated, info = vector_env.step(actions[t])
        true_next = next_observations(obs, info)
        for i, (_, rows) in enumerate(references):
            ref_next, ref_reward, ref_term, ref_trunc, ref_after = rows[t]
            np.testing.assert_array_equal(true_next[i], ref_next)
            np.testing.assert_array_equal(obs[i], ref_after)
            assert (reward[i], terminated[i], truncated[i]) == (ref_reward, ref_term, ref_trunc)
            assert bool(info.get("_final_obs", np.zeros(4, bool))[i]) == (ref_term or ref_trunc)
        ended["terminated"] += int(terminated.sum())
        ended["truncated"] += int(truncated.sum())
    assert ended["terminated"] > 0 and ended["truncated"] > 0


@pytest.mark.parametrize("workers", [2, 1])
def test_ready_first_stepping_keeps_each_env_trajectory(workers):
    pool = make_vector_env(REACH, 2, 3, workers=workers, env_kwargs=FAST_EPISODES)
    assert isinstance(pool, InProcessPool if workers == 1 else EnvPool)
    actions = np.random.default_rng(1).uniform(-1, 1, (6, 8, 2)).astype(np.float32)
    try:
        pool.send_reset(seed=20)
        steps = np.zeros(6, int)
        seen = {i: [] for i in range(6)}
        while steps.min() < 8:
            obs, reward, terminated, truncated, info, env_ids = pool.recv()
            true_next = next_observations(obs, info)
            for k, i in enumerate(env_ids):
                if steps[i] > 0:
                    seen[i].append((true_next[k], reward[k], terminated[k], truncated[k]))
            live = [i for i in env_ids if steps[i] < 8]
            pool.send(np.stack([actions[i, steps[i]] for i in live]) if live else [], live)
            for i in live:
                steps[i] += 1
        while pool.pending:
            pool.recv(pool.pending)
    finally:
        pool.close()
    for i in range(6):
        _, rows = reference_rollout(20 + i, actions[i])
        for got, ref in zip(seen[i], rows, strict=False):
            np.testing.assert_array_equal(got[0], ref[0])
            assert tuple(got[1:]) == ref[1:4]
        assert len(seen[i]) >= 7


def test_worker_errors_are_raised_in_the_parent():
    pool = make_vector_env(REACH, 1, 2, workers=2)
    try:
        pool.reset(seed=0)
        with pytest.raises(RuntimeError, match=r"sub-env [01] failed in its worker"):
            pool.step(np.array([["a", "b"], ["c", "d"]]))
    finally:
        pool.close()


def test_seed_reshape_round_trip():
    tree = {"obs": np.arange(6 * 5).reshape(6, 5), "extras": (np.arange(6),)}
    split = unflatten_seeds(tree, num_seeds=2)
    assert split["obs"].shape == (2, 3, 5) and split["extras"][0].shape == (2, 3)
    np.testing.assert_array_equal(split["obs"][1, 0], tree["obs"][3])  # seed-major order
    back = flatten_seeds(split)
    np.testing.assert_array_equal(back["obs"], tree["obs"])
    np.testing.assert_array_equal(back["extras"][0], tree["extras"][0])
    with pytest.raises(ValueError, match="multiple of 4 seeds"):
        unflatten_seeds(np.zeros(6), 4)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"num_seeds": 0}, "num_seeds"),
        ({"envs_per_seed": 1.5}, "envs_per_seed"),
        ({"workers": 0}, "workers"),
        ({"backend": "ray"}, "backend"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_vector_env(REACH, **kwargs)


# -- dead workers ------------------------------------------------------------------------


def kill_worker(pool, w):
    """SIGKILLs worker ``w`` (as the OOM killer or a segfault would end it); returns its pid."""
    pid = pool._procs[w].pid
    os.kill(pid, signal.SIGKILL)
    return pid


def close_promptly(pool) -> None:
    """``close`` returns within 10 s and leaves no worker alive."""
    start = time.monotonic()
    pool.close()
    assert time.monotonic() - start < 10
    assert not any(proc.is_alive() for proc in pool._procs)


def assert_died(error, pool, w, pid):
    assert isinstance(error, RuntimeError)
    assert error.worker == w and error.pid == pid and error.exitcode == -signal.SIGKILL
    env_ids = list(range(w, pool.num_envs, pool.num_workers))
    assert error.env_ids == env_ids
    assert str(error) == (
        f"env worker {w} (pid {pid}) died (killed by signal 9, SIGKILL); it ran sub-envs {env_ids}"
    )


def test_ready_first_recv_raises_when_a_worker_is_killed():
    pool = make_vector_env(REACH, 2, 2, workers=2, env_kwargs=FAST_EPISODES)
    rng = np.random.default_rng(2)
    try:
        pool.reset(seed=0)
        pool.send(rng.uniform(-1, 1, (4, 2)).astype(np.float32), range(4))
        pid = kill_worker(pool, 1)
        killed_envs = {1, 3}
        start = time.monotonic()
        with pytest.raises(EnvWorkerDied) as caught:
            # Results the worker sent before it died may still come back; keep the surviving
            # worker busy (never sending to the dead one) until the death is raised.
            while time.monotonic() - start < 10:
                *_, env_ids = pool.recv()
                live = [int(i) for i in env_ids if int(i) not in killed_envs]
                pool.send(rng.uniform(-1, 1, (len(live), 2)).astype(np.float32), live)
        assert time.monotonic() - start < 10
        assert_died(caught.value, pool, 1, pid)
    finally:
        close_promptly(pool)


@pytest.mark.parametrize("call", ["step", "reset"])
def test_lockstep_call_raises_when_a_worker_is_killed(call):
    pool = make_vector_env(REACH, 1, 3, workers=3, env_kwargs=FAST_EPISODES)
    try:
        pool.reset(seed=0)
        pid = kill_worker(pool, 0)
        start = time.monotonic()
        with pytest.raises(EnvWorkerDied) as caught:
            if call == "step":
                pool.step(np.zeros((3, 2), np.float32))
            else:
                pool.reset(seed=1)
        assert time.monotonic() - start < 10
        assert_died(caught.value, pool, 0, pid)
    finally:
        close_promptly(pool)
    pool.close()  # a second close is a no-op


def test_lockstep_step_raises_when_a_worker_dies_mid_wait():
    """The kill lands while ``step`` is blocked waiting (an env slower than the kill)."""
    pool = make_vector_env(REACH, 1, 2, workers=2, env_kwargs=FAST_EPISODES)
    try:
        pool.reset(seed=0)
        pid = pool._procs[1].pid
        # Stop worker 1 so its step cannot finish before the kill, then kill it from a thread
        # once the main thread is (about to be) blocked in step.
        os.kill(pid, signal.SIGSTOP)
        killer = threading.Timer(0.5, os.kill, (pid, signal.SIGKILL))
        killer.start()
        start = time.monotonic()
        with pytest.raises(EnvWorkerDied) as caught:
            pool.step(np.zeros((2, 2), np.float32))
        assert time.monotonic() - start < 10
        killer.join()
        assert_died(caught.value, pool, 1, pid)
    finally:
        pool.close()


def test_close_after_a_worker_died_is_prompt_and_stops_all_workers():
    pool = make_vector_env(REACH, 2, 2, workers=2, env_kwargs=FAST_EPISODES)
    pool.reset(seed=0)
    pool.send(np.zeros((4, 2), np.float32), range(4))  # results left unread in flight
    kill_worker(pool, 0)
    close_promptly(pool)
    assert pool._procs[0].exitcode == -signal.SIGKILL and pool._procs[1].exitcode == 0


def test_a_worker_that_stops_answering_is_raised_as_hung_and_killed_at_close():
    """SIGSTOP (a PyBullet call that never returns, as far as the pool can tell): the step
    raises EnvWorkerHung after the pool's timeout, naming the sub-env and the command, and
    close kills the worker at once instead of waiting for it."""
    pool = make_vector_env(REACH, 1, 2, workers=2, env_kwargs=FAST_EPISODES, timeout_s=1.0)
    pid = pool._procs[1].pid
    try:
        pool.reset(seed=0)
        os.kill(pid, signal.SIGSTOP)
        start = time.monotonic()
        with pytest.raises(EnvWorkerHung) as caught:
            pool.step(np.zeros((2, 2), np.float32))
        assert 1.0 <= time.monotonic() - start < 5
        error = caught.value
        assert (error.worker, error.pid, error.env_id, error.command) == (1, pid, 1, "step")
        assert str(error) == (f"env worker 1 (pid {pid}) hung: sub-env 1 did not answer its "
                              "step within 1 s (--env-timeout); it ran sub-envs [1]")  # fmt: skip
        assert isinstance(error, EnvWorkerDied)  # the run treats it as a dead worker
    finally:
        start = time.monotonic()
        pool.close()
    assert time.monotonic() - start < 3 and pool._procs[1].exitcode == -signal.SIGKILL


def test_an_idle_pools_dead_worker_is_seen_from_outside_without_waiting():
    """The watchdog's view: ``dead_worker`` is None while every worker runs, and the worker's
    error as soon as one has died, although nobody was waiting on the pool."""
    pool = make_vector_env(REACH, 1, 2, workers=2, env_kwargs=FAST_EPISODES)
    try:
        assert pool.dead_worker() is None and len(pool.sentinels()) == 2
        pid = kill_worker(pool, 0)
        start = time.monotonic()
        while (error := pool.dead_worker()) is None:
            assert time.monotonic() - start < 1.0
            time.sleep(0.01)
        assert_died(error, pool, 0, pid)
        assert len(pool.sentinels()) == 1  # the dead one is watched no more
    finally:
        close_promptly(pool)
    assert pool.sentinels() == [] and pool.dead_worker() is None


WORKER_IMPORTS = """
import sys
from pathlib import Path
import gymnasium
import jax  # the main module imports JAX, as run.py's does
from jaxvis.envs.vector import make_vector_env


class Doubled(gymnasium.ObservationWrapper):  # defined in __main__: its workers need it
    def observation(self, obs):
        return obs // 2


def jax_loaded(pid):
    return "jaxlib" in Path(f"/proc/{pid}/maps").read_text()


if __name__ == "__main__":
    plain = make_vector_env("jaxvis/ImageReach-v0", 1, 1, workers=2)
    wrapped = make_vector_env("jaxvis/ImageReach-v0", 1, 1, workers=2, wrappers=(Doubled,))
    for env in (plain, wrapped):
        env.reset(seed=0)
        env.step(env.action_space.sample())
    print(jax_loaded(plain._procs[0].pid), jax_loaded(wrapped._procs[0].pid))
    plain.close(), wrapped.close()
"""


def test_spawned_workers_do_not_import_the_parents_main_module(tmp_path):
    """A worker only steps envs: it does not load JAX because the parent's main script did
    (spawn imports it in every child), unless its env factories need that script (a wrapper
    defined there), which then still works."""
    script = tmp_path / "main_with_jax.py"
    script.write_text(WORKER_IMPORTS)
    shown = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                           check=True, env={**os.environ, "PYTHONPATH": str(ROOT)})  # fmt: skip
    assert shown.stdout.split() == ["False", "True"], shown.stderr
