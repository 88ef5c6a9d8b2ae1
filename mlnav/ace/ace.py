"""ACE — Approximate Clearance Evaluation (Otsu et al., JFR 2020), vectorized.

For a pose (x, y, psi) ACE bounds the rover's state over every way its wheels could rest
inside their footprint boxes, without a settling solver, and passes the pose iff every bound
is inside its limit (SPEC §4). Three steps:

1. **Footprints → wheel height bounds.** Each wheel's footprint is a square window of
   ``(2h+1)²`` cells around the cell that contains its nominal contact point; the window is
   large enough to hold a disk of the wheel's footprint radius (contact patch at any heading
   + a margin for suspension motion and map error) wherever the point lies inside its cell.
   The terrain min/max in it, plus the wheel radius, bound the wheel-centre height. The belly
   pan is covered the same way by a grid of small disks. Unknown (NaN) or off-map cells in
   any window fail the pose: no hole filling, unknown may hide a rock.
2. **Interval propagation** through the rocker-bogie kinematics in closed form
   (:func:`propagate_bounds`). Each state quantity is monotone in each wheel height over the
   mechanical range, so its bound is attained at a known corner of the 2⁶ wheel-height box:
   e.g. pitch⁺ takes front-wheel⁺, middle⁻, rear⁻ on both sides.
3. Belly clearance lower bound and pass/fail against :class:`~mlnav.ace.rover.Limits`; a
   passing pose gets a finite cost from how close its bounds are to the limits.

Two front ends share steps 2–3 exactly:

- :meth:`Ace.poses` — any (N, 3) array of poses on a grid (the planner's path checks);
- :meth:`Ace.map` — the whole 8-heading ACE map of a grid, every cell centre at every
  ψ_k = k·45°, from sliding-window min/max filters and shifted array views (no loop over
  cells or poses). It equals :meth:`Ace.poses` at those poses (up to float32 rounding).

:mod:`mlnav.ace.reference` is a plainly written one-pose-at-a-time version used by tests.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from functools import cached_property
from typing import Any, NamedTuple

import cv2
import numpy as np

from mlnav.ace.kinematics import (
    bogie_angle,
    bogie_pivot_height,
    diff_pivot_height,
    rocker_angle,
    roll_separation,
)
from mlnav.ace.rover import Limits, Rover
from mlnav.config import as_dict, check_keys
from mlnav.grid import CEILING_LAYER, N_HEADINGS, Grid, heading_of_channel, rotate

# Bits of AceResult.fail_bits: which check failed (several may be set).
FAIL_UNKNOWN = 1 << 0  # an unknown or off-map cell inside a wheel or belly window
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

# A radius of exactly h cells needs h, not h + 1, despite float noise in radius / resolution.
# (The cell lookup's own 1e-9-cell nudge can move a window by one cell only for points within
# ~5e-11 m of a cell edge: physically nothing.)
_CEIL_SLACK = 1e-9
# Stand-in height for "no known cell" in min filters (m): any real terrain is far below.
_NO_HEIGHT = np.float32(1e6)
_BLOCK_CELLS = 16384


@dataclass(frozen=True)
class AceParams:
    """ACE footprint and cost parameters (``conf/ace/default.yaml``), metres."""

    wheel_contact_length: float = 0.25
    wheel_margin: float = 0.04
    belly_sample_spacing: float = 0.35
    belly_margin: float = 0.02
    occluded_hole_depth: float = 0.10
    occluded_bridge_cells: float = 2.0
    w_roll: float = 1.0
    w_pitch: float = 1.0
    w_tilt: float = 1.0
    w_rocker: float = 0.5
    w_bogie: float = 0.5
    w_clearance: float = 1.0

    @staticmethod
    def from_config(cfg: Mapping[str, Any] | None) -> AceParams:
        if cfg is None:
            return AceParams()
        cfg = as_dict(cfg, "ace")
        weights = as_dict(cfg.pop("cost_weights", {}) or {}, "ace.cost_weights")
        names = [f.name for f in fields(AceParams)]
        check_keys(cfg, [n for n in names if not n.startswith("w_")] + ["cost_weights"], "ace")
        check_keys(weights, [n[2:] for n in names if n.startswith("w_")], "ace.cost_weights")
        kw = {k: float(v) for k, v in cfg.items() if k != "_target_"}
        kw.update({f"w_{k}": float(v) for k, v in weights.items()})
        for k in ("wheel_contact_length", "belly_sample_spacing"):
            if k in kw and kw[k] <= 0:
                raise ValueError(f"ace config: {k} must be positive, got {kw[k]}")
        for k in ("wheel_margin", "belly_margin", "occluded_hole_depth", "occluded_bridge_cells"):
            if k in kw and kw[k] < 0:
                raise ValueError(f"ace config: {k} must be >= 0, got {kw[k]}")
        return AceParams(**kw)


def window_half_cells(radius: float, resolution: float) -> int:
    """Half-size h (cells) of a square window that holds a disk of ``radius`` metres.

    The window is centred on the cell containing the disk's centre. Per axis the disk spans
    [p - R, p + R], whose cells run from floor((p - R)/res) >= floor(p/res) - ceil(R/res) to
    floor((p + R)/res) <= floor(p/res) + ceil(R/res): so h = ceil(R/res) always suffices.
    """
    return int(math.ceil(radius / resolution - _CEIL_SLACK))


@dataclass(frozen=True)
class Footprint:
    """Where ACE looks on the map: body-frame window centres and their half-sizes (cells).

    The belly pan is split into ``belly_nx × belly_ny`` equal rectangles (index
    ``ix * belly_ny + iy``); disk j, centred on rectangle j, covers it. Clearance is bounded
    per rectangle: the pan's lowest point over rectangle j minus the terrain max in window j.
    """

    wheel_xy: np.ndarray  # (6, 2) body-frame nominal contact points
    wheel_radius: float  # footprint disk radius (m)
    wheel_half: int  # window half-size (cells)
    belly_xy: np.ndarray  # (M, 2) body-frame centres of the belly rectangles / disks
    belly_edges_x: np.ndarray  # (nx + 1,) body-frame x of the rectangles' edges
    belly_edges_y: np.ndarray  # (ny + 1,)
    belly_radius: float
    belly_half: int
    resolution: float

    @property
    def belly_nx(self) -> int:
        return len(self.belly_edges_x) - 1

    @property
    def belly_ny(self) -> int:
        return len(self.belly_edges_y) - 1

    @staticmethod
    def build(rover: Rover, params: AceParams, resolution: float) -> Footprint:
        # Contact patch: wheel_width × contact_length, at any heading → its circumscribed disk.
        wheel_r = math.hypot(rover.wheel_width / 2, params.wheel_contact_length / 2)
        wheel_r += params.wheel_margin
        # Belly: nx × ny equal rectangles no longer than the spacing; a disk through a
        # rectangle's corners covers it.
        x0, x1 = rover.belly_x_range
        hw = rover.belly_half_width
        nx = max(1, math.ceil((x1 - x0) / params.belly_sample_spacing - _CEIL_SLACK))
        ny = max(1, math.ceil(2 * hw / params.belly_sample_spacing - _CEIL_SLACK))
        ex = np.linspace(x0, x1, nx + 1)
        ey = np.linspace(-hw, hw, ny + 1)
        xs, ys = (ex[:-1] + ex[1:]) / 2, (ey[:-1] + ey[1:]) / 2
        belly_xy = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
        belly_r = math.hypot((x1 - x0) / nx / 2, hw / ny) + params.belly_margin
        return Footprint(
            wheel_xy=rover.wheel_xy,
            wheel_radius=wheel_r,
            wheel_half=window_half_cells(wheel_r, resolution),
            belly_xy=belly_xy,
            belly_edges_x=ex,
            belly_edges_y=ey,
            belly_radius=belly_r,
            belly_half=window_half_cells(belly_r, resolution),
            resolution=resolution,
        )

    def cell_offsets(self, points_xy: np.ndarray, psi: float) -> np.ndarray:
        """(K, 2) integer (dr, dc) of body points from a pose at the centre of cell (0, 0).

        Computed exactly as :func:`ace_poses` computes cells, so the map and the per-pose
        front ends look at the same cells.
        """
        grid = Grid(np.zeros((1, 1), np.float32), self.resolution)
        cx, cy = grid.cell_to_world(0, 0)
        w = np.array([cx, cy]) + rotate(points_xy, psi)
        r, c = grid.world_to_cell(w[:, 0], w[:, 1])
        return np.stack([r, c], axis=-1)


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


def disk_offsets(radius_cells: int) -> np.ndarray:
    """(K, 2) integer (dr, dc) with dr² + dc² ≤ radius², centre included."""
    r = np.arange(-radius_cells, radius_cells + 1)
    dr, dc = np.meshgrid(r, r, indexing="ij")
    keep = dr**2 + dc**2 <= radius_cells**2
    return np.stack([dr[keep], dc[keep]], axis=1)


def bridge_sags(
    max_cells: float, resolution: float, wheel_radius: float, wheel_width: float
) -> list[tuple[int, float]]:
    """(radius in cells, sag in m) of the wheel-bridging rule for occluded cells.

    A wheel is a cylinder (radius R, width W). Where the wheel's lowest point lies over an
    occluded cell that has a seen cell within ρ cells, that seen point lies under the cylinder
    at most d = ρ·res + res/√2 from the lowest point (the lowest point can be anywhere in its
    cell), so when d ≤ W/2 the cylinder rests no lower than that seen height minus the sag
    R − √(R² − d²): a 1-cell gap sags 1.4 cm, a 2-cell gap 3.8 cm at 0.05 m. Radii whose d
    exceeds W/2 are left to the hole-depth assumption.
    """
    out = []
    for rho in range(1, int(max_cells) + 1):
        d = rho * resolution + resolution / math.sqrt(2.0)
        if d > wheel_width / 2 or d >= wheel_radius:
            break
        out.append((rho, wheel_radius - math.sqrt(wheel_radius**2 - d**2)))
    return out


class FilteredMap:
    """A grid's sliding-window min/max filters, computed once and shared by many ACE calls.

    Layers (H, W): ``wheel_min``/``wheel_max`` terrain min/max in the wheel window centred on
    each cell, ``belly_max`` the max in the belly-disk window; ``wheel_unknown`` and
    ``belly_unknown`` are 1 where the window touches a cell ACE cannot bound.

    Unknown cells. A cell with a ``ceiling`` layer value (occluded: the camera's sight line
    passed over it, so the terrain there is no higher than the ceiling, see
    :mod:`mlnav.perception`) enters the max filters at its ceiling. For the wheel min, an
    occluded cell within a few cells of seen terrain is *bridged* (:func:`bridge_sags`: the
    wheel cannot sink into a gap narrower than itself by more than its sag, a rigorous bound);
    any other occluded cell is taken as at most ``occluded_hole_depth`` below the lowest known
    cell of the window (an unseen hole deeper than that is assumed absent: documented, and
    checked on the true terrain by the simulator). Any other unknown or off-map cell fails the
    pose, as does a wheel window with no known cell at all.
    """

    def __init__(
        self,
        grid: Grid,
        footprint: Footprint,
        occluded_hole_depth: float = 0.10,
        bridges: Sequence[tuple[int, float]] = (),
    ):
        if not math.isclose(grid.resolution, footprint.resolution, rel_tol=1e-9):
            raise ValueError(
                f"grid resolution {grid.resolution} m differs from the footprint's "
                f"{footprint.resolution} m; build the Footprint for this grid's resolution"
            )
        self.grid = grid
        self.footprint = footprint
        height = grid.height
        known = np.isfinite(height)
        ceiling = grid.layers.get(CEILING_LAYER)
        occluded = ~known & np.isfinite(ceiling) if ceiling is not None else np.zeros_like(known)
        hard_unknown = (~known & ~occluded).astype(np.uint8)
        upper = np.where(
            known, height, np.where(occluded, ceiling, 0.0) if ceiling is not None else 0.0
        )
        upper = upper.astype(np.float32)
        lower = np.where(known, height, _NO_HEIGHT).astype(np.float32)
        kw = np.ones((2 * footprint.wheel_half + 1,) * 2, np.uint8)
        kb = np.ones((2 * footprint.belly_half + 1,) * 2, np.uint8)
        # Off-map cells count as unknown: constant border 1 on the unknown masks. The height
        # filters' border value never matters, because those windows are flagged unknown.
        rep, one = cv2.BORDER_REPLICATE, cv2.BORDER_CONSTANT
        wheel_min_known = cv2.erode(lower, kw, borderType=rep)
        no_known = wheel_min_known >= _NO_HEIGHT / 2
        wheel_min = wheel_min_known
        if occluded.any():
            bridged = np.full(height.shape, -np.inf, np.float32)  # best lower bound per cell
            for rho, sag in bridges:
                kern = np.zeros((2 * rho + 1,) * 2, np.uint8)
                off = disk_offsets(rho) + rho
                kern[off[:, 0], off[:, 1]] = 1
                near = cv2.erode(lower, kern, borderType=one, borderValue=float(_NO_HEIGHT))
                ok = occluded & (near < _NO_HEIGHT / 2)
                bridged = np.where(ok, np.maximum(bridged, near - np.float32(sag)), bridged)
            is_bridged = np.isfinite(bridged)
            far = occluded & ~is_bridged
            with_bridged = np.where(is_bridged, bridged, lower).astype(np.float32)
            wheel_min = cv2.erode(with_bridged, kw, borderType=rep)
            if far.any():
                hole = np.float32(occluded_hole_depth) * cv2.dilate(
                    far.astype(np.float32), kw, borderType=one, borderValue=0
                )
                wheel_min = np.minimum(wheel_min, wheel_min_known - hole)
        self.wheel_min = np.where(no_known, 0.0, wheel_min).astype(np.float32)
        self.wheel_max = cv2.dilate(upper, kw, borderType=rep)
        self.belly_max = cv2.dilate(upper, kb, borderType=rep)
        self.wheel_unknown = cv2.dilate(hard_unknown, kw, borderType=one, borderValue=1)
        self.wheel_unknown |= no_known.astype(np.uint8)
        self.belly_unknown = cv2.dilate(hard_unknown, kb, borderType=one, borderValue=1)

    def lookup(self, layer: np.ndarray, r: np.ndarray, c: np.ndarray, fill: float) -> np.ndarray:
        """``layer[r, c]`` with ``fill`` for off-map indices."""
        h, w = layer.shape
        inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
        out = layer[np.clip(r, 0, h - 1), np.clip(c, 0, w - 1)]
        return np.where(inside, out, np.asarray(fill, dtype=layer.dtype))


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
) -> AceResult:
    """Closed-form ACE bounds from wheel-centre height intervals.

    Args:
        footprint: gives the belly rectangles (``belly_edges_x``/``_y``).
        z_lo, z_hi: (6, ...) lower/upper wheel-centre heights (terrain + wheel radius), m,
            in ``WHEEL_NAMES`` order.
        belly_terrain_max: (M, ...) highest terrain in each belly window, m
            (``footprint.belly_xy`` order).
        unknown: (...) bool, a window touched a cell ACE cannot bound.
        labels_only: skip what only the reported bounds need (their NaN mask where unknown,
            the wheel drop unless it is a limit): for :meth:`Ace.map` with ``bounds=False``.
    """
    lim = rover.limits
    # (2, 3, ...) views: side (left, right) × wheel (front, middle, rear), WHEEL_NAMES order.
    zl = np.asarray(z_lo).reshape(2, 3, *np.shape(z_lo)[1:])
    zh = np.asarray(z_hi).reshape(2, 3, *np.shape(z_hi)[1:])
    att = _attitude_bounds(rover, zl, zh)
    clearance = _belly_clearance(rover, footprint, belly_terrain_max, att)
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


def _attitude_bounds(rover: Rover, zl: np.ndarray, zh: np.ndarray) -> _Attitude:
    """Attitude and suspension bounds from (2, 3, ...) lower/upper wheel-centre heights (side
    × front, middle, rear): each angle is monotone in each wheel height, so its bounds are
    the angle at the interval ends that push it each way."""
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
    # beta = kappa_d - kappa_b + const falls with zF, rises with zM, falls with zR
    # (d beta/d zR ≈ 0.26 - 0.93 rad/m < 0 over the mechanical range; tests check the corners).
    beta_hi = rocker_angle(rover, f_lo, bogie_pivot_height(rover, m_hi, r_lo)) - bogie_angle(
        rover, m_hi, r_lo
    )
    beta_lo = rocker_angle(rover, f_hi, bogie_pivot_height(rover, m_lo, r_hi)) - bogie_angle(
        rover, m_lo, r_hi
    )
    bogie = np.maximum(beta_hi - (kd0 - kb0), (kd0 - kb0) - beta_lo).max(axis=0)
    geometry = (np.maximum(r_hi - m_lo, m_hi - r_lo) > rover.l_mr).any(axis=0)
    geometry |= (np.maximum(zb_hi - f_lo, f_hi - zb_lo) > rover.l_fb).any(axis=0)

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
    rover: Rover, footprint: Footprint, belly_terrain_max: np.ndarray, att: _Attitude
) -> np.ndarray:
    """Lower bound (m) of the belly pan's height above the highest terrain under it."""
    # Belly point (xb, yb) height: mean(zD) + (xb - dx) sin(theta) + (c0 - dz) cos(theta)
    # cos(phi) + yb sin(phi) (SPEC §4); each term bounded below on its own interval. The pan
    # is a plane, so over a rectangle its lowest point is at a corner: the x and y terms are
    # bilinear in (edge, sine) and bounded at the ends of both.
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


