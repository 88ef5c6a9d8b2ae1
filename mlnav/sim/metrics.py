"""Aggregate per-trial metrics per terrain class, as SPEC §8 / paper Table I define them.

- success rate (%): successful trials / trials;
- path inefficiency (%): mean over *successful* trials of (driven − straight) / straight;
- ACE checks per cycle and overthink rate (%): over all planning cycles of the class's
  trials (each trial's per-cycle mean weighted by its number of cycles);
- plus paths evaluated per cycle, planning ms per cycle and the total of safety violations.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np


def aggregate(
    trials: Iterable[Mapping[str, Any]], key: str = "terrain_class"
) -> dict[str, dict[str, float]]:
    """``trials``: dicts of :meth:`TrialResult.metrics` plus ``key``; returns class → metrics."""
    groups: dict[str, list[Mapping[str, Any]]] = defaultdict(list)
    for t in trials:
        groups[str(t[key])].append(t)
    out = {}
    for name, ts in sorted(groups.items()):
        cycles = np.array([t["cycles"] for t in ts], float)
        ok = [t for t in ts if t["success"]]

        def per_cycle(field: str, ts=ts, cycles=cycles) -> float:
            v = np.array([t[field] for t in ts], float)
            w = np.where(np.isfinite(v), cycles, 0.0)
            return float(np.nansum(v * w) / w.sum()) if w.sum() else float("nan")

        out[name] = {
            "trials": len(ts),
            "success_rate_pct": 100.0 * len(ok) / len(ts),
            "path_inefficiency_pct": float(np.mean([t["path_inefficiency_pct"] for t in ok]))
            if ok
            else float("nan"),
            "ace_checks_per_cycle": per_cycle("ace_checks_per_cycle"),
            "overthink_rate_pct": per_cycle("overthink_rate_pct"),
            "paths_evaluated_per_cycle": per_cycle("paths_evaluated_per_cycle"),
            "planning_ms_per_cycle": float(np.nanmedian([t["planning_ms_per_cycle"] for t in ts])),
            "safety_violations": int(sum(t["safety_violations"] for t in ts)),
        }
    return out
