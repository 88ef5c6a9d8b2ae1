"""Map conventions shared by every stage (docs/concepts.md, Conventions). Written down once, tested
with drawings.

World frame: x east, y north, z up, metres. Heading psi: angle of the rover's forward axis
from +x, counter-clockwise, radians.

A ``Grid`` stores ``height[r, c]`` (float32, metres, NaN = unknown). ``origin`` is the world
(x, y) of the *corner* of cell (0, 0); cell (r, c) covers
``[x0 + c*res, x0 + (c+1)*res) x [y0 + r*res, y0 + (r+1)*res)`` and has its centre at
``x = x0 + (c + 0.5)*res``, ``y = y0 + (r + 0.5)*res``. Row index grows with y (north), so
``height[0]`` is the *southern* edge: a plot must use ``origin="lower"``.

Heading channels: k = 0..7, psi_k = k*45 deg; channel 0 faces +x (east), channel 2 faces +y.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

N_HEADINGS = 8
HEADING_STEP = 2.0 * np.pi / N_HEADINGS

# The heading-channel convention as stored in datasets and ONNX heuristics (compared as text).
HEADING_CONVENTION = "channel k: heading k*45 deg CCW from +x (east); rows grow with y (north)"

# Named Grid layers shared across stages.
# "ceiling": for an unmeasured cell that the camera's sight line passed over (occluded), an
# upper bound on its terrain height (m); NaN elsewhere. Written by mlnav.perception, read
# by ACE (mlnav.ace.ace.FilteredMap).
CEILING_LAYER = "ceiling"
# "variance": the variance (m²) of a measured cell's height (stereo noise, fused over views);
# written by mlnav.perception, read by ACE as a vertical margin.
VARIANCE_LAYER = "variance"

# Added before flooring a continuous cell coordinate so that a point lying exactly on a cell
# edge (up to float rounding) always falls into the same cell, whichever code path computed it.
# 1e-9 cell is ~5e-11 m at 0.05 m/cell: far below every footprint margin.
_CELL_EPS = 1e-9


def heading_of_channel(k: np.ndarray | int) -> np.ndarray:
    """Heading (rad) of channel ``k`` (0..7): psi_k = k * 45 deg."""
    return np.asarray(k) * HEADING_STEP


def channel_of_heading(psi: np.ndarray | float) -> np.ndarray:
    """Nearest heading channel (0..7) of heading ``psi`` (rad, any range)."""
    return np.mod(np.rint(np.asarray(psi) / HEADING_STEP), N_HEADINGS).astype(np.int64)


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap an angle (rad) into [-pi, pi)."""
    return np.mod(np.asarray(a) + np.pi, 2.0 * np.pi) - np.pi


def rotate(xy: np.ndarray, psi: np.ndarray | float) -> np.ndarray:
    """Rotate body-frame vectors ``xy`` (..., 2) by heading ``psi`` into the world frame."""
    xy = np.asarray(xy, dtype=np.float64)
    c, s = np.cos(psi), np.sin(psi)
    x, y = xy[..., 0], xy[..., 1]
    return np.stack([c * x - s * y, s * x + c * y], axis=-1)


@dataclass(frozen=True)
class Pose:
    """Planar rover pose in the world frame: position (m) and heading (rad)."""

    x: float
    y: float
    psi: float

    def as_array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.psi], dtype=np.float64)

    @staticmethod
    def from_array(a: np.ndarray) -> Pose:
        return Pose(float(a[0]), float(a[1]), float(a[2]))


