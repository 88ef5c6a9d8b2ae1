"""Synthetic terrains: reproducibility, slope convention, presets and config validation."""

import dataclasses

import numpy as np
import pytest
from omegaconf import OmegaConf

from mlnav.terrain.fractal import fit_plane_slope
from mlnav.terrain.synthetic import (
    PRESET_DIR,
    TerrainSpec,
    available_presets,
    generate_terrain,
    load_preset,
    spec_from_config,
    terrain_class,
)

SMALL = {"size_m": 10.0}  # 200 x 200 cells: keeps the tests fast


def _assert_same_terrain(a, b):
    assert np.array_equal(a.grid.height, b.grid.height)
    assert np.array_equal(a.grid.layers["rock_height"], b.grid.layers["rock_height"])
    assert a.meta.summary() == b.meta.summary()
    for part in ("rocks", "craters"):
        pa, pb = getattr(a.meta, part), getattr(b.meta, part)
        for f in dataclasses.fields(pa):
            assert np.array_equal(getattr(pa, f.name), getattr(pb, f.name)), (part, f.name)


def test_same_seed_same_terrain_different_seed_different():
    spec = load_preset("complex", **SMALL)  # craters on: every component is exercised
    a, b, c = generate_terrain(spec, 11), generate_terrain(spec, 11), generate_terrain(spec, 12)
    _assert_same_terrain(a, b)
    assert a.grid.height.dtype == np.float32 and a.grid.origin == (0.0, 0.0)
    assert not np.array_equal(a.grid.height, c.grid.height)
    assert a.meta.slope_deg != c.meta.slope_deg and a.meta.k != c.meta.k


def test_equal_seeds_of_two_presets_are_unrelated():
    # The preset name is part of the entropy: not the same fractal scaled, nor the same slope
    # quantile (benign draws slope from [0, 12], complex from [10, 25]).
    benign = generate_terrain(load_preset("benign", **SMALL), 5).meta
    complex_ = generate_terrain(load_preset("complex", **SMALL), 5).meta
    assert benign.slope_deg / 12.0 != pytest.approx((complex_.slope_deg - 10.0) / 15.0)
    assert benign.slope_azimuth_deg != pytest.approx(complex_.slope_azimuth_deg)


def test_components_draw_from_independent_streams():
    # Changing the rock abundance must not move the slope, the fractal or the craters.
    spec = load_preset("complex", **SMALL)
    sparse = generate_terrain(dataclasses.replace(spec, k=(0.08, 0.08)), 3)
    dense = generate_terrain(dataclasses.replace(spec, k=(0.2, 0.2)), 3)
    assert sparse.meta.slope_deg == dense.meta.slope_deg
    assert np.array_equal(sparse.meta.craters.x, dense.meta.craters.x)
    bare = (sparse.grid.layers["rock_height"] == 0) & (dense.grid.layers["rock_height"] == 0)
    assert bare.mean() > 0.5
    assert np.array_equal(sparse.grid.height[bare], dense.grid.height[bare])
    # Turning craters off leaves the rock population as it was.
    no_craters = dataclasses.replace(spec, craters=dataclasses.replace(spec.craters, enabled=False))
    plain = generate_terrain(no_craters, 3)
    with_craters = generate_terrain(spec, 3)
    assert np.array_equal(plain.meta.rocks.x, with_craters.meta.rocks.x)


def test_plane_only_terrain_has_the_drawn_slope_and_azimuth():
    cfg = {"size_m": 20.0, "slope_deg": [5.0, 25.0], "fractal": {"enabled": False},
           "rocks": {"enabled": False}}  # fmt: skip
    spec = spec_from_config(cfg)
    for seed in range(3):
        t = generate_terrain(spec, seed)
        slope, azimuth = fit_plane_slope(t.grid.height, t.grid.resolution)
        assert slope == pytest.approx(t.meta.slope_deg, abs=0.01)
        assert azimuth == pytest.approx(t.meta.slope_azimuth_deg, abs=0.01)
        assert t.meta.k == 0.0 and len(t.meta.rocks) == 0


def test_plane_only_terrain_tiny_example():
    """3 m map, 1 m cells, 45° rising towards azimuth 90° (north, +y): z = row - 1.

    row 2   +1 +1 +1      (north edge, y in [2, 3) m)
    row 1    0  0  0
    row 0   -1 -1 -1      (south edge, y in [0, 1) m)
    """
    cfg = {"size_m": 3.0, "resolution": 1.0, "slope_deg": 45.0, "slope_azimuth_deg": 90.0,
           "fractal": {"enabled": False}, "rocks": {"enabled": False}}  # fmt: skip
    grid = generate_terrain(spec_from_config(cfg), 0).grid
    np.testing.assert_allclose(grid.height, [[-1, -1, -1], [0, 0, 0], [1, 1, 1]], atol=1e-6)
    # Through the Grid's own lookup: the point (x=0.5, y=2.5) is in row 2.
    assert grid.height_at(np.array([0.5]), np.array([2.5]))[0] == pytest.approx(1.0)


def test_full_terrain_keeps_the_planar_slope():
    # Fractal relief is detrended and rocks/craters have no tilt on average.
    t = generate_terrain(load_preset("complex", **SMALL), 4)
    slope, _ = fit_plane_slope(t.grid.height, t.grid.resolution)
    assert slope == pytest.approx(t.meta.slope_deg, abs=0.5)


