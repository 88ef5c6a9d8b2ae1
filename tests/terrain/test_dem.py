"""DEM loader: round trips through GDAL formats, georeference, windowed reads, resampling,
rock overlay, the shared Gale DEM, and every bad input's message."""

import os
import warnings
from pathlib import Path

import numpy as np
import pytest
import rasterio
import rasterio.io
from affine import Affine
from rasterio.errors import NotGeoreferencedWarning

from mlnav.terrain.dem import DemError, load_dem, read_dem

# Mars 2000 sphere, equidistant cylindrical, metres: the CRS of HiRISE/CTX DTM mosaics.
MARS_EQC = (
    'PROJCS["Mars2000 Equidistant Cylindrical clon0",GEOGCS["GCS_Mars_2000_Sphere",'
    'DATUM["Mars_2000_(Sphere)",SPHEROID["Mars_2000_Sphere_IAU_IAG",3396190,0]],'
    'PRIMEM["Reference_Meridian",0],UNIT["degree",0.0174532925199433]],'
    'PROJECTION["Equirectangular"],PARAMETER["standard_parallel_1",0],'
    'PARAMETER["central_meridian",0],PARAMETER["false_easting",0],'
    'PARAMETER["false_northing",0],UNIT["metre",1],AXIS["Easting",EAST],AXIS["Northing",NORTH]]'
)
WEST, NORTH = 8_142_406.0, -276_455.0  # a north-west corner in Gale crater (m, MARS_EQC)


def _smooth_field(rows: int, cols: int, res: float) -> np.ndarray:
    """Gentle hills (m), row grows with y: a valid DEM in the Grid convention."""
    y, x = (np.indices((rows, cols)) + 0.5) * res
    return (0.3 * np.sin(x / 1.7) + 0.2 * np.cos(y / 2.3) + 0.01 * x).astype(np.float32)


def _north_up(res: float, west: float = WEST, north: float = NORTH) -> Affine:
    return Affine(res, 0.0, west, 0.0, -res, north)


def _write_raster(path, file_rows: np.ndarray, transform: Affine | None = None, **profile):
    """Write ``file_rows`` (in the file's row order) as a single-band raster; ``profile`` adds
    rasterio creation keys (crs, nodata, driver, ...)."""
    bands = file_rows[None] if file_rows.ndim == 2 else np.moveaxis(file_rows, -1, 0)
    profile = {"driver": "GTiff", "dtype": bands.dtype.name, **profile}
    if transform is not None:
        profile["transform"] = transform
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NotGeoreferencedWarning)  # the no-geotransform cases
        with rasterio.open(
            path, "w", width=bands.shape[2], height=bands.shape[1], count=len(bands), **profile
        ) as dst:
            dst.write(bands)


def _write_geotiff(path, grid_rows: np.ndarray, res: float | None, **profile):
    """Write heights given in the Grid convention as a north-up GeoTIFF (row 0 = north)."""
    transform = None if res is None else _north_up(res)
    _write_raster(path, np.ascontiguousarray(grid_rows[::-1]), transform, **profile)


def test_npy_round_trip(tmp_path):
    heights = _smooth_field(30, 40, 0.05)
    np.save(tmp_path / "dem.npy", heights)
    grid, info = read_dem(tmp_path / "dem.npy", resolution=0.05)
    assert np.array_equal(grid.height, heights)
    assert grid.resolution == 0.05 and grid.origin == (0.0, 0.0)
    assert grid.size_m == pytest.approx((2.0, 1.5))
    assert info.crs is None and info.transform is None and info.window == (0, 0, 40, 30)
    with pytest.raises(DemError, match="no geotransform.*only frame"):
        info.to_projected(0.0, 0.0)


