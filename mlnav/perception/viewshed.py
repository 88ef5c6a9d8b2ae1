"""What the rover perceives of the ground-truth terrain from one pose (docs/concepts.md,
Perception).

The mast camera sits ``mast_height`` above the terrain under the rover, at the rover's (x, y).
From there a truth cell is *seen* iff it is

- within ``[min_range, max_range]`` (horizontal distance from the rover to the cell centre),
- inside the field of view (a wedge of ``fov_deg`` centred on the heading; 360 = panorama),
- inside the truth map and known there,
- not occluded: the line of sight from the camera to the cell's surface point (cell centre,
  cell height) is not blocked by terrain nearer the camera.

Occlusion is the classic viewshed by elevation angle. The terrain around the rover is
resampled bilinearly on a polar lattice (rays x range bins: res/max_range rad x res/2), each
sample gets its sight-line slope ``(z - z_cam) / d`` (monotone in the elevation angle), and a
running maximum along each ray gives the horizon: the steepest slope of all terrain nearer
than ``d``. A cell at range ``d`` takes the horizon of its nearest ray up to two cells short of
it, and the last two cells (four samples) are sampled on its exact bearing instead: a ray
passes up to res/2 beside its cells, which on a side slope would let a cell's own uphill
neighbour hide it. The cell is visible iff the sight line to the point
``occlusion_tolerance`` metres above its surface clears that horizon. Terrain that is unknown
in the truth occludes nothing. The rover's own body is not modelled as an occluder (the mast
looks over it; ``min_range`` stands in for the deck hiding the nearest ground). Tests compare
the result with plain per-cell ray marching.

Seen heights get zero-mean Gaussian stereo noise ``sigma(d) = noise_sigma0 +
noise_sigma_per_m2 * d**2``; with both sigmas 0 the perceived heights are exactly the truth.

The local map is world-aligned on the truth's lattice: the same ``2*ceil(max_range/res) + 1``
square of cells as ``truth.crop_centered(x, y, ...)``, with the rover's cell in the middle. Its
``layers`` hold ``"range"`` (m) and ``"variance"`` (m^2, of the height noise) of each seen
cell, NaN elsewhere, and ``"ceiling"`` (m): an upper bound on the terrain height of each
*occluded* cell (in range, in the field of view, known in the truth, not seen), NaN elsewhere.
An occluded cell cannot rise above the sight line that passed over it, or the camera would
have seen it: its height is below ``z_cam + d * horizon - occlusion_tolerance``, with exactly
the horizon slope the visibility test compared it against. The layer stores
``z_cam + d * horizon + ceiling_margin`` (the tolerance kept as slack), so that
``truth <= ceiling`` holds for every occluded cell by construction; the margin stands for what
a real rover could not know (see :class:`~mlnav.perception.sensor.PerceptionConfig`).
:func:`mlnav.perception.fusion.fuse` merges local maps into an accumulated map, ceilings
included.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import cv2
import numpy as np

from mlnav.grid import CEILING_LAYER, VARIANCE_LAYER, Grid, Pose, wrap_angle
from mlnav.perception.sensor import PerceptionConfig

RANGE_LAYER = "range"

# Polar sampling density relative to the map resolution. A range step of half a cell and an
# angular step of one cell of arc at max_range keep shadow edges right to within about a cell
# (tests compare against a per-cell ray-marching reference).
_RANGE_STEP_CELLS = 0.5
_ARC_STEP_CELLS = 1.0
# Samples (range steps) just before each cell that are taken on the cell's own bearing rather
# than on its nearest ray: 4 x res/2 = 2 cells, enough that planes of any drivable slope are
# fully seen with zero tolerance.
_NEAR_FIELD_SAMPLES = 4
_REMAP_ROW = 4096
_REMAP_MAX = 32767  # OpenCV's remap takes fewer rows and columns than this

# Slack on the range limits so that a cell centre lying exactly on min_range or max_range (up to
# float rounding) is in, whichever way its distance was computed.
_RANGE_EPS = 1e-9


def _as_rng(rng: np.random.Generator | int | None, cfg: PerceptionConfig) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None:
        if cfg.has_noise:
            raise ValueError(
                "perceive() adds height noise but got rng=None; pass "
                "rng=np.random.default_rng(seed) (or an int seed), or set "
                "noise_sigma0 = noise_sigma_per_m2 = 0 for noise-free heights"
            )
        return np.random.default_rng(0)  # never drawn from
    return np.random.default_rng(rng)


def local_map_size(resolution: float, max_range: float) -> int:
    """Cells per side of the local map: the rover's cell plus ceil(max_range/res) each side."""
    return 2 * int(math.ceil(max_range / resolution - 1e-9)) + 1


