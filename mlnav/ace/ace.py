"""ACE — Approximate Clearance Evaluation (Otsu et al., JFR 2020), vectorized.

For a pose (x, y, psi) ACE bounds the rover's state over every way its wheels could rest
given what is uncertain — where each wheel is (the sweep to the next checked pose, slip,
localization), map noise and unknown cells — without a settling solver, and passes the pose
iff every bound is inside its limit (docs/concepts.md, ACE). Three steps:

1. **Wheel height bounds** from the rigid-wheel rest (:mod:`mlnav.ace.footprint`): each
   wheel's centre height lies in [z⁻, z⁺], z⁺ a non-flat dilation of the map's upper heights
   by the wheel's profile, z⁻ the minimum over the places the wheel can be of the same rest
   on the known lower heights. Heights are the map's ± ``noise_sigmas`` × its per-cell σ
   (``variance`` layer); an occluded cell counts at its ceiling for upper bounds and not at
   all for lower ones (a rigid wheel cannot sink below the known terrain it spans). Any other
   unknown or off-map cell where a bound needs it fails the pose (``FAIL_UNKNOWN``): unknown
   may hide a rock. The belly pan is covered by square windows of the upper heights.
2. **Interval propagation** through the rocker-bogie kinematics in closed form
   (:func:`propagate_bounds`). Each state quantity is monotone in each wheel height over the
   mechanical range, so its bound is attained at a known corner of the 2⁶ wheel-height box:
   e.g. pitch⁺ takes front-wheel⁺, middle⁻, rear⁻ on both sides.
3. Belly clearance lower bound and pass/fail against :class:`~mlnav.ace.rover.Limits`; a
   passing pose gets a finite cost from how close its bounds are to the limits.

Two front ends share steps 2–3 exactly:

- :meth:`Ace.poses` — any (N, 3) array of poses on a grid (the planner's path checks): each
  wheel's kernel at the pose's own heading, gathered cell by cell;
- :meth:`Ace.map` — the whole 8-heading ACE map of a grid, every cell centre at every
  ψ_k = k·45°, from separable non-flat dilations and shifted array views (no loop over cells
  or poses). It equals :meth:`Ace.poses` at those poses.

:mod:`mlnav.ace.reference` is a plainly written one-pose-at-a-time version used by tests.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from functools import cached_property
from typing import Any, NamedTuple

import cv2
import numpy as np

from mlnav.ace.footprint import Footprint, SeparableBlock, plane_at_offsets, separable_blocks
from mlnav.ace.kinematics import (
    bogie_angle,
    bogie_pivot_height,
    diff_pivot_height,
    rocker_angle,
    roll_separation,
)
from mlnav.ace.rover import Limits, Rover
from mlnav.config import as_dict, check_keys
from mlnav.grid import CEILING_LAYER, N_HEADINGS, VARIANCE_LAYER, Grid, heading_of_channel, rotate

# Bits of AceResult.fail_bits: which check failed (several may be set).
FAIL_UNKNOWN = 1 << 0  # an unknown or off-map cell where a bound needs a height
FAIL_GEOMETRY = 1 << 1  # wheel heights admit no rocker-bogie configuration
FAIL_ROLL = 1 << 2
FAIL_PITCH = 1 << 3
FAIL_TILT = 1 << 4
FAIL_ROCKER = 1 << 5
FAIL_BOGIE = 1 << 6
FAIL_CLEARANCE = 1 << 7
FAIL_WHEEL_DROP = 1 << 8
FAIL_NAMES = {
    FAIL_UNKNOWN: "unknown",
    FAIL_GEOMETRY: "geometry",
    FAIL_ROLL: "roll",
    FAIL_PITCH: "pitch",
    FAIL_TILT: "tilt",
    FAIL_ROCKER: "rocker",
    FAIL_BOGIE: "bogie",
    FAIL_CLEARANCE: "clearance",
    FAIL_WHEEL_DROP: "wheel_drop",
}

# Stand-in height (m) of a cell no bound may use: +BIG in upper heights (unknown may hide a
# rock), -BIG in lower heights (no support). Any real terrain and any kernel value are far
# inside ±BIG/2, so a bound beyond them flags the pose unknown.
BIG = np.float32(1e6)
# The mechanical range over which every state quantity is monotone in each wheel height (the
# corners argument of propagate_bounds): each link turned at most this far from its flat-ground
# angle, past every bogie and rocker limit and every slope to 25°. Boxes reaching past it fail
# as FAIL_GEOMETRY (e.g. past 90° a bogie lowers its pivot as its rear wheel rises).
MECHANICAL_RANGE = math.radians(35.0)


def link_height_range(rover: Rover) -> tuple[tuple[float, float], tuple[float, float]]:
    """((lo, hi) of zR − zM, (lo, hi) of zB − zF) in metres over the mechanical range."""
    a = MECHANICAL_RANGE
    bogie = rover.l_mr * math.sin(a)
    rocker0 = rover.kappa_d0 - rover.phi_f  # the F→B line's angle on flat ground
    return (-bogie, bogie), (
        rover.l_fb * math.sin(rocker0 - a),
        rover.l_fb * math.sin(min(rocker0 + a, math.pi / 2)),
    )


# The reference plane's gradient is rounded to this (rise per metre): every front end reads
# the same plane, and nearly flat maps read exactly flat.
GRADIENT_STEP = 1e-3


def reference_gradient(grid: Grid) -> tuple[float, float]:
    """(g_x, g_y): the least-squares plane's gradient over the grid's known cells, rounded to
    ``GRADIENT_STEP``; (0, 0) with fewer than three known cells or a degenerate fit.

    Any gradient gives valid bounds (:mod:`mlnav.ace.footprint`); the fitted one makes them
    tight where the terrain follows it.
    """
    height = grid.height
    known = np.isfinite(height)
    n = int(known.sum())
    if n < 3:
        return 0.0, 0.0
    # The normal equations from row and column sums: no per-cell coordinate arrays, since the
    # planner builds a FilteredMap of its whole map every cycle. Coordinates are centred on
    # the map (the origin cancels in a gradient).
    rows, cols = height.shape
    y = (np.arange(rows) - (rows - 1) / 2) * grid.resolution
    x = (np.arange(cols) - (cols - 1) / 2) * grid.resolution
    w = known.astype(np.float32)
    z = np.where(known, height, np.float32(0))
    w_col, w_row = w.sum(0, dtype=np.float64), w.sum(1, dtype=np.float64)
    z_col, z_row = z.sum(0, dtype=np.float64), z.sum(1, dtype=np.float64)
    sx, sy, sz = w_col @ x, w_row @ y, z_col.sum()
    sxx, syy = w_col @ (x * x), w_row @ (y * y)
    sxy = y @ (w @ x.astype(np.float32)).astype(np.float64)
    sxz, syz = z_col @ x, z_row @ y
    normal = np.array(
        [[sxx - sx * sx / n, sxy - sx * sy / n], [sxy - sx * sy / n, syy - sy * sy / n]]
    )
    if np.linalg.cond(normal) > 1e12:  # all cells on one line
        return 0.0, 0.0
    gx, gy = np.linalg.solve(normal, [sxz - sx * sz / n, syz - sy * sz / n])
    return tuple(float(np.round(v / GRADIENT_STEP) * GRADIENT_STEP) + 0.0 for v in (gx, gy))


_BLOCK_CELLS = 16384
_POSE_CHUNK = 128


@dataclass(frozen=True)
class AceParams:
    """ACE margins and cost weights (``conf/ace/default.yaml``); metres, radians."""

    sweep_margin: float = 0.025
    pose_margin: float = 0.04
    heading_margin: float = math.radians(2.0)
    noise_sigmas: float = 3.0
    lower_sample_cells: int = 1
    belly_sample_spacing: float = 0.35
    w_roll: float = 1.0
    w_pitch: float = 1.0
    w_tilt: float = 1.0
    w_rocker: float = 0.5
    w_bogie: float = 0.5
    w_clearance: float = 1.0

    @property
    def wheel_shift(self) -> float:
        """How far (m) a wheel centre may be from where a checked pose puts it."""
        return self.sweep_margin + self.pose_margin

    @staticmethod
    def from_config(cfg: Mapping[str, Any] | None) -> AceParams:
        if cfg is None:
            return AceParams()
        cfg = as_dict(cfg, "ace")
        weights = as_dict(cfg.pop("cost_weights", {}) or {}, "ace.cost_weights")
        cfg.pop("_target_", None)
        keys = ["sweep_margin", "pose_margin", "heading_margin_deg", "noise_sigmas",
                "lower_sample_cells", "belly_sample_spacing", "cost_weights"]  # fmt: skip
        check_keys(cfg, keys, "ace")
        names = [f.name for f in fields(AceParams)]
        check_keys(weights, [n[2:] for n in names if n.startswith("w_")], "ace.cost_weights")
        kw: dict[str, Any] = {}
        for k, v in cfg.items():
            if not (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)):
                raise ValueError(f"ace config: {k} must be a number, got {v!r}")
            if k == "heading_margin_deg":
                if not 0 <= v < 45:
                    raise ValueError(f"ace config: heading_margin_deg must be in [0, 45), got {v}")
                kw["heading_margin"] = math.radians(float(v))
            elif k == "lower_sample_cells":
                if int(v) != v or v < 1:
                    raise ValueError(
                        f"ace config: lower_sample_cells must be a whole number ≥ 1, got {v}"
                    )
                kw[k] = int(v)
            elif k == "belly_sample_spacing":
                if v <= 0:
                    raise ValueError(f"ace config: belly_sample_spacing must be positive, got {v}")
                kw[k] = float(v)
            else:
                if v < 0:
                    raise ValueError(f"ace config: {k} must be >= 0, got {v}")
                kw[k] = float(v)
        kw.update({f"w_{k}": float(v) for k, v in weights.items()})
        return AceParams(**kw)


class FilteredMap:
    """A grid's upper and lower heights, padded, and its belly-window maxima: computed once
    and shared by many :meth:`Ace.poses` calls on that grid.

    ``upper`` (m): a known cell's height + kσ, an occluded cell's ceiling, +BIG elsewhere;
    ``lower``: a known cell's height − kσ, −BIG elsewhere; both padded by ``pad`` cells of
    ±BIG (off the map nothing is known). ``gradient``: the reference plane
    (:func:`reference_gradient`). ``belly_max``: over the belly window centred on each cell,
    the upper height's maximum relative to the reference plane through that cell (≥ BIG/2
    where the window holds an unknown cell).

    ``window`` (r0, r1, c0, c1): the grid cells the layers cover (rows r0..r1-1, columns
    c0..c1-1; default the whole grid). ``upper`` and ``lower`` are the whole map's padded
    layers cut to the window and its pad, ``belly_max`` cut to the window, so every value
    equals the whole map's; the gradient is always the whole map's. A planning cycle checks
    poses within its tree's reach, and filters only the cells those poses read
    (:meth:`Ace.filtered` ``around``).
    """

    def __init__(
        self,
        grid: Grid,
        footprint: Footprint,
        noise_sigmas: float,
        window: tuple[int, int, int, int] | None = None,
    ):
        if not math.isclose(grid.resolution, footprint.resolution, rel_tol=1e-9):
            raise ValueError(
                f"grid resolution {grid.resolution} m differs from the footprint's "
                f"{footprint.resolution} m; build the Ace for this grid's resolution"
            )
        self.grid = grid
        self.footprint = footprint
        self.noise_sigmas = noise_sigmas
        self._whole: FilteredMap | None = None
        rows, cols = grid.shape
        r0, r1, c0, c1 = (0, rows, 0, cols) if window is None else window
        if not (0 <= r0 < r1 <= rows and 0 <= c0 < c1 <= cols):
            raise ValueError(f"window {window} is not a non-empty block of the {grid.shape} grid")
        self.window = (r0, r1, c0, c1)
        self.full = self.window == (0, rows, 0, cols)
        self.pad = footprint.reach + 2
        p, b = self.pad, footprint.belly_half
        # The block of the grid whose cells the window's layers read: its pad for the wheels,
        # its belly half-window for the belly maxima.
        e = max(p, b)
        er0, er1, ec0, ec1 = max(r0 - e, 0), min(r1 + e, rows), max(c0 - e, 0), min(c1 + e, cols)
        block = (slice(er0, er1), slice(ec0, ec1))
        height = grid.height[block]
        known = np.isfinite(height)
        margin = np.zeros(height.shape, np.float32)
        variance = grid.layers.get(VARIANCE_LAYER)
        if variance is not None and noise_sigmas > 0:
            variance = variance[block]
            sigma = np.sqrt(np.where(known & np.isfinite(variance), variance, 0.0))
            margin = (noise_sigmas * np.maximum(sigma, 0.0)).astype(np.float32)
        ceiling = grid.layers.get(CEILING_LAYER)
        ceiling = None if ceiling is None else ceiling[block]
        occluded = ~known & np.isfinite(ceiling) if ceiling is not None else np.zeros_like(known)
        upper = np.where(known, height + margin, BIG)
        if ceiling is not None:
            upper = np.where(occluded, ceiling, upper)
        upper = upper.astype(np.float32)
        lower = np.where(known, height - margin, -BIG).astype(np.float32)
        self.upper = _padded_block(upper, (er0, ec0), (rows, cols), self.window, p, BIG)
        self.lower = _padded_block(lower, (er0, ec0), (rows, cols), self.window, p, -BIG)
        self.gradient = reference_gradient(grid)
        # max over the window of h(u) − g·(u − x): the window's maximum of h − g·u, + g·x.
        gx, gy = self.gradient
        res = np.float32(grid.resolution)
        row_m = np.arange(er0, er1, dtype=np.float32) * res
        col_m = np.arange(ec0, ec1, dtype=np.float32) * res
        plane = np.float32(gy) * row_m[:, None] + np.float32(gx) * col_m[None, :]  # float32
        kb = np.ones((2 * b + 1,) * 2, np.uint8)
        belly = cv2.dilate(
            upper - plane, kb, borderType=cv2.BORDER_CONSTANT, borderValue=float(BIG)
        )
        inner = (slice(r0 - er0, r1 - er0), slice(c0 - ec0, c1 - ec0))
        # A block edge inside the map reads BIG past it, so only the cells at least b inside
        # it are kept: the window's, b or more from every inner edge (e ≥ b).
        self.belly_max = belly[inner] + plane[inner]

    def covers(self, rows: np.ndarray, cols: np.ndarray) -> bool:
        """Whether every cell (rows, cols) lies in the window (its layers hold them)."""
        r0, r1, c0, c1 = self.window
        return self.full or bool(
            rows.size == 0
            or (rows.min() >= r0 and rows.max() < r1 and cols.min() >= c0 and cols.max() < c1)
        )

    def whole(self) -> FilteredMap:
        """This map's layers over the whole grid: itself when it covers it, else built once."""
        if self.full:
            return self
        if self._whole is None:
            self._whole = FilteredMap(self.grid, self.footprint, self.noise_sigmas)
        return self._whole


