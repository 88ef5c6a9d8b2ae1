"""ACE's reference plane (mlnav/ace/footprint.py): the closed forms against brute force, and
what the plane buys on bare slopes."""

import math

import numpy as np
import pytest

from mlnav.ace.ace import GRADIENT_STEP, Ace, AceParams, reference_gradient
from mlnav.ace.footprint import plane_across, plane_along, plane_range, profile
from mlnav.ace.rover import load_rover
from mlnav.grid import Grid

RES = 0.05
R, HW = 0.263, 0.165


def _brute_along(u, g, e_d, e_r, n=801):
    d = np.linspace(-e_d, e_d, n)[:, None]
    delta = np.linspace(-e_r, e_r, 81)[None, :]
    s = u - d - delta
    value = np.where(np.abs(s) <= R, profile(s, R) - g * d, -np.inf)
    return value.max()


def _brute_across(u, g, e_d, e_r, n=801):
    d = np.linspace(-e_d, e_d, n)[:, None]
    delta = np.linspace(-e_r, e_r, 81)[None, :]
    ok = (np.abs(u - d - delta) <= HW).any(axis=1)
    return np.where(ok, -g * d[:, 0], -np.inf).max()


@pytest.mark.parametrize("seed", range(4))
def test_plane_kernel_bounds_the_brute_force_maximum(seed):
    """The closed form is never below a dense search (it is an upper bound) and matches it
    to the search's resolution."""
    rng = np.random.default_rng(seed)
    for _ in range(60):
        u = rng.uniform(-0.45, 0.45)
        g = rng.uniform(-0.5, 0.5)
        e_d, e_r = rng.uniform(0.0, 0.12), rng.uniform(0.0, 0.02)
        a = float(plane_along(u, g, e_d, e_r, R))
        b = _brute_along(u, g, e_d, e_r)
        if np.isinf(b):  # the grid missed a sliver of reach: the closed form may still touch
            assert a == -np.inf or abs(u) >= R + e_d + e_r - 2 * e_d / 800 - 1e-9
            continue
        assert a >= b - 1e-12
        assert a <= b + 3e-4  # grid spacing ≤ 0.3 mm, times slopes ≤ 1
        c = float(plane_across(u * 0.5, g, e_d, e_r, HW))
        bc = _brute_across(u * 0.5, g, e_d, e_r)
        if np.isfinite(bc):
            assert bc - 1e-12 <= c <= bc + abs(g) * 2 * e_d / 800 + 1e-12


def test_plane_kernel_without_slope_is_the_widened_rest():
    u = np.linspace(-0.5, 0.5, 201)
    e_d, e_r = 0.08, 0.01
    a = plane_along(u, 0.0, e_d, e_r, R)
    inside = np.abs(u) <= R + e_d + e_r
    np.testing.assert_allclose(a[inside], profile(np.maximum(np.abs(u) - e_d - e_r, 0), R)[inside])
    assert np.isneginf(a[~inside]).all()
    c = plane_across(u, 0.0, e_d, e_r, HW)
    assert (c[np.abs(u) <= HW + e_d + e_r] == 0).all()


def test_plane_range_matches_sampling():
    rng = np.random.default_rng(5)
    points = rng.uniform(-1.5, 1.5, (7, 2))
    g = (0.21, -0.13)
    for psi in rng.uniform(-math.pi, math.pi, 10):
        lo, hi = plane_range(points, psi, g, math.radians(2.0))
        for i, (px, py) in enumerate(points):
            a = np.linspace(psi - math.radians(2.0), psi + math.radians(2.0), 4001)
            v = g[0] * (np.cos(a) * px - np.sin(a) * py) + g[1] * (np.sin(a) * px + np.cos(a) * py)
            assert lo[i] <= v.min() + 1e-12 and hi[i] >= v.max() - 1e-12
            assert v.min() - lo[i] < 1e-9 and hi[i] - v.max() < 1e-9


def test_reference_gradient_is_the_fitted_plane_rounded():
    rng = np.random.default_rng(0)
    rows, cols = np.indices((80, 90))
    h = 0.2034 * cols * RES - 0.1012 * rows * RES + rng.normal(0, 0.002, (80, 90))
    h[10:20, 10:20] = np.nan  # unknown cells are left out of the fit
    gx, gy = reference_gradient(Grid(h.astype(np.float32), RES))
    assert gx == pytest.approx(0.203, abs=GRADIENT_STEP) and gy == pytest.approx(-0.101, abs=1e-3)
    assert round(gx / GRADIENT_STEP) * GRADIENT_STEP == pytest.approx(gx, abs=1e-12)
    flat = np.zeros((40, 40), np.float32)
    flat[18:22, 18:22] = 0.3  # a centred block: no slope
    assert reference_gradient(Grid(flat, RES)) == (0.0, 0.0)
    assert reference_gradient(Grid(np.full((5, 5), np.nan, np.float32), RES)) == (0.0, 0.0)


def _plane(alpha_deg: float, azimuth: float = 0.3, n: int = 200) -> Grid:
    rows, cols = np.indices((n, n))
    t = math.tan(math.radians(alpha_deg))
    h = t * RES * (math.cos(azimuth) * cols + math.sin(azimuth) * rows)
    return Grid(h.astype(np.float32), RES)


@pytest.fixture(scope="module")
def ace():
    return Ace(load_rover(), AceParams(), RES)


def test_bare_plane_passes_every_heading_up_to_two_degrees_below_the_pitch_limit(ace):
    """On a plane of slope α the kinematics reads pitch asin(tan α): the 25° limit is reached
    at 22.9°; ACE passes every heading 2° below that, whatever the pose margins."""
    headings = np.linspace(-math.pi, math.pi, 16, endpoint=False)
    grid = _plane(20.9)
    poses = np.stack([np.full(16, 5.0), np.full(16, 5.0), headings], axis=1)
    assert ace.poses(grid, poses).passed.all()
    # The limit is real: uphill at 23.5° fails on pitch.
    steep = ace.poses(_plane(23.5, azimuth=0.0), np.array([[5.0, 5.0, 0.0]]))
    assert not steep.passed[0] and "pitch" in steep.failure_reasons(0)


def test_pose_margins_do_not_widen_bounds_on_a_plane(ace):
    """The rover moves rigidly: a displacement along the slope lifts every wheel alike, which
    the reference plane takes out. Without the shift the bounds are the same."""
    grid = _plane(16.0)
    pose = np.array([[5.0, 5.0, 0.4]])
    still = Ace(ace.rover, AceParams(sweep_margin=0.0, pose_margin=0.0), RES)
    a, b = ace.poses(grid, pose), still.poses(grid, pose)
    for name in ("pitch_min", "pitch_max", "roll_min", "roll_max", "clearance"):
        assert getattr(a, name)[0] == pytest.approx(getattr(b, name)[0], abs=2e-4), name
    assert a.pitch_max[0] - a.pitch_min[0] < math.radians(2.5)
