"""The report's Markdown: the caption every table shares, the results table (a row per
method), the per-seed table (with diagnostics' trends) and the claims table (a row per claim
and metric, with its tests and verdict).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator

import numpy as np

from jaxvis.report.claims import (
    GAP_KEY,
    SEEDS_LIMIT,
    Claim,
    ClaimsSpec,
    Comparison,
    Result,
    claim_sides,
    evaluate_claims,
    verdict,
)
from jaxvis.report.intervals import T_BELOW_SEEDS
from jaxvis.report.metrics import CUMULATIVE, VALIDATION
from jaxvis.report.runs import Method
from jaxvis.report.scores import TRAIN, Reported, Summary, describe_metric, finite_mean

INTERVAL_NAMES = {
    "t": "95 % Student-t CI across seeds",
    "bootstrap": "95 % bootstrap-t CI across seeds",
    "none": "no interval (fewer than 2 seeds)",
}
INTERVAL_SHORT = {"t": "Student-t", "bootstrap": "bootstrap", "none": "none (n < 2)"}
CLAIM_COLUMNS = ["claim", "env", "better", "worse", "metric", "better - worse [95 % CI]",
                 "P(better > worse) [95 % CI]", "MDD (80 % power)", "paper's gap",
                 "seeds a side for the paper's gap", "Holm p (difference)", "Holm p (TOST)",
                 "verdict", "source"]  # fmt: skip


def distinct(values: Iterable[object]) -> str:
    """The distinct ``values`` in order, joined by `` / ``."""
    return " / ".join(str(value) for value in dict.fromkeys(values))


def validation_modes(methods: list[Method]) -> str:
    """The policy mode of ``val_score``: ``deterministic`` or ``sampled`` (a run's
    ``eval_mode``; ``both`` logs the deterministic one there), with the methods of each
    when they differ, e.g. ``deterministic (ppo, ipg) / sampled (ipg original)``."""
    modes: dict[str, list[str]] = {}
    for method in methods:
        mode = "sampled" if method.config.eval_mode == "sampled" else "deterministic"
        modes.setdefault(mode, []).append(method.label)
    if len(modes) == 1:
        return next(iter(modes))
    return " / ".join(f"{mode} ({', '.join(labels)})" for mode, labels in modes.items())


def interval_rule(methods: list[Method], summaries: list[Summary]) -> str:
    """The interval method in use, e.g. ``95 % Student-t CI across seeds``, with the methods
    of each when they differ."""
    names: dict[str, list[str]] = {}
    for method, summary in zip(methods, summaries, strict=True):
        names.setdefault(INTERVAL_NAMES[summary.interval.method], []).append(method.label)
    if len(names) == 1:
        return next(iter(names))
    return "; ".join(f"{name} ({', '.join(labels)})" for name, labels in names.items())


def caption(methods: list[Method], summaries: list[Summary]) -> str:
    """Env, seeds per method, season length, seasons, validation episodes, interval method."""
    counts = [len(method.seeds) for method in methods]
    seeds = (
        f"{counts[0]} seeds per method"
        if len(set(counts)) == 1
        else "seeds per method: " + ", ".join(f"{m.label} {len(m.seeds)}" for m in methods)
    )
    seasons = methods[0].curves[VALIDATION].shape[1]
    steps = distinct(method.config.season_steps for method in methods)
    episodes = distinct(method.config.eval_episodes for method in methods)
    return (
        f"{distinct(method.config.env for method in methods)}; {seeds}; {seasons} seasons of"
        f" {steps} env steps per seed; {episodes} {validation_modes(methods)} validation"
        f" episodes per seed"
        f" after each season; mean over seeds with {interval_rule(methods, summaries)}."
    )


def interval_cell(summary: Summary) -> str:
    """A summary's interval as ``[low, high]`` to 3 decimals, ``n/a`` for nan."""
    low, high, _ = summary.interval
    return "n/a" if np.isnan(low) else f"[{low:.3f}, {high:.3f}]"


def mean_cell(summary: Summary) -> str:
    """A summary's mean to 3 decimals, ``n/a`` for nan."""
    return "n/a" if np.isnan(summary.mean) else f"{summary.mean:.3f}"


def reported_cell(reported: Reported | None) -> str:
    """The paper's reported figure and its season, empty when there is none."""
    return "" if reported is None else f"{reported.value:.2f} (season {reported.season})"


