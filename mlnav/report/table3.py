"""Paper Table III: the planner variants on real Mars terrain, the windows of the real-terrain
suite (``conf/terrain/real.yaml``, ``pipelines.evaluate terrain=real``), a held-out test of
synthetic-to-real transfer.

One table per window (class ``dem:<name>``) and one of the windows pooled (class ``real``),
a row per variant, the cells as Table I writes them (:func:`mlnav.report.table1.class_table`);
the paper's Table III (Perseverance's drives of Sols 122 and 178) beside them, and Table
III's targets (:func:`mlnav.report.targets.real_terrain_targets`).

The runs are ``<real_eval_dir>/<variant>/aggregate.json``. Table III is "not run" when that
folder holds none, or when every window was skipped (``eval.skip_missing_terrain``: the
window's DEM file is absent); :attr:`RealTerrain.not_run` says why.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mlnav.report.document import Table
from mlnav.report.evaluations import (
    VARIANT_LABELS,
    VariantRun,
    fmt,
    fmt_ratio,
    load_runs,
    paired_checks,
    run_classes,
)
from mlnav.report.table1 import METRIC_LABELS, class_table
from mlnav.report.targets import REAL, Target, real_terrain_targets

# The paper's Table III variants, then the oracle it is bounded by.
TABLE3_VARIANTS = ("baseline", "baseline_dagger", "mlnav_dagger", "oracle_dagger")
TABLE3_METRICS = tuple(
    (m, METRIC_LABELS[m])
    for m in (
        "success_rate_pct",
        "ace_checks_per_cycle",
        "path_inefficiency_pct",
        "overthink_rate_pct",
        "safety_violations",
    )
)
# MLNav paper Table III, real Perseverance terrain: drive -> variant -> metric -> value.
PAPER_TABLE_III: dict[str, dict[str, dict[str, float]]] = {
    "Sol 122": {
        "baseline": {
            "path_inefficiency_pct": 3.1,
            "ace_checks_per_cycle": 284,
            "overthink_rate_pct": 8.3,
        },
        "mlnav": {
            "path_inefficiency_pct": 2.0,
            "ace_checks_per_cycle": 42.7,
            "overthink_rate_pct": 4.2,
        },
    },
    "Sol 178": {
        "baseline": {
            "path_inefficiency_pct": 0.13,
            "ace_checks_per_cycle": 271,
            "overthink_rate_pct": 5.6,
        },
        "mlnav": {
            "path_inefficiency_pct": 0.66,
            "ace_checks_per_cycle": 28.3,
            "overthink_rate_pct": 0.0,
        },
    },
}
PAPER_METRICS = ("path_inefficiency_pct", "ace_checks_per_cycle", "overthink_rate_pct")
TABLE_NOTE = (
    "Windows of the Gale crater HiRISE DEM (1 m, resampled to the simulator's 5 cm and "
    "overlaid with Golombek rocks), never used for training or tuning. Each cell: mean "
    "[95 % confidence interval] of our trials, as in Table I. The paper's Table III is of "
    "Perseverance's own terrain (the drives of Sols 122 and 178), not of these windows: "
    "compare the ratios, not the cells."
)
RUN_COMMAND = "`dvc repro evaluate_real_classic evaluate_real_learned`"


@dataclass
class RealTerrain:
    """Table III's inputs: the runs in ``eval_dir``, the classes they have results of (the
    windows, then ``real``), the windows skipped, and why the table was not run (None when
    it was)."""

    eval_dir: Path | None
    runs: list[VariantRun] = field(default_factory=list)
    classes: list[str] = field(default_factory=list)
    skipped: list[dict[str, Any]] = field(default_factory=list)
    not_run: str | None = None

    @property
    def windows(self) -> list[str]:
        return [c for c in self.classes if c != REAL]


def skipped_windows(runs: Sequence[VariantRun]) -> list[dict[str, Any]]:
    """The skip records of every run (``aggregate.json``'s ``skipped``), one per window."""
    out: dict[str, dict[str, Any]] = {}
    for r in runs:
        for record in r.aggregate.get("skipped") or []:
            out.setdefault(str(record["terrain_class"]), dict(record))
    return list(out.values())


def load_real(eval_dir: str | Path | None) -> RealTerrain:
    """The real-terrain runs of ``eval_dir``; an absent folder, one without runs or runs
    without any window are :attr:`RealTerrain.not_run` (with the reason), not errors."""
    if eval_dir is None:
        return RealTerrain(None, not_run="no real-terrain evaluation folder given")
    eval_dir = Path(eval_dir)
    if not any(eval_dir.glob("*/aggregate.json")):
        return RealTerrain(
            eval_dir, not_run=f"`{eval_dir}` holds no `<variant>/aggregate.json` ({RUN_COMMAND})"
        )
    runs = load_runs(eval_dir)
    classes = [c for c in run_classes(runs) if c == REAL or c.startswith("dem:")]
    skipped = skipped_windows(runs)
    why = None
    if not classes and skipped:
        reasons = sorted({s["reason"] for s in skipped})
        why = f"{'; '.join(reasons)} (every window of the suite)"
    elif not classes:
        why = f"`{eval_dir}` holds no real-terrain results (classes dem:<window> and real)"
    return RealTerrain(eval_dir, runs, classes, skipped, why)


def not_run_line(real: RealTerrain) -> str:
    return f"Table III (real terrain) was not run: {real.not_run}."


def skipped_line(real: RealTerrain) -> str | None:
    """The windows skipped while others ran, as a sentence; None when none was."""
    if real.not_run or not real.skipped:
        return None
    parts = "; ".join(f"{s['terrain_class']}: {s['reason']}" for s in real.skipped)
    return f"Windows not run: {parts}."


def window_tables(real: RealTerrain) -> list[tuple[str, Table]]:
    """(class, its table) of every window, then of the windows pooled (``real``)."""
    return [(c, class_table(real.runs, c, TABLE3_METRICS)) for c in real.classes]


def paper_table() -> Table:
    """The paper's Table III: a row per drive and variant, a column per metric it prints."""
    header = ["Drive", "Variant", *(METRIC_LABELS[m] for m in PAPER_METRICS)]
    rows = [
        [sol, VARIANT_LABELS[v], *(f"{values[m]:g}" for m in PAPER_METRICS)]
        for sol, by_variant in PAPER_TABLE_III.items()
        for v, values in by_variant.items()
    ]
    return Table(header, rows, ["l", "l"] + ["r"] * len(PAPER_METRICS))


def paper_checks_ratios() -> dict[str, float]:
    """The paper's MLNav / Baseline ACE checks per cycle of each drive."""
    return {
        sol: v["mlnav"]["ace_checks_per_cycle"] / v["baseline"]["ace_checks_per_cycle"]
        for sol, v in PAPER_TABLE_III.items()
    }


def checks_ratio_line(real: RealTerrain) -> str:
    """MLNav† / Baseline ACE checks per cycle pooled over the windows, with its paired 95 %
    bootstrap interval (pairs resampled within each window), beside the paper's."""
    by = {r.name: r for r in real.runs}
    paper = ", ".join(f"{sol} {q:.3f}" for sol, q in paper_checks_ratios().items())
    if "mlnav_dagger" in by and "baseline" in by:
        text = fmt_ratio(paired_checks(by["mlnav_dagger"], by["baseline"], REAL))
    else:
        text = "n/a (" + " and ".join(n for n in ("mlnav_dagger", "baseline") if n not in by)
        text += " not evaluated)"
    return (
        f"ACE checks per cycle, MLNav† / Baseline, the windows pooled: {text} "
        f"(paper, MLNav / Baseline: {paper})."
    )


def targets_of(real: RealTerrain) -> list[Target]:
    """Table III's targets; none when it was not run."""
    return [] if real.not_run else real_terrain_targets(real.runs)


def headline_line(real: RealTerrain) -> str:
    """Table III in one sentence for the README: pooled success and ACE checks of Baseline
    and MLNav†, or why it was not run."""
    if real.not_run:
        return not_run_line(real)
    by = {r.name: r for r in real.runs}
    cells = [
        f"{by[n].label} {fmt(by[n].metric(REAL, 'success_rate_pct'))} % success, "
        f"{fmt(by[n].metric(REAL, 'ace_checks_per_cycle'))} ACE checks/cycle"
        for n in ("baseline", "mlnav_dagger")
        if n in by
    ]
    trials = {int(r.metric(REAL, "trials")) for r in real.runs if r.name in by}
    n = f"{trials.pop()} trials" if len(trials) == 1 else "trials"
    return (
        f"Real terrain (Table III, {len(real.windows)} Gale DEM windows pooled, {n} each): "
        f"{'; '.join(cells) or 'no Baseline or MLNav† run'}."
    )
