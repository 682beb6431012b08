"""The learners between segments: SAC's per-seed schedules (ragged bursts, warm-up), what the
buffers hold at each burst, and seeds that stay independent although their envs share a pool.
Real envs (in-process ImageReach) and a tiny SAC agent."""

from __future__ import annotations

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvis.agents.sac import SACConfig, make_sac
from jaxvis.agents.sac.schedule import owed_updates, updates_due
from jaxvis.networks import NetworkConfig
from jaxvis.replay import buffer as replay
from jaxvis.replay.her import HERConfig, success_init
from jaxvis.training.cli import parse_cli
from jaxvis.training.collect import Segment
from jaxvis.training.learners import (
    Counters,
    LearnerState,
    SACLearner,
    add_rows,
    add_successes,
    season_means,
    split_evenly,
    store_rows,
    time_chunks,
)
from jaxvis.training.loop import Trainer, collect_in_segments
from jaxvis.types import Transition

SAC = ["--algo", "sac", "--env", "reach", "--workers", "1", "--eval-episodes", "1",
       "--set", "agent.network.conv_filters=[4, 4]", "--set", "agent.network.torso_hidden=[8]",
       "--set", "agent.batch_size=8", "--set", "agent.warmup_steps=24",
       "--set", "agent.episodes_per_update=3", "--set", "agent.gradient_steps=2"]  # fmt: skip


def trainer(tmp_path, *extra: str) -> Trainer:
    config, _ = parse_cli([*SAC, "--out", str(tmp_path), *extra])
    return Trainer(config, tmp_path)


def test_split_evenly_gives_the_first_live_envs_the_remainder():
    every = np.ones((2, 2), bool)
    np.testing.assert_array_equal(split_evenly(np.array([5, 2]), every), [3, 2, 1, 1])
    np.testing.assert_array_equal(
        split_evenly(np.array([1, 3]), np.ones((2, 3))), [1, 0, 0, 1, 1, 1]
    )
    # Envs at the season's end get nothing; a seed with none live gets nothing.
    live = np.array([[False, True, True], [False, False, False]])
    np.testing.assert_array_equal(split_evenly(np.array([3, 2]), live), [0, 2, 1, 0, 0, 0])


def test_time_chunks_cover_the_steps_in_order_in_powers_of_two():
    assert time_chunks(75) == [(0, 64), (64, 72), (72, 74), (74, 75)]
    assert time_chunks(256) == [(0, 256)] and time_chunks(1) == [(0, 1)] and time_chunks(0) == []
    for steps in range(1, 300):
        spans = time_chunks(steps)
        assert [a for a, _ in spans] == [0] + [b for _, b in spans[:-1]] and spans[-1][1] == steps


@pytest.mark.parametrize("where", ["host", "device"])
def test_rows_stored_in_chunks_equal_one_scan_over_all_of_them(where):
    """store_rows (time chunks, the later ones in place) leaves the buffers and success stores
    exactly as one add of all the rows would, and keeps its input state intact."""
    rng = np.random.default_rng(0)
    seeds, steps, envs = 2, 75, 3
    ends = rng.random((seeds, steps, envs)) < 0.2
    frames = rng.integers(0, 256, (seeds, steps, envs, 2, 4, 4, 3), np.uint8)  # state, goal
    rows = Transition(
        obs=jnp.asarray(frames), action=jnp.asarray(rng.normal(size=(seeds, steps, envs, 2))),
        reward=jnp.asarray((rng.random((seeds, steps, envs)) < 0.3).astype(np.float32)),
        next_obs=jnp.asarray(np.roll(frames, -1, axis=1)), terminated=jnp.asarray(ends),
        truncated=jnp.zeros((seeds, steps, envs), bool),
    )  # fmt: skip
    one = Transition(np.zeros((4, 4, 3), np.uint8), np.zeros(2, np.float32), np.float32(0),
                     np.zeros((4, 4, 3), np.uint8), False, False)  # fmt: skip
    stacked = lambda x: jax.tree.map(lambda leaf: jnp.stack([leaf] * seeds), x)  # noqa: E731
    start = LearnerState(agent={}, buffer=stacked(replay.init(one, 64, envs)),
                         success=stacked(success_init((4, 4, 3), capacity=16)),
                         key=jax.random.split(jax.random.key(0), seeds))  # fmt: skip
    before = jax.tree.map(np.array, (start.buffer, start.success))
    stored = rows if where == "device" else jax.tree.map(np.asarray, rows)
    chunked = store_rows(start, stored, HERConfig(strategy="future"))
    states = rows._replace(obs=rows.obs[:, :, :, 0], next_obs=rows.next_obs[:, :, :, 0])
    jax.tree.map(np.testing.assert_array_equal, chunked.buffer, add_rows(start.buffer, states))
    whole = add_successes(start.success, states)
    jax.tree.map(np.testing.assert_array_equal, chunked.success, whole)
    assert int(whole.count.min()) > 16  # the success ring wrapped within the rows
    jax.tree.map(np.testing.assert_array_equal, (start.buffer, start.success), before)