@pytest.mark.parametrize("driver", ["GTiff", "COG"])
def test_geotiff_round_trip_flips_north_up_rows(tmp_path, driver):
    """A north-up file's first row is the northern edge; the Grid's first row is the south.

    file row 0   N N N          grid row 2   N N N
    file row 1   . . .    ->    grid row 1   . . .
    file row 2   S S S          grid row 0   S S S
    """
    heights = _smooth_field(25, 35, 0.1)
    heights[-1, :] = 5.0  # northern edge of the Grid convention
    _write_geotiff(tmp_path / "dem.tif", heights, res=0.1, crs=MARS_EQC, driver=driver)
    grid, info = read_dem(tmp_path / "dem.tif")
    assert grid.resolution == pytest.approx(0.1)  # from the geotransform
    assert np.array_equal(grid.height, heights)
    assert np.all(grid.height_at(np.array([1.0]), np.array([2.45])) == 5.0)  # y = 2.45 m: north
    assert grid.origin == (0.0, 0.0)  # the local frame, not eastings of ~8e6 m
    assert "Equirectangular" in info.crs and info.raster_shape == (25, 35)
    assert info.transform == pytest.approx((0.1, 0.0, WEST, 0.0, -0.1, NORTH))
    # local (0, 0) is the south-west corner: 25 rows of 0.1 m below the northern edge
    assert info.to_projected(0.0, 0.0) == pytest.approx((WEST, NORTH - 2.5))
    assert info.to_projected(3.5, 2.5) == pytest.approx((WEST + 3.5, NORTH))


def test_south_up_raster_keeps_its_rows_and_maps_back(tmp_path):
    """A positive pixel height (row 0 = southern edge) is already the Grid convention."""
    heights = _smooth_field(8, 6, 0.5)
    _write_raster(tmp_path / "up.tif", heights, Affine(0.5, 0, 100.0, 0, 0.5, 200.0), crs=MARS_EQC)
    grid, info = read_dem(tmp_path / "up.tif", origin=(10.0, 20.0))
    assert np.array_equal(grid.height, heights) and grid.origin == (10.0, 20.0)
    # local (11, 22) is 1 m east, 2 m north of the south-west corner (100, 200)
    assert info.to_projected(11.0, 22.0) == pytest.approx((101.0, 202.0))


def test_raster_without_geotransform_takes_the_resolution_argument(tmp_path):
    heights = _smooth_field(10, 12, 0.05)
    _write_geotiff(tmp_path / "plain.tiff", heights, res=None)
    grid, info = read_dem(tmp_path / "plain.tiff", resolution=0.05)
    assert grid.resolution == 0.05 and info.transform is None and info.crs is None
    assert np.array_equal(grid.height, heights)  # taken as north-up, like an image
    with pytest.raises(DemError, match=r"has no resolution; pass terrain.resolution="):
        load_dem(tmp_path / "plain.tiff")
    with pytest.raises(DemError, match=r"window=.* needs a georeferenced DEM.*give crop="):
        load_dem(tmp_path / "plain.tiff", resolution=0.05, window=(0, 0, 0.2, 0.2))


def test_transform_without_crs_is_in_metres(tmp_path):
    _write_geotiff(tmp_path / "local.tif", _smooth_field(6, 6, 0.25), res=0.25)
    grid, info = read_dem(tmp_path / "local.tif")
    assert grid.resolution == 0.25 and info.crs is None


def test_projected_crs_in_feet_gives_metre_cells(tmp_path):
    # EPSG:2263 (New York Long Island, US survey feet): 1 ft cells are 0.3048006 m
    _write_geotiff(tmp_path / "ft.tif", _smooth_field(6, 6, 1.0), res=1.0, crs="EPSG:2263")
    assert load_dem(tmp_path / "ft.tif").resolution == pytest.approx(0.3048006096)


def test_nodata_from_the_file_and_the_argument_become_nan(tmp_path):
    heights = _smooth_field(10, 12, 0.05)
    heights[2, 3], heights[4, 5] = -9999.0, -32767.0
    _write_geotiff(tmp_path / "dem.tif", heights, res=0.05, crs=MARS_EQC, nodata=-9999.0)
    grid = load_dem(tmp_path / "dem.tif", nodata=-32767.0)
    assert np.isnan(grid.height[2, 3]) and np.isnan(grid.height[4, 5])
    assert np.isfinite(grid.height).sum() == heights.size - 2


