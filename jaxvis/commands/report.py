"""``jaxvis report``: paper-style figures, a results table and tests of the paper's claims for
run directories (the library is :mod:`jaxvis.report`).

    jaxvis report RUN_DIR... --out plots/ [--labels A,B,...] [--last 5] \\
        [--metric mean_season_score] [--chance RANDOM_RUN_DIR] [--claims kuka] \\
        [--reps 2000] [--reported LABEL=VALUE@SEASON ...] [--diagnostics COLUMN,COLUMN,...]

Run directories whose configs have equal ``method_key`` s (they differ only in ``seed``,
``seeds``, ``seasons``, ``workers``, ``checkpoint_every`` or ``seed_path``) are pooled into one
method: their seeds are concatenated as global seeds ``config.seed + local seed index``, and two
pooled directories holding the same global seed are refused. When the runs compared have
different season counts, a warning goes to stderr and every run is cut to the smallest (the
common prefix). ``--labels`` names the methods, one label each, in first-appearance order.

Writes into ``--out``:

- ``curves.png``: the training panel (``--metric``, by default the cumulative mean season score
  ``mean_season_score``, the paper's quantity) and the validation panel (``val_score``) against
  env steps per seed, one line per method (the mean over seeds) with its 95 % band, on one
  shared y-axis: "success rate" on the success envs (Kuka, ImageReach), else "return". The
  training band is the interval across seeds; on the success envs the validation band is the
  95 % Wilson interval of the season's episodes of all seeds pooled (binomial at that count:
  one seed's few validation episodes a season make the curve descriptive), else the interval
  across seeds; the panel titles say which. Runs of
  algo ``random`` or ``zero`` and the ``--chance`` runs are dashed grey horizontal lines at their
  chance level, their score over all their episodes, training and validation pooled (on the
  score panels only: not on a ``--metric`` that is no score).
- ``final.png``: per method the two final scores, point and 95 % interval: the last season's
  ``mean_season_score`` (training) and the mean ``val_score`` of the last ``--last`` seasons.
- ``table.md`` (printed too): a caption (env, seeds per method, season length, seasons,
  validation episodes, interval method), then per method n, seasons and both final scores as
  mean and 95 % interval.
- ``seeds.md`` (printed too): the same caption, then a row per method and seed: its training
  cumulative and final validation score and, for each ``--diagnostics`` column of
  ``metrics.csv`` (e.g. ``actor/entropy,actor/approx_kl,her/relabel_reward_rate``), the
  column's mean over the first ``--last`` seasons and over the last ``--last`` seasons,
  ``first -> last`` (a season without a value is left out; a blank cell: that run does not
  log the column). Differences between seeds of a method, and how each seed's update
  changed as it learned, read from this table.
- ``claims.md`` (with ``--claims FILE``, printed too; FILE a path or a shipped file's name,
  ``kuka`` or ``probe_mechanism``): for each claim of the file (an ordered pair of methods) and
  each of its metrics (the primary and the secondary) the difference of means ``better - worse``
  with its 95 % Welch interval, P(better > worse) with a stratified-bootstrap interval, the seeds
  per side, the minimum detectable difference at 80 % power at those seeds, the paper's gap (the
  claim's ``reported_gap``) and the seeds a side that would detect it at the pooled seed SD, the
  Welch p-value of no difference and the TOST p-value of ``|better - worse| < gap``, all
  Holm-adjusted in one family over the claims with data, and a verdict: *supported* /
  *contradicted* (difference Holm p < 0.05 and a positive / negative difference), *paper's gap
  excluded (< X)* (TOST Holm p < 0.05; X: the 90 % Welch interval's largest |bound|; it can join
  either of the two before), *not resolved (better - worse < X at 95 %)* (neither; X: the 95 %
  interval's upper bound) or *no data* (a side without a run or with < 2 seeds).

``--reported LABEL=VALUE@SEASON`` (repeatable) sets a figure a paper reported for a method
beside its runs, on the training metric: a hollow marker in the method's colour at that
season's end in ``curves.png``'s training panel and on its row of ``final.png``, and a
"reported" column in ``table.md``. The paper's Kuka numbers, for example, are cumulative
training success at season 35: ``--reported ipg=0.49@35``.

Interval rule (``jaxvis.report.intervals.mean_interval``): below ``T_BELOW_SEEDS`` (10) seeds a 95 %
Student-t interval of the mean across seeds, from 10 seeds on a 95 % bootstrap-t (studentized
bootstrap) interval; the curves' bands apply it per season to the seeds with a score in that
season. The probability of improvement is reported only per claim, beside its corrected test.
Needs the ``plot`` extra (matplotlib).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from jaxvis.report.claims import read_claims, shipped_claims
from jaxvis.report.figures import plot_curves, plot_final
from jaxvis.report.metrics import CUMULATIVE, EPISODES, SEASON, VALIDATION
from jaxvis.report.runs import Method, load_methods
from jaxvis.report.scores import TRAIN, metric_scores, read_reported, summarize
from jaxvis.report.tables import caption, claims_table, results_table, seeds_table

PROG = "jaxvis report"
DESCRIPTION = "Paper-style figures, a results table and tests of the paper's claims."
COLUMNS = (CUMULATIVE, VALIDATION, SEASON, EPISODES)  # read from every run, beside --metric


def make_parser() -> argparse.ArgumentParser:
    """The ``jaxvis report`` argument parser."""
    parser = argparse.ArgumentParser(prog=PROG, description=DESCRIPTION)
    parser.add_argument(
        "runs", nargs="+", type=Path, help="run directories, or sweep points (their seed blocks)"
    )
    parser.add_argument("--out", type=Path, default=Path("plots"), help="output directory")
    parser.add_argument("--labels", help="comma-separated labels, one per method (pooled)")
    parser.add_argument("--last", type=int, default=5, help="seasons in the final validation")
    parser.add_argument(
        "--metric",
        default=CUMULATIVE,
        help="metrics.csv column of the training panel (default: mean_season_score)",
    )
    parser.add_argument(
        "--chance",
        type=Path,
        action="append",
        default=[],
        help="a run drawn as a chance line (repeatable)",
    )
    parser.add_argument(
        "--claims",
        type=Path,
        help=f"claims YAML file, or a shipped one's name ({', '.join(shipped_claims())}):"
        " writes claims.md",
    )
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap resamples")
    parser.add_argument(
        "--reported",
        action="append",
        default=[],
        metavar="LABEL=VALUE@SEASON",
        help="a paper's score of a method at a season's end, e.g. ipg=0.49@35 (repeatable)",
    )
    parser.add_argument(
        "--diagnostics",
        default="",
        metavar="COLUMN,...",
        help="metrics.csv columns whose first and last seasons seeds.md gives per seed",
    )
    return parser


def parse_args(argv: list[str] | None) -> tuple[argparse.Namespace, list[Method], list[Method]]:
    """The options, the methods to report and the chance methods (exit 2 on bad input)."""
    """Parsed options, the methods and the ``--chance`` methods; bad input exits 2."""
    parser = make_parser()
    args = parser.parse_args(argv)
    for name in ("last", "reps"):
        if getattr(args, name) < 1:
            parser.error(f"--{name}={getattr(args, name)} is not allowed; allowed: int >= 1")
    columns = (args.metric, *COLUMNS)
    labels = args.labels.split(",") if args.labels else None
    args.diagnostics = tuple(args.diagnostics.split(",")) if args.diagnostics else ()
    if "" in args.diagnostics:
        parser.error(f"--diagnostics={','.join(args.diagnostics)} is not allowed; allowed:"
                     " comma-separated metrics.csv columns without empty names")  # fmt: skip
    try:
        args.claims = read_claims(args.claims) if args.claims else None
        methods = load_methods(args.runs, columns, labels, "runs", args.diagnostics)
        chance = load_methods(args.chance, columns, None, "--chance runs")
        args.reported = read_reported(args.reported, methods)
    except ValueError as error:
        parser.error(str(error))
    return args, methods, chance


def write_and_print(path: Path, lines: list[str]) -> None:
    """Writes ``lines`` to ``path`` and prints them."""
    text = "\n".join(lines) + "\n"
    path.write_text(text)
    print(text)


def main(argv: list[str] | None = None) -> int:
    """``jaxvis report RUN_DIR...``: tables, claims and figures; the exit status."""
    args, methods, chance = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    val_metric = f"val_last{args.last}"
    finals = {
        metric: [summarize(metric_scores(method, metric), args.reps) for method in methods]
        for metric in (TRAIN, val_metric)
    }
    text = caption(methods, finals[TRAIN])
    chance += [method for method in methods if method.chance]  # positional random/zero runs
    curves, final = args.out / "curves.png", args.out / "final.png"
    plot_curves(methods, chance, args.metric, text, curves, args.reps, args.reported)
    plot_final(methods, chance, finals, val_metric, text, final, args.reported)
    written = ["curves.png", "final.png", "table.md", "seeds.md"]
    write_and_print(
        args.out / "table.md",
        ["# Results", "", text, ""] + results_table(methods, finals, val_metric, args.reported),
    )
    per_seed = seeds_table(methods, args.diagnostics, args.last)
    write_and_print(args.out / "seeds.md", ["# Per seed", "", text, ""] + per_seed)
    if args.claims:
        lines = ["# Claims", "", text, ""] + claims_table(args.claims, methods, args.reps)
        write_and_print(args.out / "claims.md", lines)
        written.append("claims.md")
    print(f"wrote {', '.join(str(args.out / name) for name in written)}")
    return 0