class Ace:
    """ACE for one rover, parameter set and map resolution.

    >>> ace = Ace(load_rover(), AceParams(), resolution=0.05)
    >>> result = ace.poses(grid, poses)       # (N, 3) x, y, psi
    >>> amap = ace.map(grid)                  # 8-heading map of every cell
    """

    def __init__(self, rover: Rover, params: AceParams | None = None, resolution: float = 0.05):
        self.rover = rover
        self.params = params or AceParams()
        self.footprint = Footprint.build(rover, self.params, resolution)
        self.bridges = bridge_sags(
            self.params.occluded_bridge_cells, resolution, rover.wheel_radius, rover.wheel_width
        )

    @property
    def resolution(self) -> float:
        return self.footprint.resolution

    def filtered(self, grid: Grid) -> FilteredMap:
        """Min/max filters of ``grid``; pass the result to :meth:`poses` to reuse it."""
        return FilteredMap(grid, self.footprint, self.params.occluded_hole_depth, self.bridges)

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
        z_lo, z_hi, belly_max, unknown = self.wheel_height_bounds(grid, poses, fm)
        return propagate_bounds(
            self.rover, self.params, self.footprint, z_lo, z_hi, belly_max, unknown
        )

    def wheel_height_bounds(
        self, grid: Grid, poses: np.ndarray, filtered: FilteredMap | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Step 1 of ACE for (N, 3) poses: wheel-centre height bounds and the belly terrain.

        Returns ``z_lo, z_hi`` (6, N) wheel-centre heights (m, ``WHEEL_NAMES`` order),
        ``belly_max`` (M, N) highest terrain in each belly window, ``unknown`` (N,) bool.
        """
        fm = filtered if filtered is not None else self.filtered(grid)
        fp = self.footprint
        poses = np.asarray(poses, dtype=np.float64)
        xy, psi = poses[:, None, :2], poses[:, 2:3]
        wheels = xy + rotate(fp.wheel_xy[None], psi)  # (N, 6, 2) world
        wr, wc = grid.world_to_cell(wheels[..., 0], wheels[..., 1])
        rad = np.float32(self.rover.wheel_radius)
        z_lo = (fm.lookup(fm.wheel_min, wr, wc, 0.0) + rad).T
        z_hi = (fm.lookup(fm.wheel_max, wr, wc, 0.0) + rad).T
        unknown = fm.lookup(fm.wheel_unknown, wr, wc, 1).any(axis=1)
        belly = xy + rotate(fp.belly_xy[None], psi)  # (N, M, 2)
        br, bc = grid.world_to_cell(belly[..., 0], belly[..., 1])
        belly_max = fm.lookup(fm.belly_max, br, bc, 0.0).T
        unknown |= fm.lookup(fm.belly_unknown, br, bc, 1).any(axis=1)
        return z_lo, z_hi, belly_max, unknown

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

    def interior(self, k: int, rows: int, cols: int) -> tuple[int, int, int, int]:
        """(r_lo, r_hi, c_lo, c_hi): the cells whose heading-k windows all lie on a map of
        ``rows × cols`` cells; every other pose at heading k fails as off-map."""
        wheel_off, belly_off = self.heading_offsets[k]
        fp = self.footprint
        top, bottom, left, right = window_margins(
            wheel_off, belly_off, fp.wheel_half, fp.belly_half
        )
        return top, rows - bottom, left, cols - right

    def map(
        self, grid: Grid, headings: range | list[int] | None = None, bounds: bool = True
    ) -> AceMap:
        """The 8-heading ACE map: every cell centre at every heading psi_k = k·45°.

        Wheel and belly windows are shifted views of the filtered maps (one slice per window
        and heading); the belly's unknown flag is one dilation per heading with a sparse
        kernel of the belly-window offsets. Poses whose windows reach off the map fail as
        unknown without being computed (as :meth:`poses` would decide them). Results are
        (len(headings), H, W); with
        ``bounds=False`` only ``passed``, ``cost`` and ``fail_bits`` are kept (the dataset's
        labels), the other fields are empty arrays.
        """
        fm = self.filtered(grid)
        h, w = grid.shape
        ks = list(range(N_HEADINGS)) if headings is None else list(headings)
        rad = np.float32(self.rover.wheel_radius)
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
        wunk = fm.wheel_unknown.view(bool)  # 0/1 uint8 → bool without a copy
        for i, k in enumerate(ks):
            wheel_off, belly_off = self.heading_offsets[k]
            r_lo, r_hi, c_lo, c_hi = self.interior(k, h, w)
            if r_lo >= r_hi or c_lo >= c_hi:
                continue
            kernel, anchor = _sparse_kernel(belly_off)
            belly_unk = cv2.dilate(
                fm.belly_unknown,
                kernel,
                anchor=anchor,
                borderType=cv2.BORDER_CONSTANT,
                borderValue=1,
            ).view(bool)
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
                z_lo = np.stack([fm.wheel_min[v] for v in wv]) + rad
                z_hi = np.stack([fm.wheel_max[v] for v in wv]) + rad
                unknown = belly_unk[r0:r1, c_lo:c_hi] | np.logical_or.reduce([wunk[v] for v in wv])
                res = propagate_bounds(
                    self.rover,
                    self.params,
                    self.footprint,
                    z_lo,
                    z_hi,
                    [fm.belly_max[v] for v in bv],
                    unknown,
                    labels_only=not bounds,
                )
                for name, arr in out.items():
                    arr[i, r0:r1, c_lo:c_hi] = getattr(res, name)
        empty = np.empty((0,), np.float32)
        result = AceResult(**{f.name: out.get(f.name, empty) for f in fields(AceResult)})
        return AceMap(result=result, headings=tuple(ks), grid=grid)


def _sparse_kernel(offsets: np.ndarray) -> tuple[np.ndarray, tuple[int, int]]:
    """A dilation kernel whose ones sit at the (dr, dc) ``offsets`` around its anchor.

    cv2.dilate computes dst[y, x] = max over ones (i, j) of src[y + i - ay, x + j - ax], so a
    one at (ay + dr, ax + dc) reads the cell (dr, dc) away from each output cell.
    """
    p = int(np.abs(offsets).max())
    kernel = np.zeros((2 * p + 1, 2 * p + 1), np.uint8)
    kernel[offsets[:, 0] + p, offsets[:, 1] + p] = 1
    return kernel, (p, p)  # cv2 anchors are (x, y); the kernel is square and centred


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
