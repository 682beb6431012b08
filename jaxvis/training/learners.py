"""What each algorithm does with a season's data, over seed-stacked states (host shell).

- PPO: the season rollout ``[S, T, E]`` goes to one update.
- IPG: the season also goes into the replay buffer, then ``num_epochs`` replay batches are
  sampled and the update gets both (``IPGBatch``).
- SAC: gradient steps run *during* the season as ``jaxvis.agents.sac.schedule`` owes them,
  per seed; the rows collected since the last tick are flushed into the buffer first.

Replay buffers hold no convolutions, so their functions are always vmapped over seeds (never
sliced per seed: slicing would copy a seed's whole buffer on every call).
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from jaxvis.agents.ipg.agent import IPGBatch
from jaxvis.agents.sac.schedule import updates_due
from jaxvis.networks.goal import pair_goal_transition
from jaxvis.replay import buffer as replay
from jaxvis.replay.her import (
    HERConfig,
    SuccessStore,
    her_sample,
    relabel_reward_rate,
    success_add,
)
from jaxvis.training.collect import plain, stack_rows
from jaxvis.training.seeds import over_seeds, seed_slice
from jaxvis.training.updates import make_update
from jaxvis.types import Metrics, Transition


@flax.struct.dataclass
class LearnerState:
    """Everything a learner trains or stores, seed-stacked ``[S]`` (arrays only).

    Attributes:
        agent: the agent states.
        buffer: replay ``BufferState`` (an empty dict for PPO).
        success: HER's store of env-reward-1 next observations (an empty dict without HER).
        key: typed PRNG keys ``[S]`` for updates and sampling.
    """

    agent: Any
    buffer: Any
    success: Any
    key: jax.Array


class TrainingDiverged(RuntimeError):
    """A loss became NaN or inf; the run stops and the last good checkpoint is kept."""


def check_finite(metrics: Metrics, active: np.ndarray) -> None:
    """Raises TrainingDiverged naming the loss and seeds if an ``active`` seed's loss is not
    finite (metrics ``[S]``)."""
    for name, value in metrics.items():
        bad = ~np.isfinite(np.asarray(value)) & active
        if name.endswith("loss") and bad.any():
            raise TrainingDiverged(
                f"{name} is not finite for seeds {np.flatnonzero(bad).tolist()}; the run "
                "stopped and the last good checkpoint is kept"
            )


def _split(key: jax.Array) -> tuple[jax.Array, jax.Array]:
    key, sub = jax.random.split(key)
    return key, sub


split_keys = jax.jit(jax.vmap(_split))


def _add_rows(state: replay.BufferState, rows: Transition) -> replay.BufferState:
    """Appends rows ``[T, E]`` in time order (a scan of ``buffer.add``; no convolutions)."""
    return jax.lax.scan(lambda s, row: (replay.add(s, row), None), state, rows)[0]


add_rows = jax.jit(jax.vmap(_add_rows))  # [S] buffers, rows [S, T, E]


def sample_batches(
    her: HERConfig | None,
    networks: Any,
    state: replay.BufferState,
    success: Any,
    params: Any,
    key: jax.Array,
    num: int,
    batch_size: int,
) -> Transition:
    """``num`` independent replay batches ``Transition [num, batch_size]`` of one seed:
    uniform, or HER batches (``replay.her_sample``) paired for goal-conditioned agents, with
    the F variants' distances on the current torso ``params``."""
    keys = jax.random.split(key, num)
    if her is None:
        return jax.vmap(partial(replay.sample, state, batch_size=batch_size))(keys)
    features = partial(networks.state_features, params) if her.feature_distance else None
    store = success if her.strategy == "success" else None
    sample = partial(her_sample, state, store, batch_size=batch_size, config=her,
                     features_fn=features)  # fmt: skip
    batches = jax.vmap(sample)(keys)
    return pair_goal_transition(batches, networks.obs_rank)


def _add_successes(store: SuccessStore, rows: Transition) -> SuccessStore:
    """Every next state of a season (rows ``[T, E]``) that earned env reward 1."""
    return success_add(store, rows.next_obs.reshape(-1, *rows.next_obs.shape[2:]),
                       rows.reward.reshape(-1))  # fmt: skip


