"""Perception: range, field of view, occlusion, noise and fusion of local maps
(docs/concepts.md, Perception)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.ndimage import binary_dilation, gaussian_filter, map_coordinates

from mlnav.grid import Grid, Pose
from mlnav.perception import (
    CEILING_LAYER,
    RANGE_LAYER,
    VARIANCE_LAYER,
    PerceptionConfig,
    fuse,
    local_map_size,
    perceive,
)

CONF = Path(__file__).resolve().parents[2] / "conf" / "perception" / "default.yaml"
RES = 0.05
EXACT = {"noise_sigma0": 0.0, "noise_sigma_per_m2": 0.0}  # noise-free sensor


def picture(mask: np.ndarray) -> list[str]:
    """Rows of '#' (seen) / '.' (NaN), north (last row) first, as in the docstrings."""
    return [" ".join("#" if v else "." for v in row) for row in mask[::-1]]


def world_truth(height_fn, size_m: float = 30.0, origin=(0.0, 0.0), res: float = RES) -> Grid:
    """Truth grid whose height is ``height_fn(x, y)`` at every cell centre."""
    n = int(round(size_m / res))
    base = Grid(np.zeros((n, n), np.float32), res, origin)
    x, y = base.cell_centers()
    return Grid(np.asarray(height_fn(x, y), np.float32), res, origin)


def offsets(local: Grid, pose: Pose) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(dx, dy, distance) of every local cell centre from the rover."""
    x, y = local.cell_centers()
    dx, dy = x - pose.x, y - pose.y
    return dx, dy, np.hypot(dx, dy)


def seen(local: Grid) -> np.ndarray:
    return np.isfinite(local.height)


# --- lattice and range ---------------------------------------------------------------------
def test_local_map_lattice_drawn():
    """Truth 8x8 at 1 m/cell, origin (10, 20); rover at (13.4, 24.7) = truth cell (r=4, c=3).

    max_range 2 m, min_range 0 -> local map 5x5 with the rover's cell in the middle (R = (2, 2))
    and origin (11, 22) = corner of truth cell (r=2, c=1). Seen = cell centre within 2 m of
    the rover (not of the cell centre: the rover sits off-centre, NE part of its cell):

        local row   y of centre
          4  . . # . .   26.5
          3  . # # # .   25.5
          2  # # R # .   24.5      R = (13.4, 24.7) lies in local cell (2, 2), seen (#)
          1  . # # # .   23.5
          0  . . . . .   22.5
             c=0 ... 4 -> x = 11.5 ... 15.5
    """
    truth = Grid(np.zeros((8, 8), np.float32), 1.0, (10.0, 20.0))
    cfg = PerceptionConfig(min_range=0.0, max_range=2.0, **EXACT)
    pose = Pose(13.4, 24.7, 0.0)
    local = perceive(truth, pose, cfg)
    assert local.shape == (5, 5) == (local_map_size(1.0, 2.0),) * 2
    assert local.origin == (11.0, 22.0)
    assert local.world_to_cell(np.array(13.4), np.array(24.7)) == (2, 2)
    assert picture(seen(local)) == [
        ". . # . .",
        ". # # # .",
        "# # # # .",
        ". # # # .",
        ". . . . .",
    ]
    # Cell (4, 2): centre (13.5, 26.5) -> distance hypot(0.1, 1.8) = 1.803 m.
    assert local.layers[RANGE_LAYER][4, 2] == pytest.approx(np.hypot(0.1, 1.8), abs=1e-6)


def test_flat_ground_ring_seen_exactly():
    """Flat ground, zero noise: exactly the ring 1 m <= d <= 10 m is seen, at exact heights.

    Truth origin (-3.3, 1.7) is off the world lattice on purpose; the local map's origin must be
    on the truth's lattice and its cell (r, c) must be a truth cell.
    """
    truth = world_truth(lambda x, y: np.full_like(x, 1.25), origin=(-3.3, 1.7))
    pose = Pose(11.237, 16.481, 0.7)
    local = perceive(truth, pose, PerceptionConfig(**EXACT))

    assert local.resolution == truth.resolution
    assert local.shape == (401, 401)
    col0 = (local.origin[0] - truth.origin[0]) / RES
    row0 = (local.origin[1] - truth.origin[1]) / RES
    assert col0 == pytest.approx(round(col0), abs=1e-6)
    assert row0 == pytest.approx(round(row0), abs=1e-6)
    # the rover's cell is the middle one
    assert local.world_to_cell(np.array(pose.x), np.array(pose.y)) == (200, 200)

    _, _, d = offsets(local, pose)
    clear = np.abs(d - 1.0) > 1e-6
    clear &= np.abs(d - 10.0) > 1e-6  # no cell centre on a range limit by rounding
    ring = (d >= 1.0) & (d <= 10.0)
    np.testing.assert_array_equal(seen(local)[clear], ring[clear])
    assert np.all(local.height[seen(local)] == np.float32(1.25))
    np.testing.assert_allclose(local.layers[RANGE_LAYER][ring], d[ring], atol=1e-5)
    assert np.all(local.layers[VARIANCE_LAYER][ring] == 0.0)


