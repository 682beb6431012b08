"""The season loop (docs/protocol.md §1-§4): collect, update, validate, log, checkpoint;
exact resume.

One season per seed is ``season_steps`` env steps split over the seed's ``E`` envs. After the
update comes validation on separate evaluation envs with the deterministic policy. A
checkpoint after season ``k`` holds every seed's agent state, optimiser states, replay buffer
and keys, plus the host counters; the envs are reset at each season start from seeds derived
from the season (``jaxvis.training.collect``), so ``--resume`` continues exactly.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np

from jaxvis.checkpoint import Checkpointer
from jaxvis.envs.spaces import adapter_wrappers
from jaxvis.envs.vector import EnvWorkerDied, make_vector_env
from jaxvis.envs.wrappers import FrameStack, MarkFirstObservation
from jaxvis.logging import MetricsCSV, RunProgress, TensorBoardWriter, peak_resident_mb
from jaxvis.training.algorithms import ALGORITHMS
from jaxvis.training.build import build_run
from jaxvis.training.collect import Collector, EpisodeStats, SeasonCollection, act_per_env
from jaxvis.training.compilation import cache_hits, compile_seconds
from jaxvis.training.config import RunConfig
from jaxvis.training.evaluation import deterministic_act, evaluate, sampled_policy
from jaxvis.training.learners import HER_METRICS, Counters, LearnerState
from jaxvis.training.lifecycle import (
    DEFAULT_ENV_TIMEOUT_S,
    Interrupted,
    OutOfTime,
    RunGuard,
    WriteFailed,
    failure_message,
    stop_message,
)
from jaxvis.training.seeds import over_seeds

BASE_COLUMNS = (
    "seed",
    "season",
    "env_steps",
    "episodes",
    "season_score",
    "mean_season_score",
    "val_score",
    "mean_val_score",
    "mean_episode_length",
    "val_episode_length",
)
# max_rss_mb: the main process's peak resident memory so far (``getrusage``), so a run that
# the OOM killer ends silently has shown its growth season by season before.
TAIL_COLUMNS = ("steps_per_s", "update_s", "compile_s", "cache_hits", "wall_time", "max_rss_mb")
EVAL_SEED_OFFSET = 10_000_000  # evaluation env seeds never overlap the training envs'


# With eval_mode='both': the sampled policy's validation beside the mean's (val_score).
SAMPLED_COLUMNS = ("val_sampled_score", "val_sampled_episode_length")


def loss_columns(algo: str, her: bool = False) -> tuple[str, ...]:
    """The update's metric columns of ``algo``: its agent's ``metric_names``, and the
    learner's HER metrics with ``her``."""
    return (*ALGORITHMS[algo].agent_cls.metric_names, *(HER_METRICS if her else ()))


def metric_columns(algo: str, her: bool = False, eval_mode: str = "deterministic"):
    """The ``metrics.csv`` columns of a run (docs/protocol.md §5)."""
    sampled = SAMPLED_COLUMNS if eval_mode == "both" else ()
    return (*BASE_COLUMNS, *sampled, *loss_columns(algo, her), *TAIL_COLUMNS)


def env_wrappers(config: RunConfig, training: bool = False) -> tuple:
    """The wrappers every sub-env gets: float32 vectors, actions in [-1, 1]
    (``envs.spaces``), the first-observation mark when the network reads one (active only in
    ``training`` envs: validation scales every frame), and a frame stack when the network
    stacks."""
    network = config.agent.network
    stack = network.frame_stack
    wrappers = adapter_wrappers(config.env)
    if network.first_obs_unscaled:
        wrappers = (*wrappers, functools.partial(MarkFirstObservation, active=training))
    if stack > 1:
        wrappers = (*wrappers, functools.partial(FrameStack, num_stack=stack))
    return wrappers


def make_env(config: RunConfig, timeout_s: float | None = None, training: bool = False):
    """The ``S * E`` sub-envs, wrapped by :func:`env_wrappers`; a worker that does not answer
    within ``timeout_s`` raises ``EnvWorkerHung``."""
    return make_vector_env(
        config.env,
        config.seeds,
        config.envs_per_seed,
        workers=config.workers,
        wrappers=env_wrappers(config, training),
        timeout_s=timeout_s,
    )


