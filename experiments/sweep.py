"""Run a sweep file's grid of runs (``experiments/configs/*.yaml``; format in
``jaxvis/training/sweep.py``): one ``run.py`` process per point, seeds batched inside it.

    python experiments/sweep.py experiments/configs/algorithms_kuka.yaml --list
    python experiments/sweep.py experiments/configs/algorithms_kuka.yaml \\
        --seeds 3 --seasons 4 --season-steps 256 --eval-episodes 10   # a reduced protocol
    python experiments/sweep.py CONFIG --ray local        # points as tasks on a local Ray
    python experiments/sweep.py CONFIG --ray HOST:6379    # ... or on a Ray cluster

Points run into ``--out`` (default ``sweeps/<name>``): ``<out>/<point>/`` is the point's run
directory, ``<out>/<point>.log`` its console output and ``<out>/sweep.json`` the statuses.
Invoking it again skips the finished points and resumes the others from their checkpoints.
Ray is an optional extra: ``pip install -e '.[ray]'``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import NoReturn

from jaxvis.training.config import parse_set_override
from jaxvis.training.sweep import load_sweep, point_status, run_sweep

OVERRIDES = ("seeds", "envs_per_seed", "workers", "seasons", "season_steps", "eval_episodes")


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
    parser.add_argument("--ray", metavar="ADDRESS", help="run points as Ray tasks ('local')")
    parser.add_argument("--list", action="store_true", help="print the points and exit")
    return parser


def overrides_of(args: argparse.Namespace) -> dict:
    """The sweep-wide option overrides the command line gives."""
    options = {name: getattr(args, name) for name in OVERRIDES if getattr(args, name) is not None}
    pairs = {}
    for text in args.set:
        # run.py's parser: it checks the key path and reads the value as YAML.
        value = parse_set_override(text)
        key = text.partition("=")[0].strip()
        for part in key.split("."):
            value = value[part]
        pairs[key] = value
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
        out = args.out or Path("sweeps") / sweep.name
        if args.list:
            for point in sweep.points:
                print(f"{point.name}: {point_status(point, out / point.name)} {point.options}")
            return 0
        return run_sweep(sweep, out, args.ray)
    except ValueError as error:
        print(f"sweep.py: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