def test_crop_across_nodata_cells_reads_them_as_nan(tmp_path):
    # 20 x 16 cells at 1 m, value = 100 * row + col; no-data at Grid rows 6-7, cols 4-5
    heights = (100 * np.arange(16)[:, None] + np.arange(20)[None, :]).astype(np.float32)
    heights[6:8, 4:6] = -32768.0
    _write_geotiff(tmp_path / "holes.tif", heights, res=1.0, crs=MARS_EQC, nodata=-32768.0)
    grid, info = read_dem(tmp_path / "holes.tif", crop=(3.0, 5.0, 4.0, 4.0))
    # rows 5-8, cols 3-6 of the Grid; the holes are its rows 1-2, cols 1-2
    assert grid.shape == (4, 4) and grid.origin == (3.0, 5.0)
    expected = heights[5:9, 3:7].copy()
    expected[1:3, 1:3] = np.nan
    assert np.array_equal(grid.height, expected, equal_nan=True)
    # file rows count from the north: Grid rows 5-8 of 16 are file rows 7-10
    assert info.window == (3, 7, 4, 4)


def test_window_in_projected_coordinates_matches_the_crop(tmp_path):
    heights = _smooth_field(40, 50, 0.5)  # 25 m x 20 m
    _write_geotiff(tmp_path / "dem.tif", heights, res=0.5, crs=MARS_EQC)
    south = NORTH - 20.0
    by_crop, crop_info = read_dem(tmp_path / "dem.tif", crop=(4.0, 6.0, 10.0, 5.0))
    window = (WEST + 4.0, south + 6.0, WEST + 14.0, south + 11.0)
    by_window, window_info = read_dem(tmp_path / "dem.tif", window=window)
    assert by_window.shape == (10, 20) and by_window.origin == by_crop.origin == (4.0, 6.0)
    assert np.array_equal(by_window.height, by_crop.height)
    assert window_info == crop_info
    # the grid's corners map back to the window's corners
    assert window_info.to_projected(*by_window.origin) == pytest.approx(window[:2])
    x1, y1 = by_window.origin[0] + 10.0, by_window.origin[1] + 5.0
    assert window_info.to_projected(x1, y1) == pytest.approx(window[2:])


@pytest.mark.parametrize(
    "where",
    [
        {"window": (WEST - 5.0, NORTH - 10.0, WEST + 5.0, NORTH)},  # half off the west edge
        {"window": (WEST + 2.0, NORTH - 10.0, WEST + 2.0, NORTH)},  # zero width
        {"crop": (0.0, 0.0, 30.0, 5.0)},  # wider than the map
        {"crop": (-1.0, 0.0, 5.0, 5.0)},
    ],
)
def test_window_off_the_raster_names_its_extent_in_both_frames(tmp_path, where):
    _write_geotiff(tmp_path / "dem.tif", _smooth_field(40, 50, 0.5), res=0.5, crs=MARS_EQC)
    extent = (
        r"covers crop x 0–25 m, y 0–20 m from its south-west corner, or window left 8142406, "
        r"bottom -276475, right 8142431, top -276455 in its CRS; pick a window inside it"
    )
    with pytest.raises(DemError, match=r"is empty or leaves the DEM .*" + extent):
        load_dem(tmp_path / "dem.tif", **where)


@pytest.fixture
def raster_reads(monkeypatch):
    """The (window, array shape) of every ``DatasetReader.read`` call."""
    calls = []
    read = rasterio.io.DatasetReader.read

    def spy(self, *args, **kwargs):
        out = read(self, *args, **kwargs)
        calls.append((kwargs.get("window"), out.shape))
        return out

    monkeypatch.setattr(rasterio.io.DatasetReader, "read", spy)
    return calls


