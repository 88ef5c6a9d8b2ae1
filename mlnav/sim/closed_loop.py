"""The closed-loop rover simulator (docs/concepts.md, The closed loop): perceive → fuse → plan →
execute 1 m → check the truth → repeat, until the goal, a timeout, or too many cycles without a
passing path.

The planner sees only the fused map of what the rover perceived, and plans from the rover's
pose estimate; the rover perceives and moves from its true pose, and its motion is the planned
one slipped on the true terrain (:mod:`mlnav.sim.slip`). After every executed motion (turn in
place and drive) the rover's true state on the ground-truth terrain is checked along the whole
swept motion (:meth:`~mlnav.sim.truth.TruthChecker.check_motion`): a limit exceeded there is a
safety violation, which ends the trial as the worst outcome.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mlnav.grid import CEILING_LAYER, Grid, Pose
from mlnav.perception import MAP_FUSION, PerceptionConfig, fuse, perceive
from mlnav.planner.global_planner import CostToGoMap
from mlnav.planner.planner import CycleLog, Planner
from mlnav.sim.slip import Execution, SlipModel, SlipParams
from mlnav.sim.truth import TruthChecker

# A cycle whose ACE checks exceed this "overthinks" (docs/evaluation.md, Per-trial metrics).
OVERTHINK_CHECKS = 275


@dataclass(frozen=True)
class SimParams:
    goal_radius_m: float = 1.0
    execute_m: float = 1.0  # driven per cycle after the turn (ENav: ~1 m, then replan)
    max_cycles: int = 150
    max_distance_factor: float = 3.0  # timeout once driven > factor × straight-line distance
    max_stuck_cycles: int = 5  # consecutive cycles without a passing path
    # Before the first cycle the rover has seen the ground it stands on from its approach (a
    # view this far behind the start, as in the dataset): no drive starts on unseen ground.
    approach_view_m: float = 2.0
    fusion: str = MAP_FUSION  # how views merge into the rover's map (perception.fuse)
    # Execution error (mlnav/sim/slip.py); a mapping (the config's ``sim.slip``) is accepted.
    slip: SlipParams = SlipParams()

    def __post_init__(self) -> None:
        object.__setattr__(self, "slip", SlipParams.from_config(self.slip))


@dataclass
class TrialResult:
    """One drive: its outcome and per-cycle log (docs/concepts.md, The closed loop)."""

    outcome: str  # success | safety_violation | no_path | timeout_cycles | timeout_distance
    start: Pose
    goal: tuple[float, float]
    driven_m: float
    path: np.ndarray  # (N, 3) world poses the rover passed through
    cycles: list[CycleLog] = field(default_factory=list)
    violations: list[tuple[int, list[str]]] = field(default_factory=list)
    wall_s: float = 0.0
    goal_radius_m: float = 0.0  # the drive ends this close to the goal
    executions: list[Execution] = field(default_factory=list)  # every executed motion

    @property
    def success(self) -> bool:
        return self.outcome == "success"

    @property
    def straight_m(self) -> float:
        return math.hypot(self.goal[0] - self.start.x, self.goal[1] - self.start.y)

    def metrics(self) -> dict[str, Any]:
        """Per-trial metrics as docs/evaluation.md defines them. Path inefficiency (successes
        only) measures the straight line to the goal circle (straight − goal radius): a trial
        ends there."""
        checks = np.array([c.ace_checks for c in self.cycles], float)
        evaluated = np.array([c.search.paths_evaluated for c in self.cycles], float)
        first = [
            c.search.first_pass_rank for c in self.cycles if c.search.first_pass_rank is not None
        ]
        ms = np.array([c.timings_ms.get("total", np.nan) for c in self.cycles], float)
        straight = self.straight_m
        # The shortest drive that succeeds ends on the goal circle, goal_radius_m short of it.
        reach = max(straight - self.goal_radius_m, 1e-9)
        return {
            "outcome": self.outcome,
            "success": self.success,
            "safety_violations": len(self.violations),
            "cycles": len(self.cycles),
            "driven_m": self.driven_m,
            "straight_m": straight,
            "path_inefficiency_pct": (
                100.0 * (self.driven_m - reach) / reach
                if self.success and straight > self.goal_radius_m
                else float("nan")
            ),
            "ace_checks_per_cycle": float(checks.mean()) if checks.size else float("nan"),
            "overthink_rate_pct": 100.0 * float((checks > OVERTHINK_CHECKS).mean())
            if checks.size
            else float("nan"),
            "execution_checks_per_cycle": float(np.mean([c.execution_checks for c in self.cycles]))
            if self.cycles
            else float("nan"),
            "paths_evaluated_per_cycle": float(evaluated.mean())
            if evaluated.size
            else float("nan"),
            "first_pass_rank_mean": float(np.mean(first)) if first else float("nan"),
            "planning_ms_per_cycle": float(np.nanmedian(ms)) if ms.size else float("nan"),
            "heuristic_fallbacks": sum(c.heuristic_fallback is not None for c in self.cycles),
            **self.slip_metrics(),
            "wall_s": self.wall_s,
        }

    def slip_metrics(self) -> dict[str, float]:
        """What the ground did to the executed motions: along-track slip over the whole drive
        (1 − covered / planned drive length, %), the largest slip of one motion (%), and the
        largest distance (m) of the rover centre from its planned path (localization aside).
        NaN without a drive."""
        drives = [e for e in self.executions if e.planned_m > 0]
        if not drives:
            return {
                "slip_mean_pct": float("nan"),
                "slip_max_pct": float("nan"),
                "drift_max_m": float("nan"),
            }
        planned = sum(e.planned_m for e in drives)
        return {
            "slip_mean_pct": 100.0 * (1.0 - sum(e.executed_m for e in drives) / planned),
            "slip_max_pct": 100.0 * max(e.slip for e in drives),
            "drift_max_m": max(e.drift_m for e in drives),
        }


def empty_map(truth: Grid) -> Grid:
    """The rover's map before it has seen anything: the truth's lattice, all unknown."""
    nan = np.full(truth.shape, np.nan, np.float32)
    return Grid(nan, truth.resolution, truth.origin, {CEILING_LAYER: nan.copy()})


def check_start(checker: TruthChecker, start: Pose) -> None:
    """Refuse a start that already breaks a limit on the true terrain.

    Every motion's truth check includes its first pose, where the rover already stands; for
    cycle 0 that is the start, which no search checked, so such a start would be reported as
    cycle 0's violation although no plan caused it. (``sample_start_goal`` draws starts that
    pass ACE on the truth, hence are truth-safe.)
    """
    start_violations = checker.state(start.as_array()[None]).violations[0]
    if start_violations:
        raise ValueError(
            f"start {start} already violates {start_violations} on the true terrain: the rover "
            "cannot stand there; draw starts with mlnav.sim.drive.sample_start_goal (ACE "
            "passes on the truth) or move the start"
        )


def initial_map(
    truth: Grid,
    start: Pose,
    perception: PerceptionConfig,
    rng: np.random.Generator,
    params: SimParams,
) -> Grid:
    """The rover's map before its first cycle: empty, or the view from ``approach_view_m``
    back along the start heading (the approach the rover drove)."""
    rover_map = empty_map(truth)
    if params.approach_view_m > 0:
        c, s = math.cos(start.psi), math.sin(start.psi)
        back = Pose(
            start.x - params.approach_view_m * c, start.y - params.approach_view_m * s, start.psi
        )
        rover_map = fuse(
            rover_map, perceive(truth, back, perception, rng), inplace=True, method=params.fusion
        )
    return rover_map


def first_map(
    truth: Grid,
    start: Pose,
    perception: PerceptionConfig,
    rng: np.random.Generator,
    params: SimParams,
) -> Grid:
    """The map the rover plans its first cycle on: :func:`initial_map` and the view from the
    start, drawn from ``rng`` as :func:`run_trial` draws them."""
    rover_map = initial_map(truth, start, perception, rng, params)
    return fuse(
        rover_map, perceive(truth, start, perception, rng), inplace=True, method=params.fusion
    )


def run_trial(
    truth: Grid,
    start: Pose,
    goal: tuple[float, float],
    planner: Planner,
    perception: PerceptionConfig,
    rng: np.random.Generator,
    params: SimParams = SimParams(),
    truth_checker: TruthChecker | None = None,
) -> TrialResult:
    """Drive from ``start`` to ``goal`` on the true terrain ``truth``."""
    t0 = time.perf_counter()
    checker = truth_checker or TruthChecker(truth, planner.ace.rover)
    slip = SlipModel(params.slip, planner.ace.rover)
    check_start(checker, start)
    rover_map = initial_map(truth, start, perception, rng, params)
    pose = start
    trail = [start.as_array()]
    result = TrialResult(
        "timeout_cycles", start, goal, 0.0, np.empty((0, 3)), goal_radius_m=params.goal_radius_m
    )
    straight = result.straight_m
    stuck = 0
    for _ in range(params.max_cycles):
        if math.hypot(goal[0] - pose.x, goal[1] - pose.y) <= params.goal_radius_m:
            result.outcome = "success"
            break
        if result.driven_m > params.max_distance_factor * max(straight, 1.0):
            result.outcome = "timeout_distance"
            break
        rover_map = fuse(
            rover_map, perceive(truth, pose, perception, rng), inplace=True, method=params.fusion
        )
        t_global = time.perf_counter()
        cost_to_go = CostToGoMap.build(rover_map, goal, planner.costs.global_planner)
        global_ms = (time.perf_counter() - t_global) * 1e3
        # The rover plans from its pose estimate; the map is registered in the world frame.
        estimate = slip.localize(pose, rng)
        cycle = planner.plan(
            rover_map, estimate, goal, cost_to_go, params.goal_radius_m, params.execute_m
        )
        # The cycle's cost-to-go, beside the local planner's own timings ("total").
        cycle.timings_ms["global"] = global_ms
        result.cycles.append(cycle)
        if cycle.chosen is None:
            stuck += 1
            if stuck > params.max_stuck_cycles:
                result.outcome = "no_path"
                break
            continue
        stuck = 0
        motion = planner.motion(estimate, cycle.chosen, params.execute_m)
        # Defence in depth: the executed part of the path passed ACE on the rover's map, every
        # pose the search checked of it (the same poses, transformed the same way).
        if not planner.verify_executed(cycle, rover_map, params.execute_m):
            raise RuntimeError(
                f"planner chose path {cycle.chosen} whose executed poses fail ACE on the "
                "rover's map: a bug in the search, not an input error"
            )
        # The rover stops where its motion first comes within the goal radius.
        near = np.hypot(motion[:, 0] - goal[0], motion[:, 1] - goal[1]) <= params.goal_radius_m
        if near.any():
            motion = motion[: int(np.argmax(near)) + 1]
        # What the rover truly does: the motion replayed from its true pose, slipped.
        execution = slip.execute(truth, motion, estimate, pose, rng)
        result.executions.append(execution)
        motion = execution.poses
        state = checker.check_motion(motion)
        bad = [(len(result.cycles) - 1, v) for v in state.violations if v]
        trail.extend(motion)
        if bad:
            result.violations.extend(bad)
            result.outcome = "safety_violation"
            break
        step = np.hypot(*np.diff(motion[:, :2], axis=0).T).sum()
        result.driven_m += float(step)
        pose = Pose.from_array(motion[-1])
    if (
        result.outcome == "timeout_cycles"
        and math.hypot(goal[0] - pose.x, goal[1] - pose.y) <= params.goal_radius_m
    ):
        result.outcome = "success"  # reached with the last cycle's motion
    result.path = np.array(trail)
    result.wall_s = time.perf_counter() - t0
    return result
