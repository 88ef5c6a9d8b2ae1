"""DEM loader: round trips, resampling, rock overlay, and every bad input's message."""

import numpy as np
import pytest
import tifffile

from mlnav.terrain.dem import DemError, load_dem

PIXEL_SCALE = 33550
GDAL_NODATA = 42113


def _smooth_field(rows: int, cols: int, res: float) -> np.ndarray:
    """Gentle hills (m), row grows with y: a valid DEM in the Grid convention."""
    y, x = (np.indices((rows, cols)) + 0.5) * res
    return (0.3 * np.sin(x / 1.7) + 0.2 * np.cos(y / 2.3) + 0.01 * x).astype(np.float32)


def _write_geotiff(path, grid_rows: np.ndarray, res: float | None, nodata: str | None = None):
    """Write heights given in the Grid convention as a north-up GeoTIFF (row 0 = north)."""
    tags = []
    if res is not None:
        tags.append((PIXEL_SCALE, "d", 3, (res, res, 0.0), False))
    if nodata is not None:
        tags.append((GDAL_NODATA, "s", 0, nodata, False))
    tifffile.imwrite(path, np.ascontiguousarray(grid_rows[::-1]), extratags=tags)


def test_npy_round_trip(tmp_path):
    heights = _smooth_field(30, 40, 0.05)
    np.save(tmp_path / "dem.npy", heights)
    grid = load_dem(tmp_path / "dem.npy", resolution=0.05)
    assert np.array_equal(grid.height, heights)
    assert grid.resolution == 0.05 and grid.origin == (0.0, 0.0)
    assert grid.size_m == pytest.approx((2.0, 1.5))


def test_geotiff_round_trip_flips_north_up_rows(tmp_path):
    """A north-up file's first row is the northern edge; the Grid's first row is the south.

    file row 0   N N N          grid row 2   N N N
    file row 1   . . .    ->    grid row 1   . . .
    file row 2   S S S          grid row 0   S S S
    """
    heights = _smooth_field(25, 35, 0.1)
    heights[-1, :] = 5.0  # northern edge of the Grid convention
    _write_geotiff(tmp_path / "dem.tif", heights, res=0.1)
    grid = load_dem(tmp_path / "dem.tif")
    assert grid.resolution == pytest.approx(0.1)  # from ModelPixelScaleTag
    assert np.array_equal(grid.height, heights)
    assert np.all(grid.height_at(np.array([1.0]), np.array([2.45])) == 5.0)  # y = 2.45 m: north


def test_geotiff_without_pixel_scale_takes_the_argument(tmp_path):
    _write_geotiff(tmp_path / "plain.tiff", _smooth_field(10, 10, 0.05), res=None)
    assert load_dem(tmp_path / "plain.tiff", resolution=0.05).resolution == 0.05


def test_nodata_from_tag_and_argument_become_nan(tmp_path):
    heights = _smooth_field(10, 12, 0.05)
    heights[2, 3], heights[4, 5] = -9999.0, -32767.0
    _write_geotiff(tmp_path / "dem.tif", heights, res=0.05, nodata="-9999")
    grid = load_dem(tmp_path / "dem.tif", nodata=-32767.0)
    assert np.isnan(grid.height[2, 3]) and np.isnan(grid.height[4, 5])
    assert np.isfinite(grid.height).sum() == heights.size - 2


def test_resampling_keeps_area_and_mean(tmp_path):
    heights = _smooth_field(60, 80, 0.1)  # 8 m x 6 m at 0.1 m
    np.save(tmp_path / "dem.npy", heights)
    fine = load_dem(tmp_path / "dem.npy", resolution=0.1, target_resolution=0.05)
    assert fine.shape == (120, 160) and fine.resolution == 0.05
    assert fine.size_m == pytest.approx((8.0, 6.0))
    # Bilinear refinement of a smooth field: the mean moves by far less than its relief.
    assert float(fine.height.mean()) == pytest.approx(float(heights.mean()), abs=2e-3)
    coarse = load_dem(tmp_path / "dem.npy", resolution=0.1, target_resolution=0.2)
    assert coarse.shape == (30, 40)
    # Area averaging of 2 x 2 blocks keeps the mean exactly (to float32 rounding).
    assert float(coarse.height.mean()) == pytest.approx(float(heights.mean()), abs=1e-5)