@dataclasses.dataclass
class Trainer:
    """Owns the envs, the agent, the learner state and the writers of one run directory.

    ``guard`` holds the run's phase and stop requests; the trainer checks it at every env
    result, and gives it :meth:`last_word` for the watchdog (``training/lifecycle.py``)."""

    config: RunConfig
    run_dir: Path
    deadline: float | None = None  # time.monotonic() by which the last season must end
    guard: RunGuard = dataclasses.field(default_factory=RunGuard)
    env_timeout_s: float | None = DEFAULT_ENV_TIMEOUT_S

    def __post_init__(self) -> None:
        cfg = self.config
        # Validation gets its own envs of the same kind (seeded apart at reset).
        self.env = make_env(cfg, self.env_timeout_s, training=True)
        self.eval_env = make_env(cfg, self.env_timeout_s)
        self.guard.watch(self.env, self.eval_env)
        self.parts = build_run(cfg, self.env.single_observation_space, self.env.single_action_space)
        self.her, self.agent, self.learner = self.parts.her, self.parts.agent, self.parts.learner
        # The sampled policy as in training: the collector's, and validation's when asked.
        self.sample_act = over_seeds(functools.partial(act_per_env, self.agent), cfg.seed_path)
        self.collector = Collector(self.env, self.sample_act, cfg.seeds, goals=self.her is not None)
        self.eval_act = over_seeds(functools.partial(deterministic_act, self.agent), cfg.seed_path)
        self.checkpoints = Checkpointer(self.run_dir / "checkpoints")
        self.counters = Counters.new(cfg.seeds)
        self.saved_season = 0  # the newest season with a complete checkpoint
        self.checkpoint_failed = False
        self._finished: tuple[LearnerState, Counters] | None = None  # for last_word
        self.update_seconds = 0.0  # seconds of gradient updates in the running season
        self.last_season_s: float | None = None  # wall time of the last season run here

    def initial_state(self) -> LearnerState:
        return self.parts.initial_state()

    def restore(self) -> LearnerState:
        """The latest complete checkpoint (falling back past a corrupt one)."""
        _, state, meta = self.checkpoints.restore(self.parts.state_shape())
        self.counters = Counters.from_meta(meta["counters"])
        self.saved_season = self.counters.season
        return state

    def run(self, state: LearnerState, progress: RunProgress) -> LearnerState:
        """Seasons from ``counters.season`` to ``config.seasons``; checkpoints as it goes."""
        cfg = self.config
        columns = metric_columns(cfg.algo, cfg.her is not None, cfg.eval_mode)
        csv = MetricsCSV(self.run_dir / "metrics.csv", columns)
        csv.truncate_after(self.counters.season - 1)
        tb = TensorBoardWriter(self.run_dir / "tensorboard", purge_step=self.counters.season)
        self._finished = (state, dataclasses.replace(self.counters))
        try:
            while self.counters.season < self.config.seasons:
                self.guard.check()
                self._check_deadline()
                start = time.monotonic()
                state, row = self.season(state, progress)
                self._finished = (state, dataclasses.replace(self.counters))
                self.last_season_s = time.monotonic() - start
                self._write_row(csv, tb, row)
                if self._checkpoint_due():
                    self.save(state)
        except (Interrupted, EnvWorkerDied, OutOfTime):
            # ``state`` is the last finished season's (a season returns its state at its end).
            self.guard.stopping()
            if self.saved_season < self.counters.season:
                self.save(state)
            raise
        finally:
            if not self.checkpoint_failed:  # a failed save's error would be raised again
                self.checkpoints.wait()
            csv.close()
            tb.close()
        return state

    def _write_row(self, csv: MetricsCSV, tb: TensorBoardWriter, row: dict) -> None:
        season = self.counters.season - 1
        try:
            csv.write_season(season, row)
        except OSError as error:
            raise WriteFailed(csv.path, error) from error
        try:
            tb.write_season(season, row)
        except OSError as error:
            raise WriteFailed(tb.logdir, error) from error

    def _check_deadline(self) -> None:
        """Raises OutOfTime if a season as long as the last one run here would end after the
        deadline (the first season of a process always runs: there is nothing to go by)."""
        if self.deadline is None or self.last_season_s is None:
            return
        if time.monotonic() + self.last_season_s > self.deadline:
            raise OutOfTime(self.last_season_s)

    def _checkpoint_due(self) -> bool:
        season = self.counters.season
        return season % self.config.checkpoint_every == 0 or season == self.config.seasons

    def save(self, state: LearnerState, counters: Counters | None = None) -> None:
        """Writes the checkpoint of ``state`` after ``counters.season`` seasons (default:
        the trainer's counters) and waits until it is complete, holding the guard's lock.

        Raises:
            WriteFailed: the checkpoint could not be written (a full disk, ...); the previous
                checkpoint stays complete and restorable (orbax writes a temporary directory
                and renames it when done).
        """
        counters = counters or self.counters
        with self.guard.lock:
            self.guard.set_phase("checkpointing")
            try:
                meta = {"counters": counters.to_meta()}
                self.checkpoints.save(counters.season, state, meta)
                self.checkpoints.wait()
            except Exception as error:  # orbax and TensorStore wrap the OS error their way
                self.checkpoint_failed = True
                path = self.checkpoints.directory / str(counters.season)
                raise WriteFailed(path, error) from error
            self.saved_season = counters.season

    def last_word(self, reason: BaseException, locked: bool) -> tuple[int, str]:
        """The watchdog's stop (``training/lifecycle.py``): saves the last finished season
        if it is not saved yet and no checkpoint is being written (``locked``); returns
        (exit status, message)."""
        if locked and self._finished is not None and self._finished[1].season > self.saved_season:
            self.save(*self._finished)
        if isinstance(reason, Interrupted):
            signum = int(reason.args[0])
            return 128 + signum, stop_message(signum, self.saved_season, self.run_dir)
        return 1, failure_message(reason, self.saved_season, self.run_dir)

    def season(self, state: LearnerState, progress: RunProgress):
        """One season; returns the new state and the per-seed metrics row ``{name: [S]}``.

        Collection runs in the segments the learner asks for (the whole season for PPO and
        IPG; SAC's stretches between update bursts), the learner running between them."""
        cfg = self.config
        start, compile_start, hits_start = time.perf_counter(), compile_seconds(), cache_hits()
        self.update_seconds = 0.0  # the learners block on their metrics, so this is compute
        steps = cfg.season_steps // cfg.envs_per_seed
        progress.start_season(self.counters.season)
        self.guard.set_phase("collecting")
        seed = cfg.seed + self.counters.season * self.env.num_envs
        on_recv = functools.partial(self._on_recv, progress)
        season = self.collector.start_season(steps, seed, on_recv)
        state, ran, self.update_seconds = collect_in_segments(
            self.learner, season, state, self.counters
        )
        _, stats = season.finish()
        self.guard.set_phase("updating")
        update_start = time.perf_counter()
        state, losses = self.learner.season_update(state, season, self.counters)
        self.update_seconds += time.perf_counter() - update_start
        train_time = time.perf_counter() - start
        validation = self.validate(state)
        self.counters.sac_updates = self.counters.sac_updates + ran
        row = self._book(stats, losses, validation, steps, train_time, start)
        row["compile_s"] = np.full(cfg.seeds, compile_seconds() - compile_start)
        row["cache_hits"] = np.full(cfg.seeds, cache_hits() - hits_start)
        val = float(np.mean(validation["val_score"]))
        progress.finish_season(_mean_return(stats), val, int(sum(stats.count())))
        return state, row

    def validate(self, state: LearnerState) -> dict[str, np.ndarray]:
        """The season's validation (``config.eval_mode``; docs/protocol.md §3), each mode on
        the same scenes: ``val_score`` and ``val_episode_length`` ``[S]`` of the mode (the
        mean's with 'both'), and with 'both' the sampled policy's ``SAMPLED_COLUMNS``."""
        cfg = self.config
        seed = cfg.seed + EVAL_SEED_OFFSET + self.counters.season * self.eval_env.num_envs
        self.guard.set_phase("validating")
        policies = {} if cfg.eval_mode == "sampled" else {"val": self.eval_act}
        if cfg.eval_mode != "deterministic":  # only then the season's sampling keys
            keys = _eval_keys(state, self.counters.season)
            sampled = sampled_policy(self.sample_act, keys, self.eval_env.single_action_space)
            policies["val_sampled" if cfg.eval_mode == "both" else "val"] = sampled
        row = {}
        for prefix, act in policies.items():
            score, length = evaluate(self.eval_env, act, state.agent, cfg.seeds,
                                     cfg.eval_episodes, seed, goals=self.her is not None,
                                     on_recv=self._check_stop)  # fmt: skip
            row[f"{prefix}_score"], row[f"{prefix}_episode_length"] = score, length
        return row

    def _check_stop(self) -> None:
        """Raises :class:`Interrupted` once a stop signal has arrived (the handler only
        records it), or the watchdog's error for a dead worker of an idle pool, so
        collection and validation end at their next env result."""
        self.guard.check()

    def _on_recv(self, progress: RunProgress, done: int, episodes: int, return_sum: float) -> None:
        """After env results came back: ``done`` env steps this season (all envs), and the
        ``episodes`` finished so far with their summed return."""
        self._check_stop()
        progress.update(done, episodes, return_sum / episodes if episodes else math.nan)

    def _book(self, stats, losses, validation, steps, train_time, start) -> dict[str, Any]:
        """Updates the counters and returns the season's metric row ``{name: [S]}``."""
        c, cfg = self.counters, self.config
        score = np.array([np.mean(r) if r else math.nan for r in stats.returns])
        lengths = np.array([np.mean(n) if n else math.nan for n in stats.lengths])
        c.season += 1
        c.env_steps = c.env_steps + steps * cfg.envs_per_seed
        c.episodes = c.episodes + stats.count()
        c.score_sum = c.score_sum + np.nan_to_num(score)
        c.val_sum = c.val_sum + validation["val_score"]
        c.wall_time += time.perf_counter() - start
        return {
            "env_steps": c.env_steps.copy(),
            "episodes": c.episodes.copy(),
            "season_score": score,
            "mean_season_score": c.score_sum / c.season,
            **validation,
            "mean_val_score": c.val_sum / c.season,
            "mean_episode_length": lengths,
            # NaN where no gradient step ran this season (SAC's warm-up).
            **{
                k: np.asarray(losses.get(k, np.full(cfg.seeds, np.nan)))
                for k in loss_columns(cfg.algo, cfg.her is not None)
            },
            "steps_per_s": np.full(cfg.seeds, steps * self.env.num_envs / train_time),
            "update_s": np.full(cfg.seeds, self.update_seconds),
            "wall_time": np.full(cfg.seeds, c.wall_time),
            "max_rss_mb": np.full(cfg.seeds, round(peak_resident_mb(), 1)),
        }

    def close(self) -> None:
        if not self.checkpoint_failed:
            self.checkpoints.close()
        self.env.close()
        self.eval_env.close()


