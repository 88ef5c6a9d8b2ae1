"""C_goal terms, C_proxy, C_total and the global planner: expected values derived by hand."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from omegaconf import OmegaConf

from mlnav.grid import Grid
from mlnav.planner.costs import (
    CostContext,
    CostToGo,
    GoalCost,
    PlannerCosts,
    ProxyCost,
    Roughness,
    TraverseTime,
    total_cost,
)
from mlnav.planner.global_planner import CostToGoMap, GlobalPlannerParams, coarse_cell_cost
from mlnav.planner.plane_fit import known_block_mean, plane_fit_map

CONF = Path(__file__).resolve().parents[2] / "conf"
RES = 0.05


def make_ctx(grid=None, poses=None, index=None, length=None, turn=None, **kw) -> CostContext:
    """Two paths over three unique poses by default: path 0 = poses (0, 1), path 1 = (1, 2, 2)."""
    grid = grid if grid is not None else Grid(np.zeros((40, 40), np.float32), RES)
    poses = (
        np.array([[0.5, 0.5, 0.0], [1.0, 0.5, 0.0], [1.5, 0.5, 0.0]]) if poses is None else poses
    )
    index = np.array([[0, 1, -1], [1, 2, 2]]) if index is None else np.asarray(index)
    p = len(index)
    ends = poses[np.where(index >= 0, index, 0)[np.arange(p), (index >= 0).sum(1) - 1]]
    return CostContext(
        poses_world=poses,
        path_pose_index=index,
        n_poses=(index >= 0).sum(1),
        length=np.full(p, 3.0) if length is None else length,
        turn_angle=np.zeros(p) if turn is None else turn,
        end_pose_world=ends,
        grid=grid,
        goal_xy=kw.pop("goal_xy", (10.0, 0.5)),
        **kw,
    )


# --- C_goal terms ---------------------------------------------------------------------------
def test_traverse_time_by_hand():
    ctx = make_ctx(length=np.array([3.0, 3.0]), turn=np.array([0.0, -np.pi / 2]))
    t = TraverseTime(speed_m_s=0.1, turn_rate_rad_s=np.pi / 8).score(ctx)
    # path 0: 3 m / 0.1 m/s = 30 s
    # path 1: 3 m / 0.1 m/s + |−π/2| / (π/8 rad/s) = 30 + 4 = 34 s (the turn's sign is ignored)
    np.testing.assert_allclose(t, [30.0, 34.0])


def test_traverse_time_rejects_zero_speed():
    with pytest.raises(ValueError, match="speed_m_s"):
        TraverseTime(speed_m_s=0.0)


def test_roughness_is_zero_on_a_tilted_plane():
    yy, xx = np.mgrid[0:40, 0:40] * RES
    grid = Grid((0.2 * xx - 0.1 * yy + 3.0).astype(np.float32), RES)
    r = Roughness(weight=100.0, window_m=0.5).score(make_ctx(grid))
    # a plane fits itself: residual 0 (float32 heights: rounding ~1e-7 m)
    np.testing.assert_allclose(r, 0.0, atol=1e-3)


def test_roughness_of_a_checkerboard_by_hand():
    """Checkerboard of 0 / a, 3×3 window (window_m 0.1 m at 0.05 m/cell)::

    a 0 a        5 cells a and 4 cells 0 (or 4 and 5): symmetric under u → −u, v → −v,
    0 a 0        so the plane is flat at the mean; residual variance p(1 − p)·a², p = 5/9
    a 0 a        → RMS = a·√(5·4)/9 = 0.4969·a
    """
    a = 0.1
    rows, cols = np.indices((40, 40))
    grid = Grid((a * ((rows + cols) % 2)).astype(np.float32), RES)
    term = Roughness(weight=100.0, window_m=0.1)
    assert term.window_cells(RES) == 3
    r = term.score(make_ctx(grid))
    # 100 s/m × 0.1 m × √20 / 9 = 4.969 s on every path (every pose sits on an interior cell)
    np.testing.assert_allclose(r, 100.0 * a * math.sqrt(20) / 9, rtol=1e-4)


def test_roughness_of_unknown_and_off_map_poses():
    h = np.zeros((40, 40), np.float32)
    h[:, 25:] = np.nan  # x ≥ 1.25 m unknown
    ctx = make_ctx(Grid(h, RES), poses=np.array([[0.5, 0.5, 0], [1.5, 0.5, 0], [9.0, 0.5, 0]]))
    r = Roughness(weight=100.0, window_m=0.5, unknown_roughness_m=0.03).score(ctx)
    # path 0: poses 0 (flat known, 0) and 1 (unknown, 0.03 m): mean 0.015 m × 100 = 1.5 s
    # path 1: poses 1, 2 (off the map), 2: all 0.03 m → 3 s
    np.testing.assert_allclose(r, [1.5, 3.0], atol=1e-6)


def test_plane_fit_map_equals_lstsq_reference():
    """Box-filter moments vs numpy least squares on each window (partly unknown windows)."""
    rng = np.random.default_rng(0)
    h = rng.normal(0, 0.05, (30, 30)) + 0.3 * np.arange(30)[None] * RES + 100.0
    h[rng.random(h.shape) < 0.2] = np.nan
    k = 7
    slope, rms = plane_fit_map(h.astype(np.float32), RES, k, min_known_fraction=0.3)
    for r, c in [(3, 3), (10, 17), (15, 15), (26, 8), (0, 0)]:
        rs, cs = slice(max(r - 3, 0), r + 4), slice(max(c - 3, 0), c + 4)
        win = h[rs, cs].astype(np.float32).astype(np.float64)
        vv, uu = np.indices(win.shape) * RES
        ok = np.isfinite(win)
        if ok.sum() < 0.3 * k * k:
            assert np.isnan(rms[r, c])
            continue
        design = np.stack([np.ones(ok.sum()), uu[ok], vv[ok]], axis=1)
        coef, *_ = np.linalg.lstsq(design, win[ok], rcond=None)
        resid = win[ok] - design @ coef
        assert rms[r, c] == pytest.approx(np.sqrt(np.mean(resid**2)), rel=1e-6, abs=1e-7)
        assert slope[r, c] == pytest.approx(np.hypot(coef[1], coef[2]), rel=1e-6, abs=1e-6)


def test_cost_to_go_term_is_weight_times_lookup():
    grid = Grid(np.zeros((40, 40), np.float32), RES)
    ctg = CostToGoMap.build(grid, (1.75, 0.25), coarse_resolution=0.5)
    ctx = make_ctx(grid, cost_to_go=ctg, goal_xy=(1.75, 0.25))
    # ends (1.0, 0.5) and (1.5, 0.5); goal at the centre of coarse cell (0, 3)
    got = CostToGo(weight=2.0).score(ctx)
    np.testing.assert_allclose(got, 2.0 * ctg.lookup([1.0, 1.5], [0.5, 0.5]))
    with pytest.raises(ValueError, match="CostToGoMap.build"):
        CostToGo().score(make_ctx(grid))


def test_cost_to_go_is_zero_for_paths_that_reach_the_goal():
    grid = Grid(np.zeros((40, 40), np.float32), RES)
    ctg = CostToGoMap.build(grid, (1.75, 0.25), coarse_resolution=0.5)
    ctx = make_ctx(grid, cost_to_go=ctg, goal_xy=(1.75, 0.25), reached_goal=[False, True])
    got = CostToGo(weight=2.0).score(ctx)
    assert got[0] == pytest.approx(2.0 * ctg.lookup([1.0], [0.5])[0]) and got[1] == 0.0
    with pytest.raises(ValueError, match="reached_goal must have shape"):
        make_ctx(grid, reached_goal=[True])


def test_goal_cost_sums_weighted_terms():
    ctx = make_ctx(length=np.array([3.0, 6.0]), turn=np.array([0.0, 0.0]))
    goal = GoalCost({"a": TraverseTime(0.1, 1.0), "b": TraverseTime(1.0, 1.0)}, weights={"a": 2.0})
    # path 0: 2 × 3/0.1 + 1 × 3/1 = 63 s; path 1: 2 × 60 + 6 = 126 s
    np.testing.assert_allclose(goal.score(ctx), [63.0, 126.0])
    with pytest.raises(ValueError, match="unknown term"):
        GoalCost({"a": TraverseTime()}, weights={"z": 1.0})


def test_goal_cost_config_names_valid_terms():
    with pytest.raises(ValueError, match="valid terms: traverse_time, roughness, cost_to_go"):
        GoalCost.from_config({"traverse_tme": {}})
    with pytest.raises(ValueError, match="speed"):
        GoalCost.from_config({"traverse_time": {"sped_m_s": 1.0}})


def test_planner_config_builds_and_ranks():
    cfg = OmegaConf.to_container(OmegaConf.load(CONF / "planner" / "default.yaml"), resolve=True)
    costs = PlannerCosts.from_config(cfg)
    assert set(costs.goal_cost.terms) == {"traverse_time", "roughness", "cost_to_go"}
    # cost_to_go weight = 1 / speed, as its comment says
    assert costs.goal_cost.terms["cost_to_go"].weight == pytest.approx(1 / 0.042, rel=1e-3)
    grid = Grid(np.zeros((40, 40), np.float32), RES)
    ctg = CostToGoMap.build(grid, (10.0, 0.5), costs.global_planner)
    c_goal, total = costs.rank(make_ctx(grid, cost_to_go=ctg))
    # baseline (β = 0): C_total = α·C_goal, no fallback
    np.testing.assert_allclose(total.cost, costs.alpha * c_goal)
    assert not total.fallback
    # same length, flat ground: path 1 ends 0.5 m nearer the goal, cheaper by 0.5 m × 23.8 s/m
    assert c_goal[0] - c_goal[1] == pytest.approx(0.5 / 0.042, rel=0.1)


# --- C_proxy and C_total --------------------------------------------------------------------
def test_proxy_sum_and_neglog_by_hand():
    scores = np.array([0.0, 0.5, 0.9])
    ctx = make_ctx(failure_scores=scores)  # path 0 = poses (0, 1), path 1 = (1, 2, 2)
    # sum:    path 0 = 0 + 0.5 = 0.5;    path 1 = 0.5 + 0.9 + 0.9 = 2.3
    np.testing.assert_allclose(ProxyCost("sum").score(ctx), [0.5, 2.3])
    # neglog: path 0 = −ln 1 − ln 0.5 = 0.6931; path 1 = ln 2 + 2·ln 10 = 0.6931 + 4.6052 = 5.2983
    np.testing.assert_allclose(ProxyCost("neglog").score(ctx), [0.693147, 5.298317], rtol=1e-6)


def test_proxy_clips_scores():
    ctx = make_ctx(failure_scores=np.array([-0.5, 1.0, 2.0]))
    # clipped to [0, 1 − 1e-6]: path 0 = 0 + (1 − 1e-6); −ln(1e-6) = 13.8155 per sure failure
    np.testing.assert_allclose(ProxyCost("sum").score(ctx), [1 - 1e-6, 3 * (1 - 1e-6)])
    np.testing.assert_allclose(ProxyCost("neglog").score(ctx), [13.8155, 3 * 13.8155], rtol=1e-5)
    with pytest.raises(ValueError, match="valid kinds: sum, neglog"):
        ProxyCost("mean")


def test_total_cost_alpha_beta_by_hand():
    t = total_cost(np.array([10.0, 20.0]), np.array([3.0, 0.0]), alpha=2.0, beta=5.0)
    # [2·10 + 5·3, 2·20 + 5·0] = [35, 40]
    np.testing.assert_allclose(t.cost, [35.0, 40.0])
    assert not t.fallback and t.reason is None
    # β = 0 is the baseline, not a fallback: α·C_goal
    t0 = total_cost(np.array([10.0, 20.0]), np.array([np.nan, 1.0]), alpha=2.0, beta=0.0)
    np.testing.assert_allclose(t0.cost, [20.0, 40.0])
    assert not t0.fallback


@pytest.mark.parametrize(
    "proxy, why",
    [
        ([1.0, np.nan, 0.0], "NaN/inf"),
        ([1.0, np.inf, 0.0], "NaN/inf"),
        ([2.0, 2.0, 2.0], "constant"),
        ([1.0, 2.0], "shape"),
    ],
)
def test_total_cost_falls_back_to_goal_ordering(proxy, why):
    c_goal = np.array([3.0, 1.0, 2.0])
    t = total_cost(c_goal, np.array(proxy), alpha=2.0, beta=10.0)
    assert t.fallback and why in t.reason
    np.testing.assert_allclose(t.cost, 2.0 * c_goal)  # C_goal's order: 1, 2, 0


def test_nan_scores_reach_the_fallback():
    ctx = make_ctx(failure_scores=np.array([0.1, np.nan, 0.2]))
    proxy = ProxyCost("neglog").score(ctx)
    assert np.isnan(proxy).all()  # both paths use pose 1
    assert total_cost(np.array([1.0, 2.0]), proxy, 1.0, 1.0).fallback


@settings(max_examples=60, deadline=None)
@given(
    scores=hnp.arrays(np.float64, 3, elements=st.floats(allow_nan=True, allow_infinity=True)),
    kind=st.sampled_from(["sum", "neglog"]),
    beta=st.floats(0.0, 1e6),
)
def test_any_scores_rank_without_raising(scores, kind, beta):
    ctx = make_ctx(failure_scores=scores)
    c_goal = np.array([5.0, 7.0])
    t = total_cost(c_goal, ProxyCost(kind).score(ctx), alpha=1.0, beta=beta)
    assert t.cost.shape == (2,) and np.isfinite(t.cost).all()
    if t.fallback:
        np.testing.assert_array_equal(t.cost, c_goal)


def test_total_cost_rejects_bad_weights():
    with pytest.raises(ValueError, match="beta"):
        total_cost(np.ones(2), np.ones(2), alpha=1.0, beta=-1.0)
    with pytest.raises(ValueError, match="both 0"):
        total_cost(np.ones(2), np.ones(2), alpha=0.0, beta=0.0)


# --- global planner -------------------------------------------------------------------------
def test_coarse_cell_cost_by_hand():
    """10 × 10 map cells per 0.5 m block; left block a 10° plane, right block 40°, then unknown."""
    x = (np.arange(30) + 0.5) * RES
    h = np.where(x < 0.5, math.tan(math.radians(10)) * x, math.tan(math.radians(40)) * x)
    h = np.tile(h, (10, 1))
    h[:, 20:] = np.nan
    params = GlobalPlannerParams(slope_weight=2.0, roughness_weight=10.0, unknown_cost=1.5)
    cost, known = coarse_cell_cost(Grid(h.astype(np.float32), RES), 10, params)
    # block 0: 1 + 2·tan 10° + 10·0 = 1.3527; block 1: 40° > 25° → max_cost 50; block 2: 1.5
    np.testing.assert_allclose(cost, [[1 + 2 * math.tan(math.radians(10)), 50.0, 1.5]], rtol=1e-4)
    np.testing.assert_array_equal(known, [[True, True, False]])


def test_cost_to_go_on_flat_ground_is_euclidean_within_the_octile_bound():
    """Flat known ground costs 1 per m: Dijkstra gives the octile distance between cells,
    max + (√2 − 1)·min of |dx|, |dy|, at most cos 22.5° + (√2 − 1)·sin 22.5° = 1.0824 times the
    Euclidean one. Cell discretisation adds: the goal sits up to res/√2 from its cell's centre,
    and bilinear lookup between centres overestimates a cone by < res/2, so with res = 0.5 m
        d − res ≤ lookup ≤ 1.0824·d + res."""
    grid = Grid(np.zeros((400, 400), np.float32), RES)  # 20 m × 20 m
    goal = (3.1, 4.2)
    ctg = CostToGoMap.build(grid, goal, coarse_resolution=0.5)
    xy = np.random.default_rng(0).uniform(0, 20, (2000, 2))
    d = np.hypot(xy[:, 0] - goal[0], xy[:, 1] - goal[1])
    got = ctg.lookup(xy[:, 0], xy[:, 1])
    assert (got >= d - 0.5).all()
    assert (got <= 1.0824 * d + 0.5).all()
    far = d > 8
    assert (got[far] / d[far]).max() < 1.0824 + 0.5 / 8
    # along an axis and the diagonal the octile metric is exact (up to the half-cell offsets)
    assert ctg.lookup(18.25, 4.25) == pytest.approx(15.0, abs=0.2)


def test_a_wall_forces_a_detour():
    """Wall of 40° blocks (max_cost) across y = 5 m, gap at x > 8.5 m; goal below, query above::

    y 10 ┌──────────┐
         │    q     │  q = (2.25, 7.25), straight distance to g 5 m
       5 ├████████··┤  wall (y 5.0-5.5), gap at x 8.5-10
         │    g     │  g = (2.25, 2.25)
       0 └──────────┘ 10 x
    """
    h = np.zeros((200, 200), np.float32)
    x = (np.arange(200) + 0.5) * RES
    wall = np.tan(np.radians(40)) * x  # 40° ramp: > max_slope_deg
    h[100:110, :170] = wall[:170]
    ctg = CostToGoMap.build(Grid(h, RES), (2.25, 2.25), coarse_resolution=0.5, max_cost=50.0)
    got = float(ctg.lookup(2.25, 7.25))
    # around the gap: ≥ (8.5 − 2.25) + (7.25 − 2.25) ≈ 11.3 m (Euclid via the gap corner)
    detour = math.hypot(8.75 - 2.25, 5.25 - 2.25) + math.hypot(8.75 - 2.25, 7.25 - 5.25)
    assert got >= detour - 0.5
    # through the wall it would cost 4.5 m of flat + 0.5 m × 50 = 29.5: the detour is cheaper
    assert got < 4.5 + 0.5 * 50
    assert np.isfinite(ctg.cost_to_go).all()  # the wall is costly, not impassable


def test_unknown_costs_more_than_flat_known_but_is_passable():
    h = np.zeros((40, 200), np.float32)  # 10 m × 2 m corridor along x
    h[:, 100:] = np.nan  # x ≥ 5 m unknown
    ctg = CostToGoMap.build(Grid(h, RES), (0.25, 0.75), coarse_resolution=0.5, unknown_cost=1.5)
    known_end = float(ctg.lookup(4.75, 0.75))  # 4.5 m of known flat: cost 4.5
    unknown_end = float(ctg.lookup(9.75, 0.75))  # + 0.25 m at the mixed edge + 4.75 m at 1.5
    assert known_end == pytest.approx(4.5, abs=1e-6)
    # the edge between the last known (1.0) and first unknown (1.5) cell costs 0.5 × 1.25
    assert unknown_end == pytest.approx(4.5 + 0.5 * 1.25 + 4.5 * 1.5, abs=1e-6)
    assert np.isfinite(unknown_end)


def test_goal_off_the_map_and_lookups_off_the_map():
    grid = Grid(np.zeros((200, 200), np.float32), RES)  # 10 m × 10 m
    ctg = CostToGoMap.build(grid, (40.0, 5.25), coarse_resolution=0.5, unknown_cost=1.5)
    # the right column's centre x = 9.75 m: 30.25 m of unknown ground to the goal, × 1.5
    assert float(ctg.lookup(9.75, 5.25)) == pytest.approx(1.5 * 30.25, abs=1e-6)
    # 5 m further from the goal on flat known ground adds 5 m
    assert float(ctg.lookup(4.75, 5.25)) == pytest.approx(1.5 * 30.25 + 5.0, abs=1e-6)
    # 2 m beyond the left border: the border value (x clamped to 0 → the 0.25 m centre:
    # 1.5·30.25 + 9.5) plus off_map_cost 50 × 2 m
    assert float(ctg.lookup(-2.0, 5.25)) == pytest.approx(1.5 * 30.25 + 9.5 + 100.0, abs=1e-6)
    # a goal off a corner: finite everywhere, and nearer cells cost less
    corner = CostToGoMap.build(grid, (-20.0, -30.0))
    assert np.isfinite(corner.cost_to_go).all()
    assert corner.lookup(0.25, 0.25) < corner.lookup(9.75, 9.75)


def test_block_mean_ignores_unknown_cells():
    """[[1, 3], [NaN, 5]] → mean of the known cells (1 + 3 + 5) / 3 = 3; an all-NaN block → NaN."""
    h = np.array([[1.0, 3.0, np.nan, np.nan], [np.nan, 5.0, np.nan, np.nan]])
    out = known_block_mean(h, 2)
    assert out.shape == (1, 2) and out[0, 0] == pytest.approx(3.0) and np.isnan(out[0, 1])


def test_coarse_roughness_keeps_planes_flat_and_bumps_rough():
    """Fitted on 0.1 m block means: a tilted plane still scores 0, and a rough patch keeps a
    roughness close to the full-resolution one (the 1 m fit smooths 5 cm detail anyway)."""
    from mlnav.planner.costs import Roughness

    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:200, 0:200] * 0.05
    plane = (0.2 * xx + 0.1 * yy).astype(np.float32)
    bumps = plane + (0.05 * np.sin(xx * 3.0) * np.cos(yy * 2.5)).astype(np.float32)
    poses = np.stack([rng.uniform(3, 7, 50), rng.uniform(3, 7, 50), np.zeros(50)], axis=1)
    idx = np.arange(50).reshape(5, 10)
    for height, rough in ((plane, False), (bumps, True)):
        vals = {}
        for res in (None, 0.1):
            ctx = make_ctx(Grid(height, 0.05), poses, idx)
            vals[res] = Roughness(resolution_m=res).pose_roughness(ctx)
        if rough:
            assert vals[0.1].mean() == pytest.approx(vals[None].mean(), rel=0.25)
            assert vals[0.1].mean() > 0.005
        else:
            # Partial blocks at the crop's edge have an off-centre mean: < 1 mm of residual.
            assert np.abs(vals[0.1]).max() < 1e-3 and np.median(vals[0.1]) < 1e-5
