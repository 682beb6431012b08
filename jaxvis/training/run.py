"""A run from start to end, and the training command line as a module: ``python -m
jaxvis.training.run`` is ``python experiments/run.py`` (the same options; sweeps start their
runs this way, so the library does not reach into the repository's ``experiments/``).

:func:`run_training` prepares the run directory, installs the run's guard (signals and the
watchdog, ``training/lifecycle.py``), builds the :class:`~jaxvis.training.loop.Trainer`, runs
its seasons and says how the run ended; the season loop itself is ``training/loop.py``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from jaxvis.envs.vector import EnvWorkerDied
from jaxvis.logging import RunProgress
from jaxvis.policy import POLICY_DIR, write_export
from jaxvis.training import provenance
from jaxvis.training.cli import CliPaths, main_exit_code
from jaxvis.training.compilation import enable_cache
from jaxvis.training.config import RunConfig
from jaxvis.training.curves import write_curves
from jaxvis.training.learners import TrainingDiverged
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
from jaxvis.training.loop import Trainer


def train(config: RunConfig, paths: CliPaths) -> int:
    """Trains (or resumes) the parsed run; returns its exit status (``run_training``)."""
    return run_training(
        config, paths.out, paths.resume, paths.max_hours, paths.compile_cache, paths.env_timeout_s
    )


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
        f"(her {config.her_name}) on {config.env}: season score {_mean_text(score)} "
        f"(per seed {np.round(score, 3).tolist()}), validation {np.mean(val):.3f} "
        f"(per seed {np.round(val, 3).tolist()}); metrics in {run_dir / 'metrics.csv'}"
        + (f", curves in {curves}" if curves is not None else "")
    )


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
        state = trainer.run(state, progress)
        _export_policy(run_dir, config, state, trainer)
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


def _export_policy(run_dir: Path, config: RunConfig, state, trainer: Trainer) -> None:
    """Writes the finished run's final policy parameters, ``run_dir/policy/``
    (``jaxvis.policy``), so that it can be evaluated and recorded without its checkpoints.

    Raises:
        WriteFailed: the export could not be written (``--resume`` writes it again).
    """
    env = trainer.env
    try:
        write_export(run_dir, config, state.agent, trainer.counters.season,
                     env.single_observation_space, env.single_action_space)  # fmt: skip
    except OSError as error:
        raise WriteFailed(run_dir / POLICY_DIR, error) from error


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


def main(argv: list[str] | None = None) -> int:
    """Parses ``argv`` (default: the process's arguments) and trains; the exit status."""
    return main_exit_code(train, sys.argv[1:] if argv is None else argv)


if __name__ == "__main__":
    sys.exit(main())
