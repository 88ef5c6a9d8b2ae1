"""Craters: the radial profile, the size-frequency draw, the placement on the grid."""

import numpy as np
import pytest

from mlnav.terrain.craters import (
    CraterParams,
    Craters,
    crater_profile,
    crater_relief,
    sample_craters,
)


def test_profile_by_hand():
    depth, rim = 0.3, 0.1
    # Centre: rim - (depth + rim) = -depth; rim crest at r = R: +rim; r = 3R: 0.
    z = crater_profile(np.array([0.0, 1.0, 3.0, 5.0]), depth, rim)
    np.testing.assert_allclose(z, [-0.3, 0.1, 0.0, 0.0], atol=1e-12)
    # Continuous across the rim: just outside equals just inside.
    inside, outside = crater_profile(np.array([1 - 1e-9, 1 + 1e-9]), depth, rim)
    assert inside == pytest.approx(outside, abs=1e-6)


def test_crater_lands_on_its_cell():
    # A D = 2 m crater centred at world (1.25, 3.75) on 0.5 m cells, origin (0, 0): that is the
    # centre of cell row = floor(3.75 / 0.5) = 7, col = floor(1.25 / 0.5) = 2 (row grows
    # with y), so that cell is the floor, exactly -depth.
    crater = Craters(*(np.array([v]) for v in (1.25, 3.75, 2.0, 0.2, 0.05)))
    z = crater_relief((16, 8), 0.5, (0.0, 0.0), crater)
    assert np.unravel_index(np.argmin(z), z.shape) == (7, 2)
    assert z[7, 2] == pytest.approx(-0.2)
    # Beyond 3 radii (3 m) nothing changes: row 15's centre is 7.75 - 3.75 = 4 m north.
    assert not np.any(z[15])


def test_count_and_sizes_follow_the_power_law():
    params = CraterParams(enabled=True, density_per_100m2=2.0, d_min_m=1.0, d_max_m=10.0)
    craters = sample_craters((0, 200, 0, 200), np.random.default_rng(0), params)
    # Expected count: 2 / 100 m^2 * (1 - 10^-2) * 40000 m^2 = 792.
    assert len(craters) == pytest.approx(792, rel=0.1)
    # N(>= 2 m) / N(>= 1 m) = (2^-2 - 10^-2) / (1 - 10^-2) = 0.2424.
    assert np.mean(craters.diameter >= 2.0) == pytest.approx(0.2424, abs=0.04)
    assert craters.diameter.min() >= 1.0 and craters.diameter.max() <= 10.0
