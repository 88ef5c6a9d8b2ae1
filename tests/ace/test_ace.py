"""ACE front ends (per-pose, whole map, plain reference) and the physical sanity cases."""

import dataclasses
import math

import numpy as np
import pytest

from mlnav.ace.ace import FAIL_CLEARANCE, FAIL_UNKNOWN, Ace, AceParams
from mlnav.ace.footprint import profile, window_half_cells
from mlnav.ace.reference import ace_pose_reference
from mlnav.grid import Grid, heading_of_channel
from tests.conftest import random_poses, rough_terrain

RES = 0.05


def centre_pose(grid: Grid, psi: float = 0.0) -> np.ndarray:
    r, c = grid.shape[0] // 2, grid.shape[1] // 2
    x, y = grid.cell_to_world(r, c)
    return np.array([[x, y, psi]])


def test_window_half_cells_covers_the_disk():
    # A disk of radius 0.25 m at 0.05 m/cell needs 5 cells either side, not 6;
    # 0.251 m needs 6.
    assert window_half_cells(0.25, 0.05) == 5
    assert window_half_cells(0.251, 0.05) == 6


def test_flat_ground_passes_with_nominal_values(ace):
    grid = Grid(np.zeros((120, 120), np.float32), RES)
    rad = ace.rover.wheel_radius
    for k in range(8):
        pose = centre_pose(grid, heading_of_channel(k))
        res = ace.poses(grid, pose)
        assert res.passed[0]
        # Only the lower bound's covering radius and the heading margin widen the intervals:
        # a centre up to e' = 0.035 + 0.011 m off a lattice point rests at least at
        # sqrt(R² - e'²) = 0.259 m, 4 mm under the nominal 0.263 m: ±0.15° of attitude.
        z_lo, z_hi, *_ = ace.wheel_height_bounds(grid, pose)
        e = ace.footprint.cover + ace.footprint.rotation
        np.testing.assert_allclose(z_hi, rad, atol=1e-6)
        np.testing.assert_allclose(z_lo, profile(e, rad), atol=1e-6)
        for q in (res.roll_min, res.roll_max, res.pitch_min, res.pitch_max, res.rocker, res.bogie):
            assert abs(q[0]) < math.radians(0.35)
        assert ace.rover.belly_height - 0.01 < res.clearance[0] <= ace.rover.belly_height
        assert res.cost[0] < 1e-3
    amap = ace.map(grid)
    # Away from the border (off-map counts as unknown) every pose at every heading passes.
    assert amap.passed[:, 45:75, 45:75].all()
    assert not amap.passed[:, :5, :].any()


@pytest.mark.parametrize("alpha_deg", [5.0, 10.0, 18.0])
def test_tilted_plane_reads_slope(ace, alpha_deg):
    """A plane rising towards +x (east).

    north ^   heading 0 (east) climbs it: pitch ≈ +α
          |   heading 2 (north) crosses it, left side (west) low: roll ≈ -α
          +--> east (uphill)

    Rigid wheels on a plane all rest R/cos α above it, so the true state is the plane's
    (pitch asin(tan α)·…, test_kinematics); the bounds are centred on it and only as wide as
    the margins' reach along the slope: ≈ 2 × (shift + cell + lattice) × tan α of each wheel's
    height, i.e. under ±0.25 α.
    """
    t = math.tan(math.radians(alpha_deg))
    cols = np.arange(160) * RES
    grid = Grid(np.tile(t * cols, (160, 1)).astype(np.float32), RES)
    res = ace.poses(grid, centre_pose(grid, 0.0))
    lo, hi = math.degrees(res.pitch_min[0]), math.degrees(res.pitch_max[0])
    assert lo <= math.degrees(math.asin(t)) <= hi
    assert (lo + hi) / 2 == pytest.approx(math.degrees(math.asin(t)), abs=0.05 * alpha_deg)
    assert hi - lo < 0.35 * alpha_deg
    assert res.roll_max[0] == pytest.approx(-res.roll_min[0], abs=1e-6)
    assert res.roll_max[0] < math.radians(0.15 * alpha_deg + 0.2)
    res = ace.poses(grid, centre_pose(grid, math.pi / 2))
    lo, hi = math.degrees(res.roll_min[0]), math.degrees(res.roll_max[0])
    assert lo <= -alpha_deg * 0.98 and hi >= -alpha_deg * 1.02
    assert hi - lo < 0.35 * alpha_deg
    assert res.passed[0]


