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
import signal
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
from jaxvis.logging import MetricsCSV, RunProgress, TensorBoardWriter
from jaxvis.training.build import AGENTS, build_run
from jaxvis.training.collect import Collector, EpisodeStats, SeasonCollection, act_per_env
from jaxvis.training.compilation import cache_hits, compile_seconds, enable_cache
from jaxvis.training.config import RunConfig
from jaxvis.training.curves import write_curves
from jaxvis.training.evaluation import deterministic_act, evaluate
from jaxvis.training.learners import HER_METRICS, Counters, LearnerState, TrainingDiverged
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
TAIL_COLUMNS = ("steps_per_s", "update_s", "compile_s", "cache_hits", "wall_time")
EVAL_SEED_OFFSET = 10_000_000  # evaluation env seeds never overlap the training envs'


EX_TEMPFAIL = 75  # exit status of a run stopped by its deadline: resume later (sysexits.h)


class Interrupted(Exception):
    """SIGINT/SIGTERM arrived; raised at the next env step."""


class OutOfTime(Exception):
    """The next season would not finish before the deadline (``--max-hours``)."""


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


def make_env(config: RunConfig):
    """The ``S * E`` sub-envs, wrapped by :func:`env_wrappers`."""
    return make_vector_env(
        config.env,
        config.seeds,
        config.envs_per_seed,
        workers=config.workers,
        wrappers=env_wrappers(config),
    )


