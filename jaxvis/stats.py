"""Multi-seed statistics moved to :mod:`jaxvis.report.intervals` (estimates and their
intervals) and :mod:`jaxvis.report.significance` (tests of differences, Holm); these names
stay importable from here."""

from jaxvis.report.intervals import (
    T_BELOW_SEEDS,
    Interval,
    Statistic,
    binomial_interval,
    bootstrap_ci,
    iqm,
    mean_interval,
    probability_of_improvement,
    probability_of_improvement_ci,
    season_band,
    stratified_bootstrap_ci,
)
from jaxvis.report.significance import (
    difference_interval,
    holm,
    minimum_detectable_difference,
    seeds_to_detect,
    tost_p_value,
    welch_p_value,
)

__all__ = [
    "T_BELOW_SEEDS",
    "Interval",
    "Statistic",
    "binomial_interval",
    "bootstrap_ci",
    "difference_interval",
    "holm",
    "iqm",
    "mean_interval",
    "minimum_detectable_difference",
    "probability_of_improvement",
    "probability_of_improvement_ci",
    "season_band",
    "seeds_to_detect",
    "stratified_bootstrap_ci",
    "tost_p_value",
    "welch_p_value",
]
