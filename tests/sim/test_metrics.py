import math

import pytest

from mlnav.sim.metrics import aggregate


def trial(cls, success, cycles, checks, overthink, ineff, violations=0):
    return {
        "terrain_class": cls,
        "success": success,
        "cycles": cycles,
        "ace_checks_per_cycle": checks,
        "overthink_rate_pct": overthink,
        "paths_evaluated_per_cycle": 1.0,
        "planning_ms_per_cycle": 50.0,
        "path_inefficiency_pct": ineff if success else float("nan"),
        "safety_violations": violations,
    }


def test_aggregate_by_class_as_spec_defines():
    trials = [
        trial("benign", True, 10, 100.0, 0.0, 5.0),
        trial("benign", True, 30, 20.0, 50.0, 15.0),
        trial("benign", False, 10, 300.0, 100.0, 0.0),
        trial("complex", True, 4, 50.0, 25.0, 2.0),
    ]
    agg = aggregate(trials)
    b = agg["benign"]
    assert b["trials"] == 3
    assert b["success_rate_pct"] == pytest.approx(200 / 3)  # 2 of 3
    # inefficiency over successes only: (5 + 15) / 2 = 10
    assert b["path_inefficiency_pct"] == pytest.approx(10.0)
    # checks per cycle pooled over 50 cycles: (10·100 + 30·20 + 10·300) / 50 = 92
    assert b["ace_checks_per_cycle"] == pytest.approx(92.0)
    # overthink pooled: (10·0 + 30·50 + 10·100) / 50 = 50 %
    assert b["overthink_rate_pct"] == pytest.approx(50.0)
    assert agg["complex"]["success_rate_pct"] == 100.0 and agg["complex"]["safety_violations"] == 0
    assert math.isfinite(agg["complex"]["path_inefficiency_pct"])


def test_trials_without_a_start_are_left_out_and_counted():
    """A terrain with nowhere to stand is no drive: it changes no metric, only the count."""
    from mlnav.sim.metrics import NO_START, aggregate

    drive = {"terrain_class": "complex", "success": True, "outcome": "success", "cycles": 10,
             "ace_checks_per_cycle": 100.0, "path_inefficiency_pct": 5.0,
             "safety_violations": 0}  # fmt: skip
    none = {"terrain_class": "complex", "success": False, "outcome": NO_START, "cycles": 0,
            "safety_violations": 0}  # fmt: skip
    with_gap = aggregate([drive, none, drive])["complex"]
    without = aggregate([drive, drive])["complex"]
    assert with_gap["trials"] == 2 and with_gap["no_start"] == 1
    assert with_gap["success_rate_pct"] == without["success_rate_pct"] == 100.0
    assert aggregate([none])["complex"] == {"trials": 0, "no_start": 1, "safety_violations": 0}
