"""The project's targets, measured on the evaluated variants: MLNav† against Baseline,
Baseline† and Oracle† per terrain class, and the safety violations of every run.

- ACE checks of MLNav† / Baseline ≤ 0.1 on complex terrain (other classes: shown only);
- ACE checks of MLNav† / Baseline† ≤ 0.25 on complex terrain (other classes: shown only);
- success rate of MLNav† ≥ Baseline's;
- ACE checks of MLNav† / Oracle† ≤ 1.1 on benign terrain, ≤ 1.25 elsewhere;
- safety violations summed over every variant and class = 0.

Under each ratio to Baseline or Baseline†, the same ratio of Oracle† is shown, not judged: the
perfect heuristic's figure in this planner, the one a learned heuristic approaches.

The same rows for MLNav†-FF (fail-first ACE order) against Baseline and Oracle†-FF follow
when MLNav†-FF was evaluated. A target whose variants were not evaluated (or whose numbers
are NaN) is "n/a". Both sides of a ratio are pooled over the same trials (same terrains,
starts and goals: the Monte Carlo seeds are the eval section's, not the planner's), and its
95 % interval is a paired bootstrap over terrains (:func:`mlnav.report.evaluations.paired_checks`).

On the real-terrain suite (Table III, its windows pooled as class ``real``,
:func:`real_terrain_targets`): ACE checks of MLNav† / Baseline ≤ 0.2, success rate of MLNav†
≥ Baseline's, no safety violation in any variant.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from mlnav.report.document import Table
from mlnav.report.evaluations import (
    VARIANT_LABELS,
    VariantRun,
    fmt,
    fmt_ratio,
    paired_checks,
    ratio_influence,
)

SUCCESS = "success_rate_pct"
REAL = "real"  # the real-terrain suite's windows pooled
REAL_CHECKS_LIMIT = 0.2  # MLNav† / Baseline ACE checks per cycle on real terrain, pooled
BASELINE_LIMIT = 0.1  # MLNav† / Baseline ACE checks on complex terrain
BASELINE_DAGGER_LIMIT = 0.25  # MLNav† / Baseline† ACE checks on complex terrain
ORACLE_LIMITS = {"benign": 1.1}  # MLNav† / Oracle† ACE checks, per class
ORACLE_LIMIT = 1.25  # ... on every other class
COMPLEX_ONLY = " on complex only"  # a goal's suffix on the classes it is shown, not judged, on


@dataclass(frozen=True)
class Target:
    """One of the project's targets, measured: ``status`` is PASS, MISS, n/a or info."""

    name: str
    terrain_class: str
    measured: str
    goal: str
    status: str
    variants: tuple[str, ...] = ()  # the variants compared (measured / reference), if any


Measure = Callable[[VariantRun, VariantRun, str], tuple[str, str]]


def _verdict(value: float, ok: bool) -> str:
    return "n/a" if not math.isfinite(value) else ("PASS" if ok else "MISS")


def checks_ratio_info(a: VariantRun, b: VariantRun, cls: str) -> tuple[str, str]:
    """(measured, "info") of ACE checks a / b, paired: a figure beside the targets."""
    p = paired_checks(a, b, cls)
    return fmt_ratio(p), "info" if math.isfinite(p["ratio"]) else "n/a"


def _complex_only(limit: float) -> Measure:
    """(measured, status) of ACE checks ml / other, paired trial by trial with its 95 %
    bootstrap interval: the target ``limit`` is for complex terrain; elsewhere it is shown
    only."""

    def measure(ml: VariantRun, other: VariantRun, cls: str) -> tuple[str, str]:
        if cls != "complex":
            return checks_ratio_info(ml, other, cls)
        p = paired_checks(ml, other, cls)
        return fmt_ratio(p), _verdict(p["ratio"], p["ratio"] <= limit)

    return measure


checks_vs_baseline = _complex_only(BASELINE_LIMIT)
checks_vs_baseline_dagger = _complex_only(BASELINE_DAGGER_LIMIT)


def checks_vs_baseline_real(ml: VariantRun, base: VariantRun, cls: str) -> tuple[str, str]:
    p = paired_checks(ml, base, cls)
    return fmt_ratio(p), _verdict(p["ratio"], p["ratio"] <= REAL_CHECKS_LIMIT)


def success_vs_baseline(ml: VariantRun, base: VariantRun, cls: str) -> tuple[str, str]:
    a, b = ml.metric(cls, SUCCESS), base.metric(cls, SUCCESS)
    return f"{fmt(a)} vs {fmt(b)}", _verdict(a - b, a >= b)


def _complex_goal(limit: float, cls: str) -> str:
    return f"≤ {limit:g}" + ("" if cls == "complex" else COMPLEX_ONLY)


def oracle_limit(cls: str) -> float:
    return ORACLE_LIMITS.get(cls, ORACLE_LIMIT)


