import math

import numpy as np
import pytest

from mlnav.sim.metrics import aggregate, paired_ratio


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


def drive(tid, seed, cycles, checks, outcome="success", window="w"):
    return {
        "trial_id": tid,
        "terrain_seed": seed,
        "terrain_name": window,
        "cycles": cycles,
        "ace_checks_per_cycle": checks,
        "outcome": outcome,
    }


def test_paired_ratio_pools_cycles_over_the_trials_both_drove():
    a = [drive("t0", 0, 10, 30.0), drive("t1", 1, 30, 10.0), drive("t2", 2, 5, 99.0)]
    b = [drive("t0", 0, 20, 100.0), drive("t1", 1, 20, 200.0), drive("t3", 3, 5, 1.0)]
    r = paired_ratio(a, b)
    # t2 and t3 have no partner: A (10·30 + 30·10) / 40 = 15, B (20·100 + 20·200) / 40 = 150
    assert (r["trials"], r["units"]) == (2, 2)
    assert r["a"] == pytest.approx(15.0) and r["b"] == pytest.approx(150.0)
    assert r["ratio"] == pytest.approx(0.1)
    assert r["ci"][0] <= r["ratio"] <= r["ci"][1]
    # A trial either side could not start counts for neither.
    a[1]["outcome"] = "no_start"
    assert paired_ratio(a, b)["trials"] == 1 and paired_ratio(a, b)["ratio"] == pytest.approx(0.3)


def test_paired_bootstrap_cancels_what_both_variants_share():
    # Terrains from easy to very hard; A always needs 0.3 of B's checks on the same terrain.
    rng = np.random.default_rng(1)
    hard = rng.lognormal(0.0, 1.0, 40) * 100
    b = [drive(f"t{i}", i, 20, h) for i, h in enumerate(hard)]
    a = [drive(f"t{i}", i, 20, 0.3 * h) for i, h in enumerate(hard)]
    r = paired_ratio(a, b, seed=3)
    assert r["ci"] == pytest.approx([0.3, 0.3])
    # Unpaired (A's terrains drawn apart from B's) the same data leave a wide interval.
    shuffled = [
        dict(t, trial_id=f"t{j}", terrain_seed=j)
        for t, j in zip(a, rng.permutation(40), strict=True)
    ]
    wide = paired_ratio(shuffled, b, seed=3)
    assert wide["ci"][1] - wide["ci"][0] > 0.1
    assert paired_ratio(a, b, seed=3) == r  # seeded


def test_paired_ratio_resamples_whole_units_within_strata():
    # Two fixed windows, every pair on a window alike: with the windows as strata every draw
    # keeps five pairs of each and the ratio cannot move; across windows it can.
    a, b = [], []
    for w, (ca, cb) in {"flat": (10.0, 100.0), "steep": (90.0, 100.0)}.items():
        for p in range(5):
            a.append(drive(f"{w}{p}", 7, 10, ca, window=w))
            b.append(drive(f"{w}{p}", 7, 10, cb, window=w))
    fixed = paired_ratio(a, b, unit="trial_id", strata="terrain_name")
    assert fixed["ratio"] == pytest.approx(0.5) and fixed["ci"] == pytest.approx([0.5, 0.5])
    assert fixed["units"] == 10
    free = paired_ratio(a, b, unit="trial_id")
    assert free["ci"][1] - free["ci"][0] > 0.1
    # One unit (the windows share a seed): every draw is the whole suite.
    assert paired_ratio(a, b)["units"] == 1


def test_paired_ratio_without_common_trials_is_nan():
    r = paired_ratio([drive("x", 0, 5, 1.0)], [drive("y", 0, 5, 1.0)])
    assert r["trials"] == 0 and math.isnan(r["ratio"]) and all(map(math.isnan, r["ci"]))


def test_one_unit_gives_no_interval():
    # Two pairs on one terrain: every draw is the sample itself, so no interval is claimed.
    a = [drive("t0", 5, 10, 20.0), drive("t1", 5, 10, 40.0)]
    b = [drive("t0", 5, 10, 100.0), drive("t1", 5, 10, 200.0)]
    r = paired_ratio(a, b)
    assert r["units"] == 1 and r["ratio"] == pytest.approx(0.2)
    assert all(map(math.isnan, r["ci"]))
    one = aggregate([trial("benign", True, 10, 50.0, 0.0, 1.0)], ci=True)["benign"]
    assert all(map(math.isnan, one["ace_checks_per_cycle_ci"]))
    assert one["success_rate_pct_ci"][0] < 100.0  # Wilson's, for one independent trial


def test_draws_with_zero_checks_on_b_reach_an_unbounded_upper_bound():
    # B checks only on one terrain in ten: a third of the draws leave B nothing to divide by.
    a = [drive(f"t{i}", i, 10, 5.0) for i in range(10)]
    b = [drive(f"t{i}", i, 10, 50.0 if i == 9 else 0.0) for i in range(10)]
    r = paired_ratio(a, b)
    assert r["ratio"] == pytest.approx(1.0)
    assert r["ci"][0] < 1.0 and r["ci"][1] == math.inf


def test_the_interval_resamples_terrains_not_their_correlated_pairs():
    rng = np.random.default_rng(2)
    trials = []
    for seed, checks in enumerate(rng.lognormal(4.5, 0.6, 30)):
        ok = bool(rng.random() < 0.7)
        for p in range(2):  # two pairs per terrain, alike: one draw of the Monte Carlo
            t = trial("complex", ok, 10, float(checks), 5.0, 3.0)
            trials.append({**t, "terrain_seed": seed, "trial_id": f"{seed}-{p}"})
    clustered = aggregate(trials, ci=True, unit="terrain_seed")["complex"]
    naive = aggregate(trials, ci=True)["complex"]
    width = lambda m, key: m[f"{key}_ci"][1] - m[f"{key}_ci"][0]  # noqa: E731
    assert width(clustered, "ace_checks_per_cycle") > 1.2 * width(naive, "ace_checks_per_cycle")
    assert width(clustered, "success_rate_pct") > 1.2 * width(naive, "success_rate_pct")
    lo, hi = clustered["success_rate_pct_ci"]
    assert lo <= clustered["success_rate_pct"] <= hi


def test_trials_that_are_not_the_same_drive_refuse_to_pair():
    a = [drive("t0", 1, 10, 20.0), drive("t1", 2, 10, 20.0)]
    b = [drive("t0", 1, 10, 40.0), drive("t1", 3, 10, 40.0)]
    with pytest.raises(ValueError, match=r"trial t1 is not the same drive.*terrain_seed 2 vs 3"):
        paired_ratio(a, b)
    b[1] = {**drive("t1", 2, 10, 40.0), "goal_x": 9.0}
    a[1] = {**a[1], "goal_x": 8.0}
    with pytest.raises(ValueError, match="starts or ends elsewhere.*same eval config"):
        paired_ratio(a, b)
