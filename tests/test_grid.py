"""Map conventions (docs/concepts.md, Conventions), each pinned by a small drawn example."""

import numpy as np
import pytest

from mlnav.grid import Grid, Pose, channel_of_heading, heading_of_channel, rotate, wrap_angle


def test_cell_centres_and_row_direction():
    """A 2 × 3 grid at 0.5 m/cell with origin (10, 20):

    y=21.0 +-----+-----+-----+
           | 1,0 | 1,1 | 1,2 |   row 1 is north of row 0
    y=20.5 +-----+-----+-----+
           | 0,0 | 0,1 | 0,2 |   cell (0, 0): centre (10.25, 20.25)
    y=20.0 +-----+-----+-----+
         x=10.0  10.5  11.0  11.5
    """
    g = Grid(np.arange(6, dtype=np.float32).reshape(2, 3), 0.5, (10.0, 20.0))
    assert g.cell_to_world(0, 0) == (10.25, 20.25)
    assert g.cell_to_world(1, 2) == (11.25, 20.75)
    r, c = g.world_to_cell(np.array([10.01, 11.49, 10.6]), np.array([20.01, 20.99, 20.4]))
    assert r.tolist() == [0, 1, 0] and c.tolist() == [0, 2, 1]
    assert g.extent == (10.0, 11.5, 20.0, 21.0)
    assert g.height_at(np.array(11.3), np.array(20.8)) == 5.0  # row 1, col 2
    assert np.isnan(g.height_at(np.array(9.0), np.array(20.1)))


def test_cell_edges_belong_to_the_upper_cell():
    g = Grid(np.zeros((4, 4), np.float32), 0.05)
    # 0.15 / 0.05 is 2.9999999999999996 in floats: the point on the edge must be cell 3.
    r, c = g.world_to_cell(np.array(0.15), np.array(0.15))
    assert (int(r), int(c)) == (3, 3)


def test_heading_channels():
    """Channel k faces psi_k = k·45°, CCW from +x (east).

        2 (N)
    3   ^   1
    4 <-+-> 0 (E)
    5   v   7
        6
    """
    assert heading_of_channel(0) == 0.0
    assert heading_of_channel(2) == pytest.approx(np.pi / 2)
    assert channel_of_heading(np.pi / 2) == 2
    assert channel_of_heading(-np.pi / 4) == 7
    assert channel_of_heading(np.radians(200)) == 4
    assert channel_of_heading(np.radians(359)) == 0
    assert wrap_angle(3 * np.pi) == pytest.approx(-np.pi)


def test_body_to_world_rotation():
    """Heading north: the rover's left (+y body) points west (-x world)."""
    np.testing.assert_allclose(rotate(np.array([0.0, 1.0]), np.pi / 2), [-1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(rotate(np.array([1.0, 0.0]), np.pi / 2), [0.0, 1.0], atol=1e-12)


def test_rover_centric_crop():
    """A 5 × 5 crop around the rover in a 4 × 4 map: the rover's cell lands at (2, 2) and
    cells outside the map are unknown.

        crop rows (north up)        map cells
        4: ? ? ? ? ?
        3: ? . . . .                 rover in map cell (1, 1)
        2: ? . R . .
        1: ? . . . .
        0: ? ? ? ? ?
    """
    h = np.arange(16, dtype=np.float32).reshape(4, 4)
    g = Grid(h, 1.0)
    x, y = g.cell_to_world(1, 1)
    crop = g.crop_centered(x, y, 5)
    assert crop.shape == (5, 5)
    assert crop.height[2, 2] == h[1, 1]
    assert np.isnan(crop.height[0]).all() and np.isnan(crop.height[:, 0]).all()
    assert crop.height[4, 4] == h[3, 3]
    assert crop.origin == (-1.0, -1.0)
    # The crop's world coordinates agree with the map's.
    assert crop.height_at(np.array(x), np.array(y)) == g.height_at(np.array(x), np.array(y))


def test_resample_keeps_area_and_mean():
    rng = np.random.default_rng(0)
    g = Grid(rng.normal(size=(40, 60)).astype(np.float32), 0.1, (5.0, -3.0))
    fine = g.resampled(0.05)
    assert fine.shape == (80, 120) and fine.size_m == pytest.approx(g.size_m)
    coarse = g.resampled(0.2)
    assert coarse.shape == (20, 30)
    assert float(np.nanmean(coarse.height)) == pytest.approx(float(g.height.mean()), abs=1e-5)


def test_bad_grids_raise_clear_errors():
    with pytest.raises(ValueError, match="2-D"):
        Grid(np.zeros((2, 3, 4)), 0.05)
    with pytest.raises(ValueError, match="resolution"):
        Grid(np.zeros((2, 3)), 0.0)


def test_pose_round_trip():
    p = Pose(1.0, 2.0, 0.5)
    assert Pose.from_array(p.as_array()) == p


def test_crop_carries_layers():
    h = np.zeros((4, 4), np.float32)
    g = Grid(
        h, 1.0, layers={"ceiling": np.ones((4, 4), np.float32), "count": np.ones((4, 4), np.int32)}
    )
    crop = g.crop(-1, -1, 3, 3)
    assert np.isnan(crop.layers["ceiling"][0, 0]) and crop.layers["ceiling"][1, 1] == 1.0
    assert crop.layers["count"][0, 0] == 0 and crop.layers["count"][2, 2] == 1
