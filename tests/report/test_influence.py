"""The drives that carry a pooled ACE-checks ratio: each trial left out in turn."""

from __future__ import annotations

import math

import pytest

from mlnav.report.evaluations import load_runs, paired_checks, ratio_influence
from mlnav.report.targets import influence_pairs, influence_table
from tests.report.fakes import trial, write_run


def _runs(tmp_path, ml_checks, oracle_checks, cls="complex"):
    ev = tmp_path / "eval"
    write_run(
        ev, "mlnav_dagger", [trial("mlnav_dagger", cls, i, c) for i, c in enumerate(ml_checks)]
    )
    write_run(
        ev,
        "oracle_dagger",
        [trial("oracle_dagger", cls, i, c) for i, c in enumerate(oracle_checks)],
    )
    return {r.name: r for r in load_runs(ev)}


def test_the_dead_end_drive_carries_the_ratio_and_comes_first(tmp_path):
    # Every trial has 10 cycles: pooled means are plain means. One drive (trial 2) checks 10x.
    by = _runs(tmp_path, [20, 22, 400, 21], [20, 20, 40, 20])
    top = ratio_influence(by["mlnav_dagger"], by["oracle_dagger"], "complex", n=2)
    assert [e["trial_id"] for e in top][0] == "complex-0002-00"
    first = top[0]
    assert first["ratio"] == pytest.approx((20 + 22 + 400 + 21) / (20 + 20 + 40 + 20))
    assert first["without"] == pytest.approx((20 + 22 + 21) / (20 + 20 + 20))
    assert (first["a_checks"], first["a_cycles"], first["b_checks"]) == (400, 10, 40)
    assert first["a_outcome"] == "success"
    assert len(top) == 2


def test_the_table_lists_only_drives_that_move_a_ratio(tmp_path):
    # 19 ordinary drives and one dead end: only the dead end moves the ratio by 5 % or more
    by = _runs(tmp_path, [20] * 19 + [200], [20] * 19 + [40])
    table = influence_table(influence_pairs(list(by.values()), ["complex"]), n=3)
    assert [row[2] for row in table.rows] == ["complex-0019-00"]
    assert table.rows[0][0] == "MLNav† / Oracle† = 1.38"  # 580 / 420
    assert table.rows[0][3] == "200 × 10 (success)" and table.rows[0][5] == "1.00"


def test_a_ratio_no_drive_moves_says_so(tmp_path):
    by = _runs(tmp_path, [21, 22, 21, 22], [20, 21, 20, 21], cls="benign")
    table = influence_table(influence_pairs(list(by.values()), ["benign"]))
    assert [row[2] for row in table.rows] == ["none moves it by 5 %"]


def test_without_paired_trials_there_is_no_table(tmp_path):
    by = _runs(tmp_path, [20], [20])
    assert ratio_influence(by["mlnav_dagger"], by["oracle_dagger"], "complex") == []
    assert influence_table(influence_pairs(list(by.values()), ["complex"])) is None
    # the oracle not evaluated: nothing to explain
    assert influence_pairs([by["mlnav_dagger"]], ["complex"]) == []


def test_the_ratio_is_the_targets_paired_ratio_even_when_one_side_did_not_drive(tmp_path):
    # MLNav† never left trial 2 (no cycle, no checks per cycle): it weighs nothing on that side,
    # while Oracle†'s 500 checks there still count, as in the targets' paired ratio.
    ev = tmp_path / "eval"
    ml = [trial("mlnav_dagger", "complex", i, c) for i, c in enumerate([5, 5, 5])]
    ml[2].update(cycles=0, ace_checks_per_cycle=float("nan"), outcome="no_path", success=False)
    write_run(ev, "mlnav_dagger", ml)
    write_run(
        ev,
        "oracle_dagger",
        [trial("oracle_dagger", "complex", i, c) for i, c in enumerate([5, 5, 500])],
    )
    by = {r.name: r for r in load_runs(ev)}
    top = ratio_influence(by["mlnav_dagger"], by["oracle_dagger"], "complex")
    paired = paired_checks(by["mlnav_dagger"], by["oracle_dagger"], "complex")
    assert top[0]["ratio"] == pytest.approx(paired["ratio"])
    assert top[0]["trial_id"] == "complex-0002-00" and top[0]["without"] == pytest.approx(1.0)
    assert top[0]["a_cycles"] == 0 and math.isnan(top[0]["a_checks"])


def test_a_ratio_of_zero_is_left_out_not_divided_by(tmp_path):
    by = _runs(tmp_path, [0, 0, 0], [20, 30, 40])
    assert influence_table(influence_pairs(list(by.values()), ["complex"])) is None


def test_the_drive_a_ratio_rests_on_entirely_is_listed_first(tmp_path):
    # Oracle† checks only on trial 2: without it the ratio has nothing to divide by.
    by = _runs(tmp_path, [20, 20, 30], [0, 0, 80])
    top = ratio_influence(by["mlnav_dagger"], by["oracle_dagger"], "complex")
    assert top[0]["trial_id"] == "complex-0002-00" and math.isnan(top[0]["without"])
    table = influence_table(influence_pairs(list(by.values()), ["complex"]))
    assert table.rows[0][2] == "complex-0002-00" and table.rows[0][5] == "undefined"