def collect_in_segments(
    learner: Any, season: SeasonCollection, state: LearnerState, counters: Counters
) -> tuple[LearnerState, np.ndarray, float]:
    """Collects ``season`` in the segments ``learner`` asks for, running it between them
    (SAC's bursts), from the season-start ``counters`` (left unchanged, so a stop during the
    season saves the counters of the state it saves). Returns the state, the SAC gradient
    steps run per seed (``[S]``) and the seconds spent between segments."""
    act_keys, seconds = _act_keys(state), 0.0
    running = dataclasses.replace(counters)
    while not season.done:
        made = season.count.sum()
        season.run(state.agent, act_keys, learner.next_segment(season, running))
        if season.count.sum() == made:  # a learner asking for nothing would loop forever
            raise RuntimeError(f"a segment made no env step (env steps {season.count.tolist()})")
        start = time.perf_counter()
        state, ran = learner.between_segments(state, season, running)
        running.sac_updates = running.sac_updates + ran
        seconds += time.perf_counter() - start
    return state, running.sac_updates - counters.sac_updates, seconds


def _eval_keys(state: LearnerState, season: int) -> jax.Array:
    """Validation's sampling keys ``[S]`` for ``season``, apart from acting's and the
    updates' (fold 2; acting folds 1), so a resumed run draws the same."""
    return jax.vmap(lambda k: jax.random.fold_in(jax.random.fold_in(k, 2), season))(state.key)


def _act_keys(state: LearnerState) -> jax.Array:
    """Acting keys ``[S]``, folded from the learner keys so acting and updates never share."""
    return jax.vmap(lambda k: jax.random.fold_in(k, 1))(state.key)


def _mean_return(stats: EpisodeStats) -> float:
    """The mean return of a season's finished episodes over all seeds (NaN if none)."""
    returns = stats.all_returns()
    return float(np.mean(returns)) if returns else math.nan
