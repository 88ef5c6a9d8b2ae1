"""Heuristics none / oracle / learned / sobel: conventions, hand values, caching, factory."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from omegaconf import OmegaConf

from mlnav.ace import ACE_VERSION
from mlnav.grid import CEILING_LAYER, Grid, Pose, channel_of_heading, heading_of_channel
from mlnav.planner.heuristics import (
    HEURISTICS,
    LearnedHeuristic,
    MapHeuristic,
    NoHeuristic,
    OracleHeuristic,
    SobelHeuristic,
    build_heuristic,
    lookup_scores,
    reference_height,
)
from tests.conftest import rough_terrain

CONF = Path(__file__).resolve().parents[2] / "conf"
RES = 0.05
S = 64  # crop of the learned-model tests (exports in about a second)


def random_poses(rng, n, centre: Pose, half: float) -> np.ndarray:
    """n poses within ±half (m) of centre's (x, y), any heading (−360° to 360°)."""
    return np.column_stack(
        [
            rng.uniform(centre.x - half, centre.x + half, n),
            rng.uniform(centre.y - half, centre.y + half, n),
            rng.uniform(-2 * np.pi, 2 * np.pi, n),
        ]
    )


# --- the shared lookup ----------------------------------------------------------------------
def test_lookup_cell_and_channel_convention():
    """A 3 × 4 crop at origin (10, 20), 0.5 m cells; channel 2 (facing +y, north) fails at
    cell (r 1, c 2) only, channel 0 (facing +x, east) nowhere::

        r 2 │ .  .  .  .      row grows with y (north)
        r 1 │ .  .  X  .      X: centre x = 10 + 2.5·0.5 = 11.25, y = 20 + 1.5·0.5 = 20.75
        r 0 │ .  .  .  .
            └────────────
              c0 c1 c2 c3
    """
    crop = Grid(np.zeros((3, 4), np.float32), 0.5, (10.0, 20.0))
    cube = np.zeros((8, 3, 4), np.float32)
    cube[2, 1, 2] = 1.0
    poses = np.array(
        [
            [11.25, 20.75, np.pi / 2],  # X facing north → channel 2 → 1
            [11.25, 20.75, 0.0],  # X facing east → channel 0 → 0
            [11.1, 20.6, np.pi / 2 + 0.3],  # same cell, 107° → nearest channel 2 → 1
            [11.25, 20.75, np.pi / 2 - 2 * np.pi],  # −270° ≡ 90° → 1
            [10.75, 20.75, np.pi / 2],  # one cell west (c 1) → 0
            [9.9, 20.75, np.pi / 2],  # west of the crop → OUTSIDE_SCORE 1
        ]
    )
    np.testing.assert_array_equal(lookup_scores(cube, crop, poses), [1, 0, 1, 1, 0, 1])
    # linear: 67.5° lies halfway between channels 1 (0) and 2 (1) → 0.5; 90° exactly → 1
    lin = lookup_scores(cube, crop, np.array([[11.25, 20.75, 3 * np.pi / 8], poses[0]]), "linear")
    np.testing.assert_allclose(lin, [0.5, 1.0])


def test_linear_interpolation_wraps_from_channel_7_to_0():
    crop = Grid(np.zeros((1, 1), np.float32), 1.0)
    cube = np.arange(8, dtype=np.float32).reshape(8, 1, 1) / 10  # channel k scores k/10
    # psi = 337.5° = 7.5 steps: halfway between channel 7 (0.7) and channel 0 (0.0) → 0.35
    got = lookup_scores(cube, crop, np.array([[0.5, 0.5, -np.pi / 8]]), "linear")
    np.testing.assert_allclose(got, [0.35])


def test_none_heuristic_is_zero():
    grid = Grid(np.zeros((10, 10), np.float32), RES)
    scores = NoHeuristic().failure_scores(grid, Pose(0.25, 0.25, 0), np.ones((7, 3)))
    np.testing.assert_array_equal(scores, np.zeros(7))
    assert scores.dtype == np.float64


# --- oracle ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def terrain_map() -> Grid:
    h = rough_terrain(np.random.default_rng(3), (160, 160), RES, relief=0.05, n_rocks=8)
    return Grid(h, RES, (100.0, 200.0))