def test_steep_plane_fails_pitch(ace):
    t = math.tan(math.radians(28))
    grid = Grid(np.tile(t * np.arange(120) * RES, (120, 1)).astype(np.float32), RES)
    res = ace.poses(grid, centre_pose(grid, 0.0))
    assert not res.passed[0] and "pitch" in res.failure_reasons(0)


def belly_block(height: float) -> Grid:
    """Flat ground with a 0.3 m × 0.3 m block under the belly of a rover at the centre.

    . . . . . . .
    . W . . . W .      W: wheel windows (flat, zero)
    . . . # . . .      #: the block, centred under the body, clear of every wheel window
    . W . . . W .
    """
    h = np.zeros((120, 120), np.float32)
    h[57:63, 57:63] = height
    return Grid(h, RES)


def test_block_under_belly_fails_only_above_clearance(ace):
    lim = ace.rover.limits.min_clearance  # 0.20 m; flat-ground belly height 0.60 m
    flat = belly_block(0.0)
    c_flat = float(ace.poses(flat, centre_pose(flat)).clearance[0])  # 0.60 m less 4 mm
    low = belly_block(0.30)  # clearance 0.60 - 0.30 = 0.30 m ≥ 0.20 m: pass
    res = ace.poses(low, centre_pose(low))
    # The pan's lowest point over the block's rectangles lies between its flat-ground low
    # point (an edge rectangle's corner at the worst pitch and roll) and the nominal 0.60 m.
    assert res.passed[0] and c_flat - 0.30 - 1e-5 <= res.clearance[0] <= 0.30
    high = belly_block(0.45)  # clearance 0.15 m < 0.20 m: fail, for clearance only
    res = ace.poses(high, centre_pose(high))
    assert not res.passed[0]
    assert res.fail_bits[0] == FAIL_CLEARANCE
    assert c_flat - 0.45 - 1e-5 <= res.clearance[0] <= 0.15 and res.clearance[0] < lim
    # The block sits between the wheels: the wheels' bounds stay those of flat ground.
    flat_res = ace.poses(flat, centre_pose(flat))
    assert res.pitch[0] == pytest.approx(flat_res.pitch[0], abs=1e-6)
    assert res.roll[0] == pytest.approx(flat_res.roll[0], abs=1e-6)


def test_unknown_cells(ace):
    h = np.zeros((120, 120), np.float32)
    grid = Grid(h, RES)
    pose = centre_pose(grid)
    x, y = pose[0, 0] + ace.rover.x_front, pose[0, 1] + ace.rover.y_front
    r, c = grid.world_to_cell(np.array(x), np.array(y))
    h_unknown = h.copy()
    h_unknown[int(r), int(c)] = np.nan  # under the front-left wheel
    res = ace.poses(Grid(h_unknown, RES), pose)
    assert not res.passed[0] and res.fail_bits[0] & FAIL_UNKNOWN
    h_far = h.copy()
    h_far[5, 5] = np.nan  # far from every footprint
    assert ace.poses(Grid(h_far, RES), pose).passed[0]
    # Off the map is unknown too.
    assert not ace.poses(grid, np.array([[0.2, 0.2, 0.0]])).passed[0]