def results_table(
    methods: list[Method],
    finals: dict[str, list[Summary]],
    val_metric: str,
    reported: dict[str, Reported],
) -> list[str]:
    """Markdown lines: per method n, seasons and both final scores (mean, 95 % interval), and
    the ``reported`` score when any is given."""
    seasons = methods[0].curves[VALIDATION].shape[1]
    extra = " reported |" if reported else ""
    lines = [
        f"Final validation = {describe_metric(val_metric, seasons)}; training cumulative ="
        f" {describe_metric(TRAIN, seasons)}, on Kuka the training success rate the paper"
        " reports. n = seeds pooled per method; interval = the 95 % interval of the mean"
        f" across seeds (Student-t below {T_BELOW_SEEDS} seeds, bootstrap-t"
        " from there on).",
        "",
        "| method | env | n | seasons | final val mean | final val 95 % interval"
        " | train cumulative mean | train cumulative 95 % interval | interval |" + extra,
        "|---|---|---|---|---|---|---|---|---|" + ("---|" if reported else ""),
    ]
    for i, method in enumerate(methods):
        val, train = finals[val_metric][i], finals[TRAIN][i]
        cells = [method.label, method.config.env, str(len(method.seeds)), str(seasons)]
        cells += [mean_cell(val), interval_cell(val), mean_cell(train), interval_cell(train)]
        cells.append(INTERVAL_SHORT[train.interval.method])
        if reported:
            cells.append(reported_cell(reported.get(method.label)))
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def diagnostic_text(value: float) -> str:
    """3 decimals below 10 (KL, entropy, rates), 1 from there on (seconds); nan as n/a."""
    if np.isnan(value):
        return "n/a"
    return f"{value:.3f}" if abs(value) < 10 else f"{value:.1f}"


def trend_cell(values: np.ndarray, last: int) -> str:
    """``[seasons]`` -> ``"a -> b"``: the mean over the first ``last`` seasons and over the
    last ``last``; blank without a value in either."""
    first, final = finite_mean(values[:last]), finite_mean(values[-last:])
    if np.isnan(first) and np.isnan(final):
        return ""
    return f"{diagnostic_text(first)} -> {diagnostic_text(final)}"


def seeds_table(methods: list[Method], diagnostics: tuple[str, ...], last: int) -> list[str]:
    """Markdown lines: a row per method and seed with its training cumulative (the last
    season's ``mean_season_score``), its final validation (the mean ``val_score`` of the last
    ``last`` seasons) and a ``trend_cell`` per ``diagnostics`` column."""
    lines = [
        f"Per seed: train cumulative = the last season's `{CUMULATIVE}`; final val = the mean"
        f" `{VALIDATION}` of the last {last} seasons; a diagnostic column reads `a -> b`: its"
        f" mean over the first {last} seasons -> over the last {last} (seasons without a value"
        " left out; blank: the run does not log it).",
        "",
        "| method | seed | train cumulative | final val |"
        + "".join(f" {column} |" for column in diagnostics),
        "|---|---|---|---|" + "---|" * len(diagnostics),
    ]
    for method in methods:
        for row, seed in enumerate(method.seeds):
            train = finite_mean(method.curves[CUMULATIVE][row, -1:])
            val = finite_mean(method.curves[VALIDATION][row, -last:])
            cells = [method.label, str(seed)]
            cells += ["n/a" if np.isnan(x) else f"{x:.3f}" for x in (train, val)]
            cells += [trend_cell(method.curves[column][row], last) for column in diagnostics]
            lines.append("| " + " | ".join(cells) + " |")
    return lines


def difference_cell(comparison: Comparison) -> str:
    """A difference with its interval, signed to 3 decimals."""
    low, high, _ = comparison.interval
    return f"{comparison.difference:+.3f} [{low:+.3f}, {high:+.3f}]"


def p_cell(p: float) -> str:
    """A p-value to 3 decimals, ``< 0.001`` below that, ``n/a`` for nan."""
    if np.isnan(p):
        return "n/a"
    return "< 0.001" if p < 0.001 else f"{p:.3f}"


def tested_cells(comparison: Comparison, p_difference: float, p_tost: float) -> list[str]:
    """The cells of a comparison, from its difference to its verdict (Holm-adjusted ``p``)."""
    low, high = comparison.improvement_ci
    if comparison.gap is None:
        gap = ["n/a", "n/a"]
    else:
        needed = comparison.seeds_for_gap
        gap = [f"{comparison.gap:+.3f}", f"> {SEEDS_LIMIT}" if needed is None else str(needed)]
    return [
        difference_cell(comparison),
        f"{comparison.improvement:.2f} [{low:.2f}, {high:.2f}]",
        f"{comparison.mdd:.3f}",
        *gap,
        p_cell(p_difference),
        p_cell(p_tost),
        verdict(comparison, p_difference, p_tost),
    ]