def test_oracle_equals_ace_map_at_the_looked_up_cells(ace, terrain_map):
    rover = Pose(104.0, 204.0, 0.3)
    oracle = build_heuristic({"kind": "oracle", "crop_size": 128, "resolution": RES}, ace=ace)
    assert isinstance(oracle, OracleHeuristic) and oracle.name == "oracle"
    rng = np.random.default_rng(0)
    poses = random_poses(rng, 400, rover, 3.0)
    scores = oracle.failure_scores(terrain_map, rover, poses)

    crop = terrain_map.crop_centered(rover.x, rover.y, 128)
    fail = ace.map(crop, bounds=False).fail
    r, c = crop.world_to_cell(poses[:, 0], poses[:, 1])
    inside = (r >= 0) & (r < 128) & (c >= 0) & (c < 128)
    assert inside.all()  # ±3 m lies inside the 6.4 m crop
    expected = fail[channel_of_heading(poses[:, 2]), r, c]
    np.testing.assert_array_equal(scores, expected.astype(np.float64))
    assert 0 < scores.mean() < 1  # a mix of passes and failures: the test means something

    # and the same as ACE on the poses snapped to their cell centre and channel heading
    cx, cy = crop.cell_to_world(r, c)
    snapped = np.column_stack([cx, cy, heading_of_channel(channel_of_heading(poses[:, 2]))])
    np.testing.assert_array_equal(scores, ~ace.poses(crop, snapped).passed)


def test_oracle_outside_the_crop_scores_one_and_caches(ace, terrain_map):
    oracle = OracleHeuristic(ace, crop_size=128)
    rover = Pose(104.0, 204.0, 0.0)
    far = np.array([[104.0 + 3.3, 204.0, 0.0], [104.0, 204.0 - 3.5, 1.0]])  # 3.2 m half-crop
    np.testing.assert_array_equal(oracle.failure_scores(terrain_map, rover, far), [1.0, 1.0])
    # a second call on the same map (same cell) reuses the ACE map: one per planning cycle
    oracle.failure_scores(terrain_map, Pose(104.01, 204.01, 2.0), far)
    assert oracle.n_score_maps == 1
    # a map updated in place is recomputed, not served stale
    terrain_map.height[80, 80] += 0.5
    try:
        oracle.failure_scores(terrain_map, rover, far)
        assert oracle.n_score_maps == 2
    finally:
        terrain_map.height[80, 80] -= 0.5


def test_oracle_needs_ace_and_its_resolution(ace):
    with pytest.raises(ValueError, match="needs the planner's ACE"):
        build_heuristic({"kind": "oracle"})
    with pytest.raises(ValueError, match="same resolution"):
        build_heuristic({"kind": "oracle", "resolution": 0.1}, ace=ace)
    oracle = OracleHeuristic(ace, crop_size=32)
    coarse = Grid(np.zeros((20, 20), np.float32), 0.1)
    with pytest.raises(ValueError, match="m/cell"):
        oracle.failure_scores(coarse, Pose(1, 1, 0), np.zeros((1, 3)))


# --- sobel ----------------------------------------------------------------------------------
def plane(slope_deg: float, n: int = 40) -> Grid:
    x = (np.arange(n) + 0.5) * RES
    return Grid(np.tile(math.tan(math.radians(slope_deg)) * x, (n, 1)).astype(np.float32), RES)


def interior_poses() -> np.ndarray:
    g = np.linspace(0.5, 1.5, 5)  # ≥ 10 cells from the 2 m crop's edges
    xx, yy = np.meshgrid(g, g)
    return np.column_stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)])


def test_sobel_on_planes_by_hand():
    sobel = SobelHeuristic(crop_size=40, resolution=RES, slope_limit_deg=20.0, footprint_m=0.0)
    rover = Pose(1.0, 1.0, 0.0)
    # flat: gradient 0 → 0
    np.testing.assert_allclose(sobel.failure_scores(plane(0.0), rover, interior_poses()), 0.0)
    # 10° plane: 3×3 Sobel is exact on a plane, atan(tan 10°) / 20° = 0.5, at every heading
    poses = interior_poses()
    poses[:, 2] = np.linspace(0, 2 * np.pi, len(poses))
    np.testing.assert_allclose(sobel.failure_scores(plane(10.0), rover, poses), 0.5, atol=1e-5)
    # 30° ≥ the limit → 1
    np.testing.assert_allclose(sobel.failure_scores(plane(30.0), rover, poses), 1.0)


def test_sobel_increases_with_slope_and_scores_unknown():
    sobel = SobelHeuristic(crop_size=40, resolution=RES, slope_limit_deg=25.0, footprint_m=0.5)
    rover, poses = Pose(1.0, 1.0, 0.0), interior_poses()
    means = [sobel.failure_scores(plane(a), rover, poses).mean() for a in (0, 5, 10, 15, 20)]
    assert np.all(np.diff(means) > 0), means
    h = plane(10.0).height.copy()
    h[:, :] = np.nan
    unknown = Grid(h, RES)
    # all unknown: every cell, and its footprint mean, is unknown_score 0.5
    np.testing.assert_allclose(sobel.failure_scores(unknown, rover, poses), 0.5)


