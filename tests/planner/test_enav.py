"""ENav search: the cached, batched search equals a plain one-pose-at-a-time search, and only
ever chooses a path all of whose poses passed ACE — whatever the ranking."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mlnav.planner.enav import SearchParams, enav_search, enav_search_reference, fail_first_key


def random_tree(rng, n_turns=3, n_arcs=3, poses_per_arc=4):
    """A small tree with shared prefixes: turn node → arc 1 → arc 2, poses numbered uniquely.

    turn t ─┬─ arc (t, a) ─┬─ arc (t, a, b)     P = n_turns · n_arcs², unique poses
            │              └─ ...               U = n_turns·(1 + n_arcs·k + n_arcs²·k)
    """
    paths, u = [], 0
    for _t in range(n_turns):
        turn = [u]
        u += 1
        for _a in range(n_arcs):
            a_ids = list(range(u, u + poses_per_arc))
            u += poses_per_arc
            for _b in range(n_arcs):
                b_ids = list(range(u, u + poses_per_arc))
                u += poses_per_arc
                paths.append(turn + a_ids + b_ids)
    idx = np.array(paths, np.int64)
    return idx, np.full(len(idx), idx.shape[1]), u


@settings(max_examples=300, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    pass_rate=st.floats(0.5, 1.0),
    min_checks=st.sampled_from([0, 5, 40, 275]),
    budget=st.sampled_from([None, 10, 60]),
    risk=st.sampled_from([None, "random", "informed", "adversarial", "ties"]),
)
def test_cached_search_equals_plain_search(seed, pass_rate, min_checks, budget, risk):
    """Driving order (risk None), and fail-first under each kind of risk."""
    pose_order = "driving" if risk is None else "risk"
    assert_fast_equals_reference(seed, pass_rate, min_checks, budget, pose_order, risk)


def assert_fast_equals_reference(seed, pass_rate, min_checks, budget, pose_order, risk=None):
    """The batched search equals the plain one, and never chooses a path with a failing pose;
    for fail-first, under risks that are random, right, exactly wrong or all tied."""
    rng = np.random.default_rng(seed)
    idx, n, u = random_tree(rng)
    pose_pass = rng.uniform(size=u) < pass_rate
    pose_cost = rng.uniform(0, 1, u)
    c_goal = rng.uniform(0, 10, len(idx))
    order = rng.permutation(len(idx))
    params = SearchParams(min_ace_checks=min_checks, budget_checks=budget, pose_order=pose_order)
    pose_risk = None
    if risk is not None:
        pose_risk = {
            "random": rng.uniform(size=u),
            "informed": np.where(pose_pass, 0.2, 0.8) + rng.uniform(-0.1, 0.1, u),
            "adversarial": pose_pass + rng.uniform(0, 0.5, u),
            "ties": np.full(u, 0.5),
        }[risk]
    calls = []

    def check(ids):
        calls.append(len(ids))
        return pose_pass[ids], pose_cost[ids]

    fast = enav_search(order, idx, n, c_goal, check, u, params, pose_risk=pose_risk)
    ref = enav_search_reference(
        order,
        idx,
        n,
        c_goal,
        lambda i: (bool(pose_pass[i]), float(pose_cost[i])),
        params,
        pose_risk=pose_risk,
    )
    assert fast.chosen == ref.chosen
    assert fast.ace_checks == ref.ace_checks
    assert [(o.path, o.passed, o.checks) for o in fast.evaluated] == [
        (o.path, o.passed, o.checks) for o in ref.evaluated
    ]
    for a, b in zip(fast.evaluated, ref.evaluated, strict=True):
        assert a.ace_cost == b.ace_cost or abs(a.ace_cost - b.ace_cost) < 1e-9
    if fast.chosen is not None:
        assert pose_pass[idx[fast.chosen]].all()  # never a path with a failing pose


def test_shared_poses_are_checked_once():
    rng = np.random.default_rng(0)
    idx, n, u = random_tree(rng)
    seen = []

    def check(ids):
        seen.extend(ids.tolist())
        return np.ones(len(ids), bool), np.zeros(len(ids))

    res = enav_search(
        np.arange(len(idx)),
        idx,
        n,
        np.zeros(len(idx)),
        check,
        u,
        SearchParams(min_ace_checks=10**9),
    )
    assert len(seen) == len(set(seen)) == u  # every unique pose once, none twice
    assert res.ace_checks == u and res.paths_evaluated == len(idx)


def test_dagger_takes_the_first_passing_path_and_threshold_keeps_looking():
    """Paths 0, 1 fail at their 2nd pose; path 2 passes. With min_ace_checks=0 (†) the search
    stops at path 2: 2 + 2 + 3 checks (turn pose shared, so 1 + 1 + ... counted by hand)."""
    idx = np.array([[0, 1, 2], [0, 3, 4], [0, 5, 6], [0, 7, 8]])
    n = np.full(4, 3)
    ok = np.array([1, 0, 1, 0, 1, 1, 1, 1, 1], bool)
    check = lambda ids: (ok[ids], np.zeros(len(ids)))  # noqa: E731
    dag = enav_search(np.arange(4), idx, n, np.zeros(4), check, 9, SearchParams(min_ace_checks=0))
    # path 0: poses 0 ✓, 1 ✗ → 2 checks; path 1: 0 cached, 3 ✗ → 1; path 2: 5, 6 ✓ → 2. Total 5.
    assert dag.chosen == 2 and dag.ace_checks == 5 and dag.first_pass_rank == 2
    full = enav_search(
        np.arange(4), idx, n, np.array([0, 0, 5.0, 1.0]), check, 9, SearchParams(min_ace_checks=7)
    )
    # keeps going to path 3 (7, 8 ✓: 7 checks) and picks the lower C_goal: path 3.
    assert full.chosen == 3 and full.ace_checks == 7


def test_budget_without_a_pass_chooses_nothing():
    idx = np.array([[0, 1], [2, 3]])
    check = lambda ids: (np.zeros(len(ids), bool), np.zeros(len(ids)))  # noqa: E731
    res = enav_search(
        np.arange(2), idx, np.full(2, 2), np.zeros(2), check, 4, SearchParams(budget_checks=1)
    )
    assert res.chosen is None and res.ace_checks == 1 and res.paths_evaluated == 1


def test_unknown_poses_after_a_cached_failure_are_not_checked():
    """Not a tree: path 1 reaches pose 2 (failed while evaluating path 0) after an unchecked
    pose 3, and has pose 4 after it. Sequential ACE checks 3, meets the cached failure at 2,
    and never checks 4: one new check."""
    idx = np.array([[0, 2, -1], [3, 2, 4]], dtype=np.int64)
    n = np.array([2, 3])
    ok = np.array([1, 1, 0, 1, 1], bool)
    check = lambda ids: (ok[ids], np.zeros(len(ids)))  # noqa: E731
    res = enav_search(np.arange(2), idx, n, np.zeros(2), check, 5, SearchParams(min_ace_checks=0))
    assert res.ace_checks == 2 + 1 and list(res.eval_checks) == [2, 1]
    ref = enav_search_reference(np.arange(2), idx, n, np.zeros(2), lambda i: (bool(ok[i]), 0.0))
    assert ref.ace_checks == res.ace_checks


def test_threshold_is_counted_pose_by_pose():
    """Everything passes: the first path (1 turn + 4 + 4 poses = 9 checks) passes at once,
    later paths share the turn pose and add 4 or 8 poses each; with a minimum of 20 the
    search stops at exactly 20 checks, mid-path, and never chooses the undecided path."""
    rng = np.random.default_rng(0)
    idx, n, u = random_tree(rng)  # 3 turns x 3 x 3 arcs of 4 poses
    ok = lambda ids: (np.ones(len(ids), bool), np.zeros(len(ids)))  # noqa: E731
    order = np.arange(len(idx))
    c_goal = np.arange(len(idx), dtype=float)
    for impl in ("fast", "ref"):
        params = SearchParams(min_ace_checks=20)
        if impl == "fast":
            r = enav_search(order, idx, n, c_goal, ok, u, params)
        else:
            r = enav_search_reference(order, idx, n, c_goal, lambda i: (True, 0.0), params)
        # path 0: 9, path 1: +4 (13), path 2: +4 (17), path 3: +8 would be 25 -> 3 checked
        assert r.ace_checks == 20
        assert list(r.eval_checks) == [9, 4, 4, 3]
        assert list(r.eval_passed) == [True, True, True, False]
        assert r.chosen == 0


def test_fail_first_key_weighs_risk_by_the_paths_through_a_pose():
    idx = np.array([[0, 1, 2], [0, 1, 3], [0, 4, -1]], dtype=np.int64)
    key = fail_first_key(np.array([0.1, 0.5, 0.9, 0.9, 0.2]), idx, 5)
    np.testing.assert_allclose(key, [0.3, 1.0, 0.9, 0.9, 0.2])


def test_fail_first_checks_the_riskiest_pose_and_skips_known_failures():
    """Path 0 = poses 0, 1, 2 with pose 2 failing; path 1 = 3, 2 (shares the failing pose).
    Driving order: path 0 costs 3 checks, path 1 then 1 (pose 3, then the cached failure).
    Fail-first with pose 2 the riskiest: path 0 costs 1 check and path 1 none."""
    idx = np.array([[0, 1, 2], [3, 2, -1]], dtype=np.int64)
    n = np.array([3, 2])
    ok = np.array([1, 1, 0, 1], bool)
    check = lambda ids: (ok[ids], np.zeros(len(ids)))  # noqa: E731
    order, c_goal = np.arange(2), np.zeros(2)
    drive = enav_search(order, idx, n, c_goal, check, 4, SearchParams(min_ace_checks=0))
    assert list(drive.eval_checks) == [3, 1]
    ff = SearchParams(min_ace_checks=0, pose_order="risk")
    risk = np.array([0.1, 0.2, 0.9, 0.1])
    res = enav_search(order, idx, n, c_goal, check, 4, ff, pose_risk=risk)
    assert list(res.eval_checks) == [1, 0] and res.chosen is None
    # No scores: fail-first falls back to driving order.
    assert list(enav_search(order, idx, n, c_goal, check, 4, ff).eval_checks) == [3, 1]


def test_fail_first_rejects_bad_settings():
    with pytest.raises(ValueError, match="pose_order must be one of driving, risk"):
        SearchParams(pose_order="random")
    idx, n = np.array([[0, 1]]), np.array([2])
    check = lambda ids: (np.ones(len(ids), bool), np.zeros(len(ids)))  # noqa: E731
    ff = SearchParams(pose_order="risk")
    with pytest.raises(ValueError, match="pose_risk must be 2 finite numbers, one per unique pose"):
        enav_search(np.arange(1), idx, n, np.zeros(1), check, 2, ff, np.array([0.1, np.nan]))
