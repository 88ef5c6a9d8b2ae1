"""ACE is conservative: wherever the wheels actually rest inside their boxes, the rover state
(point kinematics) lies inside the ACE bounds (docs/concepts.md, ACE). Zero exceptions are
allowed."""

import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mlnav.ace.ace import FAIL_GEOMETRY, AceParams, propagate_bounds
from mlnav.ace.kinematics import rover_state
from mlnav.grid import Grid
from tests.conftest import random_poses, rough_terrain

TOL = 2e-5  # bounds are computed in float32


def _pan_clearance(rover, footprint, s, belly_max, tilt=None):
    """True lowest (pan height - terrain max) over the belly rectangles: (S, N). ``tilt``
    (S, N, 2): the reference plane's slopes along and across, under which ``belly_max``
    is read (0 if None)."""
    ex, ey, ny = footprint.belly_edges_x, footprint.belly_edges_y, footprint.belly_ny
    worst = None
    for ix in range(footprint.belly_nx):
        for iy in range(ny):
            for xb in (ex[ix], ex[ix + 1]):
                for yb in (ey[iy], ey[iy + 1]):
                    v = (
                        s.body_point_height(rover, xb, yb, rover.belly_height)
                        - belly_max[ix * ny + iy]
                    )
                    if tilt is not None:
                        v = v - (xb * tilt[..., 0] + yb * tilt[..., 1])
                    worst = v if worst is None else np.minimum(worst, v)
    return worst


def _violations(rover, res, z, belly_max, footprint, tilt=None):
    """Count samples z (S, N, 6) whose true state leaves the bounds of ``res`` (N,)."""
    s = rover_state(rover, z)
    clearance = _pan_clearance(rover, footprint, s, belly_max, tilt)  # (S, N)
    checks = [
        s.pitch < res.pitch_min - TOL,
        s.pitch > res.pitch_max + TOL,
        s.roll < res.roll_min - TOL,
        s.roll > res.roll_max + TOL,
        np.abs(s.rocker) > res.rocker + TOL,
        np.abs(s.bogie_left) > res.bogie + TOL,
        np.abs(s.bogie_right) > res.bogie + TOL,
        s.tilt > res.tilt + TOL,
        clearance < res.clearance - TOL,
    ]
    return int(np.sum([c.sum() for c in checks])), [int(c.sum()) for c in checks]


def _sample_inside(rng, z_lo, z_hi, n_samples):
    """(S, N, K) heights inside [z_lo, z_hi] (K, N); 30 % of coordinates on a face."""
    u = rng.uniform(size=(n_samples, z_lo.shape[1], z_lo.shape[0]))
    snap = rng.uniform(size=u.shape) < 0.3
    u = np.where(snap, np.round(u), u)
    return z_lo.T[None] + u * (z_hi - z_lo).T[None]


def test_conservative_on_random_terrains_1e5_samples(ace):
    rover = ace.rover
    rng = np.random.default_rng(2024)
    total, bad = 0, 0
    for t in range(5):
        grid = Grid(
            rough_terrain(
                rng, (140, 140), relief=0.05 + 0.05 * t, n_rocks=10 + 8 * t, slope_deg=4.0 * t
            ),
            0.05,
        )
        poses = random_poses(rng, grid, 1800, 1.7)
        b = ace.wheel_height_bounds(grid, poses)
        z_lo, z_hi, belly_max, unknown, side_lo, side_hi = b[:6]
        res = ace.poses(grid, poses)
        keep = ~unknown & ((res.fail_bits & FAIL_GEOMETRY) == 0)
        # Each side's three wheels take one shift from [side_lo, side_hi] on top of their box.
        side = _sample_inside(rng, side_lo[:, keep], side_hi[:, keep], 20)  # (S, N, 2)
        z = _sample_inside(
            rng, z_lo[:, keep].astype(np.float64), z_hi[:, keep].astype(np.float64), 20
        )
        z += np.repeat(side, 3, axis=-1)
        tilt = _sample_inside(rng, b.tilt_lo[:, keep], b.tilt_hi[:, keep], 20)  # (S, N, 2)
        sub = type(res)(**{k: v[keep] for k, v in res.__dict__.items()})
        n_bad, per_check = _violations(rover, sub, z, belly_max[:, keep], ace.footprint, tilt)
        total += z.shape[0] * z.shape[1]
        bad += n_bad
        assert n_bad == 0, f"terrain {t}: violations per check {per_check}"
    assert total >= 100_000, total
    assert bad == 0


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    spread=st.floats(0.0, 0.35),
    width=st.floats(0.0, 0.25),
)
def test_propagation_is_conservative_for_any_boxes(ace, seed, spread, width):
    """Arbitrary wheel boxes (not only those a map produces), sampled inside and at corners."""
    rover, fp = ace.rover, ace.footprint
    rng = np.random.default_rng(seed)
    n = 200
    z_lo = rover.wheel_radius + rng.uniform(-spread, spread, (6, n))
    z_hi = z_lo + rng.uniform(0, width, (6, n))
    belly = rng.uniform(-0.2, 0.3, (len(fp.belly_xy), n))
    res = propagate_bounds(rover, AceParams(), fp, z_lo, z_hi, belly, np.zeros(n, bool))
    keep = (res.fail_bits & FAIL_GEOMETRY) == 0
    sub = type(res)(**{k: v[keep] for k, v in res.__dict__.items()})
    z = _sample_inside(rng, z_lo[:, keep], z_hi[:, keep], 30)
    bad, per_check = _violations(rover, sub, z, belly[:, keep], fp)
    assert bad == 0, per_check


def test_bounds_are_attained_at_box_corners(ace):
    """The closed-form pitch, roll, rocker and bogie bounds are exact: some corner of the
    2⁶ wheel-height box reaches each of them (monotonicity, docs/concepts.md, ACE)."""
    rover, fp = ace.rover, ace.footprint
    rng = np.random.default_rng(7)
    n = 40
    z_lo = rover.wheel_radius + rng.uniform(-0.15, 0.15, (6, n))
    z_hi = z_lo + rng.uniform(0, 0.15, (6, n))
    belly = np.zeros((len(fp.belly_xy), n))
    res = propagate_bounds(rover, AceParams(), fp, z_lo, z_hi, belly, np.zeros(n, bool))
    corners = np.array(list(itertools.product([0, 1], repeat=6)))  # (64, 6)
    z = np.where(corners[:, None, :] == 1, z_hi.T[None], z_lo.T[None])  # (64, N, 6)
    s = rover_state(rover, z)
    np.testing.assert_allclose(s.pitch.max(0), res.pitch_max, atol=1e-9)
    np.testing.assert_allclose(s.pitch.min(0), res.pitch_min, atol=1e-9)
    np.testing.assert_allclose(s.roll.max(0), res.roll_max, atol=1e-9)
    np.testing.assert_allclose(s.roll.min(0), res.roll_min, atol=1e-9)
    np.testing.assert_allclose(np.abs(s.rocker).max(0), res.rocker, atol=1e-9)
    bogie = np.maximum(np.abs(s.bogie_left), np.abs(s.bogie_right)).max(0)
    np.testing.assert_allclose(bogie, res.bogie, atol=1e-9)
