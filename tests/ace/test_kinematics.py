import math

import numpy as np
import pytest

from mlnav.ace.kinematics import roll_separation, rover_state

R = 0.263  # wheel radius: wheel centres sit this high on flat ground at z = 0


def flat():
    return np.full(6, R)


def test_flat_ground_is_nominal(rover):
    s = rover_state(rover, flat())
    for q in (s.pitch, s.roll, s.rocker, s.bogie_left, s.bogie_right, s.z_origin):
        assert float(q) == pytest.approx(0.0, abs=1e-12)
    # zD on flat ground is the differential pivot height 0.893 m (docs/concepts.md, The rover).
    np.testing.assert_allclose(s.z_diff, [0.893, 0.893], atol=1e-9)
    np.testing.assert_allclose(s.belly_corner_heights(rover), rover.belly_height, atol=1e-9)


def test_raising_front_wheels_pitches_nose_up(rover):
    z = flat()
    z[[0, 3]] += 0.10  # front_left, front_right
    s = rover_state(rover, z)
    # Front 0.10 m up over a 1.185 + 1.075 m wheelbase: the body pitches up by a few degrees.
    assert 2.0 < math.degrees(float(s.pitch)) < 5.0
    assert float(s.roll) == pytest.approx(0.0, abs=1e-12)


def test_raising_left_wheels_rolls_left_side_up(rover):
    z = flat()
    z[:3] += 0.10  # all left wheels
    s = rover_state(rover, z)
    # zD_left - zD_right = 0.10 over the wheel-plane lever 2 × 1.1007 m → roll = 2.60°
    assert roll_separation(rover) == pytest.approx(2 * 1.1007, abs=1e-3)
    assert math.degrees(float(s.roll)) == pytest.approx(
        math.degrees(math.asin(0.1 / 2.2014)), abs=1e-3
    )
    assert float(s.pitch) == pytest.approx(0.0, abs=1e-12)
    # The body rises by half the lift at its centre line.
    assert float(s.z_origin) == pytest.approx(0.05, abs=0.005)


def test_rocker_and_bogie_signs(rover):
    z = flat()
    z[0] += 0.10  # left front up: left rocker turns nose-up relative to the right one
    assert float(rover_state(rover, z).rocker) > 0
    z = flat()
    z[1] += 0.10  # left middle wheel up: bogie rotates against the rocker
    s = rover_state(rover, z)
    assert float(s.bogie_left) > 0 and float(s.bogie_right) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("alpha_deg", [5.0, 10.0, 15.0])
def test_tilted_plane_pitch_and_roll_equal_slope(rover, alpha_deg):
    """Wheels on a plane rising along +x (pitch) or +y (roll) of the body."""
    t = math.tan(math.radians(alpha_deg))
    wx = rover.wheel_xy
    # Terrain heights at the wheels' nominal (level) positions differ by tan(α)·Δx, while the
    # tilted rover's wheelbase is foreshortened to cos(α)·Δx: the model reads asin(tan α),
    # slightly above α (15° → 15.54°): conservative.
    expected = math.degrees(math.asin(t))
    s = rover_state(rover, R + t * wx[:, 0])
    assert math.degrees(float(s.pitch)) == pytest.approx(expected, abs=0.05)
    s = rover_state(rover, R + t * wx[:, 1])
    assert math.degrees(float(s.roll)) == pytest.approx(expected, abs=0.05)


def test_diff_pivot_roll_lever_is_the_pivot_track(rover):
    import dataclasses

    spec = dataclasses.replace(rover, roll_lever="diff_pivot")
    z = flat()
    z[:3] += 0.10
    # With the pivot track as the lever: asin(0.10 / (2 × 0.7996)) = 3.585°
    assert math.degrees(float(rover_state(spec, z).roll)) == pytest.approx(3.585, abs=1e-3)


def test_vectorized_over_batches(rover):
    z = np.tile(flat(), (4, 3, 1))
    z[1, 2, 0] += 0.2
    s = rover_state(rover, z)
    assert s.pitch.shape == (4, 3)
    assert s.pitch[1, 2] > 0 and s.pitch[0, 0] == pytest.approx(0.0, abs=1e-12)


def test_overstretched_links_are_flagged(rover):
    z = flat()
    z[2] += 1.5  # rear wheel 1.5 m above the middle one: longer than the 1.075 m link
    assert bool(rover_state(rover, z).link_overstretched)
