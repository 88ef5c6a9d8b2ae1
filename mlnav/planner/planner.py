"""One ENav / MLNav planning cycle: rank the tree's paths, search them with ACE, choose one.

    tree → world poses (one vectorized transform) → paths cut at the goal circle
         → C_goal (traverse time + roughness + cost-to-go)      ┐
         → heuristic failure scores (one inference) → C_proxy   ┴→ C_total → order
         → ENav search: greedy ACE on the rover's map, per-cycle pose cache (inside a path
           in driving order, or fail-first by the heuristic with ``search.pose_order=risk``)
         → chosen path (every pose passed ACE, and so did the motion the rover would execute
           of it, verified every EXECUTION_CHECK_STEP_M / _RAD) or none

A heuristic that returns garbage (NaN, inf, a constant) is detected by ``total_cost``: the
cycle falls back to C_goal ordering and says so in its log. It cannot make the rover take a
path that failed ACE; it can only make the search longer.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from mlnav.ace.ace import Ace
from mlnav.grid import Grid, Pose, wrap_angle
from mlnav.planner.costs import CostContext, PlannerCosts
from mlnav.planner.enav import PlanResult, SearchParams, enav_search
from mlnav.planner.global_planner import CostToGoMap
from mlnav.planner.tree import PathCut, PathTree

# The search checks poses every 0.25 m (conf/tree); the motion the rover executes is verified
# at the truth check's spacing before it is chosen: every wheel moves at most 5 cm and the
# heading at most 2° between verified poses, so every pose driven through lies within
# ace.sweep_margin (half a step) of one (conf/ace/default.yaml).
EXECUTION_CHECK_STEP_M = 0.05
EXECUTION_CHECK_STEP_RAD = math.radians(2.0)


@dataclass
class CycleLog:
    """What one planning cycle did (the per-trial metrics of docs/evaluation.md come from these)."""

    pose: Pose
    search: PlanResult
    poses_world: np.ndarray  # (U, 3) the tree's poses in the world this cycle
    order: np.ndarray  # (P,) ranking used
    heuristic_fallback: str | None  # why the heuristic's ranking was dropped, if it was
    timings_ms: dict[str, float] = field(default_factory=dict)
    # (P,) poses per path as this cycle cut them at the goal circle; None: no path reached it
    n_poses: np.ndarray | None = None
    execution_checks: int = 0  # ACE poses of the executed-motion verification
    vetoed: int = 0  # passing paths whose executed motion failed the verification

    @property
    def chosen(self) -> int | None:
        return self.search.chosen

    @property
    def ace_checks(self) -> int:
        return self.search.ace_checks

    def path_pose_ids(self, tree: PathTree, path: int) -> np.ndarray:
        """Tree pose indices of ``path`` in driving order, as this cycle used it (cut at the
        goal circle)."""
        n = tree.n_poses[path] if self.n_poses is None else self.n_poses[path]
        return tree.path_pose_index[path, :n]


class Planner:
    """ENav's local planner with a pluggable heuristic (``none`` = Baseline ENav)."""

    def __init__(
        self,
        tree: PathTree,
        ace: Ace,
        costs: PlannerCosts,
        heuristic,
        search: SearchParams | None = None,
    ):
        self.tree = tree
        self.ace = ace
        self.costs = costs
        self.heuristic = heuristic
        self.search = search or SearchParams()
        # Largest distance of a wheel from the rover's centre: a turn moves it farthest.
        self._wheel_reach = float(np.hypot(*ace.rover.wheel_xy.T).max())

    def plan(
        self,
        grid: Grid,
        pose: Pose,
        goal_xy: tuple[float, float],
        cost_to_go: CostToGoMap | None = None,
        goal_radius_m: float = 0.0,
        execute_m: float = 1.0,
    ) -> CycleLog:
        """Plan on the rover's map ``grid`` from ``pose`` towards ``goal_xy``.

        With ``goal_radius_m`` > 0 (the simulator's: the drive ends inside that circle) every
        path is cut after its first pose inside the circle: costed, ACE-checked and executed
        only up to there (:meth:`~mlnav.planner.tree.PathTree.cut_at`). A path is chosen only
        if its first ``execute_m`` (and its turn) also pass at the verification spacing."""
        t = {}
        t0 = time.perf_counter()
        tree = self.tree
        poses_w = tree.to_world(pose)
        cut = tree.cut_at(
            np.hypot(poses_w[:, 0] - goal_xy[0], poses_w[:, 1] - goal_xy[1]) <= goal_radius_m
            if goal_radius_m > 0
            else None
        )
        if cost_to_go is None:
            cost_to_go = CostToGoMap.build(grid, goal_xy, self.costs.global_planner)
        t1 = time.perf_counter()
        t["global_planner"] = (t1 - t0) * 1e3
        scores = None
        if self.costs.beta > 0:
            scores = self.heuristic.failure_scores(grid, pose, poses_w)
        t2 = time.perf_counter()
        t["heuristic"] = (t2 - t1) * 1e3
        ctx = self.cost_context(grid, pose, goal_xy, cost_to_go, scores, poses_w, cut)
        c_goal, total = self.costs.rank(ctx)
        # Stable sort: equal costs keep the tree's order, so runs repeat exactly.
        order = np.argsort(total.cost, kind="stable")
        t3 = time.perf_counter()
        t["ranking"] = (t3 - t2) * 1e3
        # The cells the tree's poses read, not the whole map (equal values, a fraction of the
        # time); a pose outside them (none of the tree's) makes ACE filter the whole map.
        filtered = self.ace.filtered(grid, around=poses_w)

        def check(ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            res = self.ace.poses(grid, poses_w[ids], filtered=filtered)
            return res.passed, res.cost.astype(np.float64)

        # Fail-first needs scores the ranking trusted (no fallback: then they are finite, one
        # per pose, as total_cost checked); after a fallback, driving order.
        risk = None
        if self.search.pose_order == "risk" and scores is not None and not total.fallback:
            risk = scores
        verified: dict[tuple[int, ...], bool] = {}
        tally = {"checks": 0, "vetoed": 0}

        def vet(path: int) -> bool:
            # Paths sharing their turn and first arc execute the same motion: verified once.
            key = tuple(self.executed_pose_ids(path, execute_m, cut.n_poses).tolist())
            if key not in verified:
                motion = self.executed_motion(pose, path, execute_m, cut.n_poses)
                ok = bool(self.ace.poses(grid, motion, filtered=filtered).passed.all())
                verified[key] = ok
                tally["checks"] += len(motion)
            tally["vetoed"] += not verified[key]
            return verified[key]

        result = enav_search(
            order,
            cut.path_pose_index,
            cut.n_poses,
            c_goal,
            check,
            len(tree.poses),
            self.search,
            pose_risk=risk,
            vet=vet,
        )
        t4 = time.perf_counter()
        t["ace_search"] = (t4 - t3) * 1e3
        t["total"] = (t4 - t0) * 1e3
        # Kept until the next cycle for verify_executed (not in the log: it is map-sized).
        log = CycleLog(
            pose,
            result,
            poses_w,
            order,
            total.reason if total.fallback else None,
            t,
            cut.n_poses if cut.any_reached else None,
            execution_checks=tally["checks"],
            vetoed=tally["vetoed"],
        )
        self._last_check = (log, filtered)
        return log

    def cost_context(
        self,
        grid: Grid,
        pose: Pose,
        goal_xy: tuple[float, float],
        cost_to_go: CostToGoMap,
        scores: np.ndarray | None,
        poses_world: np.ndarray | None = None,
        cut: PathCut | None = None,
    ) -> CostContext:
        """What the cost terms see this cycle: the tree in the world at ``pose``, its paths
        as ``cut`` at the goal (whole if None)."""
        tree = self.tree
        cut = cut or tree.cut_at()
        return CostContext(
            poses_world=tree.to_world(pose) if poses_world is None else poses_world,
            path_pose_index=cut.path_pose_index,
            n_poses=cut.n_poses,
            length=cut.length,
            turn_angle=tree.turn_angle,
            end_pose_world=tree.to_world(pose, cut.end_pose),
            grid=grid,
            goal_xy=goal_xy,
            cost_to_go=cost_to_go,
            failure_scores=scores,
            reached_goal=cut.reached if cut.any_reached else None,
        )

    def executed_pose_ids(
        self, path: int, distance_m: float, n_poses: np.ndarray | None = None
    ) -> np.ndarray:
        """Tree pose indices that executing ``path`` for ``distance_m`` covers: its turn poses
        and its arc poses up to that distance, within the path as a cycle cut it at the goal
        (``n_poses`` (P,), as :attr:`CycleLog.n_poses`; None: whole paths)."""
        tree = self.tree
        n = tree.n_poses[path] if n_poses is None else n_poses[path]
        ids = tree.path_pose_index[path, :n]
        n_turn = tree.n_turn_poses[path]
        driven = ids[n_turn:]
        return np.concatenate(
            [ids[:n_turn], driven[tree.pose_distance[driven] <= distance_m + 1e-9]]
        )

    def executed_motion(
        self, pose: Pose, path: int, distance_m: float, n_poses: np.ndarray | None = None
    ) -> np.ndarray:
        """World poses (K, 3) of executing ``path`` from ``pose``: its turn in place, then
        the first ``distance_m`` of driving (stopping where a cycle's cut at the goal,
        ``n_poses`` as in :meth:`executed_pose_ids`, ends the path), at most
        EXECUTION_CHECK_STEP_M of wheel motion and EXECUTION_CHECK_STEP_RAD of heading apart."""
        tree = self.tree
        turn = float(wrap_angle(tree.turn_angle[path]))
        step = min(EXECUTION_CHECK_STEP_RAD, EXECUTION_CHECK_STEP_M / self._wheel_reach)
        n_turn = int(math.ceil(abs(turn) / step - 1e-9))
        headings = turn * np.arange(1, n_turn + 1) / max(n_turn, 1)
        turning = np.stack([np.zeros(n_turn), np.zeros(n_turn), headings], axis=1)
        length = float(tree.length[path])
        if n_poses is not None and n_poses[path] < tree.n_poses[path]:
            length = float(tree.pose_distance[tree.path_pose_index[path, n_poses[path] - 1]])
        d = min(distance_m, length)
        # Driving: the arc turns the rover, so a wheel at reach ρ moves ds·(1 + ρ|κ|) per ds.
        # The arcs the drive enters (so paths sharing their executed part sample it alike).
        starts = np.concatenate([[0.0], np.cumsum(tree.arc_lengths[path])[:-1]])
        kappa = float(np.abs(tree.curvatures[path][starts < d]).max()) if d > 0 else 0.0
        ds = EXECUTION_CHECK_STEP_M / (1.0 + self._wheel_reach * kappa)
        ds = min(ds, EXECUTION_CHECK_STEP_RAD / kappa) if kappa > 0 else ds
        n_drive = int(math.ceil(d / ds - 1e-9))
        s = d * np.arange(0, n_drive + 1) / max(n_drive, 1)
        driving = tree.pose_along(path, s) if d > 0 else np.empty((0, 3))
        body = np.concatenate([turning, driving])
        return tree.to_world(pose, body)

    def verify_executed(self, cycle: CycleLog, grid: Grid, distance_m: float) -> bool:
        """Re-check with ACE, independently of the search's cache, the motion that executing
        the cycle's chosen path for ``distance_m`` drives through, at the verification spacing
        (defence in depth)."""
        if cycle.chosen is None:
            return False
        last = getattr(self, "_last_check", None)
        # The cycle's own filters if this is the cycle just planned (the map has not changed).
        same = last is not None and last[0] is cycle and last[1].grid is grid
        filtered = last[1] if same else self.ace.filtered(grid)
        motion = self.executed_motion(cycle.pose, cycle.chosen, distance_m, cycle.n_poses)
        return bool(self.ace.poses(grid, motion, filtered=filtered).passed.all())

    def motion(self, pose: Pose, path: int, distance_m: float) -> np.ndarray:
        """World poses the rover passes through executing ``path``: its turn in place, then
        the first ``distance_m`` of driving (exact end point)."""
        tree = self.tree
        turn_ids = tree.path_pose_index[path, : tree.n_turn_poses[path]]
        body = np.concatenate([tree.poses[turn_ids], tree.prefix(path, distance_m)])
        return tree.to_world(pose, body)