def checks_vs_oracle(ml: VariantRun, oracle: VariantRun, cls: str) -> tuple[str, str]:
    p = paired_checks(ml, oracle, cls)
    return fmt_ratio(p, digits=2), _verdict(p["ratio"], p["ratio"] <= oracle_limit(cls))


def _measured(
    by: Mapping[str, VariantRun],
    name: str,
    cls: str,
    goal: str,
    needs: tuple[str, str],
    measure: Measure,
) -> Target:
    lacking = [n for n in needs if n not in by]
    if lacking:
        return Target(name, cls, f"no {' or '.join(lacking)} run", goal, "n/a", needs)
    measured, status = measure(by[needs[0]], by[needs[1]], cls)
    return Target(name, cls, measured, goal, status, needs)


def pair_targets(
    by: Mapping[str, VariantRun], ml: str, oracle: str, classes: Sequence[str]
) -> list[Target]:
    """The four targets of the learned variant ``ml`` on every class: against Baseline
    (checks, success), Baseline† (checks) and ``oracle`` (checks). Under each ratio to a
    baseline, the same ratio of ``oracle`` (status "info"): the perfect heuristic's figure
    in this planner, the one a learned heuristic approaches."""
    ml_l, or_l = VARIANT_LABELS[ml], VARIANT_LABELS[oracle]
    out = []
    for cls in classes:
        for base, limit, measure in (
            ("baseline", BASELINE_LIMIT, checks_vs_baseline),
            ("baseline_dagger", BASELINE_DAGGER_LIMIT, checks_vs_baseline_dagger),
        ):
            base_l = VARIANT_LABELS[base]
            out += [
                _measured(
                    by,
                    f"ACE checks {ml_l} / {base_l}",
                    cls,
                    _complex_goal(limit, cls),
                    (ml, base),
                    measure,
                ),
                _measured(
                    by,
                    f"ACE checks {or_l} / {base_l}",
                    cls,
                    "shown: the perfect heuristic's",
                    (oracle, base),
                    checks_ratio_info,
                ),
            ]
        out += [
            _measured(
                by,
                f"Success rate {ml_l} vs Baseline (%)",
                cls,
                "≥ Baseline",
                (ml, "baseline"),
                success_vs_baseline,
            ),
            _measured(
                by,
                f"ACE checks {ml_l} / {or_l}",
                cls,
                f"≤ {oracle_limit(cls):g}",
                (ml, oracle),
                checks_vs_oracle,
            ),
        ]
    return out


def safety_target(
    runs: Sequence[VariantRun], classes: Sequence[str], terrain_class: str = "all"
) -> Target:
    """Safety violations of ``runs`` summed over ``classes``, shown as ``terrain_class``."""
    total = sum(int(np.nansum([r.metric(c, "safety_violations") for c in classes])) for r in runs)
    return Target(
        f"Safety violations, all {len(runs)} variants",
        terrain_class,
        str(total),
        "= 0",
        "PASS" if total == 0 else "MISS",
    )


def targets(runs: Sequence[VariantRun], classes: Sequence[str]) -> list[Target]:
    """Every target (module docstring) in order: MLNav†'s, MLNav†-FF's if evaluated, safety."""
    by = {r.name: r for r in runs}
    pairs = [("mlnav_dagger", "oracle_dagger")]
    if "mlnav_dagger_ff" in by:
        pairs.append(("mlnav_dagger_ff", "oracle_dagger_ff"))
    out = [t for ml, oracle in pairs for t in pair_targets(by, ml, oracle, classes)]
    return [*out, safety_target(runs, classes)]


def real_terrain_targets(runs: Sequence[VariantRun]) -> list[Target]:
    """Table III's targets on the real-terrain suite, pooled (class ``real``): MLNav†'s ACE
    checks per cycle ≤ 1/5 of Baseline's, its success rate ≥ Baseline's, and no safety
    violation in any variant."""
    by = {r.name: r for r in runs}
    needs = ("mlnav_dagger", "baseline")
    label = VARIANT_LABELS["mlnav_dagger"]
    return [
        _measured(
            by,
            f"ACE checks {label} / Baseline",
            REAL,
            f"≤ {REAL_CHECKS_LIMIT:g} (1/5)",
            needs,
            checks_vs_baseline_real,
        ),
        _measured(
            by,
            f"Success rate {label} vs Baseline (%)",
            REAL,
            "≥ Baseline",
            needs,
            success_vs_baseline,
        ),
        safety_target(runs, [REAL], REAL),
    ]


