"""The evaluated planner variants a report reads: ``<eval_dir>/<variant>/aggregate.json`` and
``trials.csv`` (written by :func:`mlnav.sim.montecarlo.evaluate`), their names as the paper
prints them, their order, and how their numbers are written."""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

# The paper's Table I columns, in its order, then the ablations the project adds.
PAPER_VARIANTS = (
    "baseline",
    "mlnav",
    "baseline_dagger",
    "mlnav_dagger",
    "mlnav_dagger_bt",
    "mlnav_dagger_dt",
    "mlnav_dagger_vlt",
    "oracle_dagger",
    "sobel_dagger",
    "mlnav_dagger_ff",
    "oracle_dagger_ff",
)
VARIANT_LABELS = {
    "baseline": "Baseline",
    "mlnav": "MLNav",
    "baseline_dagger": "Baseline†",
    "mlnav_dagger": "MLNav†",
    "mlnav_dagger_bt": "BT",
    "mlnav_dagger_dt": "DT",
    "mlnav_dagger_vlt": "VLT",
    "oracle_dagger": "Oracle†",
    "sobel_dagger": "Sobel†",
    "mlnav_dagger_ff": "MLNav†-FF",
    "oracle_dagger_ff": "Oracle†-FF",
}
CLASS_ORDER = ("benign", "complex")
CHECKS_METRIC = "ace_checks_per_cycle"
# Classes that pool a whole run: every class ("all"), the real suite's windows ("real").
POOLED_CLASSES = ("all", "real")


@dataclass
class VariantRun:
    """One variant's evaluation: ``<eval_dir>/<name>/aggregate.json`` and its trial rows."""

    name: str
    folder: Path
    aggregate: dict[str, Any]
    trials: list[dict[str, Any]]

    @property
    def label(self) -> str:
        return VARIANT_LABELS.get(self.name, self.name)

    @property
    def title(self) -> str:
        """The paper's name and the config's: "MLNav† (mlnav_dagger)"; the name alone for a
        variant the paper does not print."""
        return self.name if self.label == self.name else f"{self.label} ({self.name})"

    @property
    def config(self) -> dict[str, Any]:
        return self.aggregate.get("config") or {}

    def metric(self, terrain_class: str, metric: str) -> float:
        """Mean of ``metric`` on ``terrain_class`` ("all": every class pooled); NaN if absent."""
        return _num(self._block(terrain_class).get(metric))

    def interval(self, terrain_class: str, metric: str) -> tuple[float, float]:
        lo_hi = self._block(terrain_class).get(f"{metric}_ci") or (None, None)
        return _num(lo_hi[0]), _num(lo_hi[1])

    def trials_of(self, terrain_class: str) -> list[dict[str, Any]]:
        """The trial rows of ``terrain_class``; a pooled class ("all", the real suite's
        "real") has every row of the run."""
        if terrain_class in POOLED_CLASSES:
            return list(self.trials)
        return [t for t in self.trials if str(t.get("terrain_class")) == terrain_class]

    def _block(self, terrain_class: str) -> Mapping[str, Any]:
        if terrain_class == "all":
            return self.aggregate.get("all") or {}
        return (self.aggregate.get("by_class") or {}).get(terrain_class) or {}


def run_parallelism(run: Mapping[str, Any]) -> int | None:
    """Trials an evaluation ran at once: as its runner recorded it, else as the config set it
    (the local pool's workers or Ray's actors; None when the config leaves it to the
    cluster)."""
    if run.get("parallelism"):
        return int(run["parallelism"])
    runner = run.get("runner") or {}
    n = (
        runner.get("workers")
        if runner.get("kind", "local") == "local"
        else runner.get("num_actors")
    )
    return int(n) if n else None


def evaluation_wall_s(aggregate: Mapping[str, Any]) -> float:
    """Seconds an evaluation took: its run's wall time, or, for a run that resumed (its last
    call ran only some of the trials), its trials' times over the trials each ran beside
    (``sittings_wall_s``, recorded per trial), else over the trials the last call ran at once
    (:func:`run_parallelism`), assuming every sitting ran as many. NaN without a run record,
    or for a resumed run whose parallelism nothing records."""
    run = aggregate.get("run") or {}
    if not run:
        return math.nan
    trials = int(aggregate.get("trials", 0))
    if int(run.get("trials_run", trials)) < trials:
        sittings = _num(run.get("sittings_wall_s"))
        if math.isfinite(sittings):
            return sittings
        n = run_parallelism(run)
        return _num(run.get("trial_wall_s_sum")) / n if n else math.nan
    return _num(run.get("wall_s"))


def _num(v: Any) -> float:
    return float("nan") if v is None else float(v)


def variant_order(names: Iterable[str]) -> list[str]:
    """The paper's columns first, in its order, then any other run alphabetically."""
    names = set(names)
    return [n for n in PAPER_VARIANTS if n in names] + sorted(names - set(PAPER_VARIANTS))


def class_order(names: Iterable[str]) -> list[str]:
    """benign, complex, then the others (e.g. ``dem:<name>``) alphabetically."""
    names = set(names)
    return [c for c in CLASS_ORDER if c in names] + sorted(names - set(CLASS_ORDER))


