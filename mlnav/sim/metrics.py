"""Aggregate per-trial metrics per terrain class, as SPEC §8 / paper Table I define them.

- success rate (%): successful trials / trials;
- path inefficiency (%): mean over *successful* trials of (driven − straight) / straight;
- ACE checks per cycle and overthink rate (%): over all planning cycles of the class's
  trials (each trial's per-cycle mean weighted by its number of cycles);
- plus paths evaluated per cycle, planning ms per cycle and the total of safety violations.

95 % confidence intervals (:func:`aggregate` with ``ci=True``): Wilson's score interval for
the success rate (a binomial proportion); for every other metric a percentile bootstrap that
resamples whole trials (the unit the Monte Carlo draws), so cycle-pooled ratios keep their
within-trial correlation.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

# Table I's metrics, in the paper's row order, then the additions SPEC §8 asks for.
TABLE_METRICS = (
    "success_rate_pct",
    "path_inefficiency_pct",
    "ace_checks_per_cycle",
    "overthink_rate_pct",
    "paths_evaluated_per_cycle",
    "first_pass_rank_mean",
    "planning_ms_per_cycle",
)
_Z95 = 1.959963984540054


def wilson_interval(successes: int, n: int, z: float = _Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion, in % (``n`` = 0: NaN)."""
    if n == 0:
        return float("nan"), float("nan")
    p = successes / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return 100.0 * max(0.0, centre - half), 100.0 * min(1.0, centre + half)


def _columns(ts: Sequence[Mapping[str, Any]]) -> dict[str, np.ndarray]:
    def col(name: str) -> np.ndarray:
        return np.array([float(t.get(name, np.nan)) for t in ts], float)

    return {
        "cycles": col("cycles"),
        "success": np.array([bool(t["success"]) for t in ts]),
        "violations": col("safety_violations"),
        **{
            name: col(name)
            for name in TABLE_METRICS
            if name not in ("success_rate_pct", "planning_ms_per_cycle")
        },
        "planning_ms_per_cycle": col("planning_ms_per_cycle"),
    }


def _metrics(c: dict[str, np.ndarray], idx: np.ndarray) -> dict[str, float]:
    """Class metrics of the trials ``idx`` (indices into the columns ``c``, repeats allowed)."""
    cycles = c["cycles"][idx]
    ok = c["success"][idx]

    def pooled(name: str) -> float:
        v = c[name][idx]
        w = np.where(np.isfinite(v), cycles, 0.0)
        return float(np.nansum(v * w) / w.sum()) if w.sum() else float("nan")

    ineff = c["path_inefficiency_pct"][idx][ok]
    ms = c["planning_ms_per_cycle"][idx]
    first = c["first_pass_rank_mean"][idx]
    return {
        "success_rate_pct": 100.0 * float(ok.mean()) if idx.size else float("nan"),
        "path_inefficiency_pct": float(np.nanmean(ineff))
        if np.isfinite(ineff).any()
        else float("nan"),
        "ace_checks_per_cycle": pooled("ace_checks_per_cycle"),
        "overthink_rate_pct": pooled("overthink_rate_pct"),
        "paths_evaluated_per_cycle": pooled("paths_evaluated_per_cycle"),
        "first_pass_rank_mean": float(np.nanmean(first))
        if np.isfinite(first).any()
        else float("nan"),
        "planning_ms_per_cycle": float(np.nanmedian(ms)) if np.isfinite(ms).any() else float("nan"),
    }


# Outcome of a trial whose terrain offered nowhere to stand (mlnav.sim.montecarlo): not a
# drive, so aggregates leave it out and count it apart.
NO_START = "no_start"


def aggregate(
    trials: Iterable[Mapping[str, Any]],
    key: str = "terrain_class",
    ci: bool = False,
    n_boot: int = 1000,
    seed: int = 0,
) -> dict[str, dict[str, Any]]:
    """``trials``: dicts of :meth:`TrialResult.metrics` plus ``key``; returns class → metrics.

    With ``ci``, each metric ``m`` also gets ``m_ci = [low, high]`` (95 %, see the module
    docstring); the bootstrap is seeded, so the same trials give the same intervals.
    """
    groups: dict[str, list[Mapping[str, Any]]] = defaultdict(list)
    for t in trials:
        groups[str(t[key])].append(t)
    out: dict[str, dict[str, Any]] = {}
    for name, all_ts in sorted(groups.items()):
        ts = [t for t in all_ts if t.get("outcome") != NO_START]
        if not ts:
            out[name] = {"trials": 0, "no_start": len(all_ts), "safety_violations": 0}
            continue
        c = _columns(ts)
        n = len(ts)
        m: dict[str, Any] = {"trials": n, "no_start": len(all_ts) - n, **_metrics(c, np.arange(n))}
        m["safety_violations"] = int(np.nansum(c["violations"]))
        if ci:
            m["success_rate_pct_ci"] = list(wilson_interval(int(c["success"].sum()), n))
            rng = np.random.default_rng(seed)
            boots = [_metrics(c, rng.integers(0, n, n)) for _ in range(n_boot)]
            for metric in TABLE_METRICS[1:]:
                v = np.array([b[metric] for b in boots], float)
                v = v[np.isfinite(v)]
                m[f"{metric}_ci"] = (
                    [float(np.percentile(v, 2.5)), float(np.percentile(v, 97.5))]
                    if v.size
                    else [float("nan"), float("nan")]
                )
        out[name] = m
    return out