INFLUENCE_MIN = 0.05  # a drive is listed when leaving it out moves the ratio by this share
INFLUENCE_NOTE = (
    "The drives that carry the ACE-checks ratios of MLNav† to Oracle† (each class) and to "
    "Baseline (the real suite) most: each ratio pooled over the same trials as in the targets, "
    "and again without one drive; up to three drives per ratio whose absence moves it by 5 % "
    "or more. A ratio that one drive moves far (a dead end where every cycle checks thousands "
    "of poses) rests on that drive; more terrains narrow it."
)


def influence_pairs(
    runs: Sequence[VariantRun], classes: Sequence[str], real_runs: Sequence[VariantRun] = ()
) -> list[tuple[VariantRun, VariantRun, str]]:
    """The ratios :func:`influence_table` explains: MLNav† / Oracle† on each class, and on the
    real-terrain suite (pooled) MLNav† / Baseline, where those variants ran."""
    by, real = {r.name: r for r in runs}, {r.name: r for r in real_runs}
    out = []
    if "mlnav_dagger" in by and "oracle_dagger" in by:
        out += [(by["mlnav_dagger"], by["oracle_dagger"], c) for c in classes]
    if "mlnav_dagger" in real and "baseline" in real:
        out.append((real["mlnav_dagger"], real["baseline"], REAL))
    return out


def influence_table(
    pairs: Sequence[tuple[VariantRun, VariantRun, str]], n: int = 3
) -> Table | None:
    """A row per drive of :func:`mlnav.report.evaluations.ratio_influence` that moves its ratio
    by at least :data:`INFLUENCE_MIN`, at most ``n`` per ratio (one "none" row for a ratio no
    drive moves that far); None when no ratio has trials to pair."""

    def side(e: Mapping[str, float | str], s: str) -> str:
        return f"{fmt(float(e[f'{s}_checks']))} × {e[f'{s}_cycles']} ({e[f'{s}_outcome']})"

    rows = []
    for a, b, cls in pairs:
        top = ratio_influence(a, b, cls, n)
        if not top:
            continue
        whole = float(top[0]["ratio"])
        if not (math.isfinite(whole) and whole > 0):
            continue  # no ratio to explain (a side without checks)
        name = f"{a.label} / {b.label} = {whole:.2f}"
        moving = [
            e
            for e in top
            if not math.isfinite(e["without"]) or abs(e["without"] / whole - 1) >= INFLUENCE_MIN
        ]
        for e in moving:
            drive, without = str(e["trial_id"]), float(e["without"])
            left = f"{without:.2f}" if math.isfinite(without) else "undefined"
            rows.append([name, cls, drive, side(e, "a"), side(e, "b"), left])
        if not moving:
            rows.append([name, cls, f"none moves it by {INFLUENCE_MIN * 100:.0f} %", "", "", ""])
    if not rows:
        return None
    sides = ["A: checks/cycle × cycles", "B: checks/cycle × cycles"]
    header = ["Ratio", "Terrain", "Drive", *sides, "Ratio without it"]
    return Table(header, rows, ["l", "l", "l", "r", "r", "r"])


def targets_table(tg: Sequence[Target]) -> Table:
    """A row per target and class."""
    return Table(
        ["Target", "Terrain", "Measured", "Goal", "Status"],
        [[t.name, t.terrain_class, t.measured, t.goal, t.status] for t in tg],
        ["l", "l", "r", "l", "c"],
    )


def ratios_table(tg: Sequence[Target], classes: Sequence[str]) -> Table:
    """The per-class targets compactly: a row per target, a column per class, "measured
    **status**" in each cell (the pooled safety target is left to :func:`safety_line`)."""
    per_class = [t for t in tg if t.terrain_class != "all"]
    by = {(t.name, t.terrain_class): t for t in per_class}
    rows = []
    for name in dict.fromkeys(t.name for t in per_class):
        goals = {t.goal for t in per_class if t.name == name}
        # the goals judged per class (not "... on complex only"), in the classes' order
        judged = [(c, by[name, c].goal) for c in classes if (name, c) in by]
        judged = [(c, g) for c, g in judged if not g.endswith(COMPLEX_ONLY)]
        if len({g for _, g in judged}) > 1:
            goal = ", ".join(f"{g} {c}" for c, g in judged)
        elif len(judged) == 1 and len(goals) > 1:
            goal = f"{judged[0][1]} ({judged[0][0]})"
        else:
            goal = sorted({g for _, g in judged} or goals)[0]
        cells = [f"{by[name, c].measured} **{by[name, c].status}**" if (name, c) in by else ""
                 for c in classes]  # fmt: skip
        rows.append([name, goal, *cells])
    return Table(["Target", "Goal", *classes], rows, ["l", "l"] + ["r"] * len(classes))


def safety_line(tg: Sequence[Target]) -> str:
    """The pooled targets (safety violations over every run) as a sentence."""
    return "; ".join(
        f"{t.name}: {t.measured} (goal {t.goal}) **{t.status}**"
        for t in tg
        if t.terrain_class == "all"
    )
