"""Aggregate per-trial metrics per terrain class, as the paper's Table I defines them, with the
additions of docs/evaluation.md.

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

# Table I's metrics, in the paper's row order, then the project's additions (docs/evaluation.md).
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


def paired_sums(
    a: Iterable[Mapping[str, Any]], b: Iterable[Mapping[str, Any]], metric: str
) -> tuple[list[str], dict[str, Mapping[str, Any]], tuple[np.ndarray, ...]]:
    """The trials two variants both drove (by ``trial_id``, ``no_start`` left out of both),
    A's rows by id, and per trial the two sums a cycle-pooled mean is made of on each side:
    (metric × cycles, cycles) of A, then of B; a trial without a finite value weighs 0."""
    a_by = {str(t["trial_id"]): t for t in a if t.get("outcome") != NO_START}
    b_by = {str(t["trial_id"]): t for t in b if t.get("outcome") != NO_START}
    ids = sorted(a_by.keys() & b_by.keys())

    def sums(by: Mapping[str, Mapping[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
        v = np.array([float(by[i].get(metric, np.nan)) for i in ids])
        w = np.array([float(by[i].get("cycles", 0.0)) for i in ids])
        w = np.where(np.isfinite(v), w, 0.0)
        return np.nan_to_num(v) * w, w

    return ids, a_by, (*sums(a_by), *sums(b_by))


def paired_ratio(
    a: Iterable[Mapping[str, Any]],
    b: Iterable[Mapping[str, Any]],
    metric: str = "ace_checks_per_cycle",
    unit: str = "terrain_seed",
    strata: str | None = None,
    n_boot: int = 2000,
    seed: int = 0,
) -> dict[str, Any]:
    """Ratio of two variants' cycle-pooled ``metric`` (A / B) over the trials both drove, and
    its 95 % paired percentile bootstrap interval.

    Trials pair by ``trial_id`` (every variant of one eval section drives the same terrains and
    start/goal pairs); a trial either side could not start (``no_start``) is left out of both.
    Each bootstrap draw resamples whole ``unit`` groups (the Monte Carlo's independent draws:
    a synthetic terrain with its pairs) and evaluates both variants on the *same* draw, so the
    terrain-to-terrain variation both share cancels in the ratio. With ``strata`` (e.g. a real
    suite's fixed windows) units are resampled within each stratum, keeping its share.

    Returns ``{"ratio", "ci": [lo, hi], "units", "trials", "a", "b"}`` (``a``, ``b`` the pooled
    values); NaN where no trial pairs or B's value is 0.
    """
    ids, a_by, (av, aw, bv, bw) = paired_sums(a, b, metric)
    nan = float("nan")
    if not ids:
        return {"ratio": nan, "ci": [nan, nan], "units": 0, "trials": 0, "a": nan, "b": nan}
    # Units (and their strata) as integer codes; per-unit sums make each draw a bincount.
    unit_of = [f"{a_by[i].get(strata, '') if strata else ''}\x00{a_by[i][unit]}" for i in ids]
    units, code = np.unique(unit_of, return_inverse=True)
    per_unit = np.stack([np.bincount(code, x, len(units)) for x in (av, aw, bv, bw)])
    stratum_of = np.array([u.split("\x00", 1)[0] for u in units])

    def ratio_of(counts: np.ndarray) -> np.ndarray:
        # counts (..., units): how often each unit is drawn -> A / B of the pooled values.
        sa, wa, sb, wb = np.moveaxis(counts @ per_unit.T, -1, 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where((wa > 0) & (wb > 0) & (sb > 0), (sa / wa) / (sb / wb), nan)

    value = ratio_of(np.ones(len(units)))
    rng = np.random.default_rng(seed)
    draws = np.zeros((n_boot, len(units)))
    for s in np.unique(stratum_of):
        g = np.flatnonzero(stratum_of == s)
        picks = g[rng.integers(0, g.size, (n_boot, g.size))]
        np.add.at(draws, (np.arange(n_boot)[:, None], picks), 1.0)
    boots = ratio_of(draws)
    boots = boots[np.isfinite(boots)]
    ci = [float(np.percentile(boots, q)) if boots.size else nan for q in (2.5, 97.5)]
    return {
        "ratio": float(value),
        "ci": ci,
        "units": len(units),
        "trials": len(ids),
        "a": float(av.sum() / aw.sum()) if aw.sum() else nan,
        "b": float(bv.sum() / bw.sum()) if bw.sum() else nan,
    }