def test_terrain_class_boundaries():
    assert terrain_class(14.99, 0.07) == "benign"
    assert terrain_class(15.0, 0.05) == "complex"  # slope < 15° is strict
    assert terrain_class(5.0, 0.0701) == "complex"
    assert terrain_class(0.0, 0.02) == "benign"


@pytest.mark.parametrize("preset", ["benign", "complex"])
def test_presets_produce_their_class(preset):
    spec = load_preset(preset, **SMALL)
    classes = {generate_terrain(spec, seed).meta.terrain_class for seed in range(8)}
    assert classes == {preset}


def test_mixed_preset_produces_both_classes_about_evenly():
    # Slope and k are drawn before anything else, so 20 terrains of 10 m are cheap.
    spec = load_preset("mixed", size_m=2.0)
    classes = [generate_terrain(spec, seed).meta.terrain_class for seed in range(20)]
    assert 4 <= classes.count("benign") <= 12, classes  # P(benign) = 0.375 by construction


def test_class_presets_draw_only_their_class():
    """benign and complex redraw (slope, k) until the pair is of their class: complex mixes
    steep terrains (past 15°) and rock fields (past 7 %)."""
    for name in ("benign", "complex"):
        spec = load_preset(name, size_m=2.0)
        metas = [generate_terrain(spec, seed).meta for seed in range(40)]
        assert {m.terrain_class for m in metas} == {name}
        again = generate_terrain(spec, 7).meta
        assert (again.slope_deg, again.k) == (metas[7].slope_deg, metas[7].k)
    steep = [m.slope_deg >= 15 for m in metas]
    assert 0.2 < np.mean(steep) < 0.8  # both kinds of complex terrain
    with pytest.raises(ValueError, match="never give a benign"):
        generate_terrain(load_preset("benign", size_m=2.0, slope_deg=[16, 20]), 0)


def test_presets_are_full_and_loadable_by_hydra():
    from hydra import compose, initialize_config_dir

    assert set(available_presets()) >= {"benign", "complex", "mixed"}
    default_keys = {f.name for f in dataclasses.fields(TerrainSpec)}
    for name in available_presets():
        raw = OmegaConf.load(PRESET_DIR / f"{name}.yaml")
        assert set(raw) == default_keys, f"{name}.yaml should set every key explicitly"
        spec = spec_from_config(raw)
        assert spec.name == name and spec.size_m == 40.0 and spec.resolution == 0.05
    with initialize_config_dir(config_dir=str(PRESET_DIR.parent), version_base=None):
        cfg = compose(overrides=["+terrain=mixed"])
    assert spec_from_config(cfg) == spec_from_config(cfg.terrain) == load_preset("mixed")
    root = OmegaConf.create({"terrain": cfg.terrain, "seed": 0, "rover": {"name": "m2020"}})
    assert spec_from_config(root) == load_preset("mixed")


def test_number_or_range_and_unknown_preset():
    spec = spec_from_config({"slope_deg": 7, "k": [0.03, 0.05]})
    assert spec.slope_deg == (7.0, 7.0) and spec.k == (0.03, 0.05)
    with pytest.raises(ValueError, match="valid presets: benign, complex, mixed"):
        load_preset("rocky")


@pytest.mark.parametrize(
    ("cfg", "message"),
    [
        ({"size_m": -5}, r"terrain\.size_m must be > 0.*give a positive value"),
        ({"resolution": 0}, r"terrain\.resolution must be > 0"),
        ({"size_m": 4000}, r"80000 cells per side.*check the units"),
        ({"k": 1.2}, r"terrain\.k = 1\.2 is out of range; use a rock abundance.*0 < k < 1"),
        ({"k": 0}, r"terrain\.k = 0 is out of range.*rocks\.enabled: false"),
        ({"k": [0.1, 0.05]}, r"terrain\.k = \[0\.1, 0\.05\] has lo > hi; write it as \[0\.05"),
        ({"slope_deg": [0, 95]}, r"terrain\.slope_deg .* out of range; use a slope in degrees"),
        ({"slope_deg": "steep"}, r"terrain\.slope_deg must be a number or a \[lo, hi\] pair"),
        ({"rocks": {"d_min_m": -0.1}}, r"terrain\.rocks\.d_min_m must be > 0"),
        ({"rocks": {"d_max_m": 0.05}}, r"terrain\.rocks\.d_max_m \(0\.05\) must be larger"),
        ({"rocks": {"burial_ratio": [0, 1]}}, r"terrain\.rocks\.burial_ratio .* in \[0, 1\)"),
        ({"rocks": {"n_bins": 0}}, r"terrain\.rocks\.n_bins must be a positive integer"),
        ({"rocks": {"diameter": 1}}, r"unknown key\(s\) terrain\.rocks\.diameter; valid keys"),
        ({"fractal": {"hurst": 1.5}}, r"terrain\.fractal\.hurst .* Hurst exponent 0 < H <= 1"),
        ({"fractal": {"enabled": "yes"}}, r"terrain\.fractal\.enabled must be true or false"),
        ({"craters": {"density_per_100m2": -1}}, r"density_per_100m2 must be >= 0"),
        ({"slope": 10}, r"unknown key\(s\) terrain\.slope; valid keys: craters"),
    ],
)
def test_config_validation_names_the_key_and_the_fix(cfg, message):
    with pytest.raises(ValueError, match=message):
        spec_from_config(cfg)


@pytest.mark.parametrize("seed", [-1, 1.5, True])
def test_seed_must_be_a_non_negative_int(seed):
    with pytest.raises(ValueError, match="seed must be a non-negative integer"):
        generate_terrain(TerrainSpec(size_m=1.0), seed)