def test_local_cells_coincide_with_truth_cells():
    """On a tilted plane each seen local cell (r, c) holds truth cell (r + row0, c + col0)."""
    truth = world_truth(lambda x, y: 0.2 * x + 0.05 * y)  # ~11 deg, every in-range cell seen
    pose = Pose(14.02, 13.61, 0.0)
    local = perceive(truth, pose, PerceptionConfig(**EXACT))
    row0 = int(round((local.origin[1] - truth.origin[1]) / RES))
    col0 = int(round((local.origin[0] - truth.origin[0]) / RES))
    r, c = np.nonzero(seen(local))
    assert r.size > 120_000  # pi * (10^2 - 1) m^2 / 0.0025 m^2 = 124,407 cells
    np.testing.assert_array_equal(local.height[r, c], truth.height[r + row0, c + col0])
    x, y = local.cell_to_world(r, c)
    np.testing.assert_array_equal(local.height[r, c], truth.height_at(x, y))


# --- occlusion -----------------------------------------------------------------------------
def test_block_east_casts_shadow():
    """A 1 m block 3..3.5 m east of the rover (|dy| < 1 m); the camera is 2 m up.

    Side view along +x (z up), sight line over the block's far top edge (3.5, 1):
    slope -1/3.5 -> back on the ground at 3.5 * 2 / (2 - 1) = 7 m.

        z=2 C
             `  .  _
        z=1      [##]  ` .  _
        z=0 ____ [##] ~~~~~~~~ ` . ______
            0    3  3.5  shadow      7    10 m
    """
    px, py = 10.025, 10.025

    def terrain(x, y):
        block = (x - px >= 3.0) & (x - px < 3.5) & (np.abs(y - py) < 1.0)
        return np.where(block, 1.0, 0.0)

    truth = world_truth(terrain, size_m=25.0)
    pose = Pose(px, py, 0.0)
    local = perceive(truth, pose, PerceptionConfig(**EXACT))
    dx, dy, _ = offsets(local, pose)
    axis = np.abs(dy) < 0.3

    assert seen(local)[axis & (dx > 1.0) & (dx < 2.9)].all()  # in front
    top = axis & (dx > 3.05) & (dx < 3.45)
    assert seen(local)[top].all()  # the block's top
    np.testing.assert_array_equal(local.height[top], 1.0)
    assert not seen(local)[axis & (dx > 3.6) & (dx < 6.8)].any()  # behind, below the sight line
    assert seen(local)[axis & (dx > 7.3) & (dx < 9.7)].all()  # beyond the shadow
    # to the side: bearing atan2(2.5, 5) = 27 deg, outside the shadow's ~18 deg
    side = (np.abs(dx - 5.0) < 0.2) & (np.abs(dy - 2.5) < 0.2)
    assert seen(local)[side].all()
    west = (dx < -1.0) & (dx > -9.5) & axis
    assert seen(local)[west].all()


def test_downhill_step_shadow_uphill_slope_seen():
    """Ground at 0 up to 4 m east, then a 1 m drop: the ridge hides the foot of the step.

    z=2 C .
    z=0 ______ .
              |  .
    z=-1      |~~~~~_________    sight line over (4, 0): slope -2/4 -> z=-1 at 6 m
        0     4  shadow  6   10 m
    """
    px, py = 10.01, 10.02
    truth = world_truth(lambda x, y: np.where(x - px < 4.0, 0.0, -1.0), size_m=25.0)
    pose = Pose(px, py, 0.0)
    local = perceive(truth, pose, PerceptionConfig(**EXACT))
    dx, dy, _ = offsets(local, pose)
    axis = np.abs(dy) < 0.3
    assert seen(local)[axis & (dx > 1.0) & (dx < 3.9)].all()
    assert not seen(local)[axis & (dx > 4.2) & (dx < 5.7)].any()
    assert seen(local)[axis & (dx > 6.4) & (dx < 9.7)].all()


@pytest.mark.parametrize(
    "name, terrain",
    [
        # flat for 2 m, then a 30 deg slope rising east, facing the rover
        ("uphill", lambda x, y: np.maximum(0.0, x - 12.0) * np.tan(np.radians(30.0))),
        # 35 deg plane falling to the south-east: side slopes on many rays
        ("tilted", lambda x, y: np.tan(np.radians(35.0)) * (-0.8 * x + 0.6 * y)),
    ],
)
def test_slopes_facing_or_across_the_rover_fully_seen(name, terrain):
    """Nothing on a plane (or a concave bend) hides any of it from above: all in range is seen,
    even with zero occlusion tolerance (the viewshed adds no self-occlusion of its own).

    uphill:   z=2 C              /        tilted: a side slope on most rays: beside a ray
              z=0 _________ / (30 deg)    the ground is higher by up to 0.7 * res / 2
    """
    pose = Pose(10.0, 10.0, 0.0)
    truth = world_truth(terrain, size_m=20.0)
    local = perceive(truth, pose, PerceptionConfig(occlusion_tolerance=0.0, **EXACT))
    _, _, d = offsets(local, pose)
    ring = (d >= 1.0 + 1e-6) & (d <= 10.0 - 1e-6)
    assert seen(local)[ring].all(), f"{name}: {np.count_nonzero(~seen(local)[ring])} cells hidden"


