"""Paper Table I: the closed-loop Monte Carlo metrics of every evaluated variant per terrain
class, with 95 % confidence intervals and the paper's values beside ours.

Laid out for reading: one table per terrain class, a row per variant, a column per metric
(docs/evaluation.md). :func:`headline_table` is the compact form (success and ACE checks of the main
variants, every class in one table).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from mlnav.report.document import Table
from mlnav.report.evaluations import PAPER_VARIANTS, VariantRun, fmt

# MLNav paper Table I (1,500 terrains): metric -> terrain class -> variant -> value.
# Only the cells the paper prints; overthink rate is given for complex terrain alone.
PAPER_TABLE_I: dict[str, dict[str, dict[str, float]]] = {
    "success_rate_pct": {
        "benign": dict(
            zip(PAPER_VARIANTS[:7], (100.0, 99.5, 99.4, 99.9, 99.9, 98.5, 99.7), strict=True)
        ),
        "complex": dict(
            zip(PAPER_VARIANTS[:7], (69.9, 72.5, 69.0, 69.3, 73.9, 59.9, 78.8), strict=True)
        ),
    },
    "ace_checks_per_cycle": {
        "benign": dict(zip(PAPER_VARIANTS[:7], (275, 262, 74, 39, 58, 78, 70), strict=True)),
        "complex": dict(zip(PAPER_VARIANTS[:7], (377, 283, 216, 90, 142, 164, 317), strict=True)),
    },
    "overthink_rate_pct": {
        "complex": dict(
            zip(PAPER_VARIANTS[:7], (20.0, 7.1, 19.0, 6.5, 10.3, 15.6, 12.6), strict=True)
        ),
    },
}

# Table I columns: the paper's four metrics, then the project's additions (docs/evaluation.md).
TABLE_ROWS = (
    ("success_rate_pct", "Success rate (%)"),
    ("path_inefficiency_pct", "Path inefficiency (%)"),
    ("ace_checks_per_cycle", "ACE checks per cycle"),
    ("overthink_rate_pct", "Overthink rate (%)"),
    ("paths_evaluated_per_cycle", "Paths evaluated per cycle"),
    ("first_pass_rank_mean", "First passing path rank"),
    ("planning_ms_per_cycle", "Planning time per cycle (ms, median)"),
    ("safety_violations", "Safety violations"),
)
METRIC_LABELS = dict(TABLE_ROWS)
# The README's compact Table I: the paper's main comparison and the oracle it is bounded by.
HEADLINE_VARIANTS = (
    "baseline",
    "mlnav",
    "baseline_dagger",
    "mlnav_dagger",
    "mlnav_dagger_vlt",
    "oracle_dagger",
)
HEADLINE_METRICS = (
    ("success_rate_pct", "Success (%)"),
    ("ace_checks_per_cycle", "ACE checks/cycle"),
)
TABLE_NOTE = (
    "Each cell: mean [95 % confidence interval] of our trials, the paper's value (MLNav "
    "paper Table I, 1,500 terrains) in parentheses where it prints one. Intervals: Wilson's "
    "score interval for the success rate, a bootstrap over terrains for the others. Path "
    "inefficiency counts successful trials only; the overthink rate is the share of planning "
    "cycles with more than 275 ACE checks."
)


def paper_value(metric: str, terrain_class: str, variant: str) -> float | None:
    return PAPER_TABLE_I.get(metric, {}).get(terrain_class, {}).get(variant)


def table_cell(run: VariantRun, terrain_class: str, metric: str) -> str:
    """Cell text: "mean [lo, hi]" (95 % CI), the paper's value in parentheses where it has one."""
    paper = paper_value(metric, terrain_class, run.name)
    if metric == "safety_violations":
        v = run.metric(terrain_class, metric)
        text = "–" if math.isnan(v) else f"{int(v)}"
    else:
        mean = run.metric(terrain_class, metric)
        lo, hi = run.interval(terrain_class, metric)
        text = fmt(mean) if math.isnan(lo) else f"{fmt(mean)} [{fmt(lo)}, {fmt(hi)}]"
    return text if paper is None else f"{text} ({paper:g})"


def class_table(
    runs: Sequence[VariantRun],
    terrain_class: str,
    metrics: Sequence[tuple[str, str]] = TABLE_ROWS,
) -> Table:
    """Table I on one terrain class: a row per variant, a column per (metric, label)."""
    header = ["Variant", *(label for _, label in metrics)]
    rows = [[r.title, *(table_cell(r, terrain_class, m) for m, _ in metrics)] for r in runs]
    return Table(header, rows, ["l"] + ["r"] * len(metrics))


def table_one(runs: Sequence[VariantRun], classes: Sequence[str]) -> list[tuple[str, Table]]:
    """Paper Table I: (terrain class, its table) for every class."""
    return [(c, class_table(runs, c)) for c in classes]


def headline_cell(run: VariantRun, terrain_class: str, metric: str) -> str:
    paper = paper_value(metric, terrain_class, run.name)
    text = fmt(run.metric(terrain_class, metric))
    return text if paper is None else f"{text} ({paper:g})"


def headline_table(runs: Sequence[VariantRun], classes: Sequence[str]) -> Table:
    """Compact Table I: success rate and ACE checks per cycle of the main variants (the others
    when none of them was evaluated), a column per metric and class; means, the paper's
    values in parentheses."""
    main = [r for r in runs if r.name in HEADLINE_VARIANTS] or list(runs)
    header = ["Variant"] + [f"{label} {c}" for _, label in HEADLINE_METRICS for c in classes]
    rows = [
        [r.title, *(headline_cell(r, c, m) for m, _ in HEADLINE_METRICS for c in classes)]
        for r in main
    ]
    return Table(header, rows, ["l"] + ["r"] * (len(header) - 1))