def test_nan_and_inf_free_costs_on_rough_terrain(ace):
    grid = Grid(rough_terrain(np.random.default_rng(1)), RES)
    amap = ace.map(grid)
    assert np.isfinite(amap.cost[amap.passed]).all()
    assert np.isinf(amap.cost[~amap.passed]).all()
    assert 0.05 < amap.passed.mean() < 0.95  # the test terrain is neither trivial nor hopeless


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_map_equals_per_pose_at_cell_centres(ace, seed):
    rng = np.random.default_rng(seed)
    grid = Grid(rough_terrain(rng, (96, 112), unknown_fraction=0.03 * seed), RES)
    amap = ace.map(grid)
    rows, cols = np.indices(grid.shape)
    x, y = grid.cell_to_world(rows.ravel(), cols.ravel())
    for k in range(8):
        poses = np.stack([x, y, np.full_like(x, heading_of_channel(k))], axis=1)
        res = ace.poses(grid, poses)
        np.testing.assert_array_equal(res.fail_bits.reshape(grid.shape), amap.result.fail_bits[k])
        passed = amap.passed[k]
        np.testing.assert_allclose(
            res.cost.reshape(grid.shape)[passed], amap.cost[k][passed], rtol=1e-5, atol=1e-6
        )
        for name in ("pitch_min", "pitch_max", "roll_min", "roll_max", "clearance", "bogie"):
            a = getattr(res, name).reshape(grid.shape)[passed]
            b = getattr(amap.result, name)[k][passed]
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6, err_msg=name)


@pytest.mark.parametrize("seed", [3, 4])
def test_per_pose_equals_plain_reference(ace, seed):
    rng = np.random.default_rng(seed)
    unknown = 0.002 if seed == 3 else 0.0  # a few small holes: both outcomes still occur
    grid = Grid(
        rough_terrain(rng, (120, 120), n_rocks=6, slope_deg=6.0, unknown_fraction=unknown), RES
    )
    poses = random_poses(rng, grid, 150, 1.5)
    res = ace.poses(grid, poses)
    n_pass = 0
    for i, (x, y, psi) in enumerate(poses):
        ref = ace_pose_reference(ace, grid, x, y, psi)
        assert bool(res.fail_bits[i] & FAIL_UNKNOWN) == ref["unknown"]
        if ref["unknown"]:
            continue
        for name in (
            "pitch_min",
            "pitch_max",
            "roll_min",
            "roll_max",
            "tilt",
            "rocker",
            "bogie",
            "clearance",
            "wheel_drop",
        ):
            assert getattr(res, name)[i] == pytest.approx(ref[name], abs=2e-5), name
        assert bool(res.passed[i]) == ref["passed"]
        n_pass += ref["passed"]
    assert 0 < n_pass < len(poses)  # both outcomes were exercised


def test_ace_params_validation():
    with pytest.raises(
        ValueError, match=r"unknown key\(s\) ace.pose_margn; valid keys: .*pose_margin"
    ):
        AceParams.from_config({"pose_margn": 0.1})
    with pytest.raises(ValueError, match=r"ace.cost_weights.rol\b"):
        AceParams.from_config({"cost_weights": {"rol": 1.0}})
    with pytest.raises(ValueError, match="pose_margin"):
        AceParams.from_config({"pose_margin": -0.1})
    with pytest.raises(ValueError, match="lower_sample_cells"):
        AceParams.from_config({"lower_sample_cells": 1.5})
    with pytest.raises(ValueError, match="heading_margin_deg"):
        AceParams.from_config({"heading_margin_deg": 90})
    p = AceParams.from_config(
        {"pose_margin": 0.02, "heading_margin_deg": 3.0, "cost_weights": {"roll": 2.0}}
    )
    assert p.pose_margin == 0.02 and p.w_roll == 2.0
    assert p.heading_margin == pytest.approx(math.radians(3.0))
    assert p.wheel_shift == pytest.approx(0.02 + p.sweep_margin)
    with pytest.raises(ValueError, match="lower_sample_cells"):  # no sample surely under it
        Ace(__import__("mlnav.ace.rover", fromlist=["x"]).load_rover(),
            AceParams(lower_sample_cells=5), RES)  # fmt: skip


def test_poses_shape_and_resolution_errors(ace):
    grid = Grid(np.zeros((10, 10), np.float32), RES)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        ace.poses(grid, np.zeros((4, 2)))
    with pytest.raises(ValueError, match="resolution"):
        ace.poses(Grid(np.zeros((10, 10), np.float32), 0.1), np.zeros((1, 3)))