def test_sobel_isolated_unknown_cell_taints_its_stencil():
    h = np.zeros((40, 40), np.float32)
    h[20, 20] = np.nan  # cell centre (1.025, 1.025)
    sobel = SobelHeuristic(crop_size=40, resolution=RES, footprint_m=0.0, unknown_score=0.7)
    # the unknown cell and its 8 neighbours have no full 3×3 stencil → 0.7; two cells away → 0
    poses = np.array([[1.025, 1.025, 0], [1.075, 1.075, 0], [1.125, 1.025, 0]])
    got = sobel.failure_scores(Grid(h, RES), Pose(1.0, 1.0, 0), poses)
    np.testing.assert_allclose(got, [0.7, 0.7, 0.0])


# --- learned --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def tiny_model_path(tmp_path_factory) -> Path:
    import torch

    from mlnav.heuristic_contract import HeuristicMetadata
    from mlnav.models.export import export_onnx
    from mlnav.models.factory import build_model

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        torch.manual_seed(0)
        model = build_model("unet", base_channels=4, depth=2, input_stride=1).eval()
        path = tmp_path_factory.mktemp("heuristic") / "tiny.onnx"
        meta = HeuristicMetadata(resolution=RES, crop_size=S, model="unet", ace_version=ACE_VERSION)
        # legacy: the faster exporter; the file format is the same for the planner
        export_onnx(model, path, input_size=S, metadata=meta, exporter="legacy")
    finally:
        torch.set_num_threads(before)
    return path


def learned_cfg(path: Path, **kw) -> dict:
    cfg = OmegaConf.to_container(OmegaConf.load(CONF / "heuristic" / "learned.yaml"), resolve=True)
    cfg.update(model_path=str(path), crop_size=S, resolution=RES, **kw)
    return cfg


def test_learned_scores_are_probabilities_of_the_right_shape(tiny_model_path, terrain_map):
    learned = build_heuristic(learned_cfg(tiny_model_path))
    assert isinstance(learned, LearnedHeuristic) and learned.name == "learned"
    rover = Pose(104.0, 204.0, 0.0)
    poses = random_poses(np.random.default_rng(1), 300, rover, 3.0)  # some beyond the 3.2 m crop
    scores = learned.failure_scores(terrain_map, rover, poses)
    assert scores.shape == (300,) and scores.dtype == np.float64
    assert ((scores >= 0) & (scores <= 1)).all()
    crop = terrain_map.crop_centered(rover.x, rover.y, S)
    outside = ~crop.contains(poses[:, 0], poses[:, 1])
    assert outside.any() and (scores[outside] == 1).all()
    # one inference per cycle: a second query on the same map reuses it
    learned.failure_scores(terrain_map, rover, poses[:5])
    assert learned.n_score_maps == 1


def test_learned_input_is_relative_to_the_ground_under_the_rover(tiny_model_path, terrain_map):
    learned = build_heuristic(learned_cfg(tiny_model_path))
    rover = Pose(104.0, 204.0, 0.0)
    poses = random_poses(np.random.default_rng(2), 100, rover, 1.5)
    lifted = Grid(terrain_map.height + np.float32(3.0), RES, terrain_map.origin)
    a = learned.failure_scores(terrain_map, rover, poses)
    b = learned.failure_scores(lifted, rover, poses)
    np.testing.assert_allclose(a, b, atol=1e-4)  # 3 m of absolute elevation changes nothing


def test_reference_height_by_hand():
    h = np.full((9, 9), 5.0, np.float32)
    h[4, 4] = np.nan  # the rover's own cell unseen
    h[4, 5] = 9.0  # one rock beside it
    h[0, 0] = -100.0  # far away, outside the radius
    crop = Grid(h, 0.5)
    # within 1.0 m (2 cells) of the centre: 12 known cells, 11 of 5 m and one of 9 m → median 5
    assert reference_height(crop, 1.0) == 5.0
    empty = np.full((9, 9), np.nan, np.float32)
    empty[0, 0] = 2.0
    assert reference_height(Grid(empty, 0.5), 1.0) == 2.0  # nothing near: the crop's median
    assert reference_height(Grid(np.full((9, 9), np.nan, np.float32), 0.5), 1.0) == 0.0


def test_learned_refuses_a_model_for_another_map(tiny_model_path):
    from mlnav.heuristic_contract import HeuristicMismatchError

    with pytest.raises(HeuristicMismatchError, match="crop"):
        build_heuristic(learned_cfg(tiny_model_path) | {"crop_size": 32})
    with pytest.raises(HeuristicMismatchError, match="m/cell"):
        build_heuristic(learned_cfg(tiny_model_path) | {"resolution": 0.1})
    with pytest.raises(ValueError, match="threads"):
        build_heuristic(learned_cfg(tiny_model_path) | {"threads": None})


