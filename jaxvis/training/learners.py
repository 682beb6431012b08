"""What each algorithm does with a season's data, over seed-stacked states (host shell).

The season loop asks its learner for the next segment of collection (``next_segment``), runs
it, and hands the learner the collection between segments (``between_segments``) and at the
season's end (``season_update``):
- PPO: one segment, the whole season ready-first; its rollout ``[S, T, E]`` goes to one
  update.
- IPG: the same, and the season also goes into the replay buffer, then ``num_epochs`` replay
  batches are sampled and the update gets both (``IPGBatch``).
- SAC: gradient steps run *during* the season as ``jaxvis.agents.sac.schedule`` owes them,
  per seed. The original schedule (``'episodes'``) owes a burst after every
  ``episodes_per_update`` finished episodes, and the policy is fixed in between, so each
  segment steps ready-first until every env has finished its share of the episodes to the
  next burst (the seed's count split evenly over its envs, so no race decides which
  episodes those are); the ``'ratio'`` schedule owes steps after every env step, so its
  segments are one lockstep step. Before a burst the rows every env of a seed has made go
  into the buffer (``SeasonCollection.take_rows``).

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
from jaxvis.training.collect import WHOLE_SEASON, SeasonCollection, Segment, plain
from jaxvis.training.seeds import over_seeds, seed_slice
from jaxvis.training.updates import keep_stopped, make_update
from jaxvis.types import Metrics, Transition


@dataclasses.dataclass
class Counters:
    """The host's running totals of a run, owned by the trainer and checkpointed with the
    learner state (:meth:`to_meta`); per-seed values are int/float arrays ``[S]``.

    Attributes:
        season: seasons finished.
        env_steps: env steps collected (summed over the seed's envs).
        episodes: episodes finished (the season-end cuts excluded).
        sac_updates: SAC gradient steps run.
        score_sum, val_sum: sums of the seasons' training and validation scores.
        wall_time: seconds of training so far (all processes of a resumed run).
    """

    season: int
    env_steps: np.ndarray
    episodes: np.ndarray
    sac_updates: np.ndarray
    score_sum: np.ndarray
    val_sum: np.ndarray
    wall_time: float

    @classmethod
    def new(cls, num_seeds: int) -> Counters:
        zeros = np.zeros(num_seeds, np.int64)
        return cls(0, zeros, zeros, zeros, np.zeros(num_seeds), np.zeros(num_seeds), 0.0)

    def to_meta(self) -> dict[str, Any]:
        """JSON-ready: numbers and lists."""
        return {k: v.tolist() if isinstance(v, np.ndarray) else v
                for k, v in dataclasses.asdict(self).items()}  # fmt: skip

    @classmethod
    def from_meta(cls, meta: dict[str, Any]) -> Counters:
        fields = {f.name: f.type for f in dataclasses.fields(cls)}
        missing = sorted(set(fields) - set(meta))
        if missing:
            raise ValueError(f"checkpoint counters lack {missing}; they hold {sorted(meta)}")
        return cls(**{k: meta[k] if k in ("season", "wall_time") else np.asarray(meta[k])
                      for k in fields})  # fmt: skip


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


# The companion sum of a sparse SAC metric: the gradient steps that defined it.
STEPS_SUFFIX = "#steps"


def season_means(sums: Metrics, steps: np.ndarray) -> Metrics:
    """Per-seed means ``[S]`` of a season's metric ``sums`` over its gradient ``steps [S]``
    (a sparse metric's over its own ``<name>#steps``); NaN where a seed ran none."""
    sums = {name: np.asarray(value) for name, value in sums.items()}
    with np.errstate(invalid="ignore", divide="ignore"):
        return {name: value / sums.get(name + STEPS_SUFFIX, steps)
                for name, value in sums.items() if not name.endswith(STEPS_SUFFIX)}  # fmt: skip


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


def _add_successes(store: SuccessStore, rows: Transition) -> SuccessStore:
    """Every next state of rows ``[T, E]`` that earned env reward 1."""
    return success_add(store, rows.next_obs.reshape(-1, *rows.next_obs.shape[2:]),
                       rows.reward.reshape(-1))  # fmt: skip


# [S] buffers / success stores, rows [S, T, E]. The first add of a call keeps its input (the
# trainer may still save the season-start state); the adds after it write in place into the
# copy the first one made.
add_rows = jax.jit(jax.vmap(_add_rows))
add_successes = jax.jit(jax.vmap(_add_successes))
_add_rows_in_place = jax.jit(jax.vmap(_add_rows), donate_argnums=0)
_add_successes_in_place = jax.jit(jax.vmap(_add_successes), donate_argnums=0)


def time_chunks(steps: int) -> list[tuple[int, int]]:
    """``[start, stop)`` spans covering ``range(steps)`` in order, one per power of two in
    ``steps``'s binary form, largest first: ``75 -> [(0, 64), (64, 72), (72, 74), (74, 75)]``.

    A ready-first segment leaves a different number of rows each time, and every new ``T``
    would compile ``add_rows`` again (on a Kuka buffer far longer than the add itself); in these
    chunks a run compiles one program per power of two however its segment lengths vary."""
    spans, start = [], 0
    for bit in reversed(range(steps.bit_length())):
        if steps >> bit & 1:
            spans.append((start, start + (1 << bit)))
            start += 1 << bit
    return spans


def store_rows(learner: LearnerState, rows: Transition, her: HERConfig | None) -> LearnerState:
    """Adds rows ``[S, T, E]`` (host or device arrays) to the buffers in time order, in
    :func:`time_chunks`; with HER the states only (goals are relabelled at sample time), and
    their env-reward-1 next states to the success stores."""
    if her is not None:
        rows = rows._replace(obs=plain(rows.obs), next_obs=plain(rows.next_obs))
    buffer, success = learner.buffer, learner.success
    steps = rows.reward.shape[1]
    for k, (start, stop) in enumerate(time_chunks(steps)):
        # Host rows slice for free; a device array's slice compiles for every new bound.
        whole = stop - start == steps
        chunk = rows if whole else jax.tree.map(lambda x, a=start, b=stop: x[:, a:b], rows)
        buffer = (add_rows if k == 0 else _add_rows_in_place)(buffer, chunk)
        if her is not None:
            success = (add_successes if k == 0 else _add_successes_in_place)(success, chunk)
    return learner.replace(buffer=buffer, success=success)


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


def replay_buffer(config: Any, example: Transition, num_envs: int) -> replay.BufferState:
    """An empty replay buffer of one seed: ``config.replay_capacity`` transitions over
    ``num_envs`` streams, frames stacked as the network stacks them."""
    return replay.init(
        example, config.replay_capacity, num_envs, frame_stack=config.network.frame_stack
    )


def store_seed_rows(
    learner: LearnerState, rows: list[Transition], her: HERConfig | None
) -> LearnerState:
    """:func:`store_rows` of per-seed host rows ``[T_s, E]``: one call over all seeds when
    every ``T_s`` is equal, else seed by seed on a copy of the seed's buffer put back
    (segments leave seeds at different steps; buffers are otherwise never sliced). The rows
    stay on the host until each chunk's add, because device ops on them (stacking, slicing)
    would compile again for every new ``T_s``."""
    lengths = {len(r.reward) for r in rows}
    if lengths == {0}:
        return learner
    if len(lengths) == 1:
        return store_rows(learner, jax.tree.map(lambda *x: np.stack(x), *rows), her)
    for i, seed_rows in enumerate(rows):
        if len(seed_rows.reward):
            one = seed_range(learner, i)
            one = store_rows(one, jax.tree.map(lambda x: x[None], seed_rows), her)
            learner = learner.replace(
                buffer=_put_seeds(learner.buffer, one.buffer, i),
                success=_put_seeds(learner.success, one.success, i),
            )
    return learner


def seed_range(learner: LearnerState, i: int) -> LearnerState:
    """Seed ``i``'s buffer and success store with their seed axis kept (``[1, ...]``)."""
    return learner.replace(
        buffer=jax.tree.map(lambda x: x[i : i + 1], learner.buffer),
        success=jax.tree.map(lambda x: x[i : i + 1], learner.success),
    )


@partial(jax.jit, static_argnums=2)
def _put_seeds(tree: Any, sub: Any, start: int) -> Any:
    """``tree`` with ``sub``'s seeds ``[k, ...]`` written from seed ``start``. Not donated:
    the trainer may still save the state it had at the season's start (a stop mid-season)."""
    return jax.tree.map(lambda leaf, x: leaf.at[start : start + x.shape[0]].set(x), tree, sub)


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

    def next_segment(self, season: SeasonCollection, counters: Counters) -> Segment:
        """The whole season at once: the policy is fixed until the season update."""
        return WHOLE_SEASON

    def between_segments(
        self, learner: LearnerState, season: SeasonCollection, counters: Counters
    ) -> tuple[LearnerState, np.ndarray]:
        """Nothing to do within the season; no SAC gradient steps ran (``[S]`` zeros)."""
        return learner, np.zeros(len(learner.key), np.int64)

    def season_update(
        self, learner: LearnerState, season: SeasonCollection, counters: Counters
    ) -> tuple[LearnerState, Metrics]:
        """One update on the season's rollout ``[S, T, E]``."""
        key, update_key = split_keys(learner.key)
        rows, _ = season.finish()
        agent, metrics = self.update(learner.agent, _seed_axis_first(rows), update_key)
        check_finite(metrics, np.ones(len(learner.key), bool))
        return learner.replace(agent=agent, key=key), metrics


@dataclasses.dataclass
class IPGLearner(PPOLearner):
    """IPG: the season into the replay buffer, then one replay batch per epoch. With HER the
    on-policy part trains on the env-reward season paired with its desired goals, and the
    replay batches are HER batches (docs/protocol.md §10)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        cfg = self.agent.config
        sample = partial(sample_batches, self.her, self.agent.networks, num=cfg.num_epochs,
                         batch_size=cfg.replay_batch_size)  # fmt: skip
        self.sample = jax.jit(jax.vmap(sample))

    def init_buffer(self, example: Transition, num_envs: int) -> replay.BufferState:
        return replay_buffer(self.agent.config, example, num_envs)

    def season_update(
        self, learner: LearnerState, season: SeasonCollection, counters: Counters
    ) -> tuple[LearnerState, Metrics]:
        """The season into the replay buffers, then one update on it and the replay batches."""
        rollout = _seed_axis_first(season.finish()[0])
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


# The learners' own metrics in HER runs: the fraction of relabelled replay copies whose
# hindsight goal counts as reached.
HER_METRICS = ("her/relabel_reward_rate",)


def her_metrics(her: HERConfig | None, batches: Transition) -> Metrics:
    """``{'her/relabel_reward_rate': [S]}`` of HER batches ``[S, N, B]`` (none without HER)."""
    if her is None:
        return {}
    rate = relabel_reward_rate(batches.reward, her.k)
    return {HER_METRICS[0]: jnp.mean(rate, axis=-1)}


@dataclasses.dataclass
class SACLearner:
    """SAC: gradient steps during the season, per seed, when the schedule owes them.

    Between segments, seed ``i`` owes ``updates_due(env_steps_i, episodes_i, sac_updates_i)``
    steps; a burst runs ``max(owed)`` steps, and seed ``i`` takes part in its first
    ``owed[i]`` of them, so every seed follows its own schedule.
    """

    agent: Any
    seed_path: str
    update_loop: str
    her: HERConfig | None = None

    def __post_init__(self) -> None:
        self.update = over_seeds(self.agent.update, self.seed_path)
        self.update_one = jax.jit(self.agent.update)
        sample = partial(sample_batches, self.her, self.agent.networks, num=1,
                         batch_size=self.agent.config.batch_size)  # fmt: skip
        self.sample = jax.jit(jax.vmap(sample))
        self.metric_sums: dict[str, jax.Array] = {}  # this season's, over its gradient steps
        self.metric_counts = np.zeros(0)

    def init_buffer(self, example: Transition, num_envs: int) -> replay.BufferState:
        return replay_buffer(self.agent.config, example, num_envs)

    def next_segment(self, season: SeasonCollection, counters: Counters) -> Segment:
        """Ratio schedule: one lockstep step. Episodes schedule: every env until it has
        finished its share of the episodes each seed needs for its next burst (shared among
        the envs still short of the season's end)."""
        config = self.agent.config
        if config.schedule == "ratio":
            return Segment(steps=1, lockstep=True)
        every = config.episodes_per_update
        need = every - (counters.episodes + season.episodes_by_seed()) % every  # [S], 1..every
        live = (season.count < season.steps).reshape(len(need), -1)
        return Segment(episodes=split_evenly(need, live))

    def between_segments(
        self, learner: LearnerState, season: SeasonCollection, counters: Counters
    ) -> tuple[LearnerState, np.ndarray]:
        """Runs the gradient steps the schedule owes each seed now; returns the new state and
        the steps run per seed (``[S]``)."""
        if not self.metric_counts.size:
            self.metric_counts = np.zeros(len(learner.key))
        progress = zip(counters.env_steps + season.steps_by_seed(),
                       counters.episodes + season.episodes_by_seed(), counters.sac_updates,
                       strict=True)  # fmt: skip
        owed = np.array([updates_due(self.agent.config, int(s), int(e), int(d))
                         for s, e, d in progress])  # fmt: skip
        if owed.max() == 0:
            return learner, owed
        learner = store_seed_rows(learner, season.take_rows(), self.her)
        learner, sums = self.burst(learner, owed)
        check_finite(jax.device_get(sums), owed > 0)  # one host sync per burst
        self.metric_sums = _add_metrics(self.metric_sums, sums, jnp.ones(len(owed), bool))
        self.metric_counts = self.metric_counts + owed
        return learner, owed

    def _sum_step(self, sums: Metrics, metrics: Metrics, active: np.ndarray) -> Metrics:
        """``sums`` plus one step's ``metrics`` of the ``active`` seeds; a sparse metric
        (``agent.sparse_metrics``) adds only where defined and counts its steps in
        ``<name>#steps``, so that its season mean skips the steps that left it NaN."""
        sparse = tuple(name for name in self.agent.sparse_metrics if name in metrics)
        defined = {f"{name}{STEPS_SUFFIX}": ~jnp.isnan(metrics[name]) for name in sparse}
        metrics = {**metrics, **{n: jnp.nan_to_num(metrics[n], nan=0.0) for n in sparse},
                   **{n: d.astype(jnp.float32) for n, d in defined.items()}}  # fmt: skip
        return _add_metrics(sums, metrics, jnp.asarray(active))

    def burst(self, learner: LearnerState, owed: np.ndarray) -> tuple[LearnerState, Metrics]:
        """``max(owed)`` gradient steps, seed ``i`` taking part in the first ``owed[i]``
        (``[S]``), each on a fresh replay batch sampled with the current params; returns the
        new state and the per-seed sums of the steps' metrics (on the device, unchecked).
        SAC's one update path: ``benchmarks/update_throughput.py`` times it."""
        sums: Metrics = {}
        for k in range(int(owed.max())):
            learner, metrics = self._gradient_step(learner, owed > k)
            sums = self._sum_step(sums, metrics, owed > k)
        return learner, sums

    def _gradient_step(
        self, learner: LearnerState, active: np.ndarray
    ) -> tuple[LearnerState, Metrics]:
        key, sample_key = split_keys(learner.key)
        key, update_key = split_keys(key)
        batches = self.sample(learner.buffer, learner.success, learner.agent.params, sample_key)
        batch = jax.tree.map(lambda x: x[:, 0], batches)
        if active.all():
            agent, metrics = self.update(learner.agent, batch, update_key)
        else:
            agent, metrics = self._update_some(learner.agent, batch, update_key, active)
            # A seed sitting this step out keeps its key, so its draws never depend on how
            # many steps the other seeds ran.
            key = keep_stopped(jnp.asarray(~active), learner.key, key)
        return learner.replace(agent=agent, key=key), {**metrics, **her_metrics(self.her, batches)}

    def _update_some(self, agent: Any, batch: Transition, keys: jax.Array, active: np.ndarray):
        """Per-seed updates of the ``active`` seeds only; the others keep their state."""
        metrics: dict[str, list] = {}
        for i in np.flatnonzero(active):
            new, seed_metrics = self.update_one(seed_slice(agent, i), seed_slice(batch, i), keys[i])
            agent = _put_seeds(agent, jax.tree.map(lambda x: x[None], new), int(i))
            for name, value in seed_metrics.items():
                metrics.setdefault(name, np.zeros(len(active)))[i] = float(value)
        return agent, metrics

    def season_update(
        self, learner: LearnerState, season: SeasonCollection, counters: Counters
    ) -> tuple[LearnerState, Metrics]:
        """Adds what no burst took to the buffers; metrics are means over the season's
        gradient steps (NaN for a seed that ran none, e.g. during the warm-up)."""
        learner = store_seed_rows(learner, season.take_rows(), self.her)
        metrics = season_means(self.metric_sums, self.metric_counts)
        self.metric_sums, self.metric_counts = {}, np.zeros(0)
        return learner, metrics


def split_evenly(total: np.ndarray, live: np.ndarray) -> np.ndarray:
    """``total [S]`` split over each seed's ``live`` envs (bool ``[S, E]``), the first
    ``total % live`` of them taking one more, the others none: ``[S * E]`` (seed-major).
    E.g. ``[5, 2]`` over all of 2 envs -> ``[3, 2, 1, 1]``."""
    live = np.asarray(live, bool)
    rank = np.cumsum(live, axis=1) - 1  # each env's place among its seed's live envs
    base, extra = np.divmod(np.asarray(total, np.int64), np.maximum(live.sum(axis=1), 1))
    return np.where(live, base[:, None] + (rank < extra[:, None]), 0).reshape(-1)


@jax.jit
def _add_metrics(sums: Metrics, metrics: Metrics, active: jax.Array) -> Metrics:
    """``sums + metrics`` per seed where ``active`` (``[S]``), on the device."""
    added = {k: jnp.where(active, v, 0.0) for k, v in metrics.items()}
    return {k: sums[k] + v if k in sums else v for k, v in added.items()}


@dataclasses.dataclass
class ChanceLearner(PPOLearner):
    """A chance baseline (``jaxvis.agents.chance``): whole seasons, never an update."""

    def __post_init__(self) -> None:
        pass  # no update to build

    def season_update(
        self, learner: LearnerState, season: SeasonCollection, counters: Counters
    ) -> tuple[LearnerState, Metrics]:
        return learner, {}
