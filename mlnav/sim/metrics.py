"""Aggregate per-trial metrics per terrain class, as the paper's Table I defines them, with the
additions of docs/evaluation.md.

- success rate (%): successful trials / trials;
- path inefficiency (%): mean over *successful* trials of (driven − straight) / straight;
- ACE checks per cycle and overthink rate (%): over all planning cycles of the class's
  trials (each trial's per-cycle mean weighted by its number of cycles);
- plus paths evaluated per cycle, planning ms per cycle and the total of safety violations.

95 % confidence intervals (:func:`aggregate` with ``ci=True``) come from what the Monte Carlo
draws independently, its *units*: a synthetic terrain with its start/goal pairs, or on a real
suite's fixed DEM window one pair. Every other metric gets a percentile bootstrap that
resamples whole units (within strata, e.g. the real windows, when given), so cycle-pooled
ratios keep their within-trial and within-terrain correlation. The success rate gets Wilson's
score interval (a binomial proportion) when each unit is one trial, and the bootstrap's when
units hold several correlated trials. With fewer than two units in every stratum a draw can
only repeat the sample, so there is no interval (NaN).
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


def bootstrap_unit(fixed_terrain: bool) -> str:
    """The trial field naming a run's independent draws: the synthetic terrain
    (``terrain_seed``) or, on fixed DEM terrain (the real suite's windows, a user's DEM), the
    start/goal pair (``trial_id``; the windows are then the strata)."""
    return "trial_id" if fixed_terrain else "terrain_seed"


def _unit_draws(
    units_of: Sequence[str], strata_of: Sequence[str], n_boot: int, seed: int
) -> tuple[np.ndarray, np.ndarray, int] | None:
    """Each trial's unit code, the ``(n_boot, units)`` counts of a bootstrap that draws units
    with replacement within each stratum, and the number of units; None when no stratum has
    two units (every draw would be the sample itself)."""
    keys = [f"{s}\x00{u}" for s, u in zip(strata_of, units_of, strict=True)]
    units, code = np.unique(keys, return_inverse=True)
    stratum_of = np.array([u.split("\x00", 1)[0] for u in units])
    groups = [np.flatnonzero(stratum_of == s) for s in np.unique(stratum_of)]
    if all(g.size < 2 for g in groups):
        return None
    rng = np.random.default_rng(seed)
    draws = np.zeros((n_boot, len(units)))
    for g in groups:
        picks = g[rng.integers(0, g.size, (n_boot, g.size))]
        np.add.at(draws, (np.arange(n_boot)[:, None], picks), 1.0)
    return code, draws, len(units)


def percentile_interval(values: np.ndarray) -> list[float]:
    """The 2.5th and 97.5th percentiles of bootstrap ``values`` (NaN draws left out; a +inf
    draw, a ratio over zero, is kept, so a bound that reaches those draws is +inf)."""
    v = np.asarray(values, float)
    v = v[~np.isnan(v)]
    if not v.size:
        return [math.nan, math.nan]
    finite = v[np.isfinite(v)]
    top = float(finite.max()) if finite.size else -math.inf
    # +inf as the largest float: percentile's interpolation stays finite, and a bound past
    # every finite draw is one that reaches the infinite ones.
    q = np.percentile(np.where(np.isposinf(v), np.finfo(float).max, v), [2.5, 97.5])
    return [float(x) if x <= top else math.inf for x in q]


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
    unit: str | None = None,
    strata: str | None = None,
) -> dict[str, dict[str, Any]]:
    """``trials``: dicts of :meth:`TrialResult.metrics` plus ``key``; returns class → metrics.

    With ``ci``, each metric ``m`` also gets ``m_ci = [low, high]`` (95 %, see the module
    docstring), resampling the ``unit`` groups (each trial its own unit when None) within the
    ``strata`` groups; the bootstrap is seeded, so the same trials give the same intervals.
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
            m.update(_intervals(c, ts, unit, strata, n_boot, seed))
        out[name] = m
    return out


def _intervals(
    c: dict[str, np.ndarray],
    ts: Sequence[Mapping[str, Any]],
    unit: str | None,
    strata: str | None,
    n_boot: int,
    seed: int,
) -> dict[str, list[float]]:
    """``{metric}_ci`` of every Table I metric over the trials ``ts`` (columns ``c``)."""
    n = len(ts)
    units_of = [str(t[unit]) if unit else str(i) for i, t in enumerate(ts)]
    strata_of = [str(t.get(strata, "")) if strata else "" for t in ts]
    resampled = _unit_draws(units_of, strata_of, n_boot, seed)
    # One trial per unit: the successes are independent draws, Wilson's case.
    independent = len(set(units_of)) == n
    metrics = TABLE_METRICS[1:] if independent else TABLE_METRICS
    out = {f"{m}_ci": [math.nan, math.nan] for m in metrics}
    if independent:
        out["success_rate_pct_ci"] = list(wilson_interval(int(c["success"].sum()), n))
    if resampled is None:
        return out
    code, draws, _ = resampled
    # Trial indices of each draw: every trial of a unit as often as the unit is drawn.
    per_trial = draws[:, code].astype(int)
    boots = [_metrics(c, np.repeat(np.arange(n), k)) for k in per_trial]
    for metric in metrics:
        out[f"{metric}_ci"] = percentile_interval(np.array([b[metric] for b in boots], float))
    return out


