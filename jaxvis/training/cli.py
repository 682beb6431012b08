"""Command line of ``experiments/run.py``: argv -> (:class:`RunConfig`, :class:`CliPaths`).

Every bad input raises :class:`CliError` with a one-line message naming the option or field,
the bad value and the allowed values; :func:`main_exit_code` turns it into
``run.py: error: <message>`` on stderr and exit status 2, without a traceback.

``--resume DIR`` takes the config from ``DIR/config.json``. Options given with it must agree
with that config, except ``--seasons``, which may be raised to extend the run.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

from jaxvis.envs import ENV_IDS
from jaxvis.envs.quiet import VERBOSE_ENV
from jaxvis.networks.factory import ARCHS, ATTENTIONS
from jaxvis.replay.her import HER_NAMES as HER_MODES
from jaxvis.training.compilation import CACHE_ENV, default_cache_dir
from jaxvis.training.config import (
    ALGOS,
    CONFIG_FILENAME,
    ENV_ALIASES,
    EVAL_MODES,
    MAX_AUTO_ENVS_PER_SEED,
    PRESETS,
    RunConfig,
    apply_overrides,
    auto_envs_per_seed,
    build_run_config,
    config_to_dict,
    read_config,
    requested_overrides,
)
from jaxvis.training.lifecycle import DEFAULT_ENV_TIMEOUT_S
from jaxvis.training.seeds import SEED_PATHS
from jaxvis.training.updates import UPDATE_LOOPS

DEFAULT_RUNS_DIR = Path("runs")


class CliError(Exception):
    """A bad command line; the message is one line naming the problem."""

    def __init__(self, message: str) -> None:
        super().__init__(" ".join(str(message).split()))


@dataclass(frozen=True)
class CliPaths:
    """Where the run lives and for how long: ``out`` is the run directory, ``resume`` whether
    it continues, ``max_hours`` the time box of this invocation (None: none),
    ``compile_cache`` JAX's persistent compilation cache directory (None: off),
    ``env_timeout_s`` how long an env worker may take to answer (None: forever). None of
    them changes the results, so they are not in ``config.json``."""

    out: Path
    resume: bool
    max_hours: float | None = None
    compile_cache: Path | None = None
    env_timeout_s: float | None = DEFAULT_ENV_TIMEOUT_S


class _Parser(argparse.ArgumentParser):
    """argparse whose errors raise CliError instead of printing usage and exiting."""

    def error(self, message: str) -> NoReturn:
        raise CliError(message)


def _choices(values: tuple) -> str:
    return ", ".join(str(v) for v in values)


def _add_model_options(parser: argparse.ArgumentParser) -> None:
    add = parser.add_argument
    add("--algo", choices=ALGOS, help=f"algorithm (default ipg): {_choices(ALGOS)}")
    add("--her", choices=HER_MODES, help=f"hindsight goals, not with ppo: {_choices(HER_MODES)}")
    aliases = ", ".join(f"{a} = {i}" for a, i in ENV_ALIASES.items())
    add(
        "--env",
        metavar="ENV",
        help=f"env id ({_choices(ENV_IDS)}, or any registered gymnasium id with a Box "
        f"observation (float vector or uint8 image) and a 1-D Box action) or alias ({aliases}); "
        "default kuka",
    )
    add("--attention", choices=ATTENTIONS, help=f"attention: {_choices(ATTENTIONS)}")
    add("--arch", type=int, choices=ARCHS, help="attention combine architecture (paper Fig. 3)")
    add("--stack", type=int, metavar="N", help="stack N frames (paper: 7)")
    add("--lstm", action="store_true", default=None, help="CNN-LSTM torso (needs --stack > 1)")
    add(
        "--preset",
        choices=PRESETS,
        help="'code': the original code's hyperparameters (default); 'paper-table': the paper's; "
        "'original': the code's values and every code path the original had "
        "(docs/protocol.md §16)",
    )
    add("--config", metavar="FILE", help="YAML or TOML overrides of the config (nested keys)")
    add(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="one override, e.g. agent.network.attention=luong (repeatable; after --config)",
    )


def _add_run_options(parser: argparse.ArgumentParser) -> None:
    add = parser.add_argument
    add("--seeds", type=int, metavar="S", help="seeds in this process (default 1)")
    add(
        "--envs-per-seed",
        type=_envs_per_seed,
        metavar="E|auto",
        help="training envs per seed; a season's steps are split over them (default auto: two "
        f"per CPU core over the seeds, at most {MAX_AUTO_ENVS_PER_SEED}, dividing the season)",
    )
    add("--workers", type=int, metavar="W", help="env worker processes (default: one per env)")
    add("--seasons", type=int, metavar="N", help="seasons to train (default 35)")
    add("--season-steps", type=int, metavar="N", help="env steps per seed per season (1024)")
    add("--eval-episodes", type=int, metavar="N", help="validation episodes per season (50)")
    add("--eval-mode", choices=EVAL_MODES, help="validation policy: its mean (deterministic, the "
        "default), sampled as in training, or both on the same scenes")  # fmt: skip
    add("--checkpoint-every", type=int, metavar="N", help="seasons between checkpoints (1)")
    add("--seed-path", choices=SEED_PATHS, help=f"seed axis: {_choices(SEED_PATHS)}")
    add("--update-loop", choices=UPDATE_LOOPS, help=f"update loop: {_choices(UPDATE_LOOPS)}")
    add("--seed", type=int, help="base seed (default 0)")
    add("--out", metavar="DIR", help="new run directory (default runs/<algo>-<her>-<time>)")
    add("--resume", metavar="DIR", help="continue the run in DIR from its latest checkpoint")
    add(
        "--max-hours",
        type=float,
        metavar="H",
        help="stop before a season that would not finish within H hours of the start, after "
        "saving; exit status 75 (EX_TEMPFAIL): --resume continues",
    )
    add(
        "--compile-cache",
        metavar="DIR|off",
        help="JAX's persistent compilation cache, so a second run of a config does not "
        f"compile again (default {default_cache_dir()}; env {CACHE_ENV})",
    )
    add(
        "--env-timeout",
        type=float,
        metavar="S",
        help="an env worker that does not answer a step or reset within S seconds is treated "
        f"as dead: exit status 1, --resume continues (default {DEFAULT_ENV_TIMEOUT_S:g}; 0: "
        "wait forever)",
    )
    add("--verbose", action="store_true", help="show PyBullet's start-up lines")


def _compile_cache(option: str | None) -> Path | None:
    if option is None:
        return default_cache_dir()
    return None if option == "off" else Path(option)


def _env_timeout(seconds: float | None) -> float | None:
    if seconds is None:
        return DEFAULT_ENV_TIMEOUT_S
    if not seconds >= 0 or seconds == float("inf"):
        raise CliError(f"--env-timeout {seconds} is not allowed; allowed: seconds > 0, or 0 "
                       "to wait forever")  # fmt: skip
    return seconds or None


def _envs_per_seed(text: str) -> int | str:
    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an int or 'auto'") from None


def make_parser(prog: str = "run.py") -> argparse.ArgumentParser:
    """The argparse parser; every option defaults to None so "not given" is visible."""
    parser = _Parser(
        prog=prog,
        description="Train SAC, PPO or IPG on an image-observation PyBullet robot.",
        allow_abbrev=False,
    )
    _add_model_options(parser)
    _add_run_options(parser)
    return parser


def check_out_dir(out: Path) -> None:
    """``out`` must be a missing or empty directory whose nearest existing ancestor is a
    writable directory."""
    if out.exists():
        if not out.is_dir():
            raise CliError(f"--out {str(out)!r} is not a directory")
        if any(out.iterdir()):
            raise CliError(f"--out {str(out)!r} is not empty; give a new directory or --resume it")
    ancestor = out
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir() or not os.access(ancestor, os.W_OK | os.X_OK):
        raise CliError(
            f"--out {str(out)!r} is not writable ({str(ancestor)!r} is not a writable dir)"
        )


def with_auto_envs(config: RunConfig, options: Mapping[str, Any]) -> RunConfig:
    """``config`` with ``--envs-per-seed auto``'s count unless a config file or ``--set``
    gave ``envs_per_seed``; prints the choice."""
    if "envs_per_seed" in requested_overrides(options):
        return config
    envs = auto_envs_per_seed(config.seeds, config.season_steps)
    seeds = f"{config.seeds} seed" + ("s" if config.seeds > 1 else "")
    print(f"--envs-per-seed auto: {envs} envs per seed ({os.cpu_count()} CPUs, {seeds})")
    return apply_overrides(config, {"envs_per_seed": envs})


def default_out_dir(config: RunConfig, now: float | None = None) -> Path:
    """``runs/<algo>-<her>-<YYYYmmdd-HHMMSS>``."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(now))
    return DEFAULT_RUNS_DIR / f"{config.algo}-{config.her_name}-{stamp}"