def _reference_clearance(truth: Grid, pose: Pose, cfg: PerceptionConfig, local: Grid) -> np.ndarray:
    """Plain ray marching, one cell at a time: how far (m) the terrain strictly between the
    camera and each local cell rises above the sight line to the point ``occlusion_tolerance``
    above the cell's surface (visible iff <= 0; NaN for cells out of range or unknown).
    Terrain is the bilinear surface through truth cell centres, sampled every res/8."""
    z_cam = float(truth.height_at(np.array(pose.x), np.array(pose.y))) + cfg.mast_height
    x, y = local.cell_centers()
    z_cell = truth.height_at(x, y)
    dx, dy = x - pose.x, y - pose.y
    d = np.hypot(dx, dy)
    wanted = (d >= cfg.min_range) & (d <= cfg.max_range) & np.isfinite(z_cell)
    excess = np.full(local.shape, np.nan)
    n_steps = int(np.ceil(cfg.max_range / (truth.resolution / 8)))
    f = np.arange(1, n_steps) / n_steps  # fractions of the way to the cell
    for r, c in zip(*np.nonzero(wanted), strict=True):
        row, col = truth.world_to_cell_float(pose.x + f * dx[r, c], pose.y + f * dy[r, c])
        z = map_coordinates(truth.height, [row - 0.5, col - 0.5], order=1, cval=np.nan)
        sight = z_cam + f * (z_cell[r, c] + cfg.occlusion_tolerance - z_cam)
        excess[r, c] = max(np.nanmax(z - sight), -np.inf)
    return excess


def test_viewshed_matches_ray_marching_on_rocky_terrain():
    """The polar viewshed agrees with plain ray marching, up to about a cell at shadow edges
    and a centimetre where the sight line grazes the terrain."""
    rng = np.random.default_rng(7)
    res = 0.1
    n = 160
    yy, xx = (np.mgrid[0:n, 0:n] + 0.5) * res
    z = 0.3 * np.sin(xx / 1.7) * np.cos(yy / 2.3) + 0.02 * rng.standard_normal((n, n))
    for cx, cy, rad in rng.uniform([1, 1, 0.2], [15, 15, 0.8], size=(25, 3)):  # domed rocks
        r2 = ((xx - cx) ** 2 + (yy - cy) ** 2) / rad**2
        z = z + np.where(r2 < 1, 0.6 * rad * np.sqrt(np.clip(1 - r2, 0, 1)), 0.0)
    truth = Grid(z.astype(np.float32), res, (0.0, 0.0))
    cfg = PerceptionConfig(min_range=0.5, max_range=6.0, mast_height=1.0, **EXACT)
    pose = Pose(8.03, 7.96, 0.0)
    local = perceive(truth, pose, cfg)
    excess = _reference_clearance(truth, pose, cfg, local)
    wanted = np.isfinite(excess)
    ref = wanted & (excess <= 0)

    fast = seen(local)
    assert not np.any(fast & ~wanted)
    assert np.count_nonzero(wanted & ~ref) > 1000  # the test terrain really casts shadows
    differ = fast != ref
    assert differ.sum() < 0.01 * wanted.sum()
    edge = binary_dilation(ref, iterations=2) & binary_dilation(wanted & ~ref, iterations=2)
    grazing = np.abs(excess) < 0.01
    assert not np.any(differ & ~edge & ~grazing)


# --- ceiling: upper bound on occluded cells -------------------------------------------------
def rocky_truth(seed: int, size_m: float = 20.0, res: float = RES) -> Grid:
    """Smooth rolling noise (~0.3 m) plus domed and box-shaped rocks (0.1-0.6 m), and one
    unknown patch (truth NaN) so that truth-unknown cells are exercised."""
    rng = np.random.default_rng(seed)
    n = int(round(size_m / res))
    yy, xx = (np.mgrid[0:n, 0:n] + 0.5) * res
    z = gaussian_filter(rng.standard_normal((n, n)), sigma=1.5 / res)
    z = 0.3 * z / np.abs(z).max()
    for cx, cy, rad in rng.uniform([0, 0, 0.15], [size_m, size_m, 0.7], size=(60, 3)):
        r2 = ((xx - cx) ** 2 + (yy - cy) ** 2) / rad**2
        z = z + np.where(r2 < 1, 0.8 * rad * np.sqrt(np.clip(1 - r2, 0, 1)), 0.0)
    for cx, cy, hx, hy, h in rng.uniform(
        [0, 0, 0.1, 0.1, 0.1], [size_m, size_m, 0.5, 0.5, 0.6], (25, 5)
    ):
        z = z + np.where((np.abs(xx - cx) < hx) & (np.abs(yy - cy) < hy), h, 0.0)
    z[int(0.55 * n) : int(0.6 * n), int(0.2 * n) : int(0.3 * n)] = np.nan
    return Grid(z.astype(np.float32), res, (0.0, 0.0))