def test_config_file_matches_dataclass_defaults():
    from omegaconf import OmegaConf

    from mlnav.ace.rover import CONF_DIR

    cfg = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "ace" / "default.yaml"))
    assert AceParams.from_config(cfg) == AceParams()
    # Every window of a wheel lies within 9 cells of its cell: a 0.275 m upper footprint
    # half-length (R + shift + cell + rotation) and its 0.18 m half-width, diagonally.
    assert Ace(__import__("mlnav.ace.rover", fromlist=["x"]).load_rover()).footprint.reach == 9


def test_occluded_cells_are_bounded_by_their_ceiling(ace):
    """An unmeasured cell under the front-left wheel, with and without a sight-line ceiling.

    . . . . .
    . ? . . .    ?: NaN height. With ceiling c the terrain there is ≤ c (the camera's
    . . R . .       sight line passed over it at c), so ACE can bound it; without a
    . . . . .       ceiling the pose fails as unknown.
    """
    h = np.zeros((120, 120), np.float32)
    grid = Grid(h, RES)
    pose = centre_pose(grid)
    flat_lo, *_ = ace.wheel_height_bounds(grid, pose)
    x, y = pose[0, 0] + ace.rover.x_front, pose[0, 1] + ace.rover.y_front
    r, c = (int(v) for v in grid.world_to_cell(np.array(x), np.array(y)))
    h = h.copy()
    h[r, c] = np.nan
    ceiling = np.full_like(h, np.nan)
    assert not ace.poses(Grid(h, RES), pose).passed[0]  # no ceiling: unknown
    ceiling[r, c] = 0.05
    res = ace.poses(Grid(h, RES, layers={"ceiling": ceiling}), pose)
    assert res.passed[0]
    z_lo, z_hi, _, unknown, *_ = ace.wheel_height_bounds(
        Grid(h, RES, layers={"ceiling": ceiling}), pose
    )
    rad = ace.rover.wheel_radius
    # front-left wheel: at most on the ceiling, 0.05 + R; at least on the known cells around
    # the gap: a rigid wheel cannot sink below the known terrain it spans, so the lower bound
    # is flat ground's.
    assert z_hi[0, 0] == pytest.approx(0.05 + rad) and z_lo[0, 0] == pytest.approx(flat_lo[0, 0])
    # other wheels untouched
    assert z_hi[1, 0] == pytest.approx(rad) and z_lo[1, 0] == pytest.approx(flat_lo[1, 0])
    # A 7 × 7-cell hole (0.35 m) under it: the wheel still spans known ground fore and aft
    # (its footprint is 0.53 m long), at |s| ≥ 0.175 m, whose profile holds the centre at
    # least sqrt(R² - (0.175 + e')²) above it.
    wide, wide_ceiling = h.copy(), ceiling.copy()
    wide[r - 3 : r + 4, c - 3 : c + 4] = np.nan
    wide_ceiling[r - 3 : r + 4, c - 3 : c + 4] = 0.05
    z_lo, _, _, unknown, *_ = ace.wheel_height_bounds(
        Grid(wide, RES, layers={"ceiling": wide_ceiling}), pose
    )
    assert not unknown[0]
    assert 0.05 < z_lo[0, 0] < rad - 0.05
    ceiling[r, c] = 1.0  # a ceiling that admits a 1 m rock: the wheel could be on it
    assert not ace.poses(Grid(h, RES, layers={"ceiling": ceiling}), pose).passed[0]


