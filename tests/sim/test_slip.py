"""Imperfect execution (mlnav/sim/slip.py): slip grows uphill, every error stays inside its
bound, ACE's margin covers the bound, and the simulator checks and records the true motion."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from mlnav.grid import Grid, Pose, rotate
from mlnav.planner.tree import load_tree
from mlnav.sim.closed_loop import SimParams, run_trial
from mlnav.sim.slip import SlipModel, SlipParams
from mlnav.sim.truth import TruthChecker
from tests.conftest import rough_terrain
from tests.sim.test_safety import PERCEPTION, Garbage, make_planner

CONF = Path(__file__).resolve().parents[2] / "conf"
EXACT = SlipParams(enabled=False)


def plane(slope_deg: float, shape: tuple[int, int] = (240, 240), res: float = 0.05) -> Grid:
    """A plane rising ``slope_deg`` towards +x (world)."""
    rows, cols = np.mgrid[0 : shape[0], 0 : shape[1]]
    x = (cols + 0.5) * res
    return Grid((math.tan(math.radians(slope_deg)) * x).astype(np.float32), res)


def straight(pose: Pose, length: float = 1.0, step: float = 0.25) -> np.ndarray:
    """World poses of a straight drive of ``length`` from ``pose`` (``pose`` first)."""
    s = np.arange(0.0, length + 1e-9, step)
    return np.stack(
        [
            pose.x + s * math.cos(pose.psi),
            pose.y + s * math.sin(pose.psi),
            np.full_like(s, pose.psi),
        ],
        axis=1,
    )


def wheels(rover, poses: np.ndarray) -> np.ndarray:
    """World wheel centres (K, 6, 2) at poses (K, 3)."""
    return poses[:, None, :2] + rotate(rover.wheel_xy[None], poses[:, 2:3])


def carry(poses: np.ndarray, src: Pose, dst: Pose) -> np.ndarray:
    """``poses`` moved rigidly so that ``src`` lands on ``dst``."""
    dpsi = dst.psi - src.psi
    xy = rotate(poses[:, :2] - [src.x, src.y], dpsi) + [dst.x, dst.y]
    return np.column_stack([xy, poses[:, 2] + dpsi])


def test_defaults_are_the_config():
    cfg = OmegaConf.to_container(OmegaConf.load(CONF / "sim" / "default.yaml"))
    assert SlipParams.from_config(cfg["slip"]) == SlipParams()
    assert SimParams(**cfg) == SimParams()
    assert SimParams(**cfg).slip.enabled  # execution error is on by default


def test_bad_keys_and_values_are_refused():
    with pytest.raises(ValueError, match="along_max"):
        SlipParams(along_max=1.0)
    with pytest.raises(ValueError, match="loc_xy_m"):
        SlipParams(loc_xy_m=-0.01)
    with pytest.raises(ValueError):
        SlipParams.from_config({"slope_gain": 0.1})


def test_plane_fit_slopes(rover):
    model = SlipModel(SlipParams(), rover)
    truth = plane(10.0)
    fwd, left = model.slopes(truth, np.array([[6.0, 6.0, 0.0], [6.0, 6.0, math.pi / 2]]))
    t = math.tan(math.radians(10.0))
    # facing +x the ground rises ahead; facing +y it rises to the right (−y body)
    np.testing.assert_allclose(fwd, [t, 0.0], atol=3e-3)
    np.testing.assert_allclose(left, [0.0, -t], atol=3e-3)


@pytest.mark.parametrize("slope_deg", [0.0, 10.0])
def test_deterministic_per_seed(rover, slope_deg):
    model, truth = SlipModel(SlipParams(), rover), plane(slope_deg)
    start = Pose(5.0, 6.0, 0.3)

    def run(seed):
        rng = np.random.default_rng(seed)
        est = model.localize(start, rng)
        return model.execute(truth, straight(est), est, start, rng).poses

    np.testing.assert_array_equal(run(4), run(4))
    assert not np.array_equal(run(4), run(5))


def test_slip_grows_uphill(rover):
    model = SlipModel(SlipParams(), rover)
    p = model.params
    rng = np.random.default_rng(0)

    def mean_slip(truth, psi):
        start = Pose(6.0, 6.0, psi)
        return np.mean(
            [model.execute(truth, straight(start), start, start, rng).slip for _ in range(200)]
        )

    flat, up, down = (
        mean_slip(plane(0.0), 0.0),
        mean_slip(plane(10.0), 0.0),
        mean_slip(plane(10.0), math.pi),
    )
    # flat: clip(U(-0.02, 0.02), 0) has mean 0.02 / 4 = 0.005; 10° up: 0.01 · 10 = 0.1 (± noise)
    assert flat <= p.along_noise / 2
    assert down <= p.along_noise / 2
    assert up == pytest.approx(10 * p.along_per_slope_deg, abs=p.along_noise / 2)
    # the model itself: none on flat ground without noise, capped on steep slopes
    assert model.along_slip(0.0, 0.0) == 0.0 and model.along_slip(-20.0, 0.0) == 0.0
    assert model.along_slip(80.0, p.along_noise) == p.along_max
    assert model.lateral_slip(0.0) == 0.0 and model.lateral_slip(45.0) == p.lateral_max


def test_slip_keeps_the_rover_on_its_path_on_a_slope(rover):
    """Without heading, turn, lateral and localization error, an uphill drive comes up short
    on the planned line."""
    params = SlipParams(
        heading_per_m_deg=0, turn_error_frac=0, lateral_max=0, loc_xy_m=0, loc_heading_deg=0
    )
    model, truth = SlipModel(params, rover), plane(12.0)
    start = Pose(5.0, 6.0, 0.0)
    e = model.execute(truth, straight(start), start, start, np.random.default_rng(1))
    np.testing.assert_allclose(e.poses, e.on_path, atol=1e-12)
    np.testing.assert_allclose(e.poses[:, 1], 6.0, atol=1e-12)
    assert e.poses[-1, 0] - 5.0 == pytest.approx(1.0 - e.slip, abs=1e-9)
    assert 0.10 <= e.slip <= 0.14  # 12° · 1 %/° ± 2 %


def test_localization_error_is_bounded(rover):
    model = SlipModel(SlipParams(), rover)
    p, rng, true = model.params, np.random.default_rng(2), Pose(3.0, 4.0, 1.0)
    est = [model.localize(true, rng) for _ in range(2000)]
    d = np.hypot([e.x - 3.0 for e in est], [e.y - 4.0 for e in est])
    h = np.abs([e.psi - 1.0 for e in est])
    assert d.max() <= p.loc_xy_m and h.max() <= math.radians(p.loc_heading_deg)
    assert d.max() > 0.9 * p.loc_xy_m  # the whole disk is drawn, not a point
    assert model.localize(true, rng) != model.localize(true, rng)  # redrawn every call


def test_wheel_displacement_never_exceeds_its_bound(rover):
    """Over many draws of tree paths, terrains up to 25° in any direction and errors, every
    true wheel centre stays within the bound of the same wheel of the planned pose at the same
    along-path position, and the heading within the heading bound."""
    model = SlipModel(SlipParams(), rover)
    tree = load_tree("default")
    bound_m, bound_rad = model.wheel_displacement_bound(rover, 1.0, math.pi)
    rng = np.random.default_rng(3)
    worst_m = worst_rad = 0.0
    for i in range(300):
        truth = Grid(rough_terrain(rng, (240, 240), relief=0.05, n_rocks=0, slope_deg=i % 26), 0.05)
        true = Pose(rng.uniform(5, 7), rng.uniform(5, 7), rng.uniform(-math.pi, math.pi))
        est = model.localize(true, rng)
        path = int(rng.integers(tree.n_paths))
        turn_ids = tree.path_pose_index[path, : tree.n_turn_poses[path]]
        body = np.concatenate([tree.poses[turn_ids], tree.prefix(path, 1.0)])
        motion = tree.to_world(est, body)
        e = model.execute(truth, motion, est, true, rng)
        planned = carry(e.on_path, true, est)  # the planned motion at the true progress
        gap = np.linalg.norm(wheels(rover, e.poses) - wheels(rover, planned), axis=-1)
        dpsi = np.abs(np.angle(np.exp(1j * (e.poses[:, 2] - planned[:, 2]))))
        worst_m, worst_rad = max(worst_m, gap.max()), max(worst_rad, dpsi.max())
        assert e.drift_m <= bound_m
    assert worst_m <= bound_m and worst_rad <= bound_rad, (worst_m, worst_rad)
    assert worst_m > 0.3 * bound_m  # the bound is not vacuous
    # 0.01 + 2.592 · (0.1° + 0.1 % · 180°) + 0.2°/m · (1/2 + 1.592) + 0.008 = 0.0380 m
    assert bound_m == pytest.approx(0.0380, abs=1e-4)
    assert math.degrees(bound_rad) == pytest.approx(0.1 + 0.18 + 0.2)


def test_ace_margin_covers_the_execution_error(rover):
    """ACE's pose margin and heading margin (conf/ace) cover the worst execution error of one
    cycle of the default simulator (conf/sim) with the tree's largest turn in place."""
    ace = OmegaConf.to_container(OmegaConf.load(CONF / "ace" / "default.yaml"))
    if "pose_margin" not in ace or "heading_margin_deg" not in ace:
        pytest.skip("conf/ace/default.yaml has no pose_margin / heading_margin_deg keys")
    sim = SimParams(**OmegaConf.to_container(OmegaConf.load(CONF / "sim" / "default.yaml")))
    tree = OmegaConf.load(CONF / "tree" / "default.yaml")
    displacement, heading = SlipModel(sim.slip, rover).wheel_displacement_bound(
        rover, sim.execute_m, math.radians(float(tree.max_turn_deg))
    )
    assert ace["pose_margin"] >= displacement
    assert ace["heading_margin_deg"] >= math.degrees(heading)


