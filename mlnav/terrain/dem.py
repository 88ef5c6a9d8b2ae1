"""Real elevation data: load a DEM into a ``Grid``, resample it, optionally add Golombek rocks.

Formats:

- ``.npy``: a 2-D float array already in the Grid convention (row 0 = southern edge, row
  grows with y/north, col grows with x/east), heights in metres. A ``.npy`` carries no cell
  size, so ``resolution`` (m/cell) must be given.
- GeoTIFF ``.tif`` / ``.tiff``: the first page (band) is read with ``tifffile``. The cell size
  comes from ``ModelPixelScaleTag`` (33550) when present, else from ``resolution``; a no-data
  value from ``GDAL_NODATA`` (42113) and/or the ``nodata`` argument becomes NaN. GeoTIFF
  rasters are stored north-up (row 0 = northern edge), so the rows are flipped into the Grid
  convention.

The map is placed at ``origin`` (default (0, 0), the south-west corner) in a local metric
frame, x east, y north: the file's georeferencing is not used for position, since projected
eastings/northings (~1e6 m) would lose centimetres in the float32 arithmetic downstream.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from mlnav.grid import Grid
from mlnav.terrain.rocks import rock_height_map, sample_rocks
from mlnav.terrain.synthetic import rock_params_from_config

SUPPORTED_EXTENSIONS = (".npy", ".tif", ".tiff")

_TAG_MODEL_PIXEL_SCALE = 33550
_TAG_GEO_KEY_DIRECTORY = 34735
_TAG_GDAL_NODATA = 42113
_GEOKEY_MODEL_TYPE = 1024  # GTModelTypeGeoKey: 1 projected, 2 geographic (degrees), 3 geocentric
_MODEL_TYPE_GEOGRAPHIC = 2


class DemError(ValueError):
    """A DEM that cannot be loaded; the message names the problem and how to fix it."""


def load_dem(
    path: str | Path,
    resolution: float | None = None,
    target_resolution: float | None = None,
    nodata: float | None = None,
    rocks: float | Mapping[str, Any] | None = None,
    seed: int = 0,
    origin: tuple[float, float] = (0.0, 0.0),
    crop: tuple[float, float, float, float] | None = None,
    max_cells: float | None = None,
) -> Grid:
    """Load a DEM (``.npy`` or GeoTIFF) as a ``Grid`` of heights in metres (NaN = unknown).

    Args:
        path: the DEM file.
        resolution: cell size (m). Required for ``.npy``; for a GeoTIFF, used only when the
            file has no ``ModelPixelScaleTag`` (and must agree with it if both are given).
        target_resolution: resample to this cell size (m) with ``Grid.resampled`` (area
            average when coarsening, bilinear when refining); None keeps the file's.
        nodata: a height value meaning "no data", in addition to the file's GDAL_NODATA tag.
        rocks: overlay a Golombek rock population after resampling: a rock abundance ``k``,
            or a mapping ``{"k": 0.05, <terrain.rocks keys>...}``. Rocks drape on the DEM
            (layer ``"rock_height"``); unknown cells stay unknown.
        seed: seed of the rock draw.
        origin: world (x, y) of the map's south-west corner (m).
        crop: ``(x0, y0, width, height)`` (m from the south-west corner) of a window to keep,
            cut before resampling; the window keeps its position in the map frame.
        max_cells: refuse a map (after ``crop``) of more cells than this at
            ``target_resolution``, before resampling allocates it.

    Raises:
        DemError: missing/unreadable file, unsupported extension, not a single 2-D band,
            missing or non-positive resolution, or no valid cell.
    """
    path = Path(path)
    height, file_resolution, file_nodata = _read_dem_file(path)
    res = _resolve_resolution(path, file_resolution, resolution)
    grid = Grid(_masked_heights(height, file_nodata, nodata, path), res, origin)
    if crop is not None:
        grid = _crop_window(grid, crop, path)
    if max_cells is not None:
        _check_size(grid, res if target_resolution is None else target_resolution, max_cells, path)

    if target_resolution is not None:
        if not np.isfinite(target_resolution) or target_resolution <= 0:
            raise DemError(
                f"target_resolution must be > 0 m/cell, got {target_resolution!r}; pass the "
                "simulator's cell size, e.g. 0.05"
            )
        if not np.isclose(target_resolution, res, rtol=1e-9, atol=0.0):
            grid = grid.resampled(float(target_resolution))
    if rocks is not None:
        grid = overlay_rocks(grid, rocks, seed)
    return grid


def _read_dem_file(path: Path) -> tuple[np.ndarray, float | None, float | None]:
    """(heights, the file's cell size or None, the file's no-data value or None)."""
    ext = path.suffix.lower()
    if ext not in SUPPORTED_EXTENSIONS:
        raise DemError(
            f"unsupported DEM format {ext or '(no extension)'!r} for {path}; convert it to a "
            f"GeoTIFF (.tif) or a NumPy array (.npy): supported {', '.join(SUPPORTED_EXTENSIONS)}"
        )
    if not path.is_file():
        raise DemError(
            f"DEM file {path} does not exist; check the path (relative paths resolve from "
            f"{Path.cwd()}; under Hydra, pass an absolute path)"
        )
    if ext == ".npy":
        return _read_npy(path), None, None
    return _read_geotiff(path)


def _masked_heights(
    height: np.ndarray, file_nodata: float | None, nodata: float | None, path: Path
) -> np.ndarray:
    """float32 heights with no-data values and non-finite cells as NaN; DemError if none is
    left."""
    height = height.astype(np.float32)
    for value in (file_nodata, nodata):
        if value is not None:
            height[height == np.float32(value)] = np.nan
    height[~np.isfinite(height)] = np.nan
    if not np.isfinite(height).any():
        raise DemError(
            f"DEM {path} has no valid cells (all NaN or no-data"
            f"{f', nodata={nodata}' if nodata is not None else ''}"
            f"{f', file nodata={file_nodata}' if file_nodata is not None else ''}); "
            "check the nodata value and that the file holds elevations"
        )
    return height


def _check_size(grid: Grid, target: float, max_cells: float, path: Path) -> None:
    """DemError if ``grid`` resampled to ``target`` m/cell would exceed ``max_cells`` cells."""
    res, target = grid.resolution, float(target)
    cells = grid.shape[0] * grid.shape[1] * (res / target) ** 2
    if cells > max_cells:
        raise DemError(
            f"the DEM {path} is {grid.shape[1] * res:.0f} × {grid.shape[0] * res:.0f} m: "
            f"{cells:,.0f} cells at {target} m/cell (limit {max_cells:,.0f}); "
            "pick a window with crop=(x0, y0, width, height) in m (terrain.crop)"
        )


def _crop_window(grid: Grid, crop: tuple[float, float, float, float], path: Path) -> Grid:
    """The window ``(x0, y0, width, height)`` (m from the map's south-west corner)."""
    x0, y0, w, h = (float(v) for v in crop)
    res = grid.resolution
    r0, c0 = int(round(y0 / res)), int(round(x0 / res))
    rows, cols = int(round(h / res)), int(round(w / res))
    if (
        min(r0, c0) < 0
        or rows < 1
        or cols < 1
        or r0 + rows > grid.shape[0]
        or c0 + cols > grid.shape[1]
    ):
        raise DemError(
            f"crop {[x0, y0, w, h]} (x0, y0, width, height in m) leaves the DEM {path}, "
            f"{grid.shape[1] * res:.0f} × {grid.shape[0] * res:.0f} m; pick a window inside it "
            "(terrain.crop)"
        )
    return grid.crop(r0, c0, rows, cols)


def overlay_rocks(grid: Grid, rocks: float | Mapping[str, Any], seed: int = 0) -> Grid:
    """``grid`` with a Golombek rock population draped on it (layer ``"rock_height"``).

    ``rocks`` is an abundance ``k`` or a mapping ``{"k": ..., <terrain.rocks keys>}``; rocks
    are drawn over the grid's area from ``np.random.default_rng(seed)``.
    """
    if isinstance(rocks, Mapping):
        cfg = dict(rocks)
        if "k" not in cfg:
            raise DemError("rocks mapping needs a rock abundance 'k', e.g. {'k': 0.05}")
        k = cfg.pop("k")
        params = rock_params_from_config(cfg)
    else:
        k, params = rocks, rock_params_from_config({})
    if isinstance(k, bool) or not isinstance(k, int | float) or not 0.0 < k < 1.0:
        raise DemError(f"rock abundance k must be in (0, 1), got {k!r}; e.g. rocks=0.05")
    x0, x1, y0, y1 = grid.extent
    population = sample_rocks(float(k), (x0, x1, y0, y1), np.random.default_rng(seed), params)
    domes = rock_height_map(grid.shape, grid.resolution, grid.origin, population)
    return Grid(grid.height + domes, grid.resolution, grid.origin, layers={"rock_height": domes})


def _read_npy(path: Path) -> np.ndarray:
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as err:
        raise DemError(
            f"could not read DEM {path} as .npy ({err}); save it with np.save(path, heights)"
        ) from err
    return _single_band(np.squeeze(data), path)


def _read_geotiff(path: Path) -> tuple[np.ndarray, float | None, float | None]:
    import tifffile

    try:
        with tifffile.TiffFile(path) as tif:
            page = tif.pages[0]
            data = page.asarray()
            tags = {tag.code: tag.value for tag in page.tags.values()}
    except Exception as err:  # tifffile raises many types for a corrupt file
        raise DemError(
            f"could not read DEM {path} as a GeoTIFF ({type(err).__name__}: {err}); check "
            "that it is a valid TIFF (e.g. gdalinfo) or save the heights as .npy"
        ) from err
    data = _single_band(data, path)

    geokeys = tags.get(_TAG_GEO_KEY_DIRECTORY)
    if geokeys is not None and _geokey(geokeys, _GEOKEY_MODEL_TYPE) == _MODEL_TYPE_GEOGRAPHIC:
        raise DemError(
            f"DEM {path} is in geographic coordinates (pixel size in degrees); reproject it to "
            "a metric CRS first (e.g. gdalwarp -t_srs <UTM or Mars equirectangular in metres>)"
        )
    file_resolution = None
    scale = tags.get(_TAG_MODEL_PIXEL_SCALE)
    if scale is not None:
        sx, sy = float(scale[0]), float(scale[1])
        if not np.isclose(sx, sy, rtol=1e-6):
            raise DemError(
                f"DEM {path} has non-square cells ({sx} x {sy} m); resample it to square cells "
                f"first (e.g. gdalwarp -tr {min(sx, sy)} {min(sx, sy)})"
            )
        file_resolution = sx
    file_nodata = None
    raw_nodata = tags.get(_TAG_GDAL_NODATA)
    if raw_nodata is not None:
        try:
            file_nodata = float(str(raw_nodata).strip().strip("\x00"))
        except ValueError as err:
            raise DemError(
                f"DEM {path} has an unparseable GDAL_NODATA tag {raw_nodata!r}; pass the "
                "no-data value explicitly with nodata=..."
            ) from err
    return data[::-1], file_resolution, file_nodata  # north-up rows -> row grows with y


def _single_band(data: np.ndarray, path: Path) -> np.ndarray:
    if data.ndim != 2:
        raise DemError(
            f"DEM {path} has shape {data.shape}, not a single 2-D elevation band; pass a "
            "single-band DEM (e.g. extract band 1 with gdal_translate -b 1, or save arr[..., 0])"
        )
    if not (np.issubdtype(data.dtype, np.floating) or np.issubdtype(data.dtype, np.integer)):
        raise DemError(
            f"DEM {path} holds {data.dtype} values, not numbers; pass a single-band DEM of "
            "heights in metres"
        )
    return data


def _resolve_resolution(path: Path, from_file: float | None, given: float | None) -> float:
    if from_file is not None and given is not None and not np.isclose(from_file, given):
        raise DemError(
            f"DEM {path} says {from_file} m/cell but resolution={given} was passed; drop the "
            "resolution argument (the file's pixel scale is used) or fix the file"
        )
    res = from_file if from_file is not None else given
    if res is None:
        raise DemError(
            f"DEM {path} has no resolution; pass resolution=<metres per cell> (a .npy or a "
            "TIFF without ModelPixelScaleTag does not record its cell size)"
        )
    if (
        isinstance(res, bool)
        or not isinstance(res, int | float)
        or not np.isfinite(res)
        or res <= 0
    ):
        raise DemError(
            f"DEM {path} resolution must be a positive number of metres per cell, got "
            f"{res!r}; pass the DEM's real cell size, e.g. resolution=0.05"
        )
    return float(res)


def _geokey(directory: Any, key_id: int) -> int | None:
    """Value of a short GeoKey stored inline in a GeoKeyDirectoryTag (None if absent)."""
    entries = np.asarray(directory, dtype=np.int64).ravel()
    for i in range(4, len(entries) - 3, 4):  # 4-value header, then (key, location, count, value)
        key, location, _, value = entries[i : i + 4]
        if key == key_id and location == 0:
            return int(value)
    return None
