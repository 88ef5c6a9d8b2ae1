"""Real elevation data: load a DEM into a ``Grid``, resample it, optionally add Golombek rocks.

Formats:

- anything GDAL reads, through ``rasterio``: GeoTIFF and Cloud-Optimized GeoTIFF, PDS3
  ``.IMG`` with an attached label or a detached ``.LBL`` beside it (either file may be named),
  ISIS cubes, ... Band 1 of a single-band raster is read, scaled by the band's scale and
  offset (a PDS3 label's ``SCALING_FACTOR``/``OFFSET``). The cell size comes from the file's
  geotransform, in metres for a projected CRS (its linear unit converted) or for a transform
  without CRS; a geographic CRS (degrees) or a raster without geotransform needs
  ``resolution``. Cells the file masks (its no-data value, mask band or alpha) and cells equal
  to the ``nodata`` argument become NaN. A north-up raster (row 0 = northern edge) has its rows
  flipped into the Grid convention; a raster without geotransform is taken to be north-up.
- ``.npy``: a 2-D float array already in the Grid convention (row 0 = southern edge, row
  grows with y/north, col grows with x/east), heights in metres. A ``.npy`` carries no cell
  size, so ``resolution`` (m/cell) must be given.

Only the window asked for (``crop`` in metres from the south-west corner, or ``window`` in
the file's CRS) is read from disk: a 400 MB DTM costs only its window, and ``max_cells`` is
checked before any cell is read.

The map is placed at ``origin`` (default (0, 0), the file's south-west corner) in a local
metric frame, x east, y north: projected eastings/northings (~1e6 m) would lose centimetres in
the float32 arithmetic downstream. :func:`read_dem` returns, beside the ``Grid``, a
:class:`DemInfo` that keeps the georeference (CRS, geotransform, window) and maps local
positions back to the file's CRS.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mlnav.grid import Grid
from mlnav.terrain.rocks import rock_height_map, sample_rocks
from mlnav.terrain.synthetic import rock_params_from_config

Transform = tuple[float, float, float, float, float, float]


class DemError(ValueError):
    """A DEM that cannot be loaded; the message names the problem and how to fix it."""


@dataclass(frozen=True)
class DemInfo:
    """Where a loaded DEM window lies in its file and in the file's CRS.

    Attributes:
        path: the file read (the detached ``.LBL`` label when its ``.IMG`` was named).
        crs: the file's CRS as WKT; None for a ``.npy`` or a raster that records none.
        transform: the whole raster's geotransform ``(a, b, c, d, e, f)`` in rasterio's
            order: the corner of file pixel (col, row) is at ``X = a·col + b·row + c``,
            ``Y = d·col + e·row + f`` in CRS units; None without a geotransform.
        raster_shape: (rows, cols) of the whole file.
        window: ``(col_off, row_off, width, height)``, the file pixels read, rows in the
            file's own order (row 0 is the northern edge of a north-up raster, the southern
            edge of a ``.npy``).
        resolution: cell size (m) of the file as read, before any ``target_resolution``.
        origin: local-frame (x, y) (m) of the file's south-west corner.
    """

    path: Path
    crs: str | None
    transform: Transform | None
    raster_shape: tuple[int, int]
    window: tuple[int, int, int, int]
    resolution: float
    origin: tuple[float, float]

    def to_projected(
        self, x: np.ndarray | float, y: np.ndarray | float
    ) -> tuple[np.ndarray, np.ndarray]:
        """The file's CRS coordinates (its units: metres for a projected CRS) of local-frame
        points ``(x, y)`` (m), e.g. where on Mars a rover pose of the simulator lies."""
        if self.transform is None:
            raise DemError(
                f"DEM {self.path} has no geotransform, so its local frame (m from the "
                "south-west corner) is its only frame; georeference the file (e.g. "
                "gdal_translate -a_srs <CRS> -a_ullr <ulx uly lrx lry>) to map it"
            )
        a, _, c, _, e, f = self.transform
        col = (np.asarray(x, dtype=np.float64) - self.origin[0]) / self.resolution
        cells_north = (np.asarray(y, dtype=np.float64) - self.origin[1]) / self.resolution
        row = self.raster_shape[0] - cells_north if e < 0 else cells_north
        return c + a * col, f + e * row


@dataclass(frozen=True)
class _Source:
    """A DEM file opened but not yet read: its size and georeference, and a window reader."""

    path: Path
    shape: tuple[int, int]  # (rows, cols) of the whole file
    north_first: bool  # the file's row 0 is its northern edge
    transform: Transform | None
    crs: Any  # rasterio.crs.CRS or None
    nodata: float | None  # the file's no-data value, for messages
    # (col_off, row_off, width, height) in file pixels -> float32 heights in file row order,
    # the cells the file masks as NaN
    read: Callable[[int, int, int, int], np.ndarray]


def load_dem(
    path: str | Path,
    resolution: float | None = None,
    target_resolution: float | None = None,
    nodata: float | None = None,
    rocks: float | Mapping[str, Any] | None = None,
    seed: int = 0,
    origin: tuple[float, float] = (0.0, 0.0),
    crop: Sequence[float] | None = None,
    window: Sequence[float] | None = None,
    max_cells: float | None = None,
) -> Grid:
    """The ``Grid`` of :func:`read_dem` (same arguments), without its :class:`DemInfo`."""
    grid, _ = read_dem(
        path,
        resolution=resolution,
        target_resolution=target_resolution,
        nodata=nodata,
        rocks=rocks,
        seed=seed,
        origin=origin,
        crop=crop,
        window=window,
        max_cells=max_cells,
    )
    return grid


def read_dem(
    path: str | Path,
    resolution: float | None = None,
    target_resolution: float | None = None,
    nodata: float | None = None,
    rocks: float | Mapping[str, Any] | None = None,
    seed: int = 0,
    origin: tuple[float, float] = (0.0, 0.0),
    crop: Sequence[float] | None = None,
    window: Sequence[float] | None = None,
    max_cells: float | None = None,
) -> tuple[Grid, DemInfo]:
    """Load a DEM (anything GDAL reads, or ``.npy``) as a ``Grid`` of heights in metres (NaN =
    unknown) in the local frame, and the :class:`DemInfo` of where it lies in the file.

    Args:
        path: the DEM file (for a PDS3 image, its ``.IMG`` or its ``.LBL``).
        resolution: cell size (m). Required for ``.npy``, for a raster without geotransform
            and for a geographic CRS (degrees); otherwise the geotransform's, and it must
            agree with it if both are given.
        target_resolution: resample to this cell size (m) with ``Grid.resampled`` (area
            average when coarsening, bilinear when refining); None keeps the file's.
        nodata: a height value meaning "no data", in addition to the cells the file masks.
        rocks: overlay a Golombek rock population after resampling: a rock abundance ``k``,
            or a mapping ``{"k": 0.05, <terrain.rocks keys>...}``. Rocks drape on the DEM
            (layer ``"rock_height"``); unknown cells stay unknown.
        seed: seed of the rock draw.
        origin: local (x, y) of the file's south-west corner (m).
        crop: ``(x0, y0, width, height)`` (m from the file's south-west corner) of a window
            to read; the window keeps its position in the local frame.
        window: ``(left, bottom, right, top)`` of a window to read, in the file's CRS units
            (metres for a projected CRS); at most one of ``crop`` and ``window``.
        max_cells: refuse a window of more cells than this at ``target_resolution``, before
            any cell is read.

    Raises:
        DemError: missing or unreadable file, not a single band of numbers, missing, rotated,
            non-square or non-positive cells, a geographic CRS without ``resolution``, a
            window off the raster or too large, or no valid cell.
    """
    path = Path(path)
    if target_resolution is not None and (
        not np.isfinite(target_resolution) or target_resolution <= 0
    ):
        raise DemError(
            f"target_resolution must be > 0 m/cell, got {target_resolution!r}; pass the "
            "simulator's cell size, e.g. 0.05"
        )
    if crop is not None and window is not None:
        raise DemError(
            f"both crop={crop!r} and window={window!r} were given for DEM {path}; pass one: "
            "crop in m from the south-west corner or window in the file's CRS"
        )
    if not path.is_file():
        raise DemError(
            f"DEM file {path} does not exist; check the path (a relative path resolves from the "
            f"directory the command runs in, {Path.cwd()}) or pass an absolute one"
        )
    with _open_dem(path) as source:
        res = _resolve_resolution(source, resolution)
        col0, row0, cols, rows = _cell_box(source, res, crop, window)
        if max_cells is not None:
            target = res if target_resolution is None else float(target_resolution)
            _check_size(source.path, rows, cols, res, target, max_cells)
        row_off = source.shape[0] - row0 - rows if source.north_first else row0
        height = source.read(col0, row_off, cols, rows)
    if source.north_first:
        height = height[::-1]  # north-up rows -> row grows with y
    x0, y0 = (float(v) for v in origin)
    grid = Grid(_masked_heights(height, nodata, source), res, (x0 + col0 * res, y0 + row0 * res))
    info = DemInfo(
        path=source.path,
        crs=None if source.crs is None else source.crs.to_wkt(),
        transform=source.transform,
        raster_shape=source.shape,
        window=(col0, row_off, cols, rows),
        resolution=res,
        origin=(x0, y0),
    )
    if target_resolution is not None and not np.isclose(
        target_resolution, res, rtol=1e-9, atol=0.0
    ):
        grid = grid.resampled(float(target_resolution))
    if rocks is not None:
        grid = overlay_rocks(grid, rocks, seed)
    return grid, info


# --- the simulator's truth from a config ------------------------------------------------------
def load_dem_truth(terrain: Mapping[str, Any]) -> Grid:
    """A real DEM as the simulator's truth (a ``conf/terrain/dem.yaml`` config): optionally a
    window of it (``crop`` in its local frame or ``window`` in its CRS), resampled to
    ``target_resolution``, with Golombek rocks overlaid (:func:`load_dem` does each step).

    Raises:
        DemError: no ``path``, anything :func:`read_dem` refuses, or no-data cells in the
            window (the simulator checks every motion on the truth, so it must be known
            everywhere).
    """
    if not terrain.get("path") or str(terrain["path"]) == "???":
        raise DemError("terrain=dem needs a file: terrain.path=/abs/path/dem.tif (or .npy)")
    rocks = terrain.get("rocks") or {}
    grid = load_dem(
        terrain["path"],
        resolution=terrain.get("resolution"),
        target_resolution=float(terrain["target_resolution"]),
        nodata=terrain.get("nodata"),
        rocks=dict(rocks) if rocks.get("k") else None,
        seed=int(terrain.get("rock_seed", 0)),
        crop=terrain.get("crop"),
        window=terrain.get("window"),
        max_cells=float(terrain["max_cells"]),
    )
    if np.isnan(grid.height).any():
        raise DemError(
            "the DEM window has no-data cells; crop them away with terrain.crop=[x0,y0,w,h] "
            "(or terrain.window=[left,bottom,right,top] in the file's CRS)"
        )
    return grid


def dem_summary(terrain: Mapping[str, Any]) -> dict[str, Any]:
    """What a results row records of a DEM truth, as of a synthetic terrain: its class
    ``dem:<file stem>``, no drawn slope (NaN) and the overlaid rock abundance ``k`` (0: none)."""
    return {
        "terrain_class": f"dem:{Path(str(terrain['path'])).stem}",
        "slope_deg": float("nan"),
        "k": float((terrain.get("rocks") or {}).get("k") or 0.0),
    }


@contextmanager
def _open_dem(path: Path) -> Iterator[_Source]:
    if path.suffix.lower() == ".npy":
        yield _npy_source(path)
    else:
        with _raster_source(path) as source:
            yield source


def _npy_source(path: Path) -> _Source:
    try:
        # Memory-mapped, so that a window costs only its own cells.
        data = np.load(path, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError) as err:
        raise DemError(
            f"could not read DEM {path} as .npy ({err}); save it with np.save(path, heights)"
        ) from err
    data = np.squeeze(data)
    if data.ndim != 2:
        raise DemError(
            f"DEM {path} has shape {data.shape}, not a single 2-D elevation band; pass a "
            "single-band DEM (e.g. save arr[..., 0])"
        )
    if not (np.issubdtype(data.dtype, np.floating) or np.issubdtype(data.dtype, np.integer)):
        raise DemError(
            f"DEM {path} holds {data.dtype} values, not numbers; pass a single-band DEM of "
            "heights in metres"
        )

    def read(col_off: int, row_off: int, width: int, height: int) -> np.ndarray:
        return np.array(data[row_off : row_off + height, col_off : col_off + width], np.float32)

    return _Source(
        path=path,
        shape=data.shape,
        north_first=False,
        transform=None,
        crs=None,
        nodata=None,
        read=read,
    )


@contextmanager
def _raster_source(path: Path) -> Iterator[_Source]:
    import rasterio
    from rasterio.errors import NotGeoreferencedWarning, RasterioIOError
    from rasterio.windows import Window

    # A PDS3 image with a detached label opens through its label.
    candidates = [path]
    if path.suffix.lower() == ".img":
        candidates += [
            p for p in (path.with_suffix(".LBL"), path.with_suffix(".lbl")) if p.is_file()
        ]
    errors = []
    for candidate in candidates:
        try:
            with warnings.catch_warnings():
                # A raster without geotransform is handled: resolution= gives its cell size.
                warnings.simplefilter("ignore", NotGeoreferencedWarning)
                src = rasterio.open(candidate)
            break
        except RasterioIOError as err:
            errors.append(f"{candidate.name}: {err}")
    else:
        raise DemError(
            f"could not read DEM {path} with GDAL ({'; '.join(errors)}); check it with gdalinfo, "
            "put a PDS3 image's .LBL label beside it, convert it to a GeoTIFF "
            "(gdal_translate in out.tif) or save the heights as .npy"
        )
    with src:
        if src.count != 1:
            raise DemError(
                f"DEM {path} has {src.count} bands ({src.height} × {src.width} pixels), not a "
                "single elevation band; pass a single-band DEM (e.g. extract band 1 with "
                "gdal_translate -b 1)"
            )
        if not src.dtypes[0].startswith(("int", "uint", "float")):
            raise DemError(
                f"DEM {path} holds {src.dtypes[0]} values, not real numbers; pass a "
                "single-band DEM of heights in metres"
            )
        # GDAL reports a missing geotransform as the identity.
        transform = None if src.transform.is_identity else tuple(src.transform)[:6]
        scale, offset = src.scales[0], src.offsets[0]

        def read(col_off: int, row_off: int, width: int, height: int) -> np.ndarray:
            try:
                band = src.read(1, window=Window(col_off, row_off, width, height), masked=True)
            except RasterioIOError as err:
                raise DemError(
                    f"could not read the window (col_off, row_off, width, height) = "
                    f"{(col_off, row_off, width, height)} of DEM {path} ({err}); check the "
                    "file with gdalinfo -checksum"
                ) from err
            heights = band.astype(np.float32).filled(np.nan)
            return heights * np.float32(scale) + np.float32(offset)

        yield _Source(
            path=Path(src.name),
            shape=(src.height, src.width),
            north_first=transform is None or transform[4] < 0,
            transform=transform,
            crs=src.crs,
            nodata=src.nodata,
            read=read,
        )


def _resolve_resolution(source: _Source, given: float | None) -> float:
    """Cell size (m): the geotransform's, or ``given`` where the file has none in metres."""
    path = source.path
    if source.transform is None:
        if given is None:
            raise DemError(
                f"DEM {path} has no resolution; pass terrain.resolution=<metres per cell> (a .npy "
                "or a raster without geotransform does not record its cell size)"
            )
        return _positive_resolution(given, path)
    a, b, _, d, e, _ = source.transform
    if b != 0 or d != 0:
        raise DemError(
            f"DEM {path} has a rotated geotransform {source.transform}; warp it onto a "
            "north-up grid first (e.g. gdalwarp -tr <res> <res> in.tif out.tif)"
        )
    if not np.isclose(abs(a), abs(e), rtol=1e-6):
        raise DemError(
            f"DEM {path} has non-square cells ({abs(a)} x {abs(e)}); resample it to square "
            f"cells first (e.g. gdalwarp -tr {min(abs(a), abs(e))} {min(abs(a), abs(e))})"
        )
    if a <= 0:
        raise DemError(
            f"DEM {path} has a pixel width of {a} (columns not growing east); warp it onto a "
            "north-up, east-growing grid first (e.g. gdalwarp in.tif out.tif)"
        )
    if source.crs is not None and source.crs.is_geographic:
        if given is None:
            raise DemError(
                f"DEM {path} is in a geographic CRS (cells of {a}°, not metres); reproject it "
                "to a metric CRS first (e.g. gdalwarp -t_srs <UTM or Mars equirectangular in "
                "metres>), or pass terrain.resolution=<metres per cell>"
            )
        return _positive_resolution(given, path)
    # A projected CRS states its linear unit; a transform without CRS is taken in metres.
    unit = source.crs.linear_units_factor[1] if source.crs is not None else 1.0
    from_file = float(a * unit)
    if given is not None and not np.isclose(from_file, given):
        raise DemError(
            f"DEM {path} says {from_file} m/cell but resolution={given} was passed; drop the "
            "resolution argument (the file's geotransform is used) or fix the file"
        )
    return from_file


def _positive_resolution(res: Any, path: Path) -> float:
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


def _cell_box(
    source: _Source, res: float, crop: Sequence[float] | None, window: Sequence[float] | None
) -> tuple[int, int, int, int]:
    """``(col0, row0, cols, rows)``: the cells to read, counted from the south-west corner."""
    n_rows, n_cols = source.shape
    if crop is not None:
        x0, y0, w, h = _four_numbers("crop", crop, "(x0, y0, width, height) in m", "[0,0,50,50]")
        asked = f"crop {[x0, y0, w, h]} (x0, y0, width, height in m)"
        box = (_cells(x0, res), _cells(y0, res), _cells(w, res), _cells(h, res))
    elif window is not None:
        if source.transform is None:
            raise DemError(
                f"window={window!r} needs a georeferenced DEM, and {source.path} has no "
                "geotransform; give crop=(x0, y0, width, height) in m from its south-west "
                "corner instead"
            )
        left, bottom, right, top = _four_numbers(
            "window", window, "(left, bottom, right, top) in the file's CRS", "[x0,y0,x1,y1]"
        )
        asked = f"window {[left, bottom, right, top]} (left, bottom, right, top in its CRS)"
        west, south, _, _ = _raster_bounds(source)
        px, py = source.transform[0], abs(source.transform[4])
        box = (_cells(left - west, px), _cells(bottom - south, py))
        box += (_cells(right - left, px), _cells(top - bottom, py))
    else:
        return 0, 0, n_cols, n_rows
    col0, row0, cols, rows = box
    if min(col0, row0) < 0 or cols < 1 or rows < 1 or col0 + cols > n_cols or row0 + rows > n_rows:
        raise DemError(
            f"{asked} is empty or leaves the DEM {source.path}, which covers "
            f"{_extent_text(source, res)}; pick a window inside it (terrain.crop or "
            "terrain.window)"
        )
    return box


def _cells(length: float, cell: float) -> int:
    return int(round(length / cell))


def _four_numbers(name: str, value: Any, meaning: str, example: str) -> tuple[float, ...]:
    try:
        numbers = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        numbers = ()
    if isinstance(value, str) or len(numbers) != 4 or not np.all(np.isfinite(numbers)):
        raise DemError(f"{name} must be four numbers {meaning}, got {value!r}; e.g. {example}")
    return numbers


def _raster_bounds(source: _Source) -> tuple[float, float, float, float]:
    """(west, south, east, north) of the whole raster in its CRS units."""
    a, _, c, _, e, f = source.transform
    n_rows, n_cols = source.shape
    north, south = (f, f + e * n_rows) if e < 0 else (f + e * n_rows, f)
    return c, south, c + a * n_cols, north


def _extent_text(source: _Source, res: float) -> str:
    """The raster's extent as a crop (local metres) and, when georeferenced, as a window."""
    n_rows, n_cols = source.shape
    text = f"crop x 0–{_num(n_cols * res)} m, y 0–{_num(n_rows * res)} m from its south-west corner"
    if source.transform is None:
        return text
    west, south, east, north = _raster_bounds(source)
    return (
        f"{text}, or window left {_num(west)}, bottom {_num(south)}, right {_num(east)}, "
        f"top {_num(north)} in its CRS"
    )


def _num(value: float) -> str:
    return np.format_float_positional(float(value), precision=3, trim="-")


def _check_size(
    path: Path, rows: int, cols: int, res: float, target: float, max_cells: float
) -> None:
    """DemError if ``rows x cols`` cells of ``res`` m resampled to ``target`` m/cell would
    exceed ``max_cells`` cells."""
    cells = rows * cols * (res / target) ** 2
    if cells > max_cells:
        raise DemError(
            f"the DEM {path} window is {cols * res:.0f} × {rows * res:.0f} m: "
            f"{cells:,.0f} cells at {target} m/cell (limit {max_cells:,.0f}); pick a smaller "
            "window with crop=(x0, y0, width, height) in m (terrain.crop) or "
            "window=(left, bottom, right, top) in the file's CRS (terrain.window)"
        )


def _masked_heights(height: np.ndarray, nodata: float | None, source: _Source) -> np.ndarray:
    """C-contiguous float32 heights with ``nodata`` and non-finite cells as NaN; DemError if
    none is left."""
    height = np.array(height, dtype=np.float32, order="C")
    if nodata is not None:
        height[height == np.float32(nodata)] = np.nan
    height[~np.isfinite(height)] = np.nan
    if not np.isfinite(height).any():
        raise DemError(
            f"DEM {source.path} has no valid cells in the window read (all NaN or no-data"
            f"{f', nodata={nodata}' if nodata is not None else ''}"
            f"{f', file nodata={source.nodata}' if source.nodata is not None else ''}); "
            "check the nodata value, the window and that the file holds elevations"
        )
    return height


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