@dataclass(frozen=True)
class Grid:
    """A 2.5-D heightmap: ``height[r, c]`` in metres (NaN = unknown) on a regular grid."""

    height: np.ndarray
    resolution: float
    origin: tuple[float, float] = (0.0, 0.0)
    layers: dict[str, np.ndarray] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        h = np.asarray(self.height)
        if h.ndim != 2:
            raise ValueError(
                f"Grid height must be a 2-D array (rows, cols), got shape {h.shape}; "
                "pass a single elevation band"
            )
        if not np.isfinite(self.resolution) or self.resolution <= 0:
            raise ValueError(
                f"Grid resolution must be a positive number of metres per cell, "
                f"got {self.resolution!r}"
            )
        if h.dtype != np.float32:
            object.__setattr__(self, "height", h.astype(np.float32))
        object.__setattr__(self, "origin", (float(self.origin[0]), float(self.origin[1])))
        for name, layer in self.layers.items():
            if np.shape(layer) != h.shape:
                raise ValueError(f"layer {name!r} has shape {np.shape(layer)}, grid is {h.shape}")

    # --- shape and extent -------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        return self.height.shape  # type: ignore[return-value]

    @property
    def size_m(self) -> tuple[float, float]:
        """(width along x, height along y) in metres."""
        return self.shape[1] * self.resolution, self.shape[0] * self.resolution

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the map area, for ``imshow(extent=...)``."""
        x0, y0 = self.origin
        w, h = self.size_m
        return x0, x0 + w, y0, y0 + h

    @property
    def known(self) -> np.ndarray:
        """Boolean mask of cells with a measured height."""
        return np.isfinite(self.height)

    # --- world <-> cell ---------------------------------------------------------------
    def world_to_cell_float(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Continuous (row, col) coordinates: cell (r, c) spans [r, r+1) x [c, c+1)."""
        x0, y0 = self.origin
        return (np.asarray(y) - y0) / self.resolution, (np.asarray(x) - x0) / self.resolution

    def world_to_cell(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Integer (row, col) of the cell containing world point (x, y); may be out of bounds."""
        rf, cf = self.world_to_cell_float(x, y)
        return (
            np.floor(rf + _CELL_EPS).astype(np.int64),
            np.floor(cf + _CELL_EPS).astype(np.int64),
        )

    def cell_to_world(self, r: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World (x, y) of the centre of cell (r, c)."""
        x0, y0 = self.origin
        res = self.resolution
        return x0 + (np.asarray(c) + 0.5) * res, y0 + (np.asarray(r) + 0.5) * res

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        r, c = self.world_to_cell(x, y)
        return (r >= 0) & (r < self.shape[0]) & (c >= 0) & (c < self.shape[1])

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """World (x, y) of every cell centre, each of shape (H, W)."""
        rows, cols = np.indices(self.shape)
        return self.cell_to_world(rows, cols)

    def height_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Height of the cell containing (x, y) (nearest-cell lookup); NaN outside the map."""
        r, c = self.world_to_cell(x, y)
        inside = (r >= 0) & (r < self.shape[0]) & (c >= 0) & (c < self.shape[1])
        out = np.full(np.shape(r), np.nan, dtype=np.float32)
        out[inside] = self.height[r[inside], c[inside]]
        return out

    # --- crops ------------------------------------------------------------------------
    def crop(self, row0: int, col0: int, rows: int, cols: int) -> Grid:
        """Sub-grid of ``rows x cols`` cells starting at (row0, col0), layers included.

        Cells outside the map are NaN (float layers too; other layers 0).
        """

        def cut(a: np.ndarray) -> np.ndarray:
            fill = np.nan if np.issubdtype(a.dtype, np.floating) else 0
            out = np.full((rows, cols), fill, dtype=a.dtype)
            r_lo, c_lo = max(row0, 0), max(col0, 0)
            r_hi, c_hi = min(row0 + rows, self.shape[0]), min(col0 + cols, self.shape[1])
            if r_lo < r_hi and c_lo < c_hi:
                out[r_lo - row0 : r_hi - row0, c_lo - col0 : c_hi - col0] = a[r_lo:r_hi, c_lo:c_hi]
            return out

        x0, y0 = self.origin
        res = self.resolution
        layers = {name: cut(layer) for name, layer in self.layers.items()}
        return Grid(cut(self.height), res, (x0 + col0 * res, y0 + row0 * res), layers)

    def crop_centered(self, x: float, y: float, size_cells: int) -> Grid:
        """Rover-centric, world-aligned square crop of ``size_cells`` per side.

        The crop is axis-aligned (not rotated with the rover) so that heading channel k keeps
        meaning world heading k*45 deg. The cell containing (x, y) becomes cell
        (size_cells // 2, size_cells // 2) of the crop. Cells outside the map are NaN.
        """
        r, c = self.world_to_cell(np.asarray(x), np.asarray(y))
        half = size_cells // 2
        return self.crop(int(r) - half, int(c) - half, size_cells, size_cells)

    def resampled(self, resolution: float) -> Grid:
        """This grid resampled to ``resolution`` m/cell over the same area (NaN-aware).

        Downsampling averages the known cells inside each new cell (INTER_AREA); upsampling
        interpolates bilinearly. A new cell is unknown where most of its source is unknown.
        """
        import cv2

        if resolution <= 0 or not np.isfinite(resolution):
            raise ValueError(f"target resolution must be positive, got {resolution!r}")
        w_m, h_m = self.size_m
        cols = max(1, int(round(w_m / resolution)))
        rows = max(1, int(round(h_m / resolution)))
        known = self.known.astype(np.float32)
        filled = np.where(known > 0, self.height, 0.0).astype(np.float32)
        interp = cv2.INTER_AREA if resolution > self.resolution else cv2.INTER_LINEAR
        num = cv2.resize(filled, (cols, rows), interpolation=interp)
        den = cv2.resize(known, (cols, rows), interpolation=interp)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = np.where(den >= 0.5, num / np.maximum(den, 1e-6), np.nan).astype(np.float32)
        return Grid(out, resolution, self.origin)