def test_rock_overlay_is_seeded_and_keeps_unknown_cells(tmp_path):
    heights = np.zeros((200, 200), dtype=np.float32)
    heights[:10] = np.nan
    np.save(tmp_path / "flat.npy", heights)
    a = load_dem(tmp_path / "flat.npy", resolution=0.05, rocks=0.1, seed=1)
    b = load_dem(tmp_path / "flat.npy", resolution=0.05, rocks={"k": 0.1}, seed=1)
    c = load_dem(tmp_path / "flat.npy", resolution=0.05, rocks=0.1, seed=2)
    assert np.array_equal(a.height, b.height, equal_nan=True)
    assert not np.array_equal(a.height, c.height, equal_nan=True)
    assert np.isnan(a.height[:10]).all()
    # k = 0.1: F(0.1 m) = 0.1 exp(-(1.79 + 1.52) 0.1) = 0.0718 of the area is rock-covered
    # (1 - exp(-0.0718) = 6.9 % after overlaps); 10 m x 10 m is a small sample.
    assert 0.03 < (a.layers["rock_height"] > 0).mean() < 0.12
    with pytest.raises(DemError, match="rock abundance k must be in"):
        load_dem(tmp_path / "flat.npy", resolution=0.05, rocks=1.5)


def _garbage(path):
    path.write_bytes(b"this is not a DEM" * 10)
    return {}


def _npy(array, **kwargs):
    def write(path):
        np.save(path, array)
        return kwargs

    return write


def _tif(array, res=0.05):
    def write(path):
        tifffile.imwrite(path, array, extratags=[(PIXEL_SCALE, "d", 3, (res, res, 0.0), False)])
        return {}

    return write


@pytest.mark.parametrize(
    ("name", "write", "message"),
    [
        ("missing.npy", None, r"does not exist; check the path"),
        ("broken.npy", _garbage, r"could not read DEM .* as \.npy .*save it with np\.save"),
        ("broken.tif", _garbage, r"could not read DEM .* as a GeoTIFF .*valid TIFF"),
        ("rgb.npy", _npy(np.zeros((5, 5, 3)), resolution=0.05), r"pass a single-band DEM"),
        ("rgb.tif", _tif(np.zeros((5, 5, 3), np.uint8)), r"\(5, 5, 3\).*pass a single-band DEM"),
        ("line.npy", _npy(np.zeros(5), resolution=0.05), r"pass a single-band DEM"),
        ("nan.npy", _npy(np.full((4, 4), np.nan), resolution=0.05), r"no valid cells.*nodata"),
        ("nores.npy", _npy(np.zeros((4, 4))), r"has no resolution; pass resolution="),
        ("zero.npy", _npy(np.zeros((4, 4)), resolution=0.0), r"positive number.*resolution=0"),
        ("neg.npy", _npy(np.zeros((4, 4)), resolution=-1.0), r"positive number.*resolution=0"),
        ("neg.tif", _tif(np.zeros((4, 4), np.float32), res=-0.1), r"positive number of metres"),
        ("dem.png", _garbage, r"unsupported DEM format '\.png'.*GeoTIFF \(\.tif\) or .*\.npy"),
        ("dem.tif", _tif(np.zeros((4, 4), np.float32)), None),  # the control: this one loads
    ],
)
def test_bad_inputs_raise_dem_error_with_the_fix(tmp_path, name, write, message):
    path = tmp_path / name
    kwargs = write(path) if write is not None else {}
    if message is None:
        assert load_dem(path, **kwargs).shape == (4, 4)
        return
    with pytest.raises(DemError, match=message):
        load_dem(path, **kwargs)


def test_conflicting_resolutions_and_bad_target(tmp_path):
    _write_geotiff(tmp_path / "dem.tif", _smooth_field(6, 6, 0.1), res=0.1)
    with pytest.raises(DemError, match=r"says 0\.1 m/cell but resolution=0\.05.*drop the"):
        load_dem(tmp_path / "dem.tif", resolution=0.05)
    with pytest.raises(DemError, match=r"target_resolution must be > 0"):
        load_dem(tmp_path / "dem.tif", target_resolution=-0.05)
    assert issubclass(DemError, ValueError)


def test_crop_keeps_the_window_in_place_and_max_cells_refuses_big_maps(tmp_path):
    # 40 x 30 cells at 1 m, value = 100 * row + col
    h = (100 * np.arange(30)[:, None] + np.arange(40)[None, :]).astype(np.float32)
    path = tmp_path / "d.npy"
    np.save(path, h)
    g = load_dem(path, resolution=1.0, crop=(10.0, 5.0, 8.0, 4.0))
    assert g.shape == (4, 8) and g.origin == (10.0, 5.0)
    assert g.height[0, 0] == 510.0 and g.height[-1, -1] == 817.0  # rows 5-8, cols 10-17
    # a 40 x 30 m map at 0.05 m is 480,000 cells
    with pytest.raises(DemError, match="480,000 cells"):
        load_dem(path, resolution=1.0, target_resolution=0.05, max_cells=100_000)
    assert load_dem(path, resolution=1.0, target_resolution=0.5, max_cells=100_000).shape == (
        60,
        80,
    )
    with pytest.raises(DemError, match="leaves the DEM"):
        load_dem(path, resolution=1.0, crop=(35.0, 0.0, 10.0, 10.0))