def load_runs(eval_dir: str | Path) -> list[VariantRun]:
    """Every ``<eval_dir>/<variant>/`` holding an ``aggregate.json``, in :func:`variant_order`."""
    from mlnav.sim.montecarlo import read_trials_csv

    eval_dir = Path(eval_dir)
    fix = "run python -m pipelines.evaluate first (or set eval_dir=<folder of the runs>)"
    if not eval_dir.is_dir():
        raise ValueError(f"no evaluation folder {eval_dir}: {fix}")
    folders = {p.parent.name: p.parent for p in eval_dir.glob("*/aggregate.json")}
    if not folders:
        raise ValueError(f"{eval_dir} holds no <variant>/aggregate.json: {fix}")
    runs = []
    for name in variant_order(folders):
        folder = folders[name]
        csv = folder / "trials.csv"
        runs.append(
            VariantRun(
                name,
                folder,
                json.loads((folder / "aggregate.json").read_text()),
                read_trials_csv(csv) if csv.is_file() else [],
            )
        )
    return runs


def run_classes(runs: Sequence[VariantRun]) -> list[str]:
    return class_order(c for r in runs for c in (r.aggregate.get("by_class") or {}))


def paired_checks(a: VariantRun, b: VariantRun, terrain_class: str) -> dict[str, Any]:
    """ACE checks per cycle of ``a`` / ``b`` on the trials both drove in ``terrain_class``,
    with its paired 95 % bootstrap interval (:func:`mlnav.sim.metrics.paired_ratio`).

    The bootstrap resamples what the Monte Carlo draws at random: synthetic terrains (with
    their pairs), and on a real suite's fixed DEM windows their start/goal pairs, within each
    window. Runs without trial rows give the aggregates' ratio and no interval.
    """
    from mlnav.sim.metrics import bootstrap_unit, paired_ratio

    ta, tb = a.trials_of(terrain_class), b.trials_of(terrain_class)
    if ta and tb:
        real = terrain_class == "real" or terrain_class.startswith("dem:")
        unit = bootstrap_unit(fixed_terrain=real)
        return paired_ratio(ta, tb, unit=unit, strata="terrain_name" if real else None)
    va, vb = (
        a.metric(terrain_class, CHECKS_METRIC),
        b.metric(terrain_class, CHECKS_METRIC),
    )
    nan = float("nan")
    return {"ratio": ratio(va, vb), "ci": [nan, nan], "units": 0, "trials": 0, "a": va, "b": vb}


def ratio_influence(
    a: VariantRun, b: VariantRun, terrain_class: str, n: int = 3
) -> list[dict[str, Any]]:
    """The ``n`` drives that carry the ACE-checks ratio ``a`` / ``b`` on ``terrain_class`` most:
    the ratio pooled over the trials both drove, exactly as :func:`paired_checks` pools it,
    recomputed without each trial in turn, largest change first. One drive that moves a
    pooled ratio far (a dead end where every cycle checks thousands of poses) says more about
    that drive than about the heuristic.

    Each entry: ``trial_id``, both sides' checks per cycle (NaN where a side has none),
    cycles and outcome (``a_*``, ``b_*``), ``without`` (the ratio without the trial, NaN when
    nothing is left) and ``ratio`` (with every trial). Empty when fewer than two trials pair.
    """
    from mlnav.sim.metrics import paired_sums, pooled_ratio

    ids, a_by, parts = paired_sums(
        a.trials_of(terrain_class), b.trials_of(terrain_class), CHECKS_METRIC
    )
    if len(ids) < 2:
        return []
    b_by = {str(t["trial_id"]): t for t in b.trials_of(terrain_class)}
    ca, wa, cb, wb = sums = np.stack(parts)
    whole = float(pooled_ratio(sums.sum(axis=1)))
    # The pooled ratio without trial k, for every k at once (NaN where undefined).
    without = pooled_ratio(sums.sum(axis=1, keepdims=True) - sums)
    out = []
    for k, i in enumerate(ids):
        out.append(
            {
                "trial_id": i,
                "a_checks": _per(ca[k], wa[k]),
                "a_cycles": int(wa[k]),
                "a_outcome": str(a_by[i].get("outcome", "")),
                "b_checks": _per(cb[k], wb[k]),
                "b_cycles": int(wb[k]),
                "b_outcome": str(b_by[i].get("outcome", "")),
                "without": float(without[k]),
                "ratio": whole,
            }
        )
    # Largest change first; a drive the ratio is undefined without (it holds every check or
    # cycle of a side) first of all.
    out.sort(key=lambda e: _change(e["ratio"], e["without"]), reverse=True)
    return out[:n]


def _per(total: float, cycles: float) -> float:
    """Checks per cycle, NaN without a cycle."""
    return total / cycles if cycles > 0 else math.nan


def _change(whole: float, without: float) -> float:
    if not math.isfinite(whole):
        return -1.0
    return abs(whole - without) if math.isfinite(without) else math.inf


def fmt_ratio(p: Mapping[str, Any], digits: int = 3) -> str:
    """A paired ratio as "0.290 [0.21, 0.38] = 80.3 / 277" (no interval where none)."""
    q, (lo, hi) = p["ratio"], p["ci"]
    text = f"{q:.{digits}f}"
    if math.isfinite(lo) and not math.isnan(hi):
        text += f" [{lo:.{digits}f}, {f'{hi:.{digits}f}' if math.isfinite(hi) else '∞'}]"
    return f"{text} = {fmt(p['a'])} / {fmt(p['b'])}"


def fmt(x: float) -> str:
    """A metric value with about three significant digits ("–" when unknown)."""
    if x is None or not math.isfinite(x):
        return "–"
    if abs(x) >= 100:
        return f"{x:.0f}"
    return f"{x:.1f}" if abs(x) >= 10 else f"{x:.2f}"


def ratio(a: float, b: float) -> float:
    """a / b, NaN unless both are finite and b > 0."""
    return a / b if math.isfinite(a) and math.isfinite(b) and b > 0 else float("nan")
