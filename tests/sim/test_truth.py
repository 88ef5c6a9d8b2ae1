"""Truth check: the exact state on the ground truth, and its agreement with ACE."""

import math

import numpy as np
import pytest

from mlnav.grid import Grid
from mlnav.sim.truth import TruthChecker
from tests.conftest import random_poses, rough_terrain


def centre(grid, psi=0.0):
    x, y = grid.cell_to_world(grid.shape[0] // 2, grid.shape[1] // 2)
    return np.array([[x, y, psi]])


def test_flat_ground_is_safe_and_nominal(rover):
    g = Grid(np.zeros((100, 100), np.float32), 0.05)
    st = TruthChecker(g, rover).state(centre(g))
    assert st.safe[0] and st.violations[0] == []
    assert st.clearance[0] == pytest.approx(rover.belly_height)
    assert st.pitch[0] == pytest.approx(0.0, abs=1e-12)


def test_steep_plane_violates_pitch(rover):
    t = math.tan(math.radians(28))
    g = Grid(np.tile(t * np.arange(100) * 0.05, (100, 1)).astype(np.float32), 0.05)
    st = TruthChecker(g, rover).state(centre(g, 0.0))
    # the true pitch is the plane's: asin(tan 28°)-ish ≈ 32°, over the 25° limit
    assert "pitch" in st.violations[0] and math.degrees(st.pitch[0]) > 25


def test_rock_under_the_belly_violates_clearance(rover):
    h = np.zeros((100, 100), np.float32)
    h[47:53, 47:53] = 0.45  # 0.60 m pan over a 0.45 m block: 0.15 m < 0.20 m
    g = Grid(h, 0.05)
    st = TruthChecker(g, rover).state(centre(g))
    assert st.violations[0] == ["clearance"] and st.clearance[0] == pytest.approx(0.15, abs=1e-6)


def test_off_the_map_is_a_violation(rover):
    g = Grid(np.zeros((40, 40), np.float32), 0.05)
    assert "off_map" in TruthChecker(g, rover).state(np.array([[0.5, 0.5, 0.0]])).violations[0]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ace_pass_on_the_true_map_implies_truth_safe(ace, seed):
    """ACE on the truth itself is conservative: every pose it passes is truly safe."""
    rng = np.random.default_rng(seed)
    g = Grid(rough_terrain(rng, (140, 140), relief=0.08, n_rocks=20, slope_deg=6.0 * seed), 0.05)
    poses = random_poses(rng, g, 400, 1.8)
    passed = ace.poses(g, poses).passed
    st = TruthChecker(g, ace.rover).state(poses[passed])
    assert passed.sum() > 5
    assert st.safe.all(), [v for v in st.violations if v][:5]
    # and the truth check is not vacuous here: some ACE-failing poses are truly unsafe too
    assert not TruthChecker(g, ace.rover).state(poses[~passed]).safe.all()