def test_a_crop_reads_only_its_window_from_disk(tmp_path, raster_reads):
    _write_geotiff(tmp_path / "big.tif", _smooth_field(400, 600, 1.0), res=1.0, crs=MARS_EQC)
    grid = load_dem(tmp_path / "big.tif", crop=(100.0, 50.0, 30.0, 20.0))
    assert grid.shape == (20, 30)
    # one read of 20 x 30 pixels, 400 - 50 - 20 = 330 rows below the northern edge
    assert len(raster_reads) == 1
    window, shape = raster_reads[0]
    assert shape == (20, 30)
    assert (window.col_off, window.row_off, window.width, window.height) == (100, 330, 30, 20)


def test_max_cells_refuses_a_window_before_reading_it(tmp_path, raster_reads):
    _write_geotiff(tmp_path / "big.tif", _smooth_field(400, 600, 1.0), res=1.0, crs=MARS_EQC)
    # 100 m x 100 m at 0.05 m is 2000² = 4,000,000 cells
    with pytest.raises(DemError, match=r"100 × 100 m: 4,000,000 cells.*terrain\.window"):
        load_dem(
            tmp_path / "big.tif",
            crop=(0.0, 0.0, 100.0, 100.0),
            target_resolution=0.05,
            max_cells=1e6,
        )
    assert raster_reads == []


def test_geographic_crs_needs_reprojection_or_an_explicit_resolution(tmp_path):
    heights = _smooth_field(6, 8, 1.0)
    transform = Affine(1e-4, 0, 137.4, 0, -1e-4, -4.6)
    _write_raster(tmp_path / "deg.tif", heights[::-1].copy(), transform, crs="EPSG:4326")
    with pytest.raises(DemError, match=r"geographic CRS \(cells of 0\.0001°.*gdalwarp -t_srs"):
        load_dem(tmp_path / "deg.tif")
    # 1e-4° of latitude on Mars is 3,396,190 m * 1e-4 * pi / 180 = 5.93 m
    grid, info = read_dem(tmp_path / "deg.tif", resolution=5.93)
    assert grid.resolution == 5.93 and np.array_equal(grid.height, heights)
    # the window and the way back stay in the file's units, degrees
    _, window_info = read_dem(
        tmp_path / "deg.tif", resolution=5.93, window=(137.4001, -4.6006, 137.4003, -4.6002)
    )
    assert window_info.window == (1, 2, 2, 4)
    assert info.to_projected(0.0, 6 * 5.93) == pytest.approx((137.4, -4.6))


def test_pds3_image_with_detached_and_attached_labels(tmp_path):
    """A PDS3 DEM: int16 samples scaled by SCALING_FACTOR and OFFSET, MISSING_CONSTANT as
    no-data, MAP_SCALE as the cell size; rows of an IMAGE run from the north."""
    raw = (np.arange(12 * 10).reshape(12, 10) - 5).astype("<i2")  # line 0 is the north
    raw[3, 4] = -32768

    def label(pointer: str) -> str:
        return f"""PDS_VERSION_ID = PDS3
RECORD_TYPE = FIXED_LENGTH
RECORD_BYTES = 20
^IMAGE = {pointer}
OBJECT = IMAGE
  LINES = 12
  LINE_SAMPLES = 10
  SAMPLE_TYPE = LSB_INTEGER
  SAMPLE_BITS = 16
  SCALING_FACTOR = 0.5
  OFFSET = -4000.0
  MISSING_CONSTANT = -32768
END_OBJECT = IMAGE
OBJECT = IMAGE_MAP_PROJECTION
  MAP_PROJECTION_TYPE = "EQUIRECTANGULAR"
  A_AXIS_RADIUS = 3396.19 <KM>
  B_AXIS_RADIUS = 3396.19 <KM>
  C_AXIS_RADIUS = 3396.19 <KM>
  CENTER_LATITUDE = 0.0 <DEG>
  CENTER_LONGITUDE = 0.0 <DEG>
  LINE_PROJECTION_OFFSET = 0.0 <PIXEL>
  SAMPLE_PROJECTION_OFFSET = 0.0 <PIXEL>
  MAP_SCALE = 2.0 <METERS/PIXEL>
END_OBJECT = IMAGE_MAP_PROJECTION
END
"""

    raw.tofile(tmp_path / "dtm.IMG")
    (tmp_path / "dtm.LBL").write_text(label('"dtm.IMG"'))
    attached = label("1025 <BYTES>").encode()
    (tmp_path / "one.IMG").write_bytes(attached.ljust(1024) + raw.tobytes())

    expected = (0.5 * raw[::-1] - 4000.0).astype(np.float32)  # heights (m), rows from the south
    expected[12 - 1 - 3, 4] = np.nan
    for name in ("dtm.IMG", "dtm.LBL", "one.IMG"):
        grid, info = read_dem(tmp_path / name)
        assert grid.resolution == 2.0 and grid.shape == (12, 10)
        assert np.array_equal(grid.height, expected, equal_nan=True)
        assert "Equirectangular" in info.crs
    assert info.path == tmp_path / "one.IMG"
    assert read_dem(tmp_path / "dtm.IMG")[1].path == tmp_path / "dtm.LBL"
    cropped = load_dem(tmp_path / "dtm.IMG", crop=(2.0, 4.0, 6.0, 4.0))
    assert np.array_equal(cropped.height, expected[2:4, 1:4], equal_nan=True)


