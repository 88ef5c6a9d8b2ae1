"""Safety is absolute: no heuristic — random, adversarial, constant, NaN or inf — may make
the rover execute a path that failed ACE on its map or break a limit on the true terrain. A
bad heuristic may only cost ACE checks."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, example, given, reject, settings
from hypothesis import strategies as st

from mlnav.ace.ace import Ace
from mlnav.grid import Grid, Pose
from mlnav.perception import PerceptionConfig
from mlnav.planner.costs import PlannerCosts
from mlnav.planner.enav import SearchParams
from mlnav.planner.heuristics import OracleHeuristic
from mlnav.planner.planner import Planner
from mlnav.planner.tree import load_tree
from mlnav.sim.closed_loop import SimParams, run_trial
from mlnav.sim.slip import SlipParams
from tests.conftest import rough_terrain


class Garbage:
    """Heuristics that lie: ``kind`` random | adversarial | constant | nan | inf | wrong_shape."""

    def __init__(self, kind: str, rng: np.random.Generator, oracle: OracleHeuristic):
        self.kind, self.rng, self.oracle, self.name = kind, rng, oracle, kind

    def failure_scores(self, grid, pose, poses_world):
        n = len(poses_world)
        if self.kind == "random":
            return self.rng.uniform(0, 1, n)
        if self.kind == "adversarial":  # the truth inverted: the worst paths rank first
            return 1.0 - self.oracle.failure_scores(grid, pose, poses_world)
        if self.kind == "constant":
            return np.full(n, 0.5)
        if self.kind == "nan":
            s = self.rng.uniform(0, 1, n)
            s[self.rng.uniform(size=n) < 0.3] = np.nan
            return s
        if self.kind == "inf":
            return np.where(self.rng.uniform(size=n) < 0.5, np.inf, -np.inf)
        return np.zeros(n + 3)  # wrong_shape


PERCEPTION = PerceptionConfig()  # defaults: 10 m range, occlusion, range-dependent noise
# The rover executes exactly what it planned: these tests are about the heuristic and the search.
EXACT = SlipParams(enabled=False)


def standable_start(ace: Ace, truth: Grid, x: float, y: float, psi: float) -> Pose:
    """The pose nearest (x, y) at heading ``psi`` where ACE passes on the truth (so the rover
    can stand there, as :func:`mlnav.sim.drive.sample_start_goal` requires): (x, y) itself, else
    the first of rings of 8 points 0.25 m, 0.5 m, ... 1.5 m out. A random terrain may put a rock
    under a fixed start; run_trial refuses a start that already breaks a limit."""
    cands = [(x, y)] + [
        (x + d * np.cos(a), y + d * np.sin(a))
        for d in np.arange(0.25, 1.51, 0.25)
        for a in np.arange(8) * np.pi / 4
    ]
    poses = np.array([(cx, cy, psi) for cx, cy in cands])
    ok = ace.poses(truth, poses).passed
    if not ok.any():
        raise ValueError(f"no pose within 1.5 m of ({x}, {y}) passes ACE on this terrain")
    return Pose(*map(float, poses[int(np.argmax(ok))]))


def make_planner(ace, heuristic, min_checks, pose_order="driving", beta=60.0):
    costs = PlannerCosts.from_config({"beta": beta})
    return Planner(
        load_tree("default"),
        ace,
        costs,
        heuristic,
        SearchParams(min_ace_checks=min_checks, budget_checks=4000, pose_order=pose_order),
    )


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**31 - 1),
    kind=st.sampled_from(["random", "adversarial", "constant", "nan", "inf", "wrong_shape"]),
    slope=st.floats(0.0, 12.0),
    rocks=st.integers(5, 40),
    min_checks=st.sampled_from([0, 275]),
    pose_order=st.sampled_from(["driving", "risk"]),
)
# Regression: the executed motion's start pose (the rover's own, never searched) once tripped
# the simulator's ACE assertion; it now checks exactly the searched poses it executes.
@example(seed=45, kind="random", slope=0.0, rocks=33, min_checks=0, pose_order="driving")
# Regression: the fixed start (4, 4) put the middle-left wheel on a 0.45 m rock (true bogie 31°
# > 20°, ACE fails it too); the truth check of cycle 0's motion, which includes the pose the
# rover stands on, reported that as a safety violation no plan had caused. The start is now
# drawn where ACE passes on the truth, and run_trial refuses an unsafe start.
@example(seed=1484634, kind="random", slope=0.0, rocks=8, min_checks=0, pose_order="driving")
def test_no_heuristic_can_cause_an_unsafe_motion(
    ace: Ace, seed, kind, slope, rocks, min_checks, pose_order
):
    rng = np.random.default_rng(seed)
    truth = Grid(rough_terrain(rng, (260, 260), relief=0.06, n_rocks=rocks, slope_deg=slope), 0.05)
    oracle = OracleHeuristic(ace, crop_size=320)
    planner = make_planner(ace, Garbage(kind, rng, oracle), min_checks, pose_order)
    try:
        start, goal = standable_start(ace, truth, 4.0, 4.0, 0.78), (9.5, 9.5)
    except ValueError:
        reject()  # rocks all around (4, 4): no trial to drive on this terrain
    trial = run_trial(
        truth, start, goal, planner, PERCEPTION, rng, SimParams(max_cycles=8, slip=EXACT)
    )
    # run_trial itself raises if an executed pose failed ACE on the rover's map.
    assert trial.violations == [], trial.violations
    assert trial.outcome != "safety_violation"
    if kind in ("nan", "inf", "wrong_shape"):
        # garbage is detected and the cycle falls back to C_goal ordering (a constant per-pose
        # score is no garbage: summed along paths it still penalises long turns)
        assert all(c.heuristic_fallback for c in trial.cycles)


def test_garbage_costs_checks_not_safety(ace):
    """On one terrain: the adversarial heuristic needs more ACE checks than the oracle, and
    both drives are safe."""
    rng = np.random.default_rng(3)
    truth = Grid(rough_terrain(rng, (300, 300), relief=0.05, n_rocks=30), 0.05)
    oracle = OracleHeuristic(ace, crop_size=320)
    start, goal = Pose(4.0, 4.0, 0.78), (11.0, 11.0)
    out = {}
    for name, h in (("oracle", oracle), ("adversarial", Garbage("adversarial", rng, oracle))):
        trial = run_trial(
            truth,
            start,
            goal,
            make_planner(ace, h, 0),
            PERCEPTION,
            np.random.default_rng(0),
            SimParams(max_cycles=12, slip=EXACT),
        )
        assert trial.violations == []
        out[name] = trial.metrics()["ace_checks_per_cycle"]
    assert out["adversarial"] > 2 * out["oracle"], out


def test_fail_first_drives_the_same_path(ace):
    """With min_ace_checks 0 a path passes iff all its poses pass, whatever their order, so
    fail-first must drive exactly the same poses as driving order (its check counts are
    measured by benchmarks/bench_pose_order.py)."""
    rng = np.random.default_rng(7)  # a rock field: cycles with failing paths, then no path
    truth = Grid(rough_terrain(rng, (300, 300), relief=0.02, n_rocks=120), 0.05)
    start, goal = Pose(4.0, 4.0, 0.78), (11.0, 11.0)
    out = {}
    for order in ("driving", "risk"):
        trial = run_trial(
            truth,
            start,
            goal,
            make_planner(ace, OracleHeuristic(ace, crop_size=320), 0, order),
            PERCEPTION,
            np.random.default_rng(0),
            SimParams(max_cycles=10, slip=EXACT),
        )
        assert trial.violations == []
        out[order] = trial
    a, b = out["driving"], out["risk"]
    assert len(a.cycles) >= 3
    assert [c.chosen for c in a.cycles] == [c.chosen for c in b.cycles]
    assert [c.pose for c in a.cycles] == [c.pose for c in b.cycles]
    checks = {k: [c.ace_checks for c in t.cycles] for k, t in out.items()}
    assert checks["risk"] != checks["driving"]  # the orders did check differently


def test_verify_executed_rechecks_the_executed_poses(ace):
    """On the map it planned on, the chosen path's executed poses pass; on a map with a block
    under every executed pose they fail (the re-check can fail, it is not the search's cache)."""
    flat = Grid(np.zeros((240, 240), np.float32), 0.05)
    planner = make_planner(ace, Garbage("constant", np.random.default_rng(0), None), 0)
    pose = Pose(6.0, 6.0, 0.0)
    cycle = planner.plan(flat, pose, (11.0, 6.0))
    assert cycle.chosen is not None and planner.verify_executed(cycle, flat, 1.0)
    blocked = Grid(np.full((240, 240), np.nan, np.float32), 0.05)  # nothing known: all fail
    assert not planner.verify_executed(cycle, blocked, 1.0)


def test_a_goal_beside_the_rover_is_reached_not_circled(ace):
    """Regression (paper trial benign-0020): every 6 m path of the default tree ends ≥ 5 m from
    its start, so costed whole (cost-to-go at the path's end) none ends near a goal 2.5 m to
    the rover's side and it circled it until the distance timeout. Cut at the goal circle, a
    path that enters it costs only the drive there."""
    from omegaconf import OmegaConf

    from mlnav.planner.heuristics import NoHeuristic
    from tests.planner.test_costs import CONF

    cfg = OmegaConf.to_container(OmegaConf.load(CONF / "planner" / "default.yaml"))
    planner = Planner(
        load_tree("default"),
        ace,
        PlannerCosts.from_config(cfg),
        NoHeuristic(),
        SearchParams(min_ace_checks=275),
    )
    flat = Grid(np.zeros((300, 300), np.float32), 0.05)
    start, goal = Pose(7.0, 7.0, np.pi / 2), (9.5, 7.0)
    trial = run_trial(
        flat, start, goal, planner, PERCEPTION, np.random.default_rng(0), SimParams(max_cycles=10)
    )
    assert trial.outcome == "success" and len(trial.cycles) <= 3, trial.metrics()
    assert trial.driven_m < 3.0 and trial.violations == []
    # The cycles cut the paths (the first one reaching the goal) and checked only the cut part.
    c = trial.cycles[0]
    assert c.n_poses is not None and c.n_poses[c.chosen] < planner.tree.n_poses[c.chosen]


def test_an_unsafe_start_is_refused(ace):
    """A start that already breaks a limit on the truth is an input error, not a safety
    violation of cycle 0's motion (which would blame a plan for where the rover was put)."""
    import pytest

    from mlnav.sim.truth import TruthChecker

    height = np.zeros((240, 240), np.float32)
    truth = Grid(height, 0.05)
    start = Pose(6.0, 6.0, 0.0)
    # a 0.45 m block under the middle-left wheel (body (0, +1.1845) at psi = 0)
    r, c = truth.world_to_cell(np.array([6.0]), np.array([6.0 + 1.1845]))
    height[int(r[0]) - 4 : int(r[0]) + 5, int(c[0]) - 4 : int(c[0]) + 5] = 0.45
    assert "bogie" in TruthChecker(truth, ace.rover).state(start.as_array()[None]).violations[0]
    planner = make_planner(ace, Garbage("constant", np.random.default_rng(0), None), 0)
    with pytest.raises(ValueError, match="already violates"):
        run_trial(truth, start, (11.0, 6.0), planner, PERCEPTION, np.random.default_rng(0))
