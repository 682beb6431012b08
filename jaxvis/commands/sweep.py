"""``jaxvis sweep``: run a sweep file's grid of runs (format in ``jaxvis/sweeps/__init__.py``),
one train process per seed block, seeds batched inside it. A shipped sweep is named by its
stem (``jaxvis sweep --help`` lists them), any other file by its path.

    jaxvis sweep algorithms_kuka --list
    jaxvis sweep algorithms_kuka --seeds 3 --seasons 4 --season-steps 256 \\
        --eval-episodes 10                               # a reduced protocol
    jaxvis sweep CONFIG --ray local                      # points as tasks on a local Ray
    jaxvis sweep CONFIG --ray HOST:6379                  # ... or on a Ray cluster
    jaxvis sweep CONFIG --seed-block 1 --max-hours 2     # a time-boxed chunk
    jaxvis sweep CONFIG --print-commands > blocks.txt    # one line per block, for Slurm:
    sbatch --array=1-$(wc -l < blocks.txt) --wrap 'sed -n "${SLURM_ARRAY_TASK_ID}p" blocks.txt | sh'

Runs live in the point store (``--store``, default ``sweeps/store``), one directory per
distinct configuration holding its seed blocks ``seeds-A-Z/`` and their logs; ``<out>/<point>``
(default ``sweeps/<name>/<point>``) links to it and ``<out>/sweep.json`` records every block's
attempts. Invoking it again skips the finished blocks and resumes the others from their
checkpoints; exit status 75 means the deadline came first. ``--print-commands`` plans the
blocks the same way (links, each pending block's ``config.json``) and prints the command of
each unfinished one instead of running it. Ray is an optional extra: ``pip install
'jaxvis[ray]'``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import NoReturn

from jaxvis.sweeps import (
    Sweep,
    block_commands,
    block_name,
    block_status,
    load_sweep,
    method_dir,
    run_sweep,
    shipped_sweeps,
)
from jaxvis.training.config import split_set_override

PROG = "jaxvis sweep"
OVERRIDES = (
    "seeds", "envs_per_seed", "workers", "seasons", "season_steps", "eval_episodes", "seed_block",
)  # fmt: skip


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        print(f"{PROG}: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def make_parser() -> argparse.ArgumentParser:
    """The ``jaxvis sweep`` argument parser."""
    parser = _Parser(
        prog=PROG,
        description=__doc__.splitlines()[0],
        epilog=f"shipped sweeps: {', '.join(shipped_sweeps())}",
        allow_abbrev=False,
    )
    parser.add_argument("config", help="sweep file (YAML): a shipped sweep's name or a path")
    for name in OVERRIDES:
        flag = "--" + name.replace("_", "-")
        parser.add_argument(flag, type=int, metavar="N", help=f"override {name} of every point")
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE",
        help="jaxvis train --set override of every point (repeatable)",
    )  # fmt: skip
    parser.add_argument("--only", action="append", metavar="NAME", help="run only these points")
    parser.add_argument("--out", type=Path, help="sweep directory (default sweeps/<name>)")
    parser.add_argument("--store", type=Path, help="point store (default <out>/../store)")
    parser.add_argument(
        "--max-hours", type=float, metavar="H",
        help="stop before a season that would end later than H hours from now (exit 75); with"
        " --print-commands, each block's time box",
    )  # fmt: skip
    parser.add_argument("--ray", metavar="ADDRESS", help="run points as Ray tasks ('local')")
    parser.add_argument(
        "--gpus", type=float, metavar="G",
        help="GPUs each point asks Ray for (default: the file's gpus, else 0: the CPU)",
    )  # fmt: skip
    actions = parser.add_mutually_exclusive_group()
    actions.add_argument("--list", action="store_true", help="print the points and exit")
    actions.add_argument(
        "--print-commands", action="store_true",
        help="plan the unfinished blocks and print one shell command each, instead of running",
    )  # fmt: skip
    return parser


def overrides_of(args: argparse.Namespace) -> dict:
    """The sweep-wide option overrides the command line gives."""
    options = {name: getattr(args, name) for name in OVERRIDES if getattr(args, name) is not None}
    pairs = dict(split_set_override(text) for text in args.set)  # jaxvis train's --set
    return {**options, "set": pairs} if pairs else options


def chosen_sweep(args: argparse.Namespace) -> Sweep:
    """The sweep of the command line: its file with the overrides, cut to ``--only``.

    Raises:
        ValueError: a bad file, override or ``--only`` name, or a bad ``--max-hours``.
    """
    sweep = load_sweep(args.config, overrides_of(args))
    if args.only:
        unknown = sorted(set(args.only) - {p.name for p in sweep.points})
        if unknown:
            raise ValueError(f"--only {unknown}: no such points in {str(args.config)!r}")
        chosen = tuple(p for p in sweep.points if p.name in args.only)
        sweep = dataclasses.replace(sweep, points=chosen)
    if args.gpus is not None:
        sweep = dataclasses.replace(sweep, gpus=args.gpus)
    if args.max_hours is not None and not args.max_hours > 0:
        raise ValueError(f"--max-hours {args.max_hours} is not allowed; allowed: hours > 0")
    return sweep


def list_points(sweep: Sweep, store: Path) -> None:
    """Prints each point: its blocks with their status, and its options."""
    for point in sweep.points:
        method = method_dir(store, point)
        blocks = [f"{block_name(c)} {block_status(c, method / block_name(c))}"
                  for c in point.blocks()]  # fmt: skip
        print(f"{point.name}: {', '.join(blocks)} {point.options}")


def main(argv: list[str] | None = None) -> int:
    """``jaxvis sweep FILE``: runs, lists or prints the file's seed blocks; the exit status."""
    args = make_parser().parse_args(argv)
    try:
        sweep = chosen_sweep(args)
        out = args.out or Path("sweeps") / sweep.name
        store = args.store or out.parent / "store"
        if args.list:
            list_points(sweep, store)
            return 0
        if args.print_commands:
            for command in block_commands(sweep, out, store, args.max_hours):
                print(command)
            return 0
        return run_sweep(sweep, out, args.ray, args.max_hours, store)
    except ValueError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 2