def perceive(
    truth: Grid,
    pose: Pose,
    cfg: PerceptionConfig | Mapping[str, Any] | None = None,
    rng: np.random.Generator | int | None = None,
) -> Grid:
    """Local heightmap seen from ``pose`` on the ground truth ``truth`` (see module docstring).

    Args:
        truth: ground-truth terrain (NaN = unknown; unknown cells are never seen).
        pose: rover pose in the world frame; only ``psi`` of it matters for a wedge FOV.
        cfg: sensor model (a ``PerceptionConfig`` or a mapping for :meth:`from_config`).
        rng: noise source (Generator or int seed); may be None only for a noise-free sensor.

    Returns:
        A world-aligned ``Grid`` at ``truth.resolution`` whose cells coincide with truth cells
        (origin on the truth's lattice), ``local_map_size(res, max_range)`` cells per side,
        the rover's cell in the middle. Unseen cells are NaN. Layers ``"range"`` (horizontal
        distance, m) and ``"variance"`` (height noise variance, m^2) are set on seen cells;
        ``"ceiling"`` (m, upper bound on the true height) on occluded cells: in range, in the
        field of view and known in the truth, but hidden behind nearer terrain.
    """
    cfg = PerceptionConfig.from_config(cfg)
    gen = _as_rng(rng, cfg)
    res = truth.resolution
    x, y = float(pose.x), float(pose.y)
    z_cam = _camera_height(truth, x, y, cfg)

    size = local_map_size(res, cfg.max_range)
    window = truth.crop_centered(x, y, size)  # NaN outside the truth; on the truth lattice
    ox, oy = window.origin
    z_cells = window.height
    # The camera in the window's pixel coordinates: pixel (r, c) is cell (r, c), centres at
    # integers as in OpenCV.
    cam_px = ((x - ox) / res - 0.5, (y - oy) / res - 0.5)
    rows, cols, d, bearing = _targets(z_cells, cam_px, pose.psi, res, cfg)

    visible, horizon = _visible(z_cells, cam_px, z_cam, pose.psi, rows, cols, d, bearing, res, cfg)
    # Occluded cells: (z - z_cam) < horizon * d - occlusion_tolerance failed the test, so
    # z < z_cam + horizon * d; the margin covers what the rover could not know (see the config).
    ceiling = np.full((size, size), np.nan, dtype=np.float32)
    hidden = ~visible
    with np.errstate(invalid="ignore", over="ignore"):
        bound = z_cam + horizon[hidden] * d[hidden] + cfg.ceiling_margin
    ceiling[rows[hidden], cols[hidden]] = np.where(np.isfinite(bound), bound, np.nan)
    rows, cols, d = rows[visible], cols[visible], d[visible]

    sigma = cfg.noise_sigma(d)
    seen_height = z_cells[rows, cols].astype(np.float64)
    if cfg.has_noise:
        seen_height = seen_height + gen.standard_normal(d.shape) * sigma

    height = np.full((size, size), np.nan, dtype=np.float32)
    range_layer = np.full((size, size), np.nan, dtype=np.float32)
    variance = np.full((size, size), np.nan, dtype=np.float32)
    height[rows, cols] = seen_height
    range_layer[rows, cols] = d
    variance[rows, cols] = sigma * sigma
    layers = {RANGE_LAYER: range_layer, VARIANCE_LAYER: variance, CEILING_LAYER: ceiling}
    return Grid(height, res, window.origin, layers=layers)


