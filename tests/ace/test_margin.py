"""ACE's decision margin: hand-derived values, and its sign is ACE's label."""

from __future__ import annotations

import numpy as np
import pytest

from mlnav.ace.ace import FAIL_GEOMETRY, FAIL_UNKNOWN
from mlnav.ace.margin import decision_margin
from mlnav.grid import Grid
from tests.ace.test_ace import RES, belly_block, centre_pose
from tests.conftest import rough_terrain


@pytest.mark.parametrize(
    ("block", "expected"),
    [
        # clearance 0.60 - 0.30 = 0.30 m against the 0.20 m limit, scale 0.60 - 0.20 = 0.40 m:
        # usage (0.20 - 0.30) / 0.40 = -0.25; the flat wheels' angles use 0: usage -1 each
        (0.30, -0.25),
        # clearance 0.15 m: violation (0.20 - 0.15) / 0.40 = +0.125, the only failing check
        (0.45, 0.125),
    ],
)
def test_margin_of_a_block_under_the_belly_is_its_clearance_share(ace, block, expected):
    grid = belly_block(block)
    result = ace.poses(grid, centre_pose(grid))
    assert decision_margin(result, ace.rover)[0] == pytest.approx(expected, abs=1e-4)


def test_flat_ground_is_a_whole_limit_from_failing(ace):
    grid = Grid(np.zeros((120, 120), np.float32), RES)
    result = ace.poses(grid, centre_pose(grid, psi=0.7))
    # every angle 0 (usage (0 - lim) / lim = -1); clearance 0.60 m: (0.20 - 0.60) / 0.40 = -1
    assert decision_margin(result, ace.rover)[0] == pytest.approx(-1.0, abs=1e-4)


@pytest.mark.parametrize("seed", [0, 1])
def test_margin_sign_is_the_label_and_nan_where_no_limit_decides(ace, seed):
    rng = np.random.default_rng(seed)
    height = rough_terrain(
        rng, (200, 200), relief=0.25, n_rocks=40, slope_deg=8.0, unknown_fraction=0.003
    )
    amap = ace.map(Grid(height, RES))
    margin = decision_margin(amap.result, ace.rover)
    bits = amap.result.fail_bits
    undecided = (bits & (FAIL_UNKNOWN | FAIL_GEOMETRY)) != 0
    assert np.array_equal(np.isnan(margin), undecided)
    decided = ~undecided
    assert decided.sum() > 10_000 and amap.fail[decided].any() and amap.passed[decided].any()
    assert np.array_equal(margin[decided] > 0, amap.fail[decided])
    assert margin.dtype == np.float32


def test_margin_needs_the_bounds(ace):
    grid = Grid(np.zeros((120, 120), np.float32), RES)
    with pytest.raises(ValueError, match=r"Ace.map\(grid\), not Ace.map\(grid, bounds=False\)"):
        decision_margin(ace.map(grid, bounds=False).result, ace.rover)
