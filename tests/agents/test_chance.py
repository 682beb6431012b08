"""Chance baselines: uniform and zero actions, the observation-keyed deterministic draw that
validation uses, and a run through the harness that measures ImageReachEasy's random rate."""

from __future__ import annotations

import csv
import math

import gymnasium
import jax
import numpy as np
import pytest

from jaxvis.agents.chance import RandomConfig, ZeroConfig, make_chance
from jaxvis.training.cli import CliError, parse_cli
from jaxvis.training.run import run_training

BOX = gymnasium.spaces.Box(np.float32([-1, 0]), np.float32([1, 2]), dtype=np.float32)
OBS = gymnasium.spaces.Box(0, 255, (4, 4, 3), np.uint8)


def frames(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (n, 4, 4, 3), np.uint8)


def test_random_actions_are_uniform_in_the_box_and_zero_is_clipped_zero():
    agent = make_chance(RandomConfig(), OBS, BOX)
    state = agent.init(jax.random.key(0))
    actions = np.asarray(agent.act(state, frames(20000), jax.random.key(1))[0])
    assert actions.shape == (20000, 2)
    assert (actions >= BOX.low).all() and (actions <= BOX.high).all()
    np.testing.assert_allclose(actions.mean(0), [0.0, 1.0], atol=0.02)
    np.testing.assert_allclose(actions.var(0), [4 / 12, 4 / 12], rtol=0.05)  # U[a, b]: (b-a)^2/12
    zero = make_chance(ZeroConfig(), OBS, BOX)
    np.testing.assert_array_equal(zero.act(state, frames(3), jax.random.key(1))[0], [[0, 0]] * 3)


def test_the_deterministic_random_policy_is_a_function_of_observation_and_seed():
    agent = make_chance(RandomConfig(), OBS, BOX)
    obs = frames(500)
    seed_0, seed_1 = agent.init(jax.random.key(0)), agent.init(jax.random.key(1))
    first = np.asarray(agent.act(seed_0, obs, jax.random.key(5), deterministic=True)[0])
    again = np.asarray(agent.act(seed_0, obs, jax.random.key(6), deterministic=True)[0])
    other = np.asarray(agent.act(seed_1, obs, jax.random.key(5), deterministic=True)[0])
    np.testing.assert_array_equal(first, again)  # the key passed in does not matter
    assert len(np.unique(first, axis=0)) == 500  # every frame its own draw
    assert not np.allclose(first, other)  # and every seed its own function
    np.testing.assert_allclose(first.mean(0), [0.0, 1.0], atol=0.1)


def test_a_chance_baseline_refuses_her_and_bad_spaces():
    with pytest.raises(CliError, match="her='future' is not allowed"):
        parse_cli(["--algo", "random", "--env", "reach", "--her", "future"])
    with pytest.raises(ValueError, match="bounded Box"):
        make_chance(RandomConfig(), OBS, gymnasium.spaces.Discrete(3))


def binomial_band(rate: float, episodes: int) -> float:
    """Half-width of a 4-sigma band around ``rate`` for ``episodes`` Bernoulli trials."""
    return 4.0 * math.sqrt(rate * (1 - rate) / episodes)


@pytest.mark.slow
def test_the_random_baseline_measures_the_documented_random_rate(tmp_path):
    """ImageReachEasy's documented random rate is 0.22 (README's environment table); the
    baseline, training and validation alike, must land on it."""
    config, paths = parse_cli(["--algo", "random", "--env", "reach-easy", "--seeds", "2",
                               "--envs-per-seed", "4", "--seasons", "1", "--season-steps", "2000",
                               "--eval-episodes", "150", "--workers", "1",
                               "--out", str(tmp_path / "run")])  # fmt: skip
    assert run_training(config, paths.out, paths.resume) == 0
    with open(paths.out / "metrics.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    episodes = sum(int(r["episodes"]) for r in rows)
    train = sum(float(r["season_score"]) * int(r["episodes"]) for r in rows) / episodes
    val = np.mean([float(r["val_score"]) for r in rows])
    assert episodes > 200
    assert abs(train - 0.22) < binomial_band(0.22, episodes), (train, episodes)
    assert abs(val - 0.22) < binomial_band(0.22, 300), val
    assert not [column for column in rows[0] if "loss" in column]  # nothing was updated
