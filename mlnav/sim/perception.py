"""What the rover perceives of the ground-truth terrain from one pose (SPEC §8).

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
a real rover could not know (see :class:`PerceptionConfig`). :func:`fuse` merges local maps
into an accumulated map, ceilings included.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any, Literal

import cv2
import numpy as np

from mlnav.config import as_dict, check_keys
from mlnav.grid import CEILING_LAYER, Grid, Pose, wrap_angle

RANGE_LAYER = "range"
VARIANCE_LAYER = "variance"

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


# How the rover's map merges views (simulator and dataset alike): heights seen several times
# are averaged by inverse variance, so the map sharpens as the rover approaches.
MAP_FUSION = "inverse_variance"


@dataclass(frozen=True)
class PerceptionConfig:
    """Sensor model of the mast cameras. Metres, except ``fov_deg`` (degrees).

    Built from Hydra (``conf/perception/default.yaml``, ``_target_`` this class) or from a
    mapping with :meth:`from_config`; every value is checked on construction.
    """

    mast_height: float = 2.0  # camera height above the terrain under the rover
    min_range: float = 1.0  # nearer ground is hidden by the rover's deck
    max_range: float = 10.0  # stereo range used for planning
    fov_deg: float = 360.0  # 360 = navcam panorama; less keeps a wedge centred on the heading
    noise_sigma0: float = 0.003  # height noise at zero range
    noise_sigma_per_m2: float = 1.0e-4  # sigma(d) = sigma0 + this * d^2 -> 1.3 cm at 10 m
    occlusion_tolerance: float = 0.01  # seen if at most this far below the grazing sight line
    # Added to the ceiling (upper bound) of occluded cells. The simulator draws the sight line
    # over the true occluder, so the bound holds here with 0; a rover only knows its stereo
    # measurement of the occluder's tip (sigma ~ 0.5 cm at 4-5 m, 1.3 cm at 10 m: 3 cm is
    # > 2 sigma at full range), and the polar lattice samples the horizon at discrete ranges
    # and bearings. The margin keeps the ceiling a bound the rover could honestly have computed.
    ceiling_margin: float = 0.03

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, _finite_number(f.name, getattr(self, f.name)))
        if self.mast_height <= 0:
            _bad("mast_height", self.mast_height, "must be > 0 m (the camera is above the ground)")
        if self.min_range < 0:
            _bad("min_range", self.min_range, "must be >= 0 m; use 0 to see up to the rover")
        if self.max_range <= self.min_range:
            _bad(
                "max_range",
                self.max_range,
                f"must be > min_range ({self.min_range} m); raise max_range or lower min_range",
            )
        if not 0 < self.fov_deg <= 360:
            _bad("fov_deg", self.fov_deg, "must be in (0, 360] degrees; 360 is a full panorama")
        for key in ("noise_sigma0", "noise_sigma_per_m2"):
            if getattr(self, key) < 0:
                _bad(key, getattr(self, key), "must be >= 0; use 0 for noise-free heights")
        if self.occlusion_tolerance < 0:
            _bad(
                "occlusion_tolerance",
                self.occlusion_tolerance,
                "must be >= 0 m (how far below the grazing sight line a cell still counts seen)",
            )
        if self.ceiling_margin < 0:
            _bad(
                "ceiling_margin",
                self.ceiling_margin,
                "must be >= 0 m (slack added to the height bound of occluded cells; a negative "
                "margin could put the bound below the terrain)",
            )

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any] | PerceptionConfig | None) -> PerceptionConfig:
        """Build from a dict or Hydra ``DictConfig``; missing keys take the defaults."""
        if cfg is None:
            return cls()
        if isinstance(cfg, cls):
            return cfg
        cfg = as_dict(cfg, "perception")
        valid = [f.name for f in fields(cls)]
        check_keys(cfg, valid, "perception")
        return cls(**{k: v for k, v in cfg.items() if k in valid})

    @property
    def fov(self) -> float:
        """Field of view (rad)."""
        return math.radians(self.fov_deg)

    @property
    def panorama(self) -> bool:
        return self.fov_deg >= 360.0

    @property
    def has_noise(self) -> bool:
        return self.noise_sigma0 > 0 or self.noise_sigma_per_m2 > 0

    def noise_sigma(self, distance: np.ndarray | float) -> np.ndarray:
        """Standard deviation (m) of the perceived height of a cell ``distance`` metres away."""
        d = np.asarray(distance, dtype=np.float64)
        return self.noise_sigma0 + self.noise_sigma_per_m2 * d * d


def _bad(key: str, value: Any, why: str) -> None:
    raise ValueError(f"perception.{key} = {value!r} is invalid: {why}")


def _finite_number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        _bad(key, value, "must be a number")
    if not math.isfinite(float(value)):
        _bad(key, value, "must be finite")
    return float(value)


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
    z_ground = float(truth.height_at(np.asarray(x), np.asarray(y)))
    if not math.isfinite(z_ground):
        where = "outside the truth map" if not truth.contains(x, y) else "on an unknown cell"
        raise ValueError(
            f"rover at ({x:.3f}, {y:.3f}) m stands {where}: the mast height needs the ground "
            "height under the rover; place the rover on a known truth cell"
        )
    z_cam = z_ground + cfg.mast_height

    size = local_map_size(res, cfg.max_range)
    window = truth.crop_centered(x, y, size)  # NaN outside the truth; on the truth lattice
    ox, oy = window.origin
    z_cells = window.height

    # Horizontal geometry of every local cell centre relative to the rover, in cells; the
    # window's pixel (r, c) is cell (r, c), centres at integers as in OpenCV.
    cam_px = ((x - ox) / res - 0.5, (y - oy) / res - 0.5)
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
    # Bearing of each cell from the heading, [-pi, pi).
    bearing = wrap_angle(np.arctan2(dy_cells[rows], dx_cells[cols]) - pose.psi)
    if not cfg.panorama:
        in_fov = np.abs(bearing) <= 0.5 * cfg.fov + 1e-12
        rows, cols, d, bearing = rows[in_fov], cols[in_fov], d[in_fov], bearing[in_fov]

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


FusionMethod = Literal["latest", "inverse_variance"]


def fuse(
    global_map: Grid,
    local: Grid,
    *,
    method: FusionMethod = "latest",
    inplace: bool = False,
) -> Grid:
    """Merge a local map into an accumulated map of the same resolution and lattice.

    ``method="latest"``: where the local map has a height, it overwrites the old height and
    every layer the local map carries. ``method="inverse_variance"``: where both maps have a
    height and the old cell has a finite variance, heights are averaged with weights 1/variance
    and the variance shrinks accordingly (a variance-0 cell stays exact); elsewhere the new
    observation is taken. Cells the local map did not see keep their old values in both
    methods; local cells outside the accumulated map are dropped.

    The ``"ceiling"`` layer (upper bound on the height of an unseen cell) follows its own rules
    in both methods: a cell with a height (seen now or before) has no ceiling (NaN); a cell
    still without a height where the local map has a finite ceiling takes the lower of the old
    and the new ceiling (``fmin``: both bound the same terrain); every other cell keeps its old
    ceiling. The layer is created (NaN) on an accumulated map that lacks it.

    Returns a new ``Grid`` (or ``global_map`` itself, updated, when ``inplace``).
    """
    if method not in ("latest", "inverse_variance"):
        raise ValueError(f"fuse method {method!r} unknown; use 'latest' or 'inverse_variance'")
    res = global_map.resolution
    if abs(local.resolution - res) > 1e-9 * res:
        raise ValueError(
            f"cannot fuse a local map at {local.resolution} m/cell into a map at {res} m/cell; "
            "perceive on a truth of the map's resolution or resample with Grid.resampled()"
        )
    col_f = (local.origin[0] - global_map.origin[0]) / res
    row_f = (local.origin[1] - global_map.origin[1]) / res
    col0, row0 = int(round(col_f)), int(round(row_f))
    if abs(col_f - col0) > 1e-6 or abs(row_f - row0) > 1e-6:
        raise ValueError(
            f"local map origin {local.origin} is not on the lattice of the accumulated map "
            f"(origin {global_map.origin}, {res} m/cell): it is offset by "
            f"({col_f - col0:+.3f}, {row_f - row0:+.3f}) cells; build both maps from the "
            "same truth lattice"
        )
    if method == "inverse_variance" and VARIANCE_LAYER not in local.layers:
        raise ValueError(
            f"inverse_variance fusion needs a {VARIANCE_LAYER!r} layer on the local map "
            "(perceive() sets it); use method='latest' otherwise"
        )

    height = global_map.height if inplace else global_map.height.copy()
    layers = global_map.layers if inplace else {k: v.copy() for k, v in global_map.layers.items()}
    for name, layer in local.layers.items():
        if name not in layers:
            dtype = np.result_type(np.asarray(layer).dtype, np.float32)  # room for NaN
            layers[name] = np.full(global_map.shape, np.nan, dtype=dtype)
    out = global_map if inplace else Grid(height, res, global_map.origin, layers)

    gh, gw = global_map.shape
    lh, lw = local.shape
    r_lo, r_hi = max(row0, 0), min(row0 + lh, gh)
    c_lo, c_hi = max(col0, 0), min(col0 + lw, gw)
    if r_lo >= r_hi or c_lo >= c_hi:
        return out
    g_sl = np.s_[r_lo:r_hi, c_lo:c_hi]
    l_sl = np.s_[r_lo - row0 : r_hi - row0, c_lo - col0 : c_hi - col0]

    new_h = local.height[l_sl]
    seen = np.isfinite(new_h)
    old_h = height[g_sl]
    if method == "inverse_variance":
        new_v = local.layers[VARIANCE_LAYER][l_sl].astype(np.float64)
        old_v = layers[VARIANCE_LAYER][g_sl].astype(np.float64)
        both = seen & np.isfinite(old_h) & np.isfinite(old_v) & (old_v + new_v > 0)
        with np.errstate(invalid="ignore", divide="ignore"):
            total = old_v + new_v
            fused_h = (old_h * new_v + new_h * old_v) / total
            fused_v = old_v * new_v / total
        merged_h = np.where(both, fused_h, new_h)
        merged_v = np.where(both, fused_v, new_v)
        old_h[seen] = merged_h[seen]
        layers[VARIANCE_LAYER][g_sl][seen] = merged_v[seen]
        others = [n for n in local.layers if n != VARIANCE_LAYER]
    else:
        old_h[seen] = new_h[seen]
        others = list(local.layers)
    for name in others:
        if name != CEILING_LAYER:
            layers[name][g_sl][seen] = local.layers[name][l_sl][seen]
    if CEILING_LAYER in layers:
        ceil = layers[CEILING_LAYER][g_sl]  # a view: updated in place
        if CEILING_LAYER in local.layers:
            new_c = local.layers[CEILING_LAYER][l_sl]
            tighten = np.isfinite(new_c) & ~np.isfinite(old_h)  # old_h now holds fused heights
            ceil[tighten] = np.fmin(ceil[tighten], new_c[tighten])
        ceil[np.isfinite(old_h)] = np.nan  # a known height needs no bound
    return out