def test_footprint_covers_the_wheel_at_every_heading(ace):
    """A 30 cm block near the corner of the front-left wheel's footprint at heading 45°.

    The block sits 0.06 m east and 0.29 m north of the wheel centre: 0.247 m along the heading
    and 0.163 m across it, inside the 0.263 × 0.165 m half-footprint (a square window aligned
    with the map would miss it). The rigid wheel rests on it at 0.30 + sqrt(R² - 0.247²).
    """
    h = np.zeros((160, 160), np.float32)
    grid = Grid(h, RES)
    pose = centre_pose(grid, math.pi / 4)
    fl = pose[0, :2] + np.array(
        [math.cos(math.pi / 4) * ace.rover.x_front - math.sin(math.pi / 4) * ace.rover.y_front,
         math.sin(math.pi / 4) * ace.rover.x_front + math.cos(math.pi / 4) * ace.rover.y_front]
    )  # fmt: skip

    # The cell centre nearest the footprint corner, (0.06, 0.29) m from the wheel centre.
    def offset(rc):
        bx, by = grid.cell_to_world(*rc)
        ds, dt = np.array([bx, by]) - fl
        c45 = math.cos(math.pi / 4)
        return (ds + dt) * c45, (dt - ds) * c45  # along, across heading 45°

    r0, c0 = (int(v) for v in grid.world_to_cell(np.array(fl[0] + 0.06), np.array(fl[1] + 0.29)))
    cells = [(r0 + i, c0 + j) for i in range(-2, 3) for j in range(-2, 3)]
    inside = [
        rc
        for rc in cells
        if abs(offset(rc)[0]) <= ace.rover.wheel_radius
        and abs(offset(rc)[1]) <= ace.rover.wheel_width / 2
    ]
    r, c = max(inside, key=lambda rc: offset(rc)[0] + offset(rc)[1])
    s, t = offset((r, c))
    assert s > 0.2 and t > 0.12  # near the corner of the footprint
    h[r, c] = 0.30
    true_z = 0.30 + float(profile(s, ace.rover.wheel_radius))
    z_lo, z_hi, *_ = ace.wheel_height_bounds(grid, pose)
    assert z_hi[0, 0] >= true_z
    assert z_hi[0, 0] > ace.rover.wheel_radius + 0.05  # the bound sees the block
    res = ace.poses(grid, pose)
    assert res.pitch_max[0] > math.radians(1.0) and res.roll_max[0] > math.radians(1.0)


def test_map_noise_widens_the_bounds_by_k_sigma(ace):
    """A map whose cells carry a height variance σ²: each bound moves by noise_sigmas·σ."""
    h = np.zeros((120, 120), np.float32)
    sigma = 0.01
    var = np.full_like(h, sigma**2)
    pose = centre_pose(Grid(h, RES))
    lo0, hi0, belly0, _, *_ = ace.wheel_height_bounds(Grid(h, RES), pose)
    lo, hi, belly, _, *_ = ace.wheel_height_bounds(Grid(h, RES, layers={"variance": var}), pose)
    k = ace.params.noise_sigmas
    np.testing.assert_allclose(hi, hi0 + k * sigma, atol=1e-6)
    np.testing.assert_allclose(lo, lo0 - k * sigma, atol=1e-6)
    np.testing.assert_allclose(belly, belly0 + k * sigma, atol=1e-6)
    exact = Ace(ace.rover, dataclasses.replace(ace.params, noise_sigmas=0.0), RES)
    lo, hi, _, _, *_ = exact.wheel_height_bounds(Grid(h, RES, layers={"variance": var}), pose)
    np.testing.assert_allclose(hi, hi0, atol=1e-7)


def test_plane_belly_clearance_is_bounded_per_rectangle(ace):
    """On a 12° plane the pan's downhill edge sits lower than the terrain at its uphill edge
    (1.6 m × tan 12° = 0.34 m); clearance is bounded per belly rectangle, so the plane keeps
    most of its 0.60 m: each rectangle loses only its window's rise (≈ 0.25 m × tan 12°) and
    the pitch interval's spread."""
    t = math.tan(math.radians(12))
    grid = Grid(np.tile(t * np.arange(120) * RES, (120, 1)).astype(np.float32), RES)
    for psi in (0.0, math.pi / 4, math.pi / 2):
        res = ace.poses(grid, centre_pose(grid, psi))
        assert res.passed[0], res.failure_reasons(0)
        assert 0.3 < res.clearance[0] < 0.6


