"""The planner verifies the motion it would execute at the truth's spacing before choosing it:
the search's vet (mlnav/planner/enav.py) and the planner's dense executed motion."""

import math

import numpy as np
from omegaconf import OmegaConf

from mlnav.ace.ace import Ace, AceParams
from mlnav.ace.rover import CONF_DIR, load_rover
from mlnav.grid import Grid, Pose
from mlnav.planner.costs import PlannerCosts
from mlnav.planner.enav import SearchParams, enav_search, enav_search_reference
from mlnav.planner.heuristics import build_heuristic
from mlnav.planner.planner import EXECUTION_CHECK_STEP_M, EXECUTION_CHECK_STEP_RAD, Planner
from mlnav.planner.tree import load_tree, tree_names


def test_a_vetoed_path_is_not_chosen_and_the_search_goes_on():
    """Paths 0-3 all pass their poses; the vet refuses path 1 (the best C_goal).

    † (threshold 0): path 0 passes first but path 1 would not be chosen anyway — order puts
    path 1 first, so † takes it only if vetted: vetoed, it goes on to path 0.
    """
    idx = np.array([[0, 1, 2], [0, 3, 4], [0, 5, 6], [0, 7, 8]])
    n = np.full(4, 3)
    check = lambda ids: (np.ones(len(ids), bool), np.zeros(len(ids)))  # noqa: E731
    asked = []

    def vet(p):
        asked.append(p)
        return p != 1

    order = np.array([1, 0, 2, 3])
    c_goal = np.array([1.0, 0.0, 2.0, 3.0])
    for params in (SearchParams(min_ace_checks=0), SearchParams(min_ace_checks=9)):
        asked.clear()
        fast = enav_search(order, idx, n, c_goal, check, 9, params, vet=vet)
        assert fast.chosen == 0 and 1 in asked
        ref = enav_search_reference(
            order, idx, n, c_goal, lambda u: (True, 0.0), params, vet=lambda p: p != 1
        )
        assert ref.chosen == fast.chosen and ref.ace_checks == fast.ace_checks
        np.testing.assert_array_equal(ref.eval_passed, fast.eval_passed)
    # Only candidates for the best are vetted: path 2 and 3 (worse C_goal) never are.
    assert set(asked) <= {0, 1}


def planner(tree_name="default"):
    rover = load_rover()
    ace = Ace(rover, AceParams(), 0.05)
    costs = PlannerCosts.from_config(OmegaConf.load(CONF_DIR / "planner" / "default.yaml"))
    heuristic = build_heuristic({"kind": "none"}, ace=ace)
    return Planner(load_tree(tree_name), ace, costs, heuristic, SearchParams(min_ace_checks=0))


def test_executed_motion_is_dense_enough_for_the_sweep_margin():
    """Every wheel moves ≤ 5 cm and the heading ≤ 2° between consecutive verified poses, so
    every pose driven through lies within ace.sweep_margin (2.5 cm, half a step) of one."""
    for name in tree_names():
        p = planner(name)
        tree = p.tree
        wheels = p.ace.rover.wheel_xy
        pose = Pose(3.0, -2.0, 0.7)
        for path in range(0, tree.n_paths, max(1, tree.n_paths // 97)):
            m = p.executed_motion(pose, path, 1.0)
            c, s = np.cos(m[:, 2]), np.sin(m[:, 2])
            w = m[:, None, :2] + np.stack(
                [c[:, None] * wheels[:, 0] - s[:, None] * wheels[:, 1],
                 s[:, None] * wheels[:, 0] + c[:, None] * wheels[:, 1]], axis=-1
            )  # fmt: skip
            steps = np.hypot(*np.diff(w, axis=0).transpose(2, 0, 1)).max(initial=0)
            dpsi = np.abs(np.angle(np.exp(1j * np.diff(m[:, 2])))).max(initial=0)
            assert steps <= EXECUTION_CHECK_STEP_M + 1e-9
            assert dpsi <= EXECUTION_CHECK_STEP_RAD + 1e-9
            # it ends where the executed motion ends: the turn, then 1 m along the path
            np.testing.assert_allclose(m[-1], p.motion(pose, path, 1.0)[-1], atol=1e-9)
    cfg = OmegaConf.load(CONF_DIR / "ace" / "default.yaml")
    assert cfg.sweep_margin >= EXECUTION_CHECK_STEP_M / 2
    assert cfg.heading_margin_deg >= math.degrees(EXECUTION_CHECK_STEP_RAD) / 2


def test_plan_verifies_the_chosen_motion_and_counts_it():
    grid = Grid(np.zeros((300, 300), np.float32), 0.05)
    p = planner()
    log = p.plan(grid, Pose(7.5, 7.5, 0.0), (12.0, 7.5))
    assert log.chosen is not None and log.vetoed == 0
    assert log.execution_checks >= len(p.executed_motion(log.pose, log.chosen, 1.0))
    assert p.verify_executed(log, grid, 1.0)


def test_paths_sharing_their_executed_part_verify_the_same_poses():
    """The vet caches by the executed part: paths with the same turn and first arc (they differ
    only after 3 m) must give the same dense motion for the first metre."""
    p = planner()
    tree = p.tree
    pose = Pose(1.0, 2.0, 0.3)
    cut = tree.cut_at()
    by_key = {}
    for path in range(tree.n_paths):
        key = tuple(p.executed_pose_ids(path, 1.0, cut.n_poses).tolist())
        motion = p.executed_motion(pose, path, 1.0, cut.n_poses)
        if key in by_key:
            np.testing.assert_array_equal(by_key[key], motion)
        by_key[key] = motion
    assert len(by_key) < tree.n_paths  # paths do share executed parts