def _padded_block(
    layer: np.ndarray,
    layer_origin: tuple[int, int],
    shape: tuple[int, int],
    window: tuple[int, int, int, int],
    pad: int,
    fill: float,
) -> np.ndarray:
    """The whole map's layer padded by ``pad`` cells of ``fill``, cut to ``window`` and its
    pad: (r1 − r0 + 2·pad, c1 − c0 + 2·pad). ``layer`` holds the map's cells from
    ``layer_origin`` on, at least the window and its pad where they lie on the map."""
    r0, r1, c0, c1 = window
    rows, cols = shape
    out = np.full((r1 - r0 + 2 * pad, c1 - c0 + 2 * pad), fill, np.float32)
    sr0, sr1, sc0, sc1 = (
        max(r0 - pad, 0),
        min(r1 + pad, rows),
        max(c0 - pad, 0),
        min(c1 + pad, cols),
    )
    lr, lc = layer_origin
    out[sr0 - r0 + pad : sr1 - r0 + pad, sc0 - c0 + pad : sc1 - c0 + pad] = layer[
        sr0 - lr : sr1 - lr, sc0 - lc : sc1 - lc
    ]
    return out


def _shift_max(
    src: np.ndarray,
    origin: tuple[int, int],
    shape: tuple[int, int],
    offsets: list[tuple[int, int]],
    values: np.ndarray | None = None,
    combine=np.maximum,
) -> np.ndarray:
    """out[r, c] = max_k src[origin + (r, c) + offsets[k]] + values[k] over ``shape``
    (``combine=np.minimum``: the min)."""
    r0, c0 = origin
    h, w = shape
    out = None
    tmp = np.empty(shape, np.float32) if values is not None else None
    for k, (dr, dc) in enumerate(offsets):
        view = src[r0 + dr : r0 + dr + h, c0 + dc : c0 + dc + w]
        if values is not None and values[k] != 0:
            np.add(view, values[k], out=tmp)
            view = tmp
        if out is None:
            out = view.copy()
        else:
            combine(out, view, out=out)
    return out