def test_reference_agrees_with_ceilings(ace):
    rng = np.random.default_rng(11)
    h = rough_terrain(rng, (120, 120), n_rocks=6, slope_deg=4.0)
    holes = rng.uniform(size=h.shape) < 0.01
    ceiling = np.where(
        holes & (rng.uniform(size=h.shape) < 0.7), h + rng.uniform(0, 0.1, h.shape), np.nan
    )
    grid = Grid(np.where(holes, np.nan, h), RES, layers={"ceiling": ceiling.astype(np.float32)})
    n = 80
    poses = np.stack(
        [rng.uniform(1.6, 4.4, n), rng.uniform(1.6, 4.4, n), rng.uniform(-np.pi, np.pi, n)], axis=1
    )
    res = ace.poses(grid, poses)
    for i, (x, y, psi) in enumerate(poses):
        ref = ace_pose_reference(ace, grid, x, y, psi)
        assert bool(res.fail_bits[i] & FAIL_UNKNOWN) == ref["unknown"]
        if not ref["unknown"]:
            assert res.clearance[i] == pytest.approx(ref["clearance"], abs=2e-5)
            assert res.pitch_max[i] == pytest.approx(ref["pitch_max"], abs=2e-5)
            assert bool(res.passed[i]) == ref["passed"]


def test_labels_only_map_matches_full_map(ace):
    grid = Grid(rough_terrain(np.random.default_rng(5), (80, 90)), RES)
    full, labels = ace.map(grid), ace.map(grid, bounds=False)
    np.testing.assert_array_equal(full.passed, labels.passed)
    np.testing.assert_array_equal(full.result.fail_bits, labels.result.fail_bits)
    np.testing.assert_array_equal(full.cost, labels.cost)
    assert labels.result.pitch_max.size == 0  # bounds not kept


@pytest.mark.parametrize("seed", [5, 6, 7])
def test_windowed_filters_give_the_whole_maps_results(ace, seed):
    """``Ace.filtered(grid, around=...)`` filters only the cells near the given positions,
    and ACE of any pose gives exactly the whole map's result with it: poses around the
    positions (at every heading, near map edges, on unknown and occluded cells and a noisy
    map) read the window; a pose elsewhere makes ACE filter the whole map itself."""
    from dataclasses import fields

    from mlnav.ace.ace import AceResult

    rng = np.random.default_rng(seed)
    shape = (220, 260)
    truth = rough_terrain(rng, shape, RES, n_rocks=10, slope_deg=6.0)
    h = rough_terrain(rng, shape, RES, n_rocks=0, unknown_fraction=0.01)  # its unknown blobs
    unknown = np.isnan(h)
    h = np.where(unknown, np.float32(np.nan), truth)
    # Half the unknown cells occluded, under a ceiling 0.1 m over the terrain.
    occluded = unknown & (rng.random(shape) < 0.5)
    ceiling = np.where(occluded, truth + np.float32(0.1), np.float32(np.nan)).astype(np.float32)
    variance = rng.uniform(0, 4e-4, shape).astype(np.float32)
    grid = Grid(h, RES, layers={"variance": variance, "ceiling": ceiling})
    # A cluster at a random place (one draw at a corner: the window is clipped to the map).
    centre = (
        np.array([0.4, 0.4]) if seed == 5 else rng.uniform([2, 2], [11, 9])
    )  # metres from the origin
    around = centre + rng.uniform(-1.5, 1.5, (200, 2))
    fm = ace.filtered(grid, around=around)
    assert not fm.full and fm.upper.size < ace.filtered(grid).upper.size
    poses = np.concatenate(
        [
            np.column_stack([around, rng.uniform(-np.pi, np.pi, len(around))]),
            random_poses(rng, grid, 60, margin=0.0),  # anywhere: most outside the window
        ]
    )
    whole = ace.poses(grid, poses)
    windowed = ace.poses(grid, poses, filtered=fm)
    inside = ace.poses(grid, poses[: len(around)], filtered=fm)
    assert whole.passed.any() and (~whole.passed).any()
    for f in fields(AceResult):
        a, b, c = getattr(whole, f.name), getattr(windowed, f.name), getattr(inside, f.name)
        np.testing.assert_array_equal(a, b, err_msg=f.name)
        np.testing.assert_array_equal(a[..., : len(around)], c, err_msg=f.name)
    # The fallback's whole-map layers are built once per window, not per call.
    assert fm.whole() is fm.whole() and fm.whole().full and fm.whole().whole() is fm.whole()
    with pytest.raises(ValueError, match="whole map"):
        ace.wheel_fields(fm, 0)