def test_next_segment_asks_for_the_episodes_to_each_seeds_next_burst(tmp_path):
    run = trainer(tmp_path, "--seeds", "2", "--envs-per-seed", "2", "--season-steps", "16")
    try:
        season = run.collector.start_season(8, seed=0)
        counters = Counters.new(2)
        counters.episodes = np.array([4, 6])  # 3 - 4 % 3 = 2 and 3 - 6 % 3 = 3 to go
        segment = run.learner.next_segment(season, counters)
        np.testing.assert_array_equal(segment.episodes, [1, 1, 2, 1])
        assert (segment.steps, segment.lockstep) == (None, False)
        ratio = trainer(tmp_path / "ratio", "--set", "agent.schedule=ratio")
        assert ratio.learner.next_segment(season, counters) == Segment(steps=1, lockstep=True)
        ratio.close()
    finally:
        run.close()


def make_sac_agent():
    network = NetworkConfig(policy="tanh_gaussian", heads=("actor", "critic"),
                            conv_filters=(4,), torso_hidden=(8,))  # fmt: skip
    obs = gymnasium.spaces.Box(0, 255, (8, 8, 3), np.uint8)
    return make_sac(SACConfig(network=network), obs, gymnasium.spaces.Box(-1, 1, (2,)))


def test_season_means_skip_the_steps_that_left_a_sparse_metric_undefined():
    """SAC's per-step sums: a sparse metric (``critic/q_gap``, NaN on a batch without a
    success) is averaged over the steps that defined it, every other one over all steps; a
    seed that ran no step gets NaN."""
    learner = SACLearner(make_sac_agent(), "sequential", "host")
    steps = [
        {"critic/loss": [1.0, 2.0], "critic/q_gap": [np.nan, 0.5]},
        {"critic/loss": [3.0, 4.0], "critic/q_gap": [0.2, np.nan]},
        {"critic/loss": [5.0, 6.0], "critic/q_gap": [0.4, 0.7]},
    ]
    sums = {}
    for metrics in steps:
        metrics = {name: jnp.asarray(value, jnp.float32) for name, value in metrics.items()}
        sums = learner._sum_step(sums, metrics, np.array([True, True]))
    means = season_means(sums, np.array([3, 3]))
    assert set(means) == {"critic/loss", "critic/q_gap"}
    np.testing.assert_allclose(means["critic/loss"], [3.0, 4.0])
    np.testing.assert_allclose(means["critic/q_gap"], [0.3, 0.6], rtol=1e-6)
    idle = season_means({"critic/loss": np.zeros(1)}, np.zeros(1))
    assert np.isnan(idle["critic/loss"]).all()


class RecordingSAC(SACLearner):
    """SACLearner that records, at every call between segments, what the schedule saw and
    what the buffers held afterwards."""

    def between_segments(self, learner, season, counters):
        before = counters.sac_updates.copy()
        steps = counters.env_steps + season.steps_by_seed()
        episodes = counters.episodes + season.episodes_by_seed()
        learner, ran = super().between_segments(learner, season, counters)
        envs = season.count.reshape(len(ran), -1)
        self.log.append((steps, episodes, before, ran, np.asarray(learner.buffer.step_count),
                         envs.min(axis=1)))  # fmt: skip
        return learner, ran