@pytest.mark.parametrize(
    "seed, pose, fov_deg",
    [
        (1, Pose(10.01, 9.98, 0.0), 360.0),
        (2, Pose(6.03, 12.02, 0.4), 360.0),  # 4 m off the west edge: part of the map is off-map
        (3, Pose(11.02, 8.97, 2.2), 120.0),  # wedge
    ],
)
def test_ceiling_bounds_every_occluded_cell_on_rocky_terrain(seed, pose, fov_deg):
    """Noise-free sensor: every occluded cell (in range, in FOV, truth-known, not seen) gets a
    finite ceiling, and the truth is below it: by at least margin + tolerance, since the cell
    failed ``z - z_cam >= horizon * d - tolerance``. Every other cell has a NaN ceiling."""
    truth = rocky_truth(seed)
    cfg = PerceptionConfig(fov_deg=fov_deg, **EXACT)
    local = perceive(truth, pose, cfg)
    ceiling = local.layers[CEILING_LAYER]
    assert ceiling.dtype == np.float32 and ceiling.shape == local.shape
    dx, dy, d = offsets(local, pose)
    x, y = local.cell_centers()
    z_true = truth.height_at(x, y)
    off_heading = np.abs(np.angle(np.exp(1j * (np.arctan2(dy, dx) - pose.psi))))
    in_fov = off_heading <= np.radians(fov_deg) / 2 + 1e-9
    in_range = (d >= cfg.min_range) & (d <= cfg.max_range)
    wanted = in_range & in_fov & np.isfinite(z_true)
    occluded = wanted & ~seen(local)
    # the terrain really casts shadows (several percent of the cells in view)
    assert np.count_nonzero(occluded) > 0.03 * np.count_nonzero(wanted)

    has = np.isfinite(ceiling)
    assert np.count_nonzero(has & occluded) == np.count_nonzero(occluded)  # 100 %
    assert not np.any(has & ~occluded)  # seen, out of range/FOV, unknown, off-map: NaN
    assert not has[seen(local)].any()
    assert not has[~in_range].any() and not has[~in_fov].any()
    assert not has[~np.isfinite(z_true)].any()  # truth-unknown and off-map cells
    if seed == 2:
        assert np.count_nonzero(~truth.contains(x, y) & in_range) > 10_000
    if seed == 1:
        assert np.count_nonzero(in_range & ~np.isfinite(z_true)) == 800  # unknown patch
    gap = ceiling[occluded] - z_true[occluded]
    assert np.all(gap >= 0.0)  # zero exceptions
    assert np.all(gap >= cfg.ceiling_margin + cfg.occlusion_tolerance - 1e-5)


def test_ceiling_matches_ray_marched_sight_line():
    """Independent check that the bound is the sight line and not merely some large number:
    on a sample of occluded cells the ceiling (less the margin) equals z_cam + d * h with h
    the steepest slope of plain ray marching, up to the polar lattice's resolution."""
    truth = rocky_truth(4)
    pose = Pose(10.01, 9.98, 0.0)
    cfg = PerceptionConfig(**EXACT)
    local = perceive(truth, pose, cfg)
    ceiling = local.layers[CEILING_LAYER]
    z_cam = float(truth.height_at(np.array(pose.x), np.array(pose.y))) + cfg.mast_height
    rr, cc = np.nonzero(np.isfinite(ceiling))
    pick = np.random.default_rng(0).choice(rr.size, size=300, replace=False)
    x, y = local.cell_to_world(rr[pick], cc[pick])
    dx, dy = x - pose.x, y - pose.y
    d = np.hypot(dx, dy)
    f = np.arange(1, 800)[:, None] / 800  # fractions of the way, res/16 steps at 10 m
    row, col = truth.world_to_cell_float(pose.x + f * dx, pose.y + f * dy)
    z = map_coordinates(truth.height, [row - 0.5, col - 0.5], order=1, cval=np.nan)
    near = (f * d >= 0.05) & (f * d <= d - 0.05)  # not the cell itself
    h_ref = np.nanmax(np.where(near, (z - z_cam) / (f * d), -np.inf), axis=0)
    err = ceiling[rr[pick], cc[pick]] - cfg.ceiling_margin - (z_cam + d * h_ref)
    assert np.median(np.abs(err)) < 0.01
    assert np.quantile(np.abs(err), 0.95) < 0.05