@dataclasses.dataclass
class Trainer:
    """Owns the envs, the agent, the learner state and the writers of one run directory."""

    config: RunConfig
    run_dir: Path
    deadline: float | None = None  # time.monotonic() by which the last season must end

    def __post_init__(self) -> None:
        cfg = self.config
        # Validation gets its own envs of the same kind (seeded apart at reset).
        self.env, self.eval_env = make_env(cfg), make_env(cfg)
        self.parts = build_run(cfg, self.env.single_observation_space, self.env.single_action_space)
        self.her, self.agent, self.learner = self.parts.her, self.parts.agent, self.parts.learner
        act = over_seeds(functools.partial(act_per_env, self.agent), cfg.seed_path)
        self.collector = Collector(self.env, act, cfg.seeds, goals=self.her is not None)
        self.eval_act = over_seeds(functools.partial(deterministic_act, self.agent), cfg.seed_path)
        self.checkpoints = Checkpointer(self.run_dir / "checkpoints")
        self.counters = Counters.new(cfg.seeds)
        self.stop_signal: int | None = None
        self.update_seconds = 0.0  # seconds of gradient updates in the running season
        self.last_season_s: float | None = None  # wall time of the last season run here

    def initial_state(self) -> LearnerState:
        return self.parts.initial_state()

    def restore(self) -> LearnerState:
        """The latest complete checkpoint (falling back past a corrupt one)."""
        _, state, meta = self.checkpoints.restore(self.parts.state_shape())
        self.counters = Counters.from_meta(meta["counters"])
        return state

    def run(self, state: LearnerState, progress: RunProgress) -> LearnerState:
        """Seasons from ``counters.season`` to ``config.seasons``; checkpoints as it goes."""
        csv = MetricsCSV(
            self.run_dir / "metrics.csv", metric_columns(self.config.algo, self.config.her)
        )
        csv.truncate_after(self.counters.season - 1)
        tb = TensorBoardWriter(self.run_dir / "tensorboard", purge_step=self.counters.season)
        saved = self.counters.season
        try:
            while self.counters.season < self.config.seasons:
                self._check_deadline()
                start = time.monotonic()
                state, row = self.season(state, progress)
                self.last_season_s = time.monotonic() - start
                csv.write_season(self.counters.season - 1, row)
                tb.write_season(self.counters.season - 1, row)
                if self._checkpoint_due():
                    self.save(state)
                    saved = self.counters.season
        except (Interrupted, EnvWorkerDied, OutOfTime):
            # ``state`` is the last finished season's (a season returns its state at its end).
            if saved < self.counters.season:
                self.save(state)
            raise
        finally:
            self.checkpoints.wait()
            csv.close()
            tb.close()
        return state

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

    def save(self, state: LearnerState) -> None:
        self.checkpoints.save(self.counters.season, state, {"counters": self.counters.to_meta()})
        self.checkpoints.wait()

    def season(self, state: LearnerState, progress: RunProgress):
        """One season; returns the new state and the per-seed metrics row ``{name: [S]}``.

        Collection runs in the segments the learner asks for (the whole season for PPO and
        IPG; SAC's stretches between update bursts), the learner running between them."""
        cfg = self.config
        start, compile_start, hits_start = time.perf_counter(), compile_seconds(), cache_hits()
        self.update_seconds = 0.0  # the learners block on their metrics, so this is compute
        steps = cfg.season_steps // cfg.envs_per_seed
        progress.start_season(self.counters.season)
        seed = cfg.seed + self.counters.season * self.env.num_envs
        on_recv = functools.partial(self._on_recv, progress)
        season = self.collector.start_season(steps, seed, on_recv)
        state, ran, self.update_seconds = collect_in_segments(
            self.learner, season, state, self.counters
        )
        _, stats = season.finish()
        update_start = time.perf_counter()
        state, losses = self.learner.season_update(state, season, self.counters)
        self.update_seconds += time.perf_counter() - update_start
        train_time = time.perf_counter() - start
        val_seed = cfg.seed + EVAL_SEED_OFFSET + self.counters.season * self.eval_env.num_envs
        goals = self.her is not None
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
        records it), so collection and validation end at their next env result."""
        if self.stop_signal is not None:
            raise Interrupted(self.stop_signal)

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
        }

    def close(self) -> None:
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


def install_signal_handlers(trainer: Trainer) -> None:
    """SIGINT/SIGTERM ask the trainer to save and stop at the next env step."""

    def request_stop(signum: int, _frame: Any) -> None:
        trainer.stop_signal = signum

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)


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


def stop_message(signum: int, season: int, run_dir: Path) -> str:
    """What a stop by ``signum`` during the season after ``season`` finished ones left."""
    if season == 0:
        return (
            f"stopped by signal {signum} during season 1, before any season finished: nothing "
            f"was saved, and --resume {run_dir} starts the run from scratch"
        )
    return (
        f"stopped by signal {signum} during season {season + 1}; season {season} (the last "
        f"finished) is saved; continue with: python experiments/run.py --resume {run_dir}"
    )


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
) -> int:
    """Trains (or resumes) the run in ``run_dir``; returns the process exit status:
    0 done, 1 diverged or an env worker died, 2 the run directory cannot be written,
    75 (EX_TEMPFAIL) the next season would not have finished within ``max_hours`` of the
    start, 128 + signal number when SIGINT/SIGTERM stopped it. Every stop keeps the last
    finished season's checkpoint, so ``--resume`` continues with the rows an uninterrupted
    run gives. ``compile_cache`` turns JAX's persistent compilation cache on in that
    directory (``jaxvis.training.compilation``)."""
    start = time.monotonic()
    if compile_cache is not None:
        enable_cache(compile_cache)
    try:
        prepare_run_dir(config, run_dir, resume)
    except OSError as error:
        print(f"run.py: error: cannot write the run directory {str(run_dir)!r}: {error}",
              file=sys.stderr)  # fmt: skip
        return 2
    deadline = None if max_hours is None else start + 3600.0 * max_hours
    trainer = Trainer(config, run_dir, deadline)
    install_signal_handlers(trainer)
    progress = RunProgress(config.seasons, config.season_steps * config.seeds)
    try:
        has_checkpoint = resume and trainer.checkpoints.latest_step() is not None
        state = trainer.restore() if has_checkpoint else trainer.initial_state()
        trainer.run(state, progress)
    except Interrupted as stop:
        progress.close()
        print(stop_message(int(stop.args[0]), trainer.counters.season, run_dir))
        return 128 + int(stop.args[0])
    except OutOfTime as stop:
        progress.close()
        season = trainer.counters.season
        print(f"stopped before season {season + 1}: at the last season's pace "
              f"({stop.args[0]:.0f} s) it would not finish within --max-hours {max_hours}; "
              f"season {season} is saved; continue with: python experiments/run.py --resume "
              f"{run_dir}")  # fmt: skip
        return EX_TEMPFAIL
    except TrainingDiverged as error:
        progress.close()
        print(f"run.py: error: {error}")
        return 1
    except EnvWorkerDied as error:
        progress.close()
        season = trainer.counters.season
        kept = f"season {season} is saved" if season else "no season had finished"
        print(f"run.py: error: {error}; {kept}; continue with: python experiments/run.py "
              f"--resume {run_dir}")  # fmt: skip
        return 1
    finally:
        trainer.close()
    progress.close()
    print(summary(run_dir, config, write_curves(run_dir)))
    return 0
