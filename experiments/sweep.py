"""Run a sweep file's grid of runs (``experiments/configs/*.yaml``; format in
``jaxvis/training/sweep.py``): one ``run.py`` process per point, seeds batched inside it.

    python experiments/sweep.py experiments/configs/algorithms_kuka.yaml --list
    python experiments/sweep.py experiments/configs/algorithms_kuka.yaml \\
        --seeds 3 --seasons 4 --season-steps 256 --eval-episodes 10   # a reduced protocol
    python experiments/sweep.py CONFIG --ray local        # points as tasks on a local Ray
    python experiments/sweep.py CONFIG --ray HOST:6379    # ... or on a Ray cluster
    python experiments/sweep.py CONFIG --seed-block 1 --max-hours 2   # a time-boxed chunk

Runs live in the point store (``--store``, default ``sweeps/store``), one directory per
distinct configuration holding its seed blocks ``seeds-A-Z/`` and their logs; ``<out>/<point>``
(default ``sweeps/<name>/<point>``) links to it and ``<out>/sweep.json`` records every block's
attempts. Invoking it again skips the finished blocks and resumes the others from their
checkpoints; exit status 75 means the deadline came first. Ray is an optional extra:
``pip install -e '.[ray]'``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import NoReturn

from jaxvis.training.config import split_set_override
from jaxvis.training.sweep import block_name, block_status, load_sweep, method_dir, run_sweep

OVERRIDES = (
    "seeds", "envs_per_seed", "workers", "seasons", "season_steps", "eval_episodes", "seed_block",
)  # fmt: skip


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        print(f"sweep.py: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def make_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="sweep.py", description=__doc__.splitlines()[0], allow_abbrev=False)
    parser.add_argument("config", type=Path, help="sweep file (YAML)")
    for name in OVERRIDES:
        flag = "--" + name.replace("_", "-")
        parser.add_argument(flag, type=int, metavar="N", help=f"override {name} of every point")
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE",
        help="run.py --set override of every point (repeatable)",
    )  # fmt: skip
    parser.add_argument("--only", action="append", metavar="NAME", help="run only these points")
    parser.add_argument("--out", type=Path, help="sweep directory (default sweeps/<name>)")
    parser.add_argument("--store", type=Path, help="point store (default <out>/../store)")
    parser.add_argument(
        "--max-hours", type=float, metavar="H",
        help="stop before a season that would end later than H hours from now (exit 75)",
    )  # fmt: skip
    parser.add_argument("--ray", metavar="ADDRESS", help="run points as Ray tasks ('local')")
    parser.add_argument("--list", action="store_true", help="print the points and exit")
    return parser


def overrides_of(args: argparse.Namespace) -> dict:
    """The sweep-wide option overrides the command line gives."""
    options = {name: getattr(args, name) for name in OVERRIDES if getattr(args, name) is not None}
    pairs = dict(split_set_override(text) for text in args.set)  # run.py's reading of --set
    return {**options, "set": pairs} if pairs else options


def main(argv: list[str] | None = None) -> int:
    args = make_parser().parse_args(argv)
    try:
        sweep = load_sweep(args.config, overrides_of(args))
        if args.only:
            unknown = sorted(set(args.only) - {p.name for p in sweep.points})
            if unknown:
                raise ValueError(f"--only {unknown}: no such points in {str(args.config)!r}")
            chosen = tuple(p for p in sweep.points if p.name in args.only)
            sweep = dataclasses.replace(sweep, points=chosen)
        if args.max_hours is not None and not args.max_hours > 0:
            raise ValueError(f"--max-hours {args.max_hours} is not allowed; allowed: hours > 0")
        out = args.out or Path("sweeps") / sweep.name
        store = args.store or out.parent / "store"
        if args.list:
            for point in sweep.points:
                method = method_dir(store, point)
                blocks = [f"{block_name(c)} {block_status(c, method / block_name(c))}"
                          for c in point.blocks()]  # fmt: skip
                print(f"{point.name}: {', '.join(blocks)} {point.options}")
            return 0
        return run_sweep(sweep, out, args.ray, args.max_hours, store)
    except ValueError as error:
        print(f"sweep.py: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