def test_ceiling_behind_block_follows_the_sight_line():
    """The 1 m block 3..3.5 m east (|dy| < 1 m) of test_block_east_casts_shadow; camera at
    z_cam = 2 m on flat ground at 0. The horizon is the steepest sight line over the block's
    top, the one grazing its far top edge (the near edge at 3 m is steeper *downwards*):

        slope = (z_top - z_cam) / d_far_edge = (1 - 2) / 3.5 = -0.2857

    so behind the block ceiling(d) = z_cam + d * slope + margin; at the cell 5 m east:
        2 - 5 / 3.5 + 0.03 = 0.6014 m   (truth 0; the line meets the ground at 7 m).
    On the 5 cm lattice the last top cell centre is at 3.45 m (the bilinear top then falls to
    0 at 3.5 m), so the sampled horizon is -1/3.45 and the ceiling 2 - 5/3.45 + 0.03 =
    0.5807 m: one cell of edge position moves it by 5 * (1/3.45 - 1/3.5) = 0.021 m.
    """
    px, py = 10.025, 10.025

    def terrain(x, y):
        block = (x - px >= 3.0) & (x - px < 3.5) & (np.abs(y - py) < 1.0)
        return np.where(block, 1.0, 0.0)

    truth = world_truth(terrain, size_m=25.0)
    pose = Pose(px, py, 0.0)
    cfg = PerceptionConfig(**EXACT)
    local = perceive(truth, pose, cfg)
    ceiling = local.layers[CEILING_LAYER]
    r, c = local.world_to_cell(np.array(px + 5.0), np.array(py))
    one_cell = 5.0 * (1 / 3.45 - 1 / 3.5)
    assert ceiling[r, c] == pytest.approx(2.0 - 5.0 / 3.5 + 0.03, abs=one_cell)
    assert ceiling[r, c] == pytest.approx(2.0 - 5.0 / 3.45 + 0.03, abs=1e-3)
    # along the whole shadow on the axis: the drawn line, above the ground, NaN on the block
    dx, dy, _ = offsets(local, pose)
    shadow = (np.abs(dy) < 0.3) & (dx > 3.6) & (dx < 6.8)
    # Off the axis the polar samples fall up to one range bin (2.5 cm) short of the edge on
    # their ray: the line tips down by at most d * 0.025 / 3.45^2 (<= 1.4 cm at 6.8 m); seen
    # up to 3.6 mm. Never above the lattice line: the bound is not loosened by the lattice.
    dev = ceiling[shadow] - (2.0 - dx[shadow] / 3.45 + 0.03)
    assert dev.max() < 1e-4 and dev.min() > -5e-3
    assert np.all(ceiling[shadow] > 0.0)
    assert np.isnan(ceiling[(np.abs(dy) < 0.3) & (dx > 3.05) & (dx < 3.45)]).all()  # seen top
    # the margin is added as it is
    bare = perceive(truth, pose, PerceptionConfig(ceiling_margin=0.0, **EXACT))
    hidden = np.isfinite(ceiling)
    np.testing.assert_array_equal(np.isfinite(bare.layers[CEILING_LAYER]), hidden)
    np.testing.assert_allclose(
        ceiling[hidden] - bare.layers[CEILING_LAYER][hidden], 0.03, atol=1e-5
    )


@pytest.mark.parametrize("method", ["latest", "inverse_variance"])
def test_fuse_ceiling_rules_drawn(method):
    """Accumulated 2x4 map (h = known height, ? = none; ceiling beside it) and a local map on
    the same cells (n = new height, . = unseen; ceiling beside it). Row 1 on top.

        old height  old ceiling     new height  new ceiling      fused ceiling
        h ? ? ?     . 5 5 .         . . n .     . . . .          . 5 . .
        ? ? ? h     4 4 . .         . . . .     9 2 3 1          4 2 3 .

    (1,1) unseen, no new bound: keeps 5      (1,2) seen now: NaN
    (0,0) fmin(4, 9) = 4    (0,1) fmin(4, 2) = 2    (0,2) new bound where none was: 3
    (0,3) height known before: stays NaN      (1,0) known height: NaN
    """
    nan = np.nan
    old_h = np.array([[nan, nan, nan, 0.0], [0.0, nan, nan, nan]], np.float32)
    old_c = np.array([[4, 4, nan, nan], [nan, 5, 5, nan]], np.float32)
    new_h = np.array([[nan, nan, nan, nan], [nan, nan, 0.5, nan]], np.float32)
    new_c = np.array([[9, 2, 3, 1], [nan, nan, nan, nan]], np.float32)
    var = np.full((2, 4), 0.01, np.float32)
    g = Grid(old_h, 1.0, layers={CEILING_LAYER: old_c, VARIANCE_LAYER: var})
    local = Grid(new_h, 1.0, layers={CEILING_LAYER: new_c, VARIANCE_LAYER: var.copy()})
    fused = fuse(g, local, method=method)
    expected = np.array([[4, 2, 3, nan], [nan, 5, nan, nan]], np.float32)
    np.testing.assert_array_equal(fused.layers[CEILING_LAYER], expected)
    np.testing.assert_array_equal(g.layers[CEILING_LAYER], old_c)  # not in place
    assert fused.height[1, 2] == 0.5  # unknown before: both methods take the new height

    # an accumulated map without a ceiling layer gets one, NaN where nothing bounds a cell
    bare = Grid(old_h.copy(), 1.0, layers={VARIANCE_LAYER: var.copy()})
    fused = fuse(bare, local, method=method)
    expected = np.array([[9, 2, 3, nan], [nan, nan, nan, nan]], np.float32)
    np.testing.assert_array_equal(fused.layers[CEILING_LAYER], expected)
    assert CEILING_LAYER not in bare.layers
    # in place gives the same
    same = fuse(g, local, method=method, inplace=True)
    assert same is g
    np.testing.assert_array_equal(g.layers[CEILING_LAYER], [[4, 2, 3, nan], [nan, 5, nan, nan]])