add_successes = jax.jit(jax.vmap(_add_successes))


def store_rows(learner: LearnerState, rows: Transition, her: HERConfig | None) -> LearnerState:
    """Adds rows ``[S, T, E]`` to the buffers; with HER the states only (goals are relabelled
    at sample time), and their env-reward-1 next states to the success stores."""
    if her is None:
        return learner.replace(buffer=add_rows(learner.buffer, rows))
    rows = rows._replace(obs=plain(rows.obs), next_obs=plain(rows.next_obs))
    return learner.replace(
        buffer=add_rows(learner.buffer, rows), success=add_successes(learner.success, rows)
    )


def _seed_axis_first(rows: Transition) -> Transition:
    """Host rows ``[S, T, E]`` as device arrays."""
    return jax.tree.map(jnp.asarray, rows)


@dataclasses.dataclass
class PPOLearner:
    """PPO: one update per season on the rollout."""

    agent: Any
    seed_path: str
    update_loop: str
    her: HERConfig | None = None  # never set for PPO (RunConfig refuses HER with PPO)

    def __post_init__(self) -> None:
        self.update = make_update(self.agent, self.seed_path, self.update_loop)

    def init_buffer(self, example: Transition, num_envs: int) -> Any:
        return {}

    def season_update(
        self, learner: LearnerState, rows: Transition, counters: dict
    ) -> tuple[LearnerState, Metrics]:
        key, update_key = split_keys(learner.key)
        agent, metrics = self.update(learner.agent, _seed_axis_first(rows), update_key)
        check_finite(metrics, np.ones(len(learner.key), bool))
        return learner.replace(agent=agent, key=key), metrics