def side_cell(side: list[Method], scores: np.ndarray | None) -> str:
    """``label (n=N)`` of the matched method, ``(no run)``, or the labels of several."""
    if len(side) != 1:
        return "(no run)" if not side else " / ".join(method.label for method in side)
    return f"{side[0].label} (n={len(side[0].seeds) if scores is None else scores.size})"


def claims_header(spec: ClaimsSpec, seasons: int, reps: int, tests: int) -> list[str]:
    """Markdown lines: what the metrics, columns and verdicts mean, and the table's head."""
    metrics = f"Primary metric `{spec.metric}`: {describe_metric(spec.metric, seasons)}."
    if spec.secondary:
        metrics += (
            f" Secondary `{spec.secondary}`: {describe_metric(spec.secondary, seasons)}"
            " (registered in the claims file; tested as the primary is, in the same Holm"
            " family)."
        )
    return [
        metrics,
        "",
        "better - worse: the difference of the means over seeds with its 95 % Welch t interval"
        " (not adjusted for multiplicity); P(better > worse): the probability of improvement"
        f" with its 95 % stratified-bootstrap interval ({reps} resamples; descriptive,"
        " uncorrected); n: seeds per side; MDD: the minimum detectable difference of the"
        " two-sided 5 % test at 80 % power at these seeds, from the pooled seed SD; paper's"
        f" gap: the better - worse the paper reports (the claims file's `{GAP_KEY}`), the"
        " TOST's margin on every metric; seeds a side for the paper's gap: the fewest seeds"
        " per side whose MDD at the pooled seed SD is at most the paper's gap; Holm p"
        " (difference): the two-sided Welch test of better - worse = 0; Holm p (TOST): the two"
        " one-sided Welch tests of |better - worse| < the paper's gap; both Holm-adjusted"
        f" together, over the {tests} tests of this table. Verdict: *supported* /"
        " *contradicted* = Holm p (difference) < 0.05 and a positive / negative difference;"
        " *paper's gap excluded (< X)* = Holm p (TOST) < 0.05, X the largest absolute bound of"
        " the 90 % Welch interval (the one the TOST inverts, unadjusted), so |better - worse| <"
        " X; both can hold; *not resolved (better - worse < X at 95 %)* = neither, X the 95 %"
        " interval's upper bound; *no data* = a side has no run or fewer than 2 seeds.",
        "",
        "| " + " | ".join(CLAIM_COLUMNS) + " |",
        "|" + "---|" * len(CLAIM_COLUMNS),
    ]


def claim_rows(
    claim: Claim,
    methods: list[Method],
    metrics: list[str],
    results: list[Result],
    adjusted: Iterator[tuple[float, float]],
) -> list[str]:
    """Markdown lines of one claim: a row per metric of ``results`` (its comparisons), one
    when no metric has data; ``adjusted`` yields each comparison's Holm p-values in turn."""
    better, worse = claim_sides(claim, methods)
    if all(isinstance(result, str) for result in results):
        metrics, results = [" / ".join(metrics)], results[:1]
    lines = []
    for metric, result in zip(metrics, results, strict=True):
        x, y = (None, None) if isinstance(result, str) else (result.x, result.y)
        cells = [claim.text, claim.env, side_cell(better, x), side_cell(worse, y), metric]
        if isinstance(result, str):
            cells += ["n/a"] * 7 + [result]
        else:
            cells += tested_cells(result, *next(adjusted))
        lines.append("| " + " | ".join([*cells, claim.source]) + " |")
    return lines


def claims_table(spec: ClaimsSpec, methods: list[Method], reps: int) -> list[str]:
    """Markdown lines: every claim of ``spec`` tested on ``methods`` on the primary and the
    secondary metric (:func:`~jaxvis.report.claims.evaluate_claims`), Holm over every test of
    the claims with data."""
    tested = evaluate_claims(spec, methods, reps)
    seasons = methods[0].curves[VALIDATION].shape[1]
    lines = claims_header(spec, seasons, reps, tested.tests)
    pairs = iter(tested.adjusted)
    for claim, row in zip(spec.claims, tested.results, strict=True):
        lines += claim_rows(claim, methods, tested.metrics, row, pairs)
    return lines