def test_fused_ceilings_bound_the_truth():
    """Two panoramas on rocky terrain, fused: the ceiling bounds the truth wherever it is set,
    is NaN wherever a height is known, and covers every cell occluded from both poses."""
    truth = rocky_truth(5)
    cfg = PerceptionConfig(**EXACT)
    acc = Grid(np.full(truth.shape, np.nan, np.float32), truth.resolution, truth.origin)
    for pose in (Pose(7.01, 9.98, 0.0), Pose(12.99, 10.02, 0.0)):
        acc = fuse(acc, perceive(truth, pose, cfg), method="inverse_variance")
    ceiling = acc.layers[CEILING_LAYER]
    has = np.isfinite(ceiling)
    assert has.sum() > 5_000
    assert not np.any(has & acc.known)
    assert np.all(ceiling[has] >= truth.height[has])
    x, y = truth.cell_centers()
    in_both = np.ones(truth.shape, bool)
    for px, py in ((7.01, 9.98), (12.99, 10.02)):
        in_both &= np.hypot(x - px, y - py) <= cfg.max_range
    occluded_twice = in_both & ~acc.known & np.isfinite(truth.height)
    assert occluded_twice.sum() > 1_000 and has[occluded_twice].all()


def test_fov_wedge_north_drawn():
    """fov 90 deg, heading +y (psi = pi/2): only a wedge north of the rover is seen.

    1 m cells, rover R at the centre of a cell, min_range 0.5 m, max_range 3 m; wedge edges
    (bearings exactly 45 deg off the heading) are inside:

        6  . . . # . . .
        5  . # # # # # .
        4  . . # # # . .
        3  . . . R . . .
        2  . . . . . . .
    """
    truth = Grid(np.zeros((9, 9), np.float32), 1.0, (0.0, 0.0))
    cfg = PerceptionConfig(min_range=0.5, max_range=3.0, fov_deg=90.0, **EXACT)
    local = perceive(truth, Pose(4.5, 4.5, np.pi / 2), cfg)
    assert picture(seen(local))[:5] == [
        ". . . # . . .",
        ". # # # # # .",
        ". . # # # . .",
        ". . . . . . .",
        ". . . . . . .",
    ]
    assert not seen(local)[:4].any()


def test_fov_wedge_at_map_resolution():
    pose = Pose(10.013, 9.987, np.pi / 2)
    truth = world_truth(lambda x, y: np.zeros_like(x), size_m=20.0)
    local = perceive(truth, pose, PerceptionConfig(fov_deg=90.0, **EXACT))
    dx, dy, d = offsets(local, pose)
    off_heading = np.degrees(np.abs(np.arctan2(dx, dy)))  # angle from +y
    clear = (np.abs(off_heading - 45.0) > 1e-6) & (np.abs(d - 1) > 1e-6) & (np.abs(d - 10) > 1e-6)
    expected = (off_heading <= 45.0) & (d >= 1.0) & (d <= 10.0)
    np.testing.assert_array_equal(seen(local)[clear], expected[clear])
    assert not seen(local)[(dy < 0) | (np.abs(dx) > np.abs(dy) + 1e-9)].any()


