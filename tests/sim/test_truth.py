"""Truth check: rigid wheels on the cell-centre terrain, rocker-bogie kinematics, swept motions."""

import math

import numpy as np
import pytest

from mlnav.grid import Grid, rotate
from mlnav.sim.truth import TruthChecker, attitude, densify_motion, roll_lever


def centre(grid, psi=0.0):
    x, y = grid.cell_to_world(grid.shape[0] // 2, grid.shape[1] // 2)
    return np.array([[x, y, psi]])


def plane(res: float, size_m: float, gx: float, gy: float) -> Grid:
    """Plane h = gx·(x − xc) + gy·(y − yc) about the map centre (small values: float32-exact)."""
    n = int(round(size_m / res))
    g = Grid(np.zeros((n, n), np.float32), res)
    x, y = g.cell_centers()
    xc, yc = g.cell_to_world(n // 2, n // 2)
    return Grid((gx * (x - xc) + gy * (y - yc)).astype(np.float32), res)


def test_flat_ground_is_safe_and_nominal(rover):
    """At 5 mm/cell and heading 0 every wheel centre (x = 1.185, 0, −1.075 m) lies over a
    cell-centre column, so each wheel touches a sample straight below its axle: exactly
    nominal."""
    g = Grid(np.zeros((800, 800), np.float32), 0.005)
    st = TruthChecker(g, rover).state(centre(g))
    assert st.safe[0] and st.violations[0] == []
    np.testing.assert_allclose(st.wheel_z[0], rover.wheel_radius, atol=1e-12)
    for q in (st.pitch, st.roll, st.rocker, st.bogie, st.tilt, st.z_origin):
        assert q[0] == pytest.approx(0.0, abs=1e-12)
    assert st.clearance[0] == pytest.approx(rover.belly_height, abs=1e-6)


def test_flat_ground_at_any_heading_sags_at_most_between_samples(rover):
    """The terrain is its samples: a wheel between cell centres sinks until its rim meets
    one. The sample nearest under the axle is ≤ res/√2 away (inside the footprint), so the
    sag is ≤ R − sqrt(R² − res²/2) = 2.4 mm at 5 cm/cell."""
    g = Grid(np.zeros((100, 100), np.float32), 0.05)
    poses = np.repeat(centre(g), 50, axis=0)
    poses[:, 2] = np.linspace(-math.pi, math.pi, 50)
    poses[:, :2] += np.random.default_rng(0).uniform(0, 0.05, (50, 2))
    st = TruthChecker(g, rover).state(poses)
    r = rover.wheel_radius
    sag = r - math.sqrt(r * r - 0.05**2 / 2)
    assert st.safe.all()
    assert (st.wheel_z <= r + 1e-12).all() and (st.wheel_z >= r - sag).all()
    assert np.abs(st.clearance - rover.belly_height).max() <= 2 * sag
    assert np.abs(st.pitch).max() < math.radians(0.2) and np.abs(st.roll).max() < math.radians(0.2)


@pytest.mark.parametrize("alpha_deg", [5.0, 14.0, 20.0])
def test_plane_along_the_heading_pitches_by_asin_tan_alpha(rover, alpha_deg):
    """Uphill plane at 5 mm/cell, heading 0, pose on a cell centre: every wheel centre
    (x = 1.185, 0, −1.075 m: whole cells) sits at the same place in its cell, so all six lift
    by the same amount, R(1/cos α − 1) up to the sampling (≤ (res/2)²/(2R cos³α) ≈ 1.4e-5 m).

    The wheels stand at their nominal horizontal positions and the kinematics read heights
    only, so heights x_i·tan α over rigid links read sin θ = tan α: θ = asin(tan α), exactly
    (14.44° at 14°, 21.34° at 20°): the model's pitch exceeds the plane's slope.
    """
    a = math.radians(alpha_deg)
    g = plane(0.005, 3.4, math.tan(a), 0.0)
    st = TruthChecker(g, rover).state(centre(g))
    plane_z = math.tan(a) * rover.wheel_xy[:, 0]  # under each wheel centre
    lift = st.wheel_z[0] - plane_z - rover.wheel_radius
    np.testing.assert_allclose(lift, rover.wheel_radius * (1 / math.cos(a) - 1), atol=2e-5)
    assert np.ptp(lift) < 1e-6
    assert st.pitch[0] == pytest.approx(math.asin(math.tan(a)), abs=1e-6)
    assert st.roll[0] == pytest.approx(0.0, abs=1e-9)
    assert st.rocker[0] == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("alpha_deg", [5.0, 14.0, 20.0])
def test_side_slope_rolls_by_about_asin_tan_alpha(rover, alpha_deg):
    """Left side uphill (heading 0, plane rising with y). Each wheel rests on its footprint's
    uphill edge, the highest cell-centre row with |t| ≤ w/2; where that row lands differs per
    wheel by < res, i.e. < res·tan α = 1.8 mm of height at 5 mm/cell and 20°, and the lever
    is linearised at flat ground (7e-5° at 20°): roll = asin(tan α) within 0.05°.
    """
    a = math.radians(alpha_deg)
    g = plane(0.005, 3.4, 0.0, math.tan(a))
    st = TruthChecker(g, rover).state(centre(g))
    assert math.degrees(st.roll[0]) == pytest.approx(math.degrees(math.asin(math.tan(a))), abs=0.05)
    assert abs(math.degrees(st.pitch[0])) < 0.05


def test_raising_front_wheels_pitches_nose_up_and_left_wheels_roll_left_up(rover):
    """Heading 90° (north): body forward = +y, body left = −x. A 10 cm plateau under the
    front wheels (body x > 0.8 m) → pitch > 0; under the left wheels (body y > 0.6 m) → roll > 0.

        front plateau (y > yc + 0.8)      left plateau (x < xc − 0.6)
        ########                          ##......
        ........   ^ heading              ##......
    """
    res = 0.005  # wheel centres over sample rows (see the flat-ground test)
    g = Grid(np.zeros((1000, 1000), np.float32), res)
    pose = centre(g, math.pi / 2)
    xc, yc = pose[0, :2]
    x, y = g.cell_centers()
    front = Grid(np.where(y > yc + 0.8, 0.1, 0.0).astype(np.float32), res)
    left = Grid(np.where(x < xc - 0.6, 0.1, 0.0).astype(np.float32), res)
    st_f = TruthChecker(front, rover).state(pose)
    st_l = TruthChecker(left, rover).state(pose)
    np.testing.assert_allclose(st_f.wheel_z[0, [0, 3]], rover.wheel_radius + 0.1, atol=1e-6)
    assert st_f.pitch[0] > math.radians(1) and abs(st_f.roll[0]) < 1e-9
    np.testing.assert_allclose(st_l.wheel_z[0, :3], rover.wheel_radius + 0.1, atol=1e-6)
    assert st_l.roll[0] > math.radians(1) and abs(st_l.pitch[0]) < 1e-9


def test_block_at_the_footprint_corner_lifts_the_wheel(rover):
    """Heading 45°; a 30 cm one-cell block whose centre lies at the front-left wheel's
    footprint corner, (s, t) ≈ (0.25, 0.15) m in the heading frame (|s| ≤ R = 0.263,
    |t| ≤ w/2 = 0.165), i.e. ≈ (0.07, 0.28) m east/north of the wheel centre. The wheel then
    rests on its rim over the block: z = 0.30 + sqrt(R² − s²) (≈ 0.38 m, vs R = 0.263).
    """
    res, psi = 0.05, math.radians(45)
    h = np.zeros((120, 120), np.float32)
    g0 = Grid(h, res)
    pose = centre(g0, psi)
    wheel = pose[0, :2] + rotate(rover.wheel_xy[0], psi)
    r, c = g0.world_to_cell(*(wheel + rotate(np.array([0.25, 0.15]), psi)))
    q = np.array(g0.cell_to_world(r, c))
    s, t = rotate(q - wheel, -psi)
    assert abs(s) <= rover.wheel_radius and abs(t) <= rover.wheel_width / 2 and s > 0.2
    flat = TruthChecker(g0, rover).state(pose)
    h = h.copy()
    h[r, c] = 0.30
    st = TruthChecker(Grid(h, res), rover).state(pose)
    expected = 0.30 + math.sqrt(rover.wheel_radius**2 - s**2)
    assert st.wheel_z[0, 0] == pytest.approx(expected, abs=1e-6)
    np.testing.assert_array_equal(st.wheel_z[0, 1:], flat.wheel_z[0, 1:])
    assert st.pitch[0] > 0 and st.roll[0] > 0  # front-left up: nose up, left up


def test_block_under_the_belly_fails_clearance(rover):
    h = np.zeros((800, 800), np.float32)  # 5 mm/cell: nominal on flat ground
    h[370:430, 370:430] = 0.45  # 0.60 m pan over a 0.45 m block: 0.15 m < 0.20 m
    g = Grid(h, 0.005)
    st = TruthChecker(g, rover).state(centre(g))
    assert st.violations[0] == ["clearance"]
    assert st.clearance[0] == pytest.approx(0.15, abs=1e-6)


def test_off_the_map_and_unknown_are_violations(rover):
    g = Grid(np.zeros((40, 40), np.float32), 0.05)
    assert "off_map" in TruthChecker(g, rover).state(np.array([[0.5, 0.5, 0.0]])).violations[0]
    h = np.zeros((100, 100), np.float32)
    h[50, 50] = np.nan  # under the belly
    g = Grid(h, 0.05)
    st = TruthChecker(g, rover).state(centre(g))
    assert st.off_map[0] and st.violations[0] == ["off_map"]


def test_densify_motion_spacing(rover):
    """A turn in place of 90°, a 1 m drive, then a turn across ±180° (170° → −170°)."""
    motion = np.array(
        [[0.0, 0.0, 0.0], [0.0, 0.0, math.pi / 2], [0.0, 1.0, math.pi / 2], [0.0, 1.0, 0.0]]
    )
    motion = np.vstack([motion, [[0.0, 1.0, math.radians(170)], [0.0, 1.0, math.radians(-170)]]])
    dense = densify_motion(motion, reach_m=1.6)
    for p in motion:  # the given poses are kept (headings mod 2π)
        same = np.isclose(dense[:, :2], p[:2]).all(axis=1)
        same &= np.isclose(np.cos(dense[:, 2] - p[2]), 1.0)
        assert same.any()
    step_psi = np.abs(np.diff(dense[:, 2]))
    assert step_psi.max() <= math.radians(2) + 1e-12
    # every wheel centre moves ≤ 5 cm between consecutive poses
    wheels = dense[:, None, :2] + rotate(rover.wheel_xy[None], dense[:, 2:3])
    assert np.hypot(*np.diff(wheels, axis=0).transpose(2, 0, 1)).max() <= 0.05 + 1e-12
    assert np.hypot(*np.diff(dense[:, :2], axis=0).T).max() <= 0.05 + 1e-12
    # 170° → −170° goes the short way, through 180°: 20°, not 340°
    assert dense[-1, 2] == pytest.approx(math.radians(190), abs=1e-12)  # unwrapped
    assert np.diff(dense[:, 2])[-1] > 0
    assert len(densify_motion(motion[:1])) == 1


def test_check_motion_sees_what_lies_between_the_poses(rover):
    """Two poses 2 m apart on flat ground, a 45 cm block midway under the belly's path."""
    h = np.zeros((140, 140), np.float32)
    h[68:72, 68:72] = 0.45
    g = Grid(h, 0.05)
    motion = np.array([[2.5, 3.5, 0.0], [4.5, 3.5, 0.0]])
    checker = TruthChecker(g, rover)
    assert checker.state(motion).safe.all()
    assert not checker.check_motion(motion).safe.all()


def test_kinematics_agree_with_mlnav_ace_kinematics(rover):
    """Cross-check: rigid-triangle rotations here vs ``φ + asin`` in mlnav.ace.kinematics, on
    random wheel heights within ±0.3 m of nominal (inside the mechanical range)."""
    from mlnav.ace.kinematics import roll_separation, rover_state

    rng = np.random.default_rng(0)
    z = rover.wheel_radius + rng.uniform(-0.3, 0.3, (20_000, 6))
    a, k = attitude(rover, z), rover_state(rover, z)
    assert not k.link_overstretched.any()
    assert roll_lever(rover) == pytest.approx(roll_separation(rover), rel=1e-8)
    for name in ("pitch", "roll", "rocker", "bogie_left", "bogie_right", "z_origin"):
        np.testing.assert_allclose(getattr(a, name), getattr(k, name), atol=1e-9, err_msg=name)
    np.testing.assert_allclose(a.z_diff, k.z_diff, atol=1e-9)
    np.testing.assert_allclose(a.tilt, k.tilt, atol=1e-9)
