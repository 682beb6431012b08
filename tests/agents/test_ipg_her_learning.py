"""IPG+HER learns the cheap image task where HER's desired goal means something.

On ``jaxvis/ImageReachGoal-v0`` the reset observation shows the dot on the target, so the
paper's desired goal (the episode's initial observation, docs/protocol.md §10) is the goal
image. The test drives the harness's own pieces (``Collector`` with goal pairs, ``IPGLearner``
with HER ``future`` batches, ``evaluate``) without the CSV/checkpoint shell of ``Trainer``.
"""

from __future__ import annotations

import functools
import time

import jax
import pytest
from probe import TRAIN_STEP_SIZE, reach_ipg_config

from jaxvis.envs.vector import make_vector_env
from jaxvis.replay.her import HERConfig
from jaxvis.training.build import build_run
from jaxvis.training.collect import WHOLE_SEASON, Collector, act_per_env
from jaxvis.training.config import RunConfig
from jaxvis.training.evaluation import deterministic_act, evaluate
from jaxvis.training.learners import Counters
from jaxvis.training.seeds import over_seeds

GOAL_REACH = "jaxvis/ImageReachGoal-v0"
ENVS, STEPS, SEASONS, EVAL_EPISODES = 32, 16, 100, 200
# Pixel distances between 16x16 ImageReach frames: 0 for the same image, 0.4-0.5 for a dot
# moved by 0.02 of the arena, >= 0.88 once the dots no longer overlap; so h = 0.6 means "the
# same image", where the default h = 0.3 (tuned for 48x48 Kuka frames) would too.
THRESHOLD_H = 0.6
# Measured on this 2-core machine (200 evaluation episodes): 0.155 after 100 seasons (51 200
# env steps, 94 s with the CPU shared). Before actions were keyed per env and step (same
# algorithm, other random draws): 0.175 after 100 seasons and 0.22 after 200, while plain IPG
# (no goal input, no HER) on the same env and budget reached 0.25 after 100 and 0.23-0.28 up
# to 200. Uniform random actions succeed in 9.5 % (400 episodes). So HER is slower than plain
# IPG here; the test guards that the goal-conditioned HER path learns at all. With the
# raw-sample likelihood and the one-season target lag: 0.23 before, 0.18 after (one seed).
SUCCESS_THRESHOLD = 0.13


@pytest.mark.slow
@pytest.mark.learning
def test_ipg_her_future_learns_image_reach_with_a_goal_image():
    env = make_vector_env(GOAL_REACH, 1, ENVS, workers=1, env_kwargs={"step_size": TRAIN_STEP_SIZE})
    eval_env = make_vector_env(GOAL_REACH, 1, 10, workers=1)
    config = reach_ipg_config(ENVS, STEPS, epochs=4, replay_batch=64, goal_conditioned=True)
    run_config = RunConfig(algo="ipg", her=HERConfig(strategy="future", threshold=THRESHOLD_H),
                           env=GOAL_REACH,
                           envs_per_seed=ENVS, season_steps=ENVS * STEPS, seed_path="sequential",
                           agent=config)  # fmt: skip
    run = build_run(run_config, env.single_observation_space, env.single_action_space)
    agent, learner, state = run.agent, run.learner, run.initial_state()
    collector = Collector(env, over_seeds(functools.partial(act_per_env, agent)), 1, goals=True)
    start = time.perf_counter()
    try:
        for season in range(SEASONS):
            keys = jax.vmap(lambda k, s=season: jax.random.fold_in(k, s))(state.key)
            collection = collector.start_season(STEPS, seed=1000 * season)
            collection.run(state.agent, keys, WHOLE_SEASON)
            state, _ = learner.season_update(state, collection, Counters.new(1))
        act = over_seeds(functools.partial(deterministic_act, agent))
        (rate,), _ = evaluate(eval_env, act, state.agent, 1, EVAL_EPISODES, 10_000, goals=True)
    finally:
        env.close()
        eval_env.close()
    print(f"IPG+HER ImageReachGoal: success {rate:.3f} after {time.perf_counter() - start:.0f} s")
    assert rate >= SUCCESS_THRESHOLD