@pytest.mark.slow
def test_sac_bursts_follow_each_seeds_schedule_with_the_rows_all_its_envs_made(tmp_path):
    """Two seeds whose episode counts differ (as after a resumed season): every call runs
    exactly the steps each seed's schedule owes (none in the warm-up), bursts differ per seed,
    each burst trains on the rows that all of the seed's envs have made, and at the season's
    end the buffers hold the whole season and the schedule is met."""
    schedule = ["--set", "agent.episodes_per_update=2", "--set", "agent.warmup_steps=56"]
    run = trainer(
        tmp_path, "--seeds", "2", "--envs-per-seed", "2", "--season-steps", "160", *schedule
    )
    try:
        learner = RecordingSAC(run.agent, "auto", "auto")
        learner.log = []
        state, counters = run.initial_state(), Counters.new(2)
        counters.episodes = np.array([0, 1])
        season = run.collector.start_season(80, seed=3)
        state, ran, _ = collect_in_segments(learner, season, state, counters)
        # The trainer's counters stay the season start's until the season is booked, so a
        # stop mid-season saves the counters of the state it saves.
        assert not counters.sac_updates.any() and ran.sum() > 0
        counters.sac_updates = counters.sac_updates + ran
        state, metrics = learner.season_update(state, season, counters)
    finally:
        run.close()
    config = run.agent.config
    assert len(learner.log) >= 4
    for steps, episodes, before, ran, buffer_rows, all_envs_made in learner.log:
        due = [
            updates_due(config, int(s), int(e), int(d))
            for s, e, d in zip(steps, episodes, before, strict=True)
        ]
        np.testing.assert_array_equal(ran, due)
        trained = ran > 0
        np.testing.assert_array_equal(buffer_rows[trained], all_envs_made[trained])
    ran = np.array([entry[3] for entry in learner.log])
    assert (ran[:, 0] != ran[:, 1]).any()  # the seeds' bursts differ
    warm_up = [e for e in learner.log if (e[0] < config.warmup_steps).all()]
    assert warm_up and all((e[3] == 0).all() for e in warm_up)
    assert any((e[1] >= config.episodes_per_update).any() for e in warm_up)  # owed but warm
    np.testing.assert_array_equal(np.asarray(state.buffer.step_count), [80, 80])
    final = zip(counters.env_steps + 160, counters.episodes + season.episodes_by_seed(),
                strict=True)  # fmt: skip
    np.testing.assert_array_equal(
        counters.sac_updates, [owed_updates(config, s, e) for s, e in final]
    )
    assert np.isfinite(metrics["critic/loss"]).all()


@pytest.mark.slow
def test_a_seed_trains_the_same_with_or_without_another_seed_beside_it(tmp_path):
    """Seed 1 of a 2-seed run against seed 1 alone (its state, its envs' reset seeds and its
    acting key): the other seed, whose envs end their segments at other steps and whose
    bursts run at other times, changes nothing, neither the rows seed 1's buffer gets nor its
    parameters or keys (a seed sitting out another's gradient steps keeps its key)."""
    extra = [
        "--envs-per-seed",
        "2",
        "--season-steps",
        "128",
        "--set",
        "agent.episodes_per_update=2",
    ]
    both = trainer(tmp_path / "both", "--seeds", "2", *extra)
    alone = trainer(tmp_path / "alone", "--seeds", "1", *extra)
    try:
        state = both.initial_state()
        counters = Counters.new(2)
        counters.episodes = np.array([1, 0])  # 1 and 2 episodes to their first bursts
        season = both.collector.start_season(64, seed=10)
        trained_both, ran_both, _ = collect_in_segments(both.learner, season, state, counters)
        trained_both, _ = both.learner.season_update(trained_both, season, counters)
        one = jax.tree.map(lambda x: x[1:], state)
        single = Counters.new(1)
        season = alone.collector.start_season(64, seed=12)  # sub-envs 2 and 3 of the pair
        trained_alone, ran_alone, _ = collect_in_segments(alone.learner, season, one, single)
        trained_alone, _ = alone.learner.season_update(trained_alone, season, single)
    finally:
        both.close()
        alone.close()
    assert ran_alone[0] == ran_both[1] > 0

    def leaves(state):
        return jax.tree.leaves((state.agent, state.buffer, jax.random.key_data(state.key)))

    for got, want in zip(leaves(trained_alone), leaves(trained_both), strict=True):
        np.testing.assert_array_equal(np.asarray(got)[0], np.asarray(want)[1])
