"""Claims and verdicts: a claims file (an ordered pair of methods per claim, e.g. the shipped
``jaxvis/report/claims/kuka.yaml``) read and validated, each claim's sides matched to the
methods, its difference tested on each metric, Holm-adjusted in one family, and its verdict.
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path
from typing import NamedTuple

import numpy as np
import yaml

from jaxvis.report import intervals, significance
from jaxvis.report.runs import Method, default_label
from jaxvis.report.scores import CONFIDENCE, check_metric, metric_scores
from jaxvis.training.config import ENV_ALIASES

POWER = 0.8
SEEDS_LIMIT = 1000  # seeds a side for the paper's gap beyond this read "> 1000"
ALPHA = 0.05  # a claim's Holm-adjusted p-value must be below it
TOST_CONFIDENCE = 1.0 - 2.0 * ALPHA  # the Welch interval a TOST at ALPHA inverts: 90 %
CLAIM_KEYS = ("claim", "env", "better", "worse", "source")
GAP_KEY = "reported_gap"  # optional: the paper's better - worse, the TOST's margin
SPEC_KEYS = ("metric", "secondary", "claims")
SHIPPED_SUFFIX = ".yaml"


class Claim(NamedTuple):
    text: str
    env: str
    better: tuple[str, ...]  # accepted method labels
    worse: tuple[str, ...]
    source: str
    gap: float | None  # the paper's reported better - worse (> 0), None when it gives none


class ClaimsSpec(NamedTuple):
    metric: str
    secondary: str | None
    claims: list[Claim]


class Comparison(NamedTuple):
    """``better - worse`` on one metric: per-seed scores ``[n_x]``, ``[n_y]`` and the tests."""

    x: np.ndarray
    y: np.ndarray
    difference: float
    interval: intervals.Interval
    p_value: float
    improvement: float
    improvement_ci: tuple[float, float]
    mdd: float
    gap: float | None  # the TOST margin: the paper's reported better - worse
    tost_p: float  # nan without a gap
    bound: float  # X: the largest |bound| of the TOST's 90 % Welch interval
    seeds_for_gap: int | None  # seeds a side to detect the paper's gap (None: none, or > limit)


Result = Comparison | str  # a comparison, or why there is none ('no data', 'ambiguous ...')


class ClaimResults(NamedTuple):
    """Every claim's results per metric (``[claims][metrics]``) and, for the comparisons in
    that order, their Holm-adjusted ``(difference p, TOST p)``."""

    metrics: list[str]
    results: list[list[Result]]
    adjusted: list[tuple[float, float]]
    tests: int  # the tests in the Holm family


def pooled_sd(x: np.ndarray, y: np.ndarray) -> float:
    """The pooled seed standard deviation of ``x`` ``[n_x]`` and ``y`` ``[n_y]`` (each >= 2)."""
    squares = (x.size - 1) * x.var(ddof=1) + (y.size - 1) * y.var(ddof=1)
    return float(np.sqrt(squares / (x.size + y.size - 2)))


def compare(x: np.ndarray, y: np.ndarray, reps: int, gap: float | None) -> Comparison:
    """Tests of ``mean(x) - mean(y)`` for per-seed scores ``x`` ``[n_x]``, ``y`` ``[n_y]``:
    the difference test, and with the paper's ``gap`` the TOST at that margin and the seeds a
    side that detect a true difference of ``gap`` at the pooled seed SD."""
    difference, diff_interval = significance.difference_interval(x, y, CONFIDENCE)
    improvement = intervals.probability_of_improvement(x[:, None], y[:, None])
    improvement_ci = intervals.probability_of_improvement_ci(
        x[:, None], y[:, None], reps, CONFIDENCE
    )
    sd = pooled_sd(x, y)
    mdd = significance.minimum_detectable_difference(sd, x.size, y.size, CONFIDENCE, POWER)
    low, high, _ = significance.difference_interval(x, y, TOST_CONFIDENCE)[1]
    tost_p, needed = np.nan, None
    if gap is not None:
        tost_p = significance.tost_p_value(x, y, gap)
        needed = significance.seeds_to_detect(gap, sd, CONFIDENCE, POWER, SEEDS_LIMIT)
    return Comparison(x, y, difference, diff_interval, significance.welch_p_value(x, y),
                      improvement, improvement_ci, mdd, gap, tost_p, max(abs(low), abs(high)),
                      needed)  # fmt: skip


def matching(methods: list[Method], env: str, labels: tuple[str, ...]) -> list[Method]:
    """The methods of ``env`` (an id or alias) whose label is in ``labels``, or, where no
    label is, whose default label is: a method named on the command line (``--labels``) is
    not also matched through its default label (``ppo original``'s is ``ppo``)."""
    env = ENV_ALIASES.get(env, env)
    in_env = [method for method in methods if method.config.env == env]
    named = [method for method in in_env if method.label in labels]
    return named or [method for method in in_env if default_label(method.config) in labels]


def claim_sides(claim: Claim, methods: list[Method]) -> tuple[list[Method], list[Method]]:
    """The methods that match the claim's better and worse labels on its env."""
    return matching(methods, claim.env, claim.better), matching(methods, claim.env, claim.worse)


def claim_comparison(claim: Claim, methods: list[Method], metric: str, reps: int) -> Result:
    """The comparison on ``metric``, or why there is none (``no data``, ``ambiguous ...``)."""
    sides = claim_sides(claim, methods)
    if any(len(side) > 1 for side in sides):
        labels = ", ".join(method.label for side in sides if len(side) > 1 for method in side)
        return f"ambiguous: {labels} all match; list one label per side"
    if not all(sides):
        return "no data"
    x, y = (metric_scores(side[0], metric) for side in sides)
    return compare(x, y, reps, claim.gap) if min(x.size, y.size) >= 2 else "no data"


def evaluate_claims(spec: ClaimsSpec, methods: list[Method], reps: int) -> ClaimResults:
    """Every claim of ``spec`` tested on ``methods`` on the primary and the secondary metric,
    with Holm over every test of the claims with data: the difference tests and the TOSTs of
    both metrics form one family, so its family-wise error holds for every verdict together."""
    metrics = [spec.metric] + ([spec.secondary] if spec.secondary else [])
    results = [[claim_comparison(c, methods, m, reps) for m in metrics] for c in spec.claims]
    tested = [result for row in results for result in row if not isinstance(result, str)]
    adjusted = significance.holm([c.p_value for c in tested] + [c.tost_p for c in tested])
    pairs = list(zip(adjusted[: len(tested)], adjusted[len(tested) :], strict=True))
    return ClaimResults(metrics, results, pairs, int(np.isfinite(adjusted).sum()))


def verdict(comparison: Comparison, p_difference: float, p_tost: float) -> str:
    """The Holm-adjusted tests' verdicts, joined: supported / contradicted (the difference
    test, by the difference's sign) and paper's gap excluded (the TOST, X its interval's
    largest |bound|); both can hold. Not resolved, with the 95 % upper bound, when neither
    rejects at ALPHA."""
    verdicts = []
    if p_difference < ALPHA:
        verdicts.append("supported" if comparison.difference > 0 else "contradicted")
    if p_tost < ALPHA:  # nan (no reported gap) never is
        verdicts.append(f"paper's gap excluded (< {comparison.bound:.3f})")
    if verdicts:
        return "; ".join(verdicts)
    return f"not resolved (better - worse < {comparison.interval.high:.3f} at 95 %)"


def label_list(value: object, where: str) -> tuple[str, ...]:
    """A claim side: one label or a non-empty list of labels."""
    labels = [value] if isinstance(value, str) else value
    if not isinstance(labels, list) or not labels or not all(isinstance(v, str) for v in labels):
        raise ValueError(f"{where} is {value!r}; allowed: a method label or a list of labels")
    return tuple(labels)


def parse_claim(entry: object, where: str) -> Claim:
    """One ``claims:`` entry, a mapping with CLAIM_KEYS and, optionally, GAP_KEY."""
    if not isinstance(entry, dict):
        raise ValueError(f"{where} is {entry!r}; allowed: a mapping with keys {CLAIM_KEYS}")
    for key in CLAIM_KEYS:
        if key not in entry:
            raise ValueError(f"{where} lacks the key {key!r} (needed: {', '.join(CLAIM_KEYS)})")
    allowed = (*CLAIM_KEYS, GAP_KEY)
    unknown = sorted(set(entry) - set(allowed))
    if unknown:
        raise ValueError(f"{where} has unknown keys {unknown}; allowed: {', '.join(allowed)}")
    better = label_list(entry["better"], f"{where}.better")
    worse = label_list(entry["worse"], f"{where}.worse")
    gap = reported_gap(entry.get(GAP_KEY), f"{where}.{GAP_KEY}")
    return Claim(str(entry["claim"]), str(entry["env"]), better, worse, str(entry["source"]), gap)


def reported_gap(value: object, where: str) -> float | None:
    """A claim's optional paper's gap: None, or a number > 0 (a TOST margin must be)."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0 < value < np.inf:
        raise ValueError(
            f"{where} is {value!r}; allowed: a number > 0, the paper's better - worse on the"
            " primary metric"
        )
    return float(value)


def shipped_claims() -> dict[str, Path]:
    """The claims files that ship with jaxvis, by name (file stem), in name order."""
    directory = Path(str(importlib.resources.files("jaxvis.report") / "claims"))
    return {path.stem: path for path in sorted(directory.glob(f"*{SHIPPED_SUFFIX}"))}


def claims_path(name_or_path: Path) -> Path:
    """An existing path as it is, else the shipped claims file of that name (``kuka``), else
    the path (whose reading then fails, naming it)."""
    path = Path(name_or_path)
    shipped = shipped_claims().get(path.name.removesuffix(SHIPPED_SUFFIX))
    return shipped if not path.exists() and path.parent == Path(".") and shipped else path


def _parse_spec(data: object) -> ClaimsSpec:
    if not isinstance(data, dict):
        raise ValueError(f"the file holds {type(data).__name__}; allowed: a mapping")
    for key in ("metric", "claims"):
        if key not in data:
            raise ValueError(f"the key {key!r} is missing")
    unknown = sorted(set(data) - set(SPEC_KEYS))
    if unknown:
        raise ValueError(f"unknown keys {unknown}; allowed: {', '.join(SPEC_KEYS)}")
    secondary = data.get("secondary")
    if not isinstance(data["claims"], list) or not data["claims"]:
        raise ValueError("'claims' must be a non-empty list")
    return ClaimsSpec(
        check_metric(data["metric"]),
        None if secondary is None else check_metric(secondary),
        [parse_claim(entry, f"claims[{i}]") for i, entry in enumerate(data["claims"])],
    )


def read_claims(path: Path) -> ClaimsSpec:
    """The claims file (a path or a shipped name, :func:`claims_path`): ``metric``, optional
    ``secondary``, a non-empty ``claims`` list.

    Raises:
        ValueError: unreadable YAML, a missing or unknown key or an unknown metric, naming it
            and the file.
    """
    try:
        return _parse_spec(yaml.safe_load(claims_path(path).read_text()))
    except (OSError, yaml.YAMLError, ValueError) as error:
        raise ValueError(f"--claims {str(path)!r}: {error}") from None