def _shared_dir() -> Path | None:
    """The project's shared data folder: $MLNAV_SHARED, <repo>/shared or beside the repo."""
    repo = Path(__file__).resolve().parents[2]
    candidates = [os.environ.get("MLNAV_SHARED"), repo / "shared", repo.parent / "shared"]
    for candidate in candidates:
        if candidate and (Path(candidate) / "data" / "mars_dem").is_dir():
            return Path(candidate)
    return None


def test_the_shared_gale_dem_loads_with_its_georeference():
    """The HiRISE-derived 1 m DEM on Curiosity's traverse (data/mars_dem/gale_hirise_1m)."""
    shared = _shared_dir()
    gale = None if shared is None else shared / "data/mars_dem/gale_hirise_1m/missionDEM.tif"
    if gale is None or not gale.is_file():
        pytest.skip("shared Gale DEM absent (set MLNAV_SHARED to the folder holding data/)")
    grid, info = read_dem(gale)
    assert grid.shape == (337, 348) and grid.resolution == 1.0
    assert grid.size_m == pytest.approx((348.0, 337.0))
    assert "Mars" in info.crs and "Equirectangular" in info.crs
    assert np.isfinite(grid.height).all()  # the file declares -32767 as no-data; none is used
    assert -4473.0 < np.nanmin(grid.height) < np.nanmax(grid.height) < -4437.0
    # the south-west corner: upper-left (8142406, -276455) less 337 rows of 1 m
    assert info.to_projected(0.0, 0.0) == pytest.approx((8_142_406.0, -276_792.0))
    # a 70 m window at the simulator's resolution, as conf/terrain/dem.yaml loads it
    window = load_dem(
        gale, crop=(100.0, 100.0, 70.0, 70.0), target_resolution=0.05, max_cells=4_000_000
    )
    assert window.shape == (1400, 1400) and window.origin == (100.0, 100.0)
    assert np.isfinite(window.height).all()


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


def _tif(array, transform: Affine | None = None):
    transform = _north_up(0.05) if transform is None else transform

    def write(path):
        _write_raster(path, array, transform, crs=MARS_EQC)
        return {}

    return write