def _block_dilation(src: np.ndarray, pad: int, shape: tuple[int, int], block: SeparableBlock):
    """max over the block's offsets q of src[p + q] + value(q), for the (H, W) cells p of a
    source padded by ``pad``: a pass across the heading, then one along it."""
    (br, bc), (xr, xc), (ar, ac) = block.base, block.cross, block.along
    ja = block.along_steps
    # The cross pass is needed on the output cells shifted by every along step.
    ext_r = int(np.abs(ja * ar).max())
    ext_c = int(np.abs(ja * ac).max())
    h, w = shape
    mid_shape = (h + 2 * ext_r, w + 2 * ext_c)
    cross = [(br + int(i) * xr, bc + int(i) * xc) for i in block.cross_steps]
    mid = _shift_max(src, (pad - ext_r, pad - ext_c), mid_shape, cross, block.cross_values)
    along = [(int(j) * ar, int(j) * ac) for j in ja]
    return _shift_max(mid, (ext_r, ext_c), shape, along, block.along_values)


class WheelBounds(NamedTuple):
    """ACE's view of the terrain for a batch of poses (m), relative to the reference plane
    carried with the rover (:mod:`mlnav.ace.footprint`): every height bounds h − g·(o − p),
    o the rover's true position and p the pose's (for o = p, the height itself).

    ``z_lo, z_hi`` (6, N): wheel-centre heights (``WHEEL_NAMES`` order), each less its
    side's shift; ``side_lo, side_hi`` (2, N): that shift, for the left and right side (the
    heading margin turns the sides' mean lateral offset on the plane); ``belly_max`` (M, N):
    highest terrain in each belly window relative to the plane through its cell;
    ``tilt_lo, tilt_hi`` (2, N): the plane's rise per metre along the heading and to its left
    (:meth:`Footprint.plane_tilt`); ``unknown`` (N,) bool: a window leaves the map, or a
    bound needed a height no cell gave.
    """

    z_lo: np.ndarray
    z_hi: np.ndarray
    belly_max: np.ndarray
    unknown: np.ndarray
    side_lo: np.ndarray
    side_hi: np.ndarray
    tilt_lo: np.ndarray
    tilt_hi: np.ndarray


