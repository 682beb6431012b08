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
import sys
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np

from jaxvis.checkpoint import Checkpointer
from jaxvis.envs.spaces import adapter_wrappers
from jaxvis.envs.vector import EnvWorkerDied, make_vector_env
from jaxvis.envs.wrappers import FrameStack
from jaxvis.logging import MetricsCSV, RunProgress, TensorBoardWriter, peak_resident_mb
from jaxvis.training import provenance
from jaxvis.training.build import AGENTS, build_run
from jaxvis.training.collect import Collector, EpisodeStats, SeasonCollection, act_per_env
from jaxvis.training.compilation import cache_hits, compile_seconds, enable_cache
from jaxvis.training.config import RunConfig
from jaxvis.training.curves import write_curves
from jaxvis.training.evaluation import deterministic_act, evaluate
from jaxvis.training.learners import HER_METRICS, Counters, LearnerState, TrainingDiverged
from jaxvis.training.lifecycle import (
    DEFAULT_ENV_TIMEOUT_S,
    EX_TEMPFAIL,
    Interrupted,
    OutOfTime,
    RunGuard,
    WriteFailed,
    failure_message,
    saved_words,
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


def loss_columns(algo: str, her: str = "none") -> tuple[str, ...]:
    """The update's metric columns of ``algo``: its agent's ``metric_names``, and the
    learner's HER metrics when ``her`` is not 'none'."""
    return (*AGENTS[algo].metric_names, *(HER_METRICS if her != "none" else ()))


def metric_columns(algo: str, her: str = "none") -> tuple[str, ...]:
    return (*BASE_COLUMNS, *loss_columns(algo, her), *TAIL_COLUMNS)


def env_wrappers(config: RunConfig) -> tuple:
    """The wrappers every sub-env gets: float32 vectors, actions in [-1, 1]
    (``envs.spaces``), and a frame stack when the network stacks."""
    stack = config.agent.network.frame_stack
    wrappers = adapter_wrappers(config.env)
    if stack > 1:
        wrappers = (*wrappers, functools.partial(FrameStack, num_stack=stack))
    return wrappers


def make_env(config: RunConfig, timeout_s: float | None = None):
    """The ``S * E`` sub-envs, wrapped by :func:`env_wrappers`; a worker that does not answer
    within ``timeout_s`` raises ``EnvWorkerHung``."""
    return make_vector_env(
        config.env,
        config.seeds,
        config.envs_per_seed,
        workers=config.workers,
        wrappers=env_wrappers(config),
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
        self.env = make_env(cfg, self.env_timeout_s)
        self.eval_env = make_env(cfg, self.env_timeout_s)
        self.guard.watch(self.env, self.eval_env)
        self.parts = build_run(cfg, self.env.single_observation_space, self.env.single_action_space)
        self.her, self.agent, self.learner = self.parts.her, self.parts.agent, self.parts.learner
        act = over_seeds(functools.partial(act_per_env, self.agent), cfg.seed_path)
        self.collector = Collector(self.env, act, cfg.seeds, goals=self.her is not None)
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
        csv = MetricsCSV(
            self.run_dir / "metrics.csv", metric_columns(self.config.algo, self.config.her)
        )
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
        val_seed = cfg.seed + EVAL_SEED_OFFSET + self.counters.season * self.eval_env.num_envs
        goals = self.her is not None
        self.guard.set_phase("validating")
        val, val_len = evaluate(
            *(self.eval_env, self.eval_act, state.agent, cfg.seeds, cfg.eval_episodes, val_seed),
            goals=goals,
            on_recv=self._check_stop,
        )
        self.counters.sac_updates = self.counters.sac_updates + ran
        row = self._book(stats, losses, val, val_len, steps, train_time, start)
        row["compile_s"] = np.full(cfg.seeds, compile_seconds() - compile_start)
        row["cache_hits"] = np.full(cfg.seeds, cache_hits() - hits_start)
        progress.finish_season(_mean_return(stats), float(np.mean(val)), int(sum(stats.count())))
        return state, row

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

    def _book(self, stats, losses, val, val_len, steps, train_time, start) -> dict[str, Any]:
        """Updates the counters and returns the season's metric row ``{name: [S]}``."""
        c, cfg = self.counters, self.config
        score = np.array([np.mean(r) if r else math.nan for r in stats.returns])
        lengths = np.array([np.mean(n) if n else math.nan for n in stats.lengths])
        c.season += 1
        c.env_steps = c.env_steps + steps * cfg.envs_per_seed
        c.episodes = c.episodes + stats.count()
        c.score_sum = c.score_sum + np.nan_to_num(score)
        c.val_sum = c.val_sum + val
        c.wall_time += time.perf_counter() - start
        return {
            "env_steps": c.env_steps.copy(),
            "episodes": c.episodes.copy(),
            "season_score": score,
            "mean_season_score": c.score_sum / c.season,
            "val_score": val,
            "mean_val_score": c.val_sum / c.season,
            "mean_episode_length": lengths,
            "val_episode_length": val_len,
            # NaN where no gradient step ran this season (SAC's warm-up).
            **{
                k: np.asarray(losses.get(k, np.full(cfg.seeds, np.nan)))
                for k in loss_columns(cfg.algo, cfg.her)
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


def _act_keys(state: LearnerState) -> jax.Array:
    """Acting keys ``[S]``, folded from the learner keys so acting and updates never share."""
    return jax.vmap(lambda k: jax.random.fold_in(k, 1))(state.key)


def summary(run_dir: Path, config: RunConfig, curves: Path | None = None) -> str:
    """The final console summary: last season's scores per seed and their mean, and where
    the metrics (and the ``curves`` figure, if one was drawn) are."""
    import csv

    with open(run_dir / "metrics.csv", newline="") as handle:
        rows = [r for r in csv.DictReader(handle) if int(r["season"]) == config.seasons - 1]
    if not rows:
        return f"no complete season in {run_dir}"
    val = np.array([float(r["val_score"]) for r in rows])
    score = np.array([float(r["season_score"]) for r in rows])
    return (
        f"finished {config.seasons} seasons x {config.seeds} seeds of {config.algo} "
        f"(her {config.her}) on {config.env}: season score {_mean_text(score)} "
        f"(per seed {np.round(score, 3).tolist()}), validation {np.mean(val):.3f} "
        f"(per seed {np.round(val, 3).tolist()}); metrics in {run_dir / 'metrics.csv'}"
        + (f", curves in {curves}" if curves is not None else "")
    )


def _mean_return(stats: EpisodeStats) -> float:
    """The mean return of a season's finished episodes over all seeds (NaN if none)."""
    returns = stats.all_returns()
    return float(np.mean(returns)) if returns else math.nan


def _mean_text(values: np.ndarray) -> str:
    """The mean over seeds of the finite values, or a note that there were none."""
    finite = values[np.isfinite(values)]
    return f"{finite.mean():.3f}" if finite.size else "nan (no episode finished)"


def prepare_run_dir(config: RunConfig, run_dir: Path, resume: bool) -> None:
    """Writes a new run's ``config.json`` (creating the directory), then writes and removes
    a small probe file, so an unwritable directory, a file in the way or a full disk shows
    before any env starts.

    Raises:
        OSError: from the file system.
    """
    from jaxvis.training.config import write_config

    if not resume:
        write_config(config, run_dir)
    probe = run_dir / ".jaxvis-write-test"
    probe.write_bytes(bytes(4096))
    probe.unlink()


def run_training(
    config: RunConfig,
    run_dir: Path,
    resume: bool,
    max_hours: float | None = None,
    compile_cache: Path | None = None,
    env_timeout_s: float | None = DEFAULT_ENV_TIMEOUT_S,
) -> int:
    """Trains (or resumes) the run in ``run_dir``; returns the process exit status
    (``training/lifecycle.py``): 0 done, 1 diverged, an env worker died or hung
    (``env_timeout_s``) or a checkpoint could not be written, 2 the run directory cannot be
    written, 75 (EX_TEMPFAIL) the next season would not have finished within ``max_hours``
    of the start, 128 + signal number when SIGINT/SIGTERM stopped it. Every stop keeps the
    last finished season's checkpoint, so ``--resume`` continues with the rows an
    uninterrupted run gives. ``compile_cache`` turns JAX's persistent compilation cache on
    in that directory (``jaxvis.training.compilation``). Each invocation is recorded in
    ``run_dir/run.json`` (``jaxvis.training.provenance``)."""
    start = time.monotonic()
    if compile_cache is not None:
        enable_cache(compile_cache)
    try:
        prepare_run_dir(config, run_dir, resume)
        invocation = provenance.begin(run_dir)  # run.json: what made this run
    except OSError as error:
        print(f"run.py: error: cannot write the run directory {str(run_dir)!r}: {error}",
              file=sys.stderr)  # fmt: skip
        return 2
    deadline = None if max_hours is None else start + 3600.0 * max_hours
    guard = RunGuard()
    guard.install()  # from here on a signal stops the run, in whatever phase
    status = 1  # also where the envs did not start, or an exception escapes (Python's 1)
    try:
        status = _train(config, run_dir, resume, max_hours, invocation, Trainer(
            config, run_dir, deadline, guard, env_timeout_s))  # fmt: skip
    except EnvWorkerDied as error:  # the envs did not start
        print(failure_message(error, 0, run_dir))
    finally:
        guard.close()
        invocation.end(status)
    return status


def _train(
    config: RunConfig,
    run_dir: Path,
    resume: bool,
    max_hours,
    invocation: provenance.Invocation,
    trainer: Trainer,
) -> int:
    """:func:`run_training` once its trainer is built: runs it and says how it ended."""
    progress = RunProgress(config.seasons, config.season_steps * config.seeds)
    trainer.guard.on_phase, trainer.guard.on_tick = progress.set_phase, progress.refresh
    trainer.guard.hard_stop = invocation.ending(trainer.last_word)
    try:
        has_checkpoint = resume and trainer.checkpoints.latest_step() is not None
        state = trainer.restore() if has_checkpoint else trainer.initial_state()
        trainer.run(state, progress)
    except (Interrupted, OutOfTime, TrainingDiverged, EnvWorkerDied, WriteFailed) as error:
        progress.close()
        code, message = _ending(error, trainer.saved_season, run_dir, max_hours)
        print(message)
        return code
    finally:
        trainer.guard.close()  # before the pools close: their workers' exits are no failure
        trainer.close()
    progress.close()
    print(summary(run_dir, config, write_curves(run_dir)))
    return 0


def _ending(error: Exception, saved: int, run_dir: Path, max_hours) -> tuple[int, str]:
    """(exit status, message) of a run that stopped with ``error`` after ``saved`` seasons."""
    if isinstance(error, Interrupted):
        return 128 + int(error.args[0]), stop_message(int(error.args[0]), saved, run_dir)
    if isinstance(error, OutOfTime):
        return EX_TEMPFAIL, (
            f"stopped before season {saved + 1}: at the last season's pace "
            f"({error.args[0]:.0f} s) it would not finish within --max-hours {max_hours}; "
            f"{saved_words(saved)}; continue with: python experiments/run.py --resume {run_dir}"
        )
    if isinstance(error, TrainingDiverged):
        return 1, f"run.py: error: {error}"
    return 1, failure_message(error, saved, run_dir)