# --- factory and configs --------------------------------------------------------------------
def test_build_heuristic_bad_kind_lists_valid_kinds():
    with pytest.raises(ValueError, match="valid kinds: learned, none, oracle, sobel"):
        build_heuristic({"kind": "unet"})
    with pytest.raises(ValueError, match="valid keys"):
        build_heuristic({"kind": "sobel", "slope_limit": 20})


@pytest.mark.parametrize("kind", sorted(p.stem for p in (CONF / "heuristic").glob("*.yaml")))
def test_every_heuristic_config_builds(kind, ace, tiny_model_path):
    cfg = OmegaConf.to_container(OmegaConf.load(CONF / "heuristic" / f"{kind}.yaml"), resolve=True)
    assert cfg["kind"] == kind and kind in HEURISTICS
    if kind == "learned":
        cfg.update(model_path=str(tiny_model_path), crop_size=S)
    h = build_heuristic(cfg, ace=ace)
    assert h.name == kind
    if isinstance(h, MapHeuristic):
        assert h.resolution == RES


def test_outside_score_is_configurable_for_map_heuristics(ace):
    # A 20 x 20 crop of zeros (p = 0 inside); a pose 100 m away is off the crop.
    h = build_heuristic({"kind": "sobel", "crop_size": 20, "resolution": 0.05}, ace=ace)
    assert h.outside_score == 1.0
    h0 = build_heuristic(
        {"kind": "sobel", "crop_size": 20, "resolution": 0.05, "outside_score": 0.0}, ace=ace
    )
    grid = Grid(np.zeros((60, 60), np.float32), 0.05)
    far = np.array([[100.0, 100.0, 0.0]])
    assert h.failure_scores(grid, Pose(1.5, 1.5, 0.0), far)[0] == 1.0
    assert h0.failure_scores(grid, Pose(1.5, 1.5, 0.0), far)[0] == 0.0
    with pytest.raises(ValueError, match="in \\[0, 1\\]"):
        build_heuristic({"kind": "sobel", "outside_score": 2.0}, ace=ace)
    with pytest.raises(ValueError, match="not to 'none'"):
        build_heuristic({"kind": "none", "outside_score": 0.0})


def test_learned_input_carries_the_ceilings_of_occluded_cells():
    """The map's ceiling layer reaches the network, relative to the same ground height."""

    seen = {}

    class Recorder:
        metadata = SimpleNamespace(crop_size=8, resolution=0.1, pos_weight=1.0)

        def predict_logits(self, height, ceiling=None):
            seen["height"], seen["ceiling"] = height, ceiling
            return np.zeros((8, 8, 8), np.float32)

    h = np.full((8, 8), 2.0, np.float32)
    h[0, 0] = np.nan
    ceiling = np.full((8, 8), np.nan, np.float32)
    ceiling[0, 0] = 2.5
    LearnedHeuristic(Recorder()).score_map(Grid(h, 0.1, layers={CEILING_LAYER: ceiling}))
    assert seen["height"][4, 4] == 0.0 and seen["ceiling"][0, 0] == pytest.approx(0.5)


@pytest.mark.parametrize("interpolation", ["nearest", "linear"])
def test_learned_scores_calibrate_only_the_looked_up_logits(interpolation):
    """The learned heuristic caches the network's logits and calibrates the poses it looks
    up: exactly the scores the whole calibrated map gives those poses (NaN logits included),
    with one inference per crop."""
    from mlnav.heuristic_contract import calibrated_probability
    from mlnav.planner.heuristics import lookup_scores

    rng = np.random.default_rng(0)
    s = 64
    logits = rng.normal(0, 6, (8, s, s)).astype(np.float32)
    logits[3, :5, :5] = np.nan

    class Net:
        metadata = SimpleNamespace(crop_size=s, resolution=0.1, pos_weight=3.2)
        calls = 0

        def predict_logits(self, height, ceiling=None):
            Net.calls += 1
            return logits

    h = LearnedHeuristic(Net(), heading_interpolation=interpolation)
    grid = Grid(np.zeros((100, 100), np.float32), 0.1)
    pose = Pose(5.0, 5.0, 0.3)
    poses = np.column_stack(
        [rng.uniform(1.5, 8.5, 4000), rng.uniform(1.5, 8.5, 4000), rng.uniform(-7, 7, 4000)]
    )
    got = h.failure_scores(grid, pose, poses)
    crop = h.crop(grid, pose)
    whole = calibrated_probability(logits, 3.2)
    want = lookup_scores(whole, crop, poses, interpolation, h.outside_score)
    np.testing.assert_array_equal(got, want)
    assert np.isnan(got).any() and np.array_equal(h.score_map(crop), whole, equal_nan=True)
    h.failure_scores(grid, pose, poses[:10])
    assert Net.calls == 2 and h.n_score_maps == 1  # score_map above is not cached