def test_disabled_is_exact(rover):
    model, truth = SlipModel(EXACT, rover), plane(15.0)
    start = Pose(5.0, 6.0, 0.0)
    rng = np.random.default_rng(0)
    assert model.localize(start, rng) is start
    motion = straight(start)
    e = model.execute(truth, motion, start, start, rng)
    assert e.poses is motion and e.slip == 0.0 and e.drift_m == 0.0
    assert model.wheel_displacement_bound(rover, 1.0, math.pi) == (0.0, 0.0)
    assert rng.uniform() == np.random.default_rng(0).uniform()  # no draw consumed


class RecordingChecker(TruthChecker):
    """The truth checker, keeping every batch of poses it checks."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.checked: list[np.ndarray] = []

    def check_motion(self, motion):
        self.checked.append(np.array(motion))
        return super().check_motion(motion)


def _trial(ace, truth, slip: SlipParams, seed: int = 0):
    planner = make_planner(ace, Garbage("constant", np.random.default_rng(0), None), 0)
    checker = RecordingChecker(truth, ace.rover)
    start, goal = Pose(4.0, 6.0, 0.0), (10.0, 6.0)
    trial = run_trial(
        truth,
        start,
        goal,
        planner,
        PERCEPTION,
        np.random.default_rng(seed),
        SimParams(max_cycles=4, slip=slip),
        truth_checker=checker,
    )
    return trial, planner, checker


def test_disabled_slip_executes_the_plan_exactly(ace):
    """Slip off: each cycle plans from the true pose, and the trail is exactly the planned
    motions (planner.motion from the cycle's pose), one after the other."""
    trial, planner, checker = _trial(ace, plane(6.0), EXACT)
    assert trial.violations == [] and len(trial.executions) >= 3
    pose, trail = trial.start, [trial.start.as_array()]
    for cycle, e in zip(trial.cycles, trial.executions, strict=True):
        assert cycle.pose == pose
        motion = planner.motion(pose, cycle.chosen, 1.0)
        np.testing.assert_array_equal(e.poses, motion)
        trail.extend(motion)
        pose = Pose.from_array(motion[-1])
    np.testing.assert_array_equal(trial.path, np.array(trail))
    assert trial.metrics()["slip_mean_pct"] == 0.0 and trial.metrics()["drift_max_m"] == 0.0


def test_the_truth_check_and_the_trail_see_the_true_motion(ace):
    """Slip on, uphill: the truth checker checks the slipped motion (not the planned one), the
    trail and driven_m follow the true poses, and the next cycle starts from the true end pose
    (its plan from an estimate near it)."""
    slip = SlipParams()
    trial, planner, checker = _trial(ace, plane(8.0), slip, seed=1)
    assert trial.violations == [] and len(trial.executions) >= 3
    motions = checker.checked  # every executed motion, swept densely by the checker
    assert len(motions) == len(trial.executions)
    driven, trail = 0.0, [trial.start.as_array()]
    for i, (cycle, e, checked) in enumerate(
        zip(trial.cycles, trial.executions, motions, strict=True)
    ):
        np.testing.assert_array_equal(checked, e.poses)
        planned = planner.motion(cycle.pose, cycle.chosen, 1.0)
        assert not np.allclose(e.poses, planned)  # slipped: not the plan
        trail.extend(e.poses)
        driven += float(np.hypot(*np.diff(e.poses[:, :2], axis=0).T).sum())
        if i + 1 < len(trial.cycles):
            nxt = trial.cycles[i + 1].pose
            assert math.hypot(nxt.x - e.poses[-1, 0], nxt.y - e.poses[-1, 1]) <= slip.loc_xy_m
    np.testing.assert_array_equal(trial.path, np.array(trail))
    assert trial.driven_m == pytest.approx(driven, rel=1e-12)
    m = trial.metrics()
    # 8° uphill: 8 % ± 2 % along-track slip on the drive towards +x
    assert 4.0 <= m["slip_mean_pct"] <= 12.0 and 0 < m["drift_max_m"] < 0.04
    assert trial.driven_m < sum(e.planned_m for e in trial.executions)