@dataclasses.dataclass
class IPGLearner(PPOLearner):
    """IPG: the season into the replay buffer, then one replay batch per epoch. With HER the
    on-policy part trains on the env-reward season paired with its desired goals, and the
    replay batches are HER batches (SPEC §5)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        cfg = self.agent.config
        sample = partial(sample_batches, self.her, self.agent.networks, num=cfg.num_epochs,
                         batch_size=cfg.replay_batch_size)  # fmt: skip
        self.sample = jax.jit(jax.vmap(sample))

    def init_buffer(self, example: Transition, num_envs: int) -> replay.BufferState:
        return replay.init(
            example,
            self.agent.config.replay_capacity,
            num_envs,
            frame_stack=self.agent.config.network.frame_stack,
        )

    def season_update(
        self, learner: LearnerState, rows: Transition, counters: dict
    ) -> tuple[LearnerState, Metrics]:
        rollout = _seed_axis_first(rows)
        learner = store_rows(learner, rollout, self.her)
        key, sample_key = split_keys(learner.key)
        replay_batches = self.sample(learner.buffer, learner.success, learner.agent.params,
                                     sample_key)  # fmt: skip
        key, update_key = split_keys(key)
        batch = IPGBatch(rollout=rollout, replay=replay_batches)
        agent, metrics = self.update(learner.agent, batch, update_key)
        check_finite(metrics, np.ones(len(learner.key), bool))
        return learner.replace(agent=agent, key=key), {
            **metrics,
            **her_metrics(self.her, replay_batches),
        }


def her_metrics(her: HERConfig | None, batches: Transition) -> Metrics:
    """``{'her/relabel_reward_rate': [S]}`` of HER batches ``[S, N, B]`` (none without HER)."""
    if her is None:
        return {}
    rate = relabel_reward_rate(batches.reward, her.k)
    return {"her/relabel_reward_rate": jnp.mean(rate, axis=-1)}


@dataclasses.dataclass
class SACLearner:
    """SAC: gradient steps during the season, per seed, when the schedule owes them.

    ``counters`` (host, per seed) carries ``env_steps``, ``episodes`` and ``sac_updates``.
    A tick runs ``max(owed)`` steps; seed ``i`` takes part in its first ``owed[i]`` of them,
    so every seed follows its own schedule.
    """

    agent: Any
    seed_path: str
    update_loop: str
    her: HERConfig | None = None
    updates_during_season = True

    def __post_init__(self) -> None:
        self.update = over_seeds(self.agent.update, self.seed_path)
        self.update_one = jax.jit(self.agent.update)
        sample = partial(sample_batches, self.her, self.agent.networks, num=1,
                         batch_size=self.agent.config.batch_size)  # fmt: skip
        self.sample = jax.jit(jax.vmap(sample))
        self.flushed = 0
        self.metric_sums: dict[str, np.ndarray] = {}
        self.metric_counts = np.zeros(0)

    def init_buffer(self, example: Transition, num_envs: int) -> replay.BufferState:
        return replay.init(
            example,
            self.agent.config.replay_capacity,
            num_envs,
            frame_stack=self.agent.config.network.frame_stack,
        )

    def on_step(self, learner: LearnerState, rows: list[Transition], counters: dict) -> Any:
        """After each env step: flush and run the owed gradient steps, if any."""
        if len(rows) == 1:
            self.flushed, self.metric_sums = 0, {}
            self.metric_counts = np.zeros(len(counters["env_steps"]))
        steps = np.asarray(counters["env_steps"]) + len(rows) * _envs(rows)
        done = zip(steps, counters["episodes_now"], counters["sac_updates"], strict=True)
        owed = np.array(
            [updates_due(self.agent.config, int(s), int(e), int(d)) for s, e, d in done]
        )
        if owed.max() == 0:
            return learner
        learner = store_rows(learner, _seed_axis_first(stack_rows(rows[self.flushed :])), self.her)
        self.flushed = len(rows)
        for k in range(int(owed.max())):
            learner = self._gradient_step(learner, owed > k)
        counters["sac_updates"] = (np.asarray(counters["sac_updates"]) + owed).tolist()
        return learner

    def _gradient_step(self, learner: LearnerState, active: np.ndarray) -> LearnerState:
        key, sample_key = split_keys(learner.key)
        key, update_key = split_keys(key)
        batches = self.sample(learner.buffer, learner.success, learner.agent.params, sample_key)
        batch = jax.tree.map(lambda x: x[:, 0], batches)
        if active.all():
            agent, metrics = self.update(learner.agent, batch, update_key)
        else:
            agent, metrics = self._update_some(learner.agent, batch, update_key, active)
        self._accumulate({**metrics, **her_metrics(self.her, batches)}, active)
        return learner.replace(agent=agent, key=key)

    def _update_some(self, agent: Any, batch: Transition, keys: jax.Array, active: np.ndarray):
        """Per-seed updates of the ``active`` seeds only; the others keep their state."""
        metrics: dict[str, list] = {}
        for i in np.flatnonzero(active):
            new, seed_metrics = self.update_one(seed_slice(agent, i), seed_slice(batch, i), keys[i])
            agent = _put_seed(agent, new, int(i))
            for name, value in seed_metrics.items():
                metrics.setdefault(name, np.zeros(len(active)))[i] = float(value)
        return agent, metrics

    def _accumulate(self, metrics: Metrics, active: np.ndarray) -> None:
        check_finite(metrics, active)
        for name, value in metrics.items():
            value = np.where(active, np.asarray(value), 0.0)
            self.metric_sums[name] = self.metric_sums.get(name, 0.0) + value
        self.metric_counts = self.metric_counts + active

    def season_update(
        self, learner: LearnerState, rows: Transition, counters: dict
    ) -> tuple[LearnerState, Metrics]:
        """Flushes the rest of the season; metrics are means over its gradient steps (NaN for
        a seed that ran none, e.g. during the warm-up)."""
        rest = jax.tree.map(lambda x: x[:, self.flushed :], rows)
        if rest.reward.shape[1]:
            learner = store_rows(learner, _seed_axis_first(rest), self.her)
        with np.errstate(invalid="ignore", divide="ignore"):
            metrics = {k: v / self.metric_counts for k, v in self.metric_sums.items()}
        self.flushed, self.metric_sums = 0, {}
        return learner, metrics


def _envs(rows: list[Transition]) -> int:
    return rows[0].reward.shape[1]


@partial(jax.jit, static_argnums=2, donate_argnums=0)
def _put_seed(tree: Any, sub: Any, index: int) -> Any:
    return jax.tree.map(lambda leaf, x: leaf.at[index].set(x), tree, sub)


LEARNERS = {"ppo": PPOLearner, "ipg": IPGLearner, "sac": SACLearner}