def _camera_height(truth: Grid, x: float, y: float, cfg: PerceptionConfig) -> float:
    """World z (m) of the camera: ``mast_height`` above the truth under the rover at (x, y)."""
    z_ground = float(truth.height_at(np.asarray(x), np.asarray(y)))
    if not math.isfinite(z_ground):
        where = "outside the truth map" if not truth.contains(x, y) else "on an unknown cell"
        raise ValueError(
            f"rover at ({x:.3f}, {y:.3f}) m stands {where}: the mast height needs the ground "
            "height under the rover; place the rover on a known truth cell"
        )
    return z_ground + cfg.mast_height


def _targets(
    z_cells: np.ndarray,
    cam_px: tuple[float, float],
    psi: float,
    res: float,
    cfg: PerceptionConfig,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The cells of the local window the camera could see, before occlusion: known in the
    truth, within the range limits and inside the field of view around heading ``psi``.

    Returns ``(rows, cols, distance, bearing)``: window indices, horizontal distance (m) from
    the camera and bearing from the heading (rad, [-pi, pi)) of each such cell.
    """
    size = z_cells.shape[0]
    dx_cells = np.arange(size) - cam_px[0]  # per column
    dy_cells = np.arange(size) - cam_px[1]  # per row
    dist = np.hypot(dx_cells[None, :], dy_cells[:, None]) * res
    in_range = (
        (dist >= cfg.min_range - _RANGE_EPS)
        & (dist <= cfg.max_range + _RANGE_EPS)
        & np.isfinite(z_cells)
    )
    rows, cols = np.nonzero(in_range)
    d = dist[rows, cols]
    bearing = wrap_angle(np.arctan2(dy_cells[rows], dx_cells[cols]) - psi)
    if not cfg.panorama:
        in_fov = np.abs(bearing) <= 0.5 * cfg.fov + 1e-12
        rows, cols, d, bearing = rows[in_fov], cols[in_fov], d[in_fov], bearing[in_fov]
    return rows, cols, d, bearing


def _visible(
    z_window: np.ndarray,
    cam_px: tuple[float, float],
    z_cam: float,
    psi: float,
    rows: np.ndarray,
    cols: np.ndarray,
    distance: np.ndarray,
    bearing: np.ndarray,
    res: float,
    cfg: PerceptionConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """Viewshed test of the target cells ``z_window[rows, cols]``.

    ``cam_px`` = (col, row) of the camera in ``z_window``'s pixel coordinates (cell centres at
    integers, OpenCV's convention); ``distance`` (m) and ``bearing`` (rad from the heading
    ``psi``) locate each target as seen from it.

    Returns ``(visible, horizon)``: the boolean test result and, per target, the horizon slope
    it was compared against (steepest ``(z - z_cam) / d`` of the terrain nearer the camera;
    -inf where nothing nearer is known). A target is visible iff
    ``z - z_cam >= horizon * distance - occlusion_tolerance``.
    """
    z_src = np.ascontiguousarray(z_window, dtype=np.float32)
    z_target = z_src[rows, cols]
    z_cam32 = np.float32(z_cam)

    # Polar lattice: bins at (k + 1) * dr, k = 0..n_bins-1; rays at start + a * dtheta from psi.
    n_bins = int(math.ceil(cfg.max_range / (_RANGE_STEP_CELLS * res)))
    dr = cfg.max_range / n_bins
    max_dtheta = _ARC_STEP_CELLS * res / cfg.max_range
    if cfg.panorama:
        n_rays = int(math.ceil(2.0 * math.pi / max_dtheta))
        dtheta, start = 2.0 * math.pi / n_rays, -math.pi
    else:
        n_rays = int(math.ceil(cfg.fov / max_dtheta)) + 1
        dtheta, start = cfg.fov / (n_rays - 1), -0.5 * cfg.fov
    ray_angle = psi + start + dtheta * np.arange(n_rays)
    sample_range = (dr * np.arange(1, n_bins + 1)).astype(np.float32)
    step_px = sample_range / np.float32(res)

    # Heights along every ray (bins x rays, so the running max runs over contiguous rows).
    map_x = np.float32(cam_px[0]) + np.outer(step_px, np.cos(ray_angle).astype(np.float32))
    map_y = np.float32(cam_px[1]) + np.outer(step_px, np.sin(ray_angle).astype(np.float32))
    z_polar = _remap_linear(z_src, map_x, map_y)
    slope = (z_polar - z_cam32) / sample_range[:, None]
    slope[np.isnan(slope)] = -np.inf  # unknown terrain occludes nothing
    horizon = np.maximum.accumulate(slope, axis=0)

    # Far field: horizon of the polar samples at least n_near bins short of the target,
    # i.e. bins k with (k + 1) * dr <= d - n_near * dr.
    n_near = _NEAR_FIELD_SAMPLES
    ray = np.rint((bearing - start) / dtheta).astype(np.intp)
    ray = np.mod(ray, n_rays) if cfg.panorama else np.clip(ray, 0, n_rays - 1)
    k = np.floor(distance / dr + 1e-9).astype(np.intp) - (n_near + 1)
    limit = np.where(k >= 0, horizon[np.clip(k, 0, n_bins - 1), ray], -np.inf)

    # Near field: the last n_near samples before the target, taken on its exact bearing: a ray
    # passes up to res/2 beside its targets and there would see their neighbours instead.
    if n_near:
        back_px = np.float32(dr / res) * np.arange(1, n_near + 1, dtype=np.float32)[:, None]
        inv_d = (1.0 / np.maximum(distance, 1e-12)).astype(np.float32)
        ux = (cols - cam_px[0]).astype(np.float32) * np.float32(res) * inv_d
        uy = (rows - cam_px[1]).astype(np.float32) * np.float32(res) * inv_d
        near_col = cols.astype(np.float32) - back_px * ux  # (n_near, targets)
        near_row = rows.astype(np.float32) - back_px * uy
        near_d = distance.astype(np.float32) - back_px * np.float32(res)
        with np.errstate(divide="ignore", invalid="ignore"):  # near_d = 0 right at the rover
            near_slope = (_remap_linear(z_src, near_col, near_row) - z_cam32) / near_d
        if cfg.min_range < n_near * dr:
            near_slope[~(near_d > 0)] = -np.inf  # at or behind the camera
        # fmax ignores NaN: unknown terrain occludes nothing
        limit = np.fmax(limit, np.fmax.reduce(near_slope, axis=0))
    return (z_target - z_cam32) >= limit * distance - cfg.occlusion_tolerance, limit


def _remap_linear(z: np.ndarray, col: np.ndarray, row: np.ndarray) -> np.ndarray:
    """Bilinear samples of ``z`` at float pixel coordinates of any shape (pixel centres at
    integers); NaN outside the array or next to an unknown cell.

    OpenCV's remap takes fewer than 32767 rows and columns, so longer point sets are laid out
    in rows of ``_REMAP_ROW`` (padded) and reshaped back.
    """
    shape = np.shape(col)
    if len(shape) == 2 and max(shape) < _REMAP_MAX:
        return cv2.remap(
            z,
            np.asarray(col, np.float32),
            np.asarray(row, np.float32),
            interpolation=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=float("nan"),
        )
    n = int(np.prod(shape))
    rows = max(1, -(-n // _REMAP_ROW))
    map_x = np.full(rows * _REMAP_ROW, -1.0, np.float32)
    map_y = np.full(rows * _REMAP_ROW, -1.0, np.float32)
    map_x[:n] = np.ravel(col)
    map_y[:n] = np.ravel(row)
    out = cv2.remap(
        z,
        map_x.reshape(rows, _REMAP_ROW),
        map_y.reshape(rows, _REMAP_ROW),
        interpolation=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=float("nan"),
    )
    return out.reshape(-1)[:n].reshape(shape)