# --- noise ---------------------------------------------------------------------------------
def test_noise_grows_with_range_and_is_unbiased():
    """sigma(d) = 0.003 + 0.0001 d^2: 3.2 mm at 1.5 m, 1.2 cm at 9.5 m (defaults)."""
    cfg = PerceptionConfig()
    assert float(cfg.noise_sigma(10.0)) == pytest.approx(0.013)
    pose = Pose(10.0, 10.0, 0.0)
    truth = world_truth(lambda x, y: np.zeros_like(x), size_m=20.0)
    local = perceive(truth, pose, cfg, np.random.default_rng(3))
    _, _, d = offsets(local, pose)
    err = local.height.astype(np.float64)  # truth is 0
    near = seen(local) & (d < 2.0)
    far = seen(local) & (d > 9.0)
    assert near.sum() > 3000 and far.sum() > 20000
    assert np.std(err[near]) == pytest.approx(np.mean(cfg.noise_sigma(d[near])), rel=0.1)
    assert np.std(err[far]) == pytest.approx(np.mean(cfg.noise_sigma(d[far])), rel=0.1)
    assert np.std(err[far]) > 3 * np.std(err[near])
    z = err[seen(local)] / cfg.noise_sigma(d[seen(local)])
    assert abs(z.mean()) < 0.02 and z.std() == pytest.approx(1.0, abs=0.03)
    np.testing.assert_allclose(
        local.layers[VARIANCE_LAYER][seen(local)], cfg.noise_sigma(d[seen(local)]) ** 2, rtol=1e-5
    )
    # reproducible from a seed; a noisy sensor needs an rng
    again = perceive(truth, pose, cfg, 3)
    np.testing.assert_array_equal(again.height, local.height)
    with pytest.raises(ValueError, match="rng"):
        perceive(truth, pose, cfg, None)


# --- unknown truth and map edges -----------------------------------------------------------
def test_unknown_truth_stays_unknown_and_occludes_nothing():
    """A tall block 3..3.5 m east whose cells are unknown in the truth: not seen, no shadow."""
    px, py = 10.025, 10.025

    def terrain(x, y):
        block = (x - px >= 3.0) & (x - px < 3.5) & (np.abs(y - py) < 1.0)
        return np.where(block, np.nan, 0.0)

    truth = world_truth(terrain, size_m=25.0)
    pose = Pose(px, py, 0.0)
    local = perceive(truth, pose, PerceptionConfig(**EXACT))
    dx, dy, d = offsets(local, pose)
    unknown = ~np.isfinite(truth.height_at(*local.cell_centers()))
    assert unknown.sum() == 10 * 39  # 3.0 <= dx < 3.5 and |dy| < 1 (dy = -0.95 .. 0.95)
    assert not seen(local)[unknown].any()
    ring = (d >= 1.0 + 1e-6) & (d <= 10.0 - 1e-6)
    assert seen(local)[ring & ~unknown].all()


def test_rover_near_map_corner():
    """Rover 0.5 m from the SW corner: cells outside the truth are NaN, the rest as on flat."""
    truth = world_truth(lambda x, y: np.full_like(x, -2.0), size_m=12.0)
    pose = Pose(0.51, 0.52, 0.3)
    local = perceive(truth, pose, PerceptionConfig(**EXACT))
    assert local.shape == (401, 401)
    x, y = local.cell_centers()
    inside = truth.contains(x, y)
    assert inside.sum() < 0.5 * inside.size
    assert not seen(local)[~inside].any()
    _, _, d = offsets(local, pose)
    ring = (d >= 1.0 + 1e-6) & (d <= 10.0 - 1e-6)
    assert seen(local)[ring & inside].all()
    assert np.all(local.height[seen(local)] == -2.0)


def test_rover_off_the_map_or_on_unknown_raises():
    truth = Grid(np.zeros((20, 20), np.float32), RES)
    with pytest.raises(ValueError, match="outside the truth map"):
        perceive(truth, Pose(5.0, 0.5, 0.0), PerceptionConfig(**EXACT))
    truth.height[10, 10] = np.nan
    with pytest.raises(ValueError, match="unknown cell"):
        perceive(truth, Pose(0.52, 0.52, 0.0), PerceptionConfig(**EXACT))


# --- fusion --------------------------------------------------------------------------------
def test_fuse_overwrites_where_seen_keeps_old_elsewhere():
    """Global 4x6 map (old values o, unknown ?) and a local 3x3 map two cells east, one north,
    hanging one column over the east edge (dropped). Local: n = new height, . = unseen.

        global (row 3 on top)     local at col 4, row 1      fused
          ? ? ? ? ? ?               n n n                     ? ? ? ? n ?
          o o o o o o               . n .    (col 6 is        o o o o o n
          o o o o o o               n . n     off the map)    o o o o n o
          o o o o o o                                         o o o o o o
    """
    old = np.full((4, 6), 1.0, np.float32)
    old[3] = np.nan
    g = Grid(old, 0.5, (100.0, 200.0))
    new = np.array([[5.0, np.nan, 5.0], [np.nan, 6.0, np.nan], [7.0, 7.0, 7.0]], np.float32)
    local = Grid(new, 0.5, (102.0, 200.5), layers={RANGE_LAYER: np.full((3, 3), 4.0)})
    fused = fuse(g, local)
    expected = old.copy()
    expected[1, 4], expected[2, 5], expected[3, 4:6] = 5.0, 6.0, 7.0
    np.testing.assert_array_equal(fused.height, expected)
    np.testing.assert_array_equal(g.height, old)  # not in place by default
    assert fused.origin == g.origin and fused.resolution == g.resolution
    rng_layer = fused.layers[RANGE_LAYER]
    assert np.all(rng_layer[np.isfinite(rng_layer)] == 4.0)
    assert np.count_nonzero(np.isfinite(rng_layer)) == 4

    same = fuse(g, local, inplace=True)
    assert same is g
    np.testing.assert_array_equal(g.height, expected)