def _flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    flat = {}
    for name, value in data.items():
        key = f"{prefix}{name}"
        if isinstance(value, Mapping):
            flat.update(_flatten(value, f"{key}."))
        else:
            flat[key] = value
    return flat


def resume_config(saved: RunConfig, options: Mapping[str, Any]) -> RunConfig:
    """``saved`` with ``options`` applied; raises CliError naming every field they change,
    except ``seasons`` raised to extend the run."""
    requested = requested_overrides(options)
    if requested.get("algo", saved.algo) != saved.algo:
        raise CliError(
            f"--resume: algo={requested['algo']!r} differs from the run's {saved.algo!r}"
        )
    config = apply_overrides(saved, requested)
    if config.seasons < saved.seasons:
        raise CliError(f"--resume: seasons={config.seasons} is below the run's {saved.seasons}")
    old, new = _flatten(config_to_dict(saved)), _flatten(config_to_dict(config))
    changed = [key for key in new if key != "seasons" and new[key] != old.get(key)]
    if changed:
        diffs = ", ".join(f"{k}={new[k]!r} (run: {old.get(k)!r})" for k in changed)
        raise CliError(f"--resume: options differ from the run's {CONFIG_FILENAME}: {diffs}")
    return config


def _resolve(args: argparse.Namespace) -> tuple[RunConfig, CliPaths]:
    if args.verbose:
        os.environ[VERBOSE_ENV] = "1"  # env worker processes inherit it
    if args.max_hours is not None and not args.max_hours > 0:
        raise CliError(f"--max-hours {args.max_hours} is not allowed; allowed: hours > 0")
    auto = args.envs_per_seed in (None, "auto")
    options = {**vars(args), "envs_per_seed": None} if auto else vars(args)
    if args.resume is None:
        config = build_run_config(options)
        if auto:
            config = with_auto_envs(config, options)
        out = Path(args.out) if args.out is not None else default_out_dir(config)
        check_out_dir(out)
        cache, timeout = _compile_cache(args.compile_cache), _env_timeout(args.env_timeout)
        return config, CliPaths(out, False, args.max_hours, cache, timeout)
    if args.out is not None:
        raise CliError("--out and --resume cannot be combined (a resumed run stays in its DIR)")
    if args.preset is not None:
        raise CliError("--preset cannot be combined with --resume (config.json fixes the values)")
    run_dir = Path(args.resume)
    if not (run_dir / CONFIG_FILENAME).is_file():
        raise CliError(f"--resume {str(run_dir)!r} is not a run directory (no {CONFIG_FILENAME})")
    try:
        saved = read_config(run_dir)
    except ValueError as error:
        raise CliError(f"--resume {str(run_dir)!r} is not a jaxvis run: {error}") from error
    cache, timeout = _compile_cache(args.compile_cache), _env_timeout(args.env_timeout)
    paths = CliPaths(run_dir, True, args.max_hours, cache, timeout)
    return resume_config(saved, options), paths


def parse_cli(argv: list[str], prog: str = "run.py") -> tuple[RunConfig, CliPaths]:
    """The run config and directory of a command line (``--help`` prints and exits 0).

    Raises:
        CliError: any bad option, value, config file or directory (one-line message).
    """
    args = make_parser(prog).parse_args(argv)
    try:
        return _resolve(args)
    except ValueError as error:
        raise CliError(str(error)) from error


def main_exit_code(
    main: Callable[[RunConfig, CliPaths], int], argv: list[str], prog: str = "run.py"
) -> int:
    """Runs ``main(*parse_cli(argv))``; a CliError prints ``<prog>: error: <message>`` to
    stderr and gives 2 (argparse's usage-error status), without a traceback.

    Usage in ``experiments/run.py``: ``sys.exit(main_exit_code(train, sys.argv[1:]))``.
    """
    try:
        return main(*parse_cli(argv, prog))
    except CliError as error:
        print(f"{prog}: error: {error}", file=sys.stderr)
        return 2