@dataclass(frozen=True)
class AceResult:
    """ACE outcome and bounds for a batch of poses (all arrays of the batch shape).

    Angles in radians (absolute bounds, i.e. max |quantity|), lengths in metres.
    """

    passed: np.ndarray  # bool
    cost: np.ndarray  # finite where passed, +inf elsewhere
    fail_bits: np.ndarray  # int16, FAIL_* flags
    roll_min: np.ndarray  # left side up > 0
    roll_max: np.ndarray
    pitch_min: np.ndarray  # nose up > 0
    pitch_max: np.ndarray
    tilt: np.ndarray  # max tilt
    rocker: np.ndarray  # max |rocker (differential) angle|
    bogie: np.ndarray  # max |bogie angle| over both sides
    clearance: np.ndarray  # min belly clearance
    wheel_drop: np.ndarray  # max over wheels of (z+ - z-)

    @property
    def pitch(self) -> np.ndarray:
        """max |pitch|."""
        return np.maximum(self.pitch_max, -self.pitch_min)

    @property
    def roll(self) -> np.ndarray:
        """max |roll|."""
        return np.maximum(self.roll_max, -self.roll_min)

    def failure_reasons(self, i: int | tuple = ()) -> list[str]:
        """Names of the failed checks of one pose (index ``i`` into the batch)."""
        bits = int(np.asarray(self.fail_bits)[i])
        return [name for bit, name in FAIL_NAMES.items() if bits & bit]