def test_fuse_inverse_variance():
    # old 1.0 (var 0.01), new 2.0 (var 0.03): (1*0.03 + 2*0.01) / 0.04 = 1.25, var 0.0075
    g = Grid(np.ones((2, 2), np.float32), 1.0, layers={VARIANCE_LAYER: np.full((2, 2), 0.01)})
    local = Grid(
        np.array([[2.0, np.nan], [2.0, 2.0]], np.float32),
        1.0,
        layers={VARIANCE_LAYER: np.array([[0.03, np.nan], [0.0, 0.03]])},
    )
    g.height[1, 1] = np.nan  # unknown before: takes the new observation as it is
    fused = fuse(g, local, method="inverse_variance")
    np.testing.assert_allclose(fused.height, [[1.25, 1.0], [2.0, 2.0]])
    np.testing.assert_allclose(fused.layers[VARIANCE_LAYER], [[0.0075, 0.01], [0.0, 0.03]])


def test_fuse_two_perceptions_union_of_coverage():
    """Two noise-free panoramas 12 m apart on a plane: the fused map is the union of both rings."""
    truth = world_truth(lambda x, y: 0.1 * x, size_m=30.0)
    cfg = PerceptionConfig(**EXACT)
    acc = Grid(np.full(truth.shape, np.nan, np.float32), truth.resolution, truth.origin)
    x, y = truth.cell_centers()
    union = np.zeros(truth.shape, bool)
    for px in (8.01, 20.01):
        acc = fuse(acc, perceive(truth, Pose(px, 15.02, 0.0), cfg))
        d = np.hypot(x - px, y - 15.02)
        union |= (d >= 1.0) & (d <= 10.0)
    np.testing.assert_array_equal(acc.known, union)
    np.testing.assert_array_equal(acc.height[acc.known], truth.height[acc.known])


@pytest.mark.parametrize(
    "local, match",
    [
        (Grid(np.zeros((2, 2), np.float32), 0.5, (0.25, 0.0)), "not on the lattice"),
        (Grid(np.zeros((2, 2), np.float32), 0.25, (0.0, 0.0)), "m/cell"),
    ],
)
def test_fuse_lattice_mismatch_raises(local, match):
    g = Grid(np.zeros((4, 4), np.float32), 0.5, (0.0, 0.0))
    with pytest.raises(ValueError, match=match):
        fuse(g, local)


def test_fuse_bad_method_raises():
    g = Grid(np.zeros((4, 4), np.float32), 0.5)
    with pytest.raises(ValueError, match="inverse_variance"):
        fuse(g, g, method="mean")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="variance"):
        fuse(g, g, method="inverse_variance")


# --- configuration -------------------------------------------------------------------------
@pytest.mark.parametrize(
    "key, value",
    [
        ("mast_height", 0.0),
        ("mast_height", -2.0),
        ("min_range", -0.1),
        ("max_range", 1.0),  # not above min_range
        ("fov_deg", 0.0),
        ("fov_deg", 400.0),
        ("noise_sigma0", -0.001),
        ("noise_sigma_per_m2", -1e-4),
        ("occlusion_tolerance", -0.01),
        ("ceiling_margin", -0.01),
        ("ceiling_margin", float("inf")),
        ("max_range", float("nan")),
        ("mast_height", "tall"),
        ("fov_deg", True),
    ],
)
def test_bad_config_names_the_key(key, value):
    with pytest.raises(ValueError, match=f"perception.{key}"):
        PerceptionConfig(**{key: value})
    with pytest.raises(ValueError, match=f"perception.{key}"):
        PerceptionConfig.from_config({key: value})


def test_unknown_config_key_lists_valid_keys():
    with pytest.raises(ValueError, match="max_range"):
        PerceptionConfig.from_config({"max_rnage": 5.0})


def test_yaml_config_instantiates_to_defaults():
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    cfg = OmegaConf.load(CONF)
    assert instantiate(cfg) == PerceptionConfig()
    assert PerceptionConfig.from_config(cfg) == PerceptionConfig()
    # perceive also takes the raw mapping
    truth = Grid(np.zeros((60, 60), np.float32), 0.5)
    local = perceive(truth, Pose(15.0, 15.0, 0.0), cfg, np.random.default_rng(0))
    assert local.shape == (41, 41)