def paired_sums(
    a: Iterable[Mapping[str, Any]], b: Iterable[Mapping[str, Any]], metric: str
) -> tuple[list[str], dict[str, Mapping[str, Any]], tuple[np.ndarray, ...]]:
    """The trials two variants both drove (by ``trial_id``, ``no_start`` left out of both),
    A's rows by id, and per trial the two sums a cycle-pooled mean is made of on each side:
    (metric × cycles, cycles) of A, then of B; a trial without a finite value weighs 0.

    Raises ValueError when a shared ``trial_id`` names different drives in the two runs
    (another terrain seed, pair or start/goal): runs of different eval configs do not pair.
    """
    a_by = {str(t["trial_id"]): t for t in a if t.get("outcome") != NO_START}
    b_by = {str(t["trial_id"]): t for t in b if t.get("outcome") != NO_START}
    ids = sorted(a_by.keys() & b_by.keys())
    for i in ids:
        _check_same_drive(i, a_by[i], b_by[i])

    def sums(by: Mapping[str, Mapping[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
        v = np.array([float(by[i].get(metric, np.nan)) for i in ids])
        w = np.array([float(by[i].get("cycles", 0.0)) for i in ids])
        w = np.where(np.isfinite(v), w, 0.0)
        return np.nan_to_num(v) * w, w

    return ids, a_by, (*sums(a_by), *sums(b_by))


# What makes two rows of one trial id the same drive: the terrain and the start/goal pair.
_DRIVE_KEYS = ("terrain_name", "terrain_seed", "pair_index")
_DRIVE_COORDS = ("start_x", "start_y", "goal_x", "goal_y")


def _check_same_drive(tid: str, a: Mapping[str, Any], b: Mapping[str, Any]) -> None:
    for k in _DRIVE_KEYS:
        if k in a and k in b and str(a[k]) != str(b[k]):
            raise ValueError(
                f"trial {tid} is not the same drive in the two runs ({k} {a[k]} vs {b[k]}): "
                "they were evaluated with different eval seeds or terrain settings; rerun "
                "both variants with the same eval config to compare them"
            )
    for k in _DRIVE_COORDS:
        if k in a and k in b and not math.isclose(float(a[k]), float(b[k]), abs_tol=1e-6):
            raise ValueError(
                f"trial {tid} starts or ends elsewhere in the two runs ({k} {a[k]} vs {b[k]}): "
                "they were evaluated with different terrain or goal settings; rerun both "
                "variants with the same eval config to compare them"
            )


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
    values); NaN where no trial pairs or B's value is 0. The interval is NaN when no stratum
    has two units, and its upper bound +inf when it reaches draws where B's value is 0.
    """
    ids, a_by, (av, aw, bv, bw) = paired_sums(a, b, metric)
    nan = float("nan")
    if not ids:
        return {"ratio": nan, "ci": [nan, nan], "units": 0, "trials": 0, "a": nan, "b": nan}
    sums = np.stack([av, aw, bv, bw])
    value = pooled_ratio(sums.sum(axis=1))
    resampled = _unit_draws(
        [str(a_by[i][unit]) for i in ids],
        [str(a_by[i].get(strata, "")) if strata else "" for i in ids],
        n_boot,
        seed,
    )
    if resampled is None:
        ci, n_units = [nan, nan], len({str(a_by[i][unit]) for i in ids})
    else:
        code, draws, n_units = resampled
        per_unit = np.stack([np.bincount(code, x, n_units) for x in sums])
        boots = pooled_ratio(np.moveaxis(draws @ per_unit.T, -1, 0), over_zero=math.inf)
        ci = percentile_interval(boots)
    return {
        "ratio": float(value),
        "ci": ci,
        "units": n_units,
        "trials": len(ids),
        "a": float(av.sum() / aw.sum()) if aw.sum() else nan,
        "b": float(bv.sum() / bw.sum()) if bw.sum() else nan,
    }


def pooled_ratio(sums: np.ndarray, over_zero: float = math.nan) -> np.ndarray:
    """A / B of the pooled means from ``sums`` = (A's metric × cycles, A's cycles, B's, B's)
    along the first axis; NaN where a side has no cycle, ``over_zero`` where only B's mean
    is 0 (a bootstrap draw's ratio past every bound: +inf), NaN where both are."""
    sa, wa, sb, wb = sums
    ok = (wa > 0) & (wb > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = (sa / wa) / (sb / wb)
    return np.where(ok & (sb > 0), r, np.where(ok & (sa > 0), over_zero, math.nan))
