"""Vector envs: shapes, seeding, SAME_STEP autoreset, ready-first stepping, (S, E) reshapes."""

import numpy as np
import pytest

from jaxvis.envs.image_reach import ImageReachEnv
from jaxvis.envs.vector import (
    EnvPool,
    flatten_seeds,
    make_vector_env,
    next_observations,
    unflatten_seeds,
)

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


@pytest.fixture(params=["pool", "gymnasium", "sync"])
def vector_env(request):
    backend = "pool" if request.param == "sync" else request.param
    workers = 1 if request.param == "sync" else 2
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


def test_ready_first_stepping_keeps_each_env_trajectory():
    pool = make_vector_env(REACH, 2, 3, workers=2, env_kwargs=FAST_EPISODES)
    assert isinstance(pool, EnvPool)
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