def _truncated_tif(path):
    _write_raster(path, np.zeros((200, 300), np.float32), _north_up(0.05), crs=MARS_EQC)
    with open(path, "r+b") as f:
        f.truncate(path.stat().st_size // 2)  # the header opens, half the pixels are gone
    return {}


@pytest.mark.parametrize(
    ("name", "write", "message"),
    [
        ("missing.npy", None, r"does not exist; check the path"),
        ("broken.npy", _garbage, r"could not read DEM .* as \.npy .*save it with np\.save"),
        ("broken.tif", _garbage, r"could not read DEM .* with GDAL .*not recognized.*gdalinfo"),
        ("cut.tif", _truncated_tif, r"could not read the window .* gdalinfo -checksum"),
        ("rgb.npy", _npy(np.zeros((5, 5, 3)), resolution=0.05), r"pass a single-band DEM"),
        ("rgb.tif", _tif(np.zeros((5, 5, 3), np.uint8)), r"3 bands \(5 × 5 .*gdal_translate -b 1"),
        ("line.npy", _npy(np.zeros(5), resolution=0.05), r"pass a single-band DEM"),
        ("cplx.tif", _tif(np.zeros((4, 4), np.complex64)), r"complex64 values, not real numbers"),
        ("nan.npy", _npy(np.full((4, 4), np.nan), resolution=0.05), r"no valid cells.*nodata"),
        ("nores.npy", _npy(np.zeros((4, 4))), r"has no resolution; pass terrain.resolution="),
        ("zero.npy", _npy(np.zeros((4, 4)), resolution=0.0), r"positive number.*resolution=0"),
        ("neg.npy", _npy(np.zeros((4, 4)), resolution=-1.0), r"positive number.*resolution=0"),
        (
            "west.tif",
            _tif(np.zeros((4, 4), np.float32), Affine(-0.1, 0, WEST, 0, -0.1, NORTH)),
            r"pixel width of -0\.1 \(columns not growing east\).*gdalwarp in\.tif out\.tif",
        ),
        (
            "tall.tif",
            _tif(np.zeros((4, 4), np.float32), Affine(0.1, 0, WEST, 0, -0.2, NORTH)),
            r"non-square cells \(0\.1 x 0\.2\).*gdalwarp -tr 0\.1 0\.1",
        ),
        (
            "rotated.tif",
            _tif(np.zeros((4, 4), np.float32), Affine(0.1, 0.02, WEST, 0.02, -0.1, NORTH)),
            r"rotated geotransform.*warp it onto a north-up grid.*gdalwarp -tr",
        ),
        ("both.npy", _npy(np.zeros((4, 4)), crop=[0, 0, 1, 1], window=[0, 0, 1, 1]), "pass one"),
        ("crop3.npy", _npy(np.zeros((4, 4)), resolution=1.0, crop=[0, 0, 1]), r"four numbers"),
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


def test_any_gdal_format_loads_a_png_with_a_resolution(tmp_path):
    heights = np.arange(12, dtype=np.uint8).reshape(3, 4)  # file order: row 0 north
    _write_raster(tmp_path / "dem.png", heights, driver="PNG")
    grid = load_dem(tmp_path / "dem.png", resolution=0.5)
    assert np.array_equal(grid.height, heights[::-1].astype(np.float32))


def test_conflicting_resolutions_and_bad_target(tmp_path):
    _write_geotiff(tmp_path / "dem.tif", _smooth_field(6, 6, 0.1), res=0.1, crs=MARS_EQC)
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
    g, info = read_dem(path, resolution=1.0, crop=(10.0, 5.0, 8.0, 4.0), origin=(2.0, 3.0))
    assert g.shape == (4, 8) and g.origin == (12.0, 8.0)
    assert g.height[0, 0] == 510.0 and g.height[-1, -1] == 817.0  # rows 5-8, cols 10-17
    assert info.window == (10, 5, 8, 4) and info.origin == (2.0, 3.0)  # .npy rows: from south
    # a 40 x 30 m map at 0.05 m is 480,000 cells
    with pytest.raises(DemError, match="480,000 cells"):
        load_dem(path, resolution=1.0, target_resolution=0.05, max_cells=100_000)
    assert load_dem(path, resolution=1.0, target_resolution=0.5, max_cells=100_000).shape == (
        60,
        80,
    )
    with pytest.raises(DemError, match="leaves the DEM"):
        load_dem(path, resolution=1.0, crop=(35.0, 0.0, 10.0, 10.0))