def _interval_max_cos(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """max of cos(a) over a in [lo, hi] (|a| < pi/2): cos of the point nearest zero."""
    return np.cos(_nearest_zero(lo, hi))


def _nearest_zero(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """|a| of the a in [lo, hi] closest to 0: max(lo, -hi, 0) (arithmetic, no masked where)."""
    return np.maximum(np.maximum(lo, -hi), 0.0)


class _Attitude(NamedTuple):
    """Bounds (rad) of the rover's attitude and suspension angles over wheel-centre height
    intervals, with what the belly clearance reads of them; ``geometry`` flags intervals no
    rocker-bogie configuration fits."""

    roll_min: np.ndarray
    roll_max: np.ndarray
    sin_roll_lo: np.ndarray
    sin_roll_hi: np.ndarray
    pitch_min: np.ndarray
    pitch_max: np.ndarray
    pitch_abs: np.ndarray
    roll: np.ndarray
    tilt: np.ndarray
    rocker: np.ndarray
    bogie: np.ndarray
    geometry: np.ndarray
    zd_lo: np.ndarray  # (2, ...) lower differential pivot heights (left, right), m


def propagate_bounds(
    rover: Rover,
    params: AceParams,
    footprint: Footprint,
    z_lo: np.ndarray,
    z_hi: np.ndarray,
    belly_terrain_max: np.ndarray,
    unknown: np.ndarray,
    labels_only: bool = False,
    side_shift: tuple[np.ndarray, np.ndarray] | None = None,
    plane_tilt: tuple[np.ndarray, np.ndarray] | None = None,
) -> AceResult:
    """Closed-form ACE bounds from wheel-centre height intervals.

    Args:
        footprint: gives the belly rectangles (``belly_edges_x``/``_y``).
        z_lo, z_hi: (6, ...) lower/upper wheel-centre heights (terrain + wheel radius), m,
            in ``WHEEL_NAMES`` order, each up to its side's shift.
        belly_terrain_max: (M, ...) highest terrain in each belly window, m
            (``footprint.belly_xy`` order).
        unknown: (...) bool, a window touched a cell ACE cannot bound.
        labels_only: skip what only the reported bounds need (their NaN mask where unknown,
            the wheel drop unless it is a limit): for :meth:`Ace.map` with ``bounds=False``.
        side_shift: (lo, hi), each (2, ...) (left, right): a height added to all three wheels
            of a side. It moves a side's pivots with it and turns none of its links, so it
            enters the roll and the clearance only, once per side. None: 0.
        plane_tilt: (lo, hi), each (2, ...): the reference plane's rise per metre along the
            heading and to its left (:meth:`Footprint.plane_tilt`); the belly terrain is
            relative to that plane through each rectangle's cell. None: 0.
    """
    lim = rover.limits
    # (2, 3, ...) views: side (left, right) × wheel (front, middle, rear), WHEEL_NAMES order.
    zl = np.asarray(z_lo).reshape(2, 3, *np.shape(z_lo)[1:])
    zh = np.asarray(z_hi).reshape(2, 3, *np.shape(z_hi)[1:])
    att = _attitude_bounds(rover, zl, zh, side_shift)
    clearance = _belly_clearance(rover, footprint, belly_terrain_max, att, plane_tilt)
    need_drop = lim.max_wheel_drop is not None or not labels_only
    wheel_drop = (
        (zh - zl).reshape(6, *np.shape(att.pitch_min)).max(axis=0) if need_drop else clearance
    )
    bits = _fail_bits(lim, att, clearance, wheel_drop, unknown)
    passed = bits == 0
    cost = np.where(
        passed, _cost(params, lim, rover.belly_height, att, clearance), np.float32(np.inf)
    )
    bounds = {
        "roll_min": att.roll_min,
        "roll_max": att.roll_max,
        "pitch_min": att.pitch_min,
        "pitch_max": att.pitch_max,
        "tilt": att.tilt,
        "rocker": att.rocker,
        "bogie": att.bogie,
        "clearance": clearance,
        "wheel_drop": wheel_drop,
    }
    if not labels_only:
        nan_where_unknown = np.where(unknown, np.float32(np.nan), np.float32(0.0))
        bounds = {k: v + nan_where_unknown for k, v in bounds.items()}
    return AceResult(passed=passed, cost=cost, fail_bits=bits.astype(np.int16), **bounds)


def _attitude_bounds(rover: Rover, zl: np.ndarray, zh: np.ndarray, side_shift=None) -> _Attitude:
    """Attitude and suspension bounds from (2, 3, ...) lower/upper wheel-centre heights (side
    × front, middle, rear) and the sides' shifts: each angle is monotone in each wheel height,
    so its bounds are the angle at the interval ends that push it each way."""
    kd0, kb0 = rover.kappa_d0, rover.kappa_b0
    f_lo, m_lo, r_lo = zl[:, 0], zl[:, 1], zl[:, 2]
    f_hi, m_hi, r_hi = zh[:, 0], zh[:, 1], zh[:, 2]

    # zB and zD increase with both inputs; kappa_d increases with zB, decreases with zF.
    zb_lo = bogie_pivot_height(rover, m_lo, r_lo)
    zb_hi = bogie_pivot_height(rover, m_hi, r_hi)
    kd_lo = rocker_angle(rover, f_hi, zb_lo)
    kd_hi = rocker_angle(rover, f_lo, zb_hi)
    zd_lo = diff_pivot_height(rover, f_lo, zb_lo)
    zd_hi = diff_pivot_height(rover, f_hi, zb_hi)
    if side_shift is not None:  # zD(z + c) = zD(z) + c
        zd_lo = zd_lo + side_shift[0]
        zd_hi = zd_hi + side_shift[1]
    # beta = kappa_d - kappa_b + const falls with zF, rises with zM, falls with zR
    # (d beta/d zR ≈ 0.26 - 0.93 rad/m < 0 over the mechanical range; tests check the corners).
    beta_hi = rocker_angle(rover, f_lo, bogie_pivot_height(rover, m_hi, r_lo)) - bogie_angle(
        rover, m_hi, r_lo
    )
    beta_lo = rocker_angle(rover, f_hi, bogie_pivot_height(rover, m_lo, r_hi)) - bogie_angle(
        rover, m_lo, r_hi
    )
    bogie = np.maximum(beta_hi - (kd0 - kb0), (kd0 - kb0) - beta_lo).max(axis=0)
    # Outside the mechanical range the angles are not monotone in the heights (a bogie past
    # 90° lowers its pivot as its rear wheel rises): such boxes fail as geometry.
    (b_lo, b_hi), (d_lo, d_hi) = link_height_range(rover)
    geometry = ((r_hi - m_lo > b_hi) | (r_lo - m_hi < b_lo)).any(axis=0)
    geometry |= ((zb_hi - f_lo > d_hi) | (zb_lo - f_hi < d_lo)).any(axis=0)

    pitch_min = kd0 - 0.5 * (kd_hi[0] + kd_hi[1])
    pitch_max = kd0 - 0.5 * (kd_lo[0] + kd_lo[1])
    rocker = 0.5 * np.maximum(kd_hi[1] - kd_lo[0], kd_hi[0] - kd_lo[1])  # |delta_left|
    sep = roll_separation(rover)
    sin_roll_lo = np.clip((zd_lo[0] - zd_hi[1]) / sep, -1.0, 1.0)
    sin_roll_hi = np.clip((zd_hi[0] - zd_lo[1]) / sep, -1.0, 1.0)
    roll_min, roll_max = np.arcsin(sin_roll_lo), np.arcsin(sin_roll_hi)
    roll = np.maximum(roll_max, -roll_min)
    pitch_abs = np.maximum(pitch_max, -pitch_min)
    tilt = np.arccos(np.clip(np.cos(pitch_abs) * np.cos(roll), -1.0, 1.0))
    return _Attitude(
        roll_min, roll_max, sin_roll_lo, sin_roll_hi, pitch_min, pitch_max, pitch_abs, roll,
        tilt, rocker, bogie, geometry, zd_lo,
    )  # fmt: skip


def _belly_clearance(
    rover: Rover,
    footprint: Footprint,
    belly_terrain_max: np.ndarray,
    att: _Attitude,
    plane_tilt: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Lower bound (m) of the belly pan's height above the highest terrain under it."""
    # Belly point (xb, yb) height: mean(zD) + (xb - dx) sin(theta) + (c0 - dz) cos(theta)
    # cos(phi) + yb sin(phi); each term bounded below on its own interval. The terrain is read
    # relative to the reference plane, a·xb + b·yb at the pan point, so the
    # pan is compared with it point by point: pan − plane is linear over a rectangle, its
    # lowest point at a corner, and the x and y terms are bounded at the ends of edge, sine
    # and plane slope.
    dx, _, dz = rover.diff_pivot
    c0 = rover.belly_height
    s_lo, s_hi = np.sin(att.pitch_min), np.sin(att.pitch_max)
    sin_roll_lo, sin_roll_hi = att.sin_roll_lo, att.sin_roll_hi
    if c0 <= dz:  # negative coefficient: worst case is the largest cos(theta) cos(phi)
        # cos(phi) over the roll interval peaks at the sine nearest zero: sqrt(1 - s²).
        s_near = _nearest_zero(sin_roll_lo, sin_roll_hi)
        max_cos = _interval_max_cos(att.pitch_min, att.pitch_max)
        cos_term = (c0 - dz) * max_cos * np.sqrt(1.0 - s_near**2)
    else:
        cos_term = (c0 - dz) * np.cos(att.pitch_abs) * np.cos(att.roll)
    nx, ny = footprint.belly_nx, footprint.belly_ny
    # Per edge, (x - dx)·sin(theta) is smallest at the low sine if x >= dx, else at the high
    # one (same for y·sin(phi)): one product per edge. float(): a NumPy float64 scalar would
    # promote the float32 arrays to float64.
    x_edge = [(x - dx) * (s_lo if x >= dx else s_hi) for x in map(float, footprint.belly_edges_x)]
    y_edge = [
        y * (sin_roll_lo if y >= 0 else sin_roll_hi) for y in map(float, footprint.belly_edges_y)
    ]
    if plane_tilt is not None:
        (a_lo, b_lo), (a_hi, b_hi) = plane_tilt
        x_edge = [
            e - x * (a_hi if x >= 0 else a_lo)
            for e, x in zip(x_edge, map(float, footprint.belly_edges_x), strict=True)
        ]
        y_edge = [
            e - y * (b_hi if y >= 0 else b_lo)
            for e, y in zip(y_edge, map(float, footprint.belly_edges_y), strict=True)
        ]
    x_rect = [np.minimum(a, b) for a, b in zip(x_edge[:-1], x_edge[1:], strict=True)]
    y_rect = [np.minimum(a, b) for a, b in zip(y_edge[:-1], y_edge[1:], strict=True)]
    worst = None  # min over rectangles of (x term + y term - terrain max), in place
    for ix in range(nx):
        acc = y_rect[0] - belly_terrain_max[ix * ny]
        for iy in range(1, ny):
            np.minimum(acc, y_rect[iy] - belly_terrain_max[ix * ny + iy], out=acc)
        acc += x_rect[ix]
        worst = acc if worst is None else np.minimum(worst, acc, out=worst)
    return 0.5 * (att.zd_lo[0] + att.zd_lo[1]) + cos_term + worst


def _fail_bits(
    lim: Limits, att: _Attitude, clearance: np.ndarray, wheel_drop: np.ndarray, unknown: np.ndarray
) -> np.ndarray:
    """int16 ``FAIL_*`` bits of each pose: every limit its bounds exceed, or ``FAIL_UNKNOWN``
    alone where a window touched a cell ACE cannot bound."""
    bits = att.geometry * np.int16(FAIL_GEOMETRY)
    for bit, bad in (
        (FAIL_ROLL, att.roll > lim.roll),
        (FAIL_PITCH, att.pitch_abs > lim.pitch),
        (FAIL_TILT, att.tilt > lim.tilt),
        (FAIL_ROCKER, att.rocker > lim.rocker),
        (FAIL_BOGIE, att.bogie > lim.bogie),
        (FAIL_CLEARANCE, clearance < lim.min_clearance),
    ):
        bits |= bad * np.int16(bit)
    if lim.max_wheel_drop is not None:
        bits |= (wheel_drop > lim.max_wheel_drop) * np.int16(FAIL_WHEEL_DROP)
    # Bounds computed over unknown cells mean nothing: report only the unknown, and NaN bounds.
    # (Arithmetic instead of masked np.where, which costs ~10 adds per element.)
    known = ~unknown
    return bits * known + unknown * np.int16(FAIL_UNKNOWN)


def _cost(
    params: AceParams, lim: Limits, belly_height: float, att: _Attitude, clearance: np.ndarray
) -> np.ndarray:
    """Sum of weight · usage², usage = bound / limit (clearance: share of the margin between
    flat-ground clearance and the limit that is used up)."""
    c0 = belly_height
    clear_use = np.maximum(c0 - clearance, 0.0) * (1.0 / (c0 - lim.min_clearance))
    return (
        (params.w_roll / lim.roll**2) * att.roll**2
        + (params.w_pitch / lim.pitch**2) * att.pitch_abs**2
        + (params.w_tilt / lim.tilt**2) * att.tilt**2
        + (params.w_rocker / lim.rocker**2) * att.rocker**2
        + (params.w_bogie / lim.bogie**2) * att.bogie**2
        + params.w_clearance * clear_use**2
    )


def window_margins(
    wheel_off: np.ndarray, belly_off: np.ndarray, wheel_half: int, belly_half: int
) -> tuple[int, int, int, int]:
    """(top, bottom, left, right): how many cells each window of a pose with these (K, 2)
    wheel and belly (d_row, d_col) offsets reaches beyond the pose's cell on each side (0 at
    least), i.e. the map margin where some window would leave the map."""
    wheel_off, belly_off = np.asarray(wheel_off), np.asarray(belly_off)

    def reach(axis: int, sign: int) -> int:
        return max(
            int((wheel_half + sign * wheel_off[:, axis]).max()),
            int((belly_half + sign * belly_off[:, axis]).max()),
            0,
        )

    return reach(0, -1), reach(0, 1), reach(1, -1), reach(1, 1)


class Ace:
    """ACE for one rover, parameter set and map resolution.

    >>> ace = Ace(load_rover(), AceParams(), resolution=0.05)
    >>> result = ace.poses(grid, poses)       # (N, 3) x, y, psi
    >>> amap = ace.map(grid)                  # 8-heading map of every cell
    """

    def __init__(self, rover: Rover, params: AceParams | None = None, resolution: float = 0.05):
        self._kernel_blocks: dict[tuple[float, float], dict] = {}
        self.rover = rover
        self.params = p = params or AceParams()
        self.footprint = Footprint.build(
            rover,
            resolution,
            p.wheel_shift,
            p.heading_margin,
            p.lower_sample_cells,
            p.belly_sample_spacing,
        )

    @property
    def resolution(self) -> float:
        return self.footprint.resolution

    def filtered(self, grid: Grid, around: np.ndarray | None = None) -> FilteredMap:
        """Upper/lower heights of ``grid``; pass the result to :meth:`poses` to reuse it.

        ``around`` (N, ≥2) world positions: filter only the cells that poses at them (any
        heading) read, not the whole map. :meth:`poses` of a pose elsewhere filters the
        whole map itself, so the results never depend on ``around``, only the time."""
        if around is None or len(around) == 0:
            return FilteredMap(grid, self.footprint, self.params.noise_sigmas)
        around = np.asarray(around, dtype=np.float64)
        r, c = grid.world_to_cell(around[:, 0], around[:, 1])
        fp = self.footprint
        body = max(np.hypot(*fp.wheel_xy.T).max(), np.hypot(*fp.belly_xy.T).max())
        m = int(math.ceil(body / grid.resolution)) + 2  # any heading's wheel and belly cells
        rows, cols = grid.shape
        window = (
            int(np.clip(r.min() - m, 0, rows - 1)),
            int(np.clip(r.max() + m + 1, 1, rows)),
            int(np.clip(c.min() - m, 0, cols - 1)),
            int(np.clip(c.max() + m + 1, 1, cols)),
        )
        if window[0] >= window[1] or window[2] >= window[3]:  # every position is off the map
            return FilteredMap(grid, self.footprint, self.params.noise_sigmas)
        return FilteredMap(grid, self.footprint, self.params.noise_sigmas, window)

    # --- (a) any poses ----------------------------------------------------------------
    def poses(
        self, grid: Grid, poses: np.ndarray, filtered: FilteredMap | None = None
    ) -> AceResult:
        """ACE of an (N, 3) array of poses (x, y, psi) in the grid's world frame."""
        poses = np.asarray(poses, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] != 3:
            raise ValueError(f"poses must be an (N, 3) array of (x, y, psi), got {poses.shape}")
        fm = filtered if filtered is not None else self.filtered(grid)
        if fm.grid is not grid:
            raise ValueError("the FilteredMap was built for another grid; rebuild it")
        b = self.wheel_height_bounds(grid, poses, fm)
        return propagate_bounds(
            self.rover,
            self.params,
            self.footprint,
            b.z_lo,
            b.z_hi,
            b.belly_max,
            b.unknown,
            side_shift=(b.side_lo, b.side_hi),
            plane_tilt=(b.tilt_lo, b.tilt_hi),
        )

    def wheel_height_bounds(
        self, grid: Grid, poses: np.ndarray, filtered: FilteredMap | None = None
    ) -> WheelBounds:
        """Step 1 of ACE for (N, 3) poses: wheel-centre height bounds and the belly terrain
        (:class:`WheelBounds`)."""
        fm = filtered if filtered is not None else self.filtered(grid)
        fp = self.footprint
        poses = np.asarray(poses, dtype=np.float64)
        n = len(poses)
        h, w = grid.shape
        xy, psi = poses[:, None, :2], poses[:, 2]
        wheels = xy + rotate(fp.wheel_xy[None], psi[:, None])  # (N, 6, 2) world
        wr, wc = grid.world_to_cell(wheels[..., 0], wheels[..., 1])
        belly = xy + rotate(fp.belly_xy[None], psi[:, None])  # (N, M, 2)
        br, bc = grid.world_to_cell(belly[..., 0], belly[..., 1])
        rw, rb = fp.reach, fp.belly_half
        outside = ((wr < rw) | (wr >= h - rw) | (wc < rw) | (wc >= w - rw)).any(axis=1)
        outside |= ((br < rb) | (br >= h - rb) | (bc < rb) | (bc >= w - rb)).any(axis=1)
        g = fm.gradient
        # The plane terms: −g·(cell centre − p) + the wheel's offset on the plane (lo, hi).
        wx, wy = grid.cell_to_world(np.clip(wr, 0, h - 1), np.clip(wc, 0, w - 1))
        cell_plane = g[0] * (wx - xy[..., 0]) + g[1] * (wy - xy[..., 1])  # (N, 6)
        body_lo, body_hi = fp.wheel_plane_range(psi, g)
        side_lo, side_hi = fp.side_plane_range(psi, g)
        plane_lo = (body_lo - cell_plane - math.hypot(*g) * fp.cover).T.astype(np.float32)
        plane_hi = (body_hi - cell_plane).T.astype(np.float32)
        bx, by = grid.cell_to_world(np.clip(br, 0, h - 1), np.clip(bc, 0, w - 1))
        belly_plane = -(g[0] * (bx - xy[..., 0]) + g[1] * (by - xy[..., 1]))  # (N, M)
        tilt_lo, tilt_hi = fp.plane_tilt(psi, g)
        wr, wc = np.clip(wr, 0, h - 1), np.clip(wc, 0, w - 1)
        br, bc = np.clip(br, 0, h - 1), np.clip(bc, 0, w - 1)
        if not (fm.covers(wr, wc) and fm.covers(br, bc)):
            fm = fm.whole()  # a pose outside the window: the whole map's layers
        r0, _, c0, _ = fm.window
        wr, wc = wr - r0 + fm.pad, wc - c0 + fm.pad
        br, bc = br - r0, bc - c0
        z_lo = np.empty((6, n), np.float32)
        z_hi = np.empty((6, n), np.float32)
        width = fm.upper.shape[1]
        flat_up = fp.upper_offsets[:, 0] * width + fp.upper_offsets[:, 1]
        # Lower bound: the cells every lattice point's kernel reads, gathered once per wheel.
        flat_patch = fp.lower_patch[:, 0] * width + fp.lower_patch[:, 1]
        lattice = fp.lattice_values(g).astype(np.float32)[:, None, None]  # (S, 1, 1)
        upper, lower = fm.upper.ravel(), fm.lower.ravel()
        base = wr * width + wc  # (N, 6) flat index of each wheel's cell in the padded layers
        # Kernels depend on the heading only: a path tree's poses share many.
        headings, which = np.unique(psi, return_inverse=True)
        up_along = np.empty((len(headings), len(fp.upper_offsets)), np.float32)
        up_cross, low_values = (
            np.empty_like(up_along),
            np.empty((len(headings), len(fp.lower_offsets)), np.float32),
        )
        for i in range(0, len(headings), _POSE_CHUNK):
            part = slice(i, i + _POSE_CHUNK)
            up_along[part], up_cross[part] = fp.upper_parts(headings[part], g)
            low_values[part] = fp.lower_values(headings[part])
        # Offsets lead every gathered array, so each max / min combines whole (6, n) slabs.
        for s0 in range(0, n, _POSE_CHUNK):
            sl = slice(s0, min(s0 + _POSE_CHUNK, n))
            b = base[sl].T[None]  # (1, 6, n)
            up = upper[flat_up[:, None, None] + b]  # (K, 6, n)
            k = which[sl]
            up += up_cross[k].T[:, None, :]  # across, then along: the map front end's rounding
            up += up_along[k].T[:, None, :]
            z_hi[:, sl] = up.max(axis=0)
            cells = lower[flat_patch[:, None, None] + b]  # (|patch|, 6, n)
            lo = cells[fp.lower_patch_index]  # (K', S, 6, n)
            lo += low_values[k].T[:, None, None, :]
            rest = lo.max(axis=0)  # (S, 6, n)
            rest += lattice
            z_lo[:, sl] = rest.min(axis=0)
        z_lo += plane_lo
        z_hi += plane_hi
        belly_max = fm.belly_max[br, bc].T + belly_plane.T.astype(np.float32)
        unknown = outside | (z_hi >= BIG / 2).any(axis=0) | (z_lo <= -BIG / 2).any(axis=0)
        unknown |= (belly_max >= BIG / 2).any(axis=0)
        return WheelBounds(
            z_lo,
            z_hi,
            belly_max,
            unknown,
            side_lo.T.astype(np.float32),
            side_hi.T.astype(np.float32),
            tilt_lo.T.astype(np.float32),
            tilt_hi.T.astype(np.float32),
        )

    # --- (b) the whole 8-heading map ------------------------------------------------------
    @cached_property
    def heading_offsets(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per heading channel k, the (d_row, d_col) cell offsets of the wheels (6, 2) and of
        the belly windows (M, 2) from the pose's cell (:meth:`Footprint.cell_offsets`)."""
        fp = self.footprint
        return [
            (fp.cell_offsets(fp.wheel_xy, psi), fp.cell_offsets(fp.belly_xy, psi))
            for psi in heading_of_channel(np.arange(N_HEADINGS))
        ]

    def kernel_blocks(self, gradient) -> dict[tuple[str, int], list[SeparableBlock]]:
        """The separable blocks of the upper and lower wheel kernels of heading channels 0-3
        on the reference plane ``gradient`` (channel k + 4 shares channel k's kernel)."""
        gradient = tuple(gradient)
        cached = self._kernel_blocks.get(gradient)
        if cached is not None:
            return cached
        fp = self.footprint
        out = {}
        for k in range(4):
            psi = k * math.pi / 4
            along, cross = fp.upper_parts(psi, gradient)
            out["upper", k] = separable_blocks(fp.upper_offsets, along, cross, k)
            lower = fp.lower_values(psi)
            flat = np.where(np.isfinite(lower), np.float32(0), np.float32(-np.inf))
            out["lower", k] = separable_blocks(fp.lower_offsets, lower, flat, k)
        if len(self._kernel_blocks) >= 64:
            self._kernel_blocks.clear()
        self._kernel_blocks[gradient] = out
        return out

    def plane_terms(self, gradient, k: int):
        """The reference plane's per-window constants of heading channel k (m, float32):
        wheels' lo and hi (6, 1, 1), the sides' shift (lo, hi) (2, 1, 1), the plane's tilt
        (lo, hi) (2,) and belly rectangles' (M,); as :meth:`wheel_height_bounds` computes
        them for a pose at a cell centre."""
        fp = self.footprint
        wheel_off, belly_off = self.heading_offsets[k]
        psi = float(heading_of_channel(k))
        res = self.resolution
        cell_plane = plane_at_offsets(gradient, wheel_off, res)
        body_lo, body_hi = fp.wheel_plane_range(psi, gradient)
        lo = body_lo - cell_plane - math.hypot(*gradient) * fp.cover
        hi = body_hi - cell_plane
        belly = -plane_at_offsets(gradient, belly_off, res)
        side_lo, side_hi = fp.side_plane_range(psi, gradient)
        tilt_lo, tilt_hi = fp.plane_tilt(psi, gradient)
        shape, side = (6, 1, 1), (2, 1, 1)
        return (
            lo.astype(np.float32).reshape(shape),
            hi.astype(np.float32).reshape(shape),
            (side_lo.astype(np.float32).reshape(side), side_hi.astype(np.float32).reshape(side)),
            (tilt_lo.astype(np.float32), tilt_hi.astype(np.float32)),
            belly.astype(np.float32),
        )

    def interior(self, k: int, rows: int, cols: int) -> tuple[int, int, int, int]:
        """(r_lo, r_hi, c_lo, c_hi): the cells whose heading-k windows all lie on a map of
        ``rows × cols`` cells; every other pose at heading k fails as off-map."""
        wheel_off, belly_off = self.heading_offsets[k]
        fp = self.footprint
        top, bottom, left, right = window_margins(wheel_off, belly_off, fp.reach, fp.belly_half)
        return top, rows - bottom, left, cols - right

    def wheel_fields(self, fm: FilteredMap, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(z⁺, z⁻) (H, W): a wheel whose centre lies in cell (r, c) at heading channel k has
        its centre height within [z⁻, z⁺] (m). The per-pose front end's bounds as fields."""
        if not fm.full:
            raise ValueError("wheel_fields needs the whole map's FilteredMap (Ace.filtered(grid))")
        shape = fm.grid.shape
        blocks = self.kernel_blocks(fm.gradient)
        upper = None
        for b in blocks["upper", k % 4]:
            d = _block_dilation(fm.upper, fm.pad, shape, b)
            upper = d if upper is None else np.maximum(upper, d, out=upper)
        rest = None  # lower rest of a centre within `cover` of each cell centre
        for b in blocks["lower", k % 4]:
            d = _block_dilation(fm.lower, fm.pad, shape, b)
            rest = d if rest is None else np.maximum(rest, d, out=rest)
        # The least over the lattice, each point moved onto the plane of the wheel's cell.
        fp = self.footprint
        samples = fp.lower_samples
        pad = int(np.abs(samples).max())
        padded = np.pad(rest, pad, constant_values=-BIG)
        lattice = fp.lattice_values(fm.gradient).astype(np.float32)
        offsets = [(int(dr), int(dc)) for dr, dc in samples]
        lower = _shift_max(padded, (pad, pad), shape, offsets, lattice, combine=np.minimum)
        return upper, lower

    def map(
        self, grid: Grid, headings: range | list[int] | None = None, bounds: bool = True
    ) -> AceMap:
        """The 8-heading ACE map: every cell centre at every heading psi_k = k·45°.

        Wheel bounds are fields of separable non-flat dilations (:meth:`wheel_fields`, one
        pair per heading pair k, k + 4), read at each wheel's cell offset as shifted views;
        belly windows likewise. Poses whose windows reach off the map fail as unknown without
        being computed (as :meth:`poses` decides them). Results are (len(headings), H, W);
        with ``bounds=False`` only ``passed``, ``cost`` and ``fail_bits`` are kept (the
        dataset's labels), the other fields are empty arrays.
        """
        fm = self.filtered(grid)
        h, w = grid.shape
        ks = list(range(N_HEADINGS)) if headings is None else list(headings)
        kept = [f.name for f in fields(AceResult)]
        if not bounds:
            kept = ["passed", "cost", "fail_bits"]
        # Every pose starts as "a window leaves the map": exactly what ACE says of the poses
        # near the border, which are therefore never computed.
        fill = {"passed": False, "fail_bits": FAIL_UNKNOWN, "cost": np.inf}
        dtypes = {"passed": bool, "fail_bits": np.int16}
        out = {
            name: np.full((len(ks), h, w), fill.get(name, np.nan), dtypes.get(name, np.float32))
            for name in kept
        }
        belly_unknown = fm.belly_max >= BIG / 2
        field_cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for i, k in enumerate(ks):
            r_lo, r_hi, c_lo, c_hi = self.interior(k, h, w)
            if r_lo >= r_hi or c_lo >= c_hi:
                continue
            if k % 4 not in field_cache:
                field_cache[k % 4] = self.wheel_fields(fm, k)
            upper, lower = field_cache[k % 4]
            wheel_off, belly_off = self.heading_offsets[k]
            terms = self.plane_terms(fm.gradient, k)
            wheel_lo, wheel_hi, side_shift, plane_tilt, belly_plane = terms
            # Row blocks of ~16k cells keep the temporaries of propagate_bounds in cache.
            block = max(1, _BLOCK_CELLS // (c_hi - c_lo))
            for r0 in range(r_lo, r_hi, block):
                r1 = min(r0 + block, r_hi)
                wv = [
                    (slice(r0 + dr, r1 + dr), slice(c_lo + dc, c_hi + dc)) for dr, dc in wheel_off
                ]
                bv = [
                    (slice(r0 + dr, r1 + dr), slice(c_lo + dc, c_hi + dc)) for dr, dc in belly_off
                ]
                z_lo = np.stack([lower[v] for v in wv])
                z_hi = np.stack([upper[v] for v in wv])
                unknown = (z_hi >= BIG / 2).any(axis=0) | (z_lo <= -BIG / 2).any(axis=0)
                unknown |= np.logical_or.reduce([belly_unknown[v] for v in bv])
                z_lo += wheel_lo
                z_hi += wheel_hi
                res = propagate_bounds(
                    self.rover,
                    self.params,
                    self.footprint,
                    z_lo,
                    z_hi,
                    [fm.belly_max[v] + c for v, c in zip(bv, belly_plane, strict=True)],
                    unknown,
                    labels_only=not bounds,
                    side_shift=side_shift,
                    plane_tilt=plane_tilt,
                )
                for name, arr in out.items():
                    arr[i, r0:r1, c_lo:c_hi] = getattr(res, name)
        empty = np.empty((0,), np.float32)
        result = AceResult(**{f.name: out.get(f.name, empty) for f in fields(AceResult)})
        return AceMap(result=result, headings=tuple(ks), grid=grid)


@dataclass(frozen=True)
class AceMap:
    """The ACE map of a grid: ``result`` arrays are (len(headings), H, W)."""

    result: AceResult
    headings: tuple[int, ...]
    grid: Grid

    @property
    def passed(self) -> np.ndarray:
        return self.result.passed

    @property
    def cost(self) -> np.ndarray:
        return self.result.cost

    @property
    def fail(self) -> np.ndarray:
        """(K, H, W) bool: ACE fails — the dataset label."""
        return ~self.result.passed
