"""The rover's true state on the ground-truth terrain, and the safety check after a motion.

ACE bounds the state over every way the wheels *could* rest; this computes how they *do*
rest, as the independent physical truth the simulator checks against (docs/concepts.md,
"The closed loop"). A limit exceeded here is a **safety violation**, the worst outcome there
is.

The terrain is its cell-centre samples: the heightmap's samples are the terrain, nothing is
interpolated between them.

Truth model, frames and units (metres, radians):

* **Wheels** are rigid cylinders (radius R, width w) with a horizontal axle perpendicular to
  the heading. Wheel i at world position P_i (the pose ⊕ ``rover.wheel_xy[i]``) rests with
  its centre at ``z_i = max h(q) + sqrt(R² − s²)`` over the cell centres q with ``|s| ≤ R``
  and ``|t| ≤ w/2``, (s, t) = q − P_i in the heading frame (s along the heading). An unknown
  or off-map cell inside a footprint flags the pose ``off_map``.
* **Rocker-bogie** in each side's side view (x forward, z up), as two rigid triangles: the
  bogie M-B-R turns about the middle wheel until the rear wheel sits at its height, the
  rocker F-D-B about the front wheel until the bogie pivot sits at its height; the angles
  κb, κd are the M→B and F→D lines' elevations above the backward horizontal (atan2 of the
  turned triangles). This is the same model as :mod:`mlnav.ace.kinematics`, written as
  rotations of rigid triangles instead of ``φ + asin``, so the two cross-check each other.
  Pitch θ = κd0 − mean κd, rocker δ = (κd_right − κd_left)/2, bogie β = κd − κb − κd0 + κb0,
  roll φ = asin((zD_left − zD_right) / lever), tilt = acos(cos θ cos φ).
* **Belly clearance**: the lowest zpan(q) − h(q) over the cell centres q under the belly-pan
  rectangle, zpan = z_origin + c0 cos θ cos φ + xb sin θ + yb sin φ, (xb, yb) = q in the
  body frame (the belly pan's geometry: ``mlnav/ace/rover.py``).
* **Motions** are checked densely (:func:`densify_motion`): no wheel moves more than 5 cm
  between two checked poses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from mlnav.ace.rover import Rover
from mlnav.grid import Grid, rotate, wrap_angle

# Poses per vectorized batch: bounds the (poses × footprint cells) temporaries to ~30 MB.
_CHUNK = 2048

# Checked quantities in the order violations are reported.
VIOLATION_NAMES = (
    "off_map",
    "geometry",
    "pitch",
    "roll",
    "tilt",
    "rocker",
    "bogie",
    "clearance",
)


@dataclass(frozen=True)
class TruthState:
    """True state at K poses: arrays (K,) in radians and metres; ``violations`` per pose.

    ``pitch`` (nose up > 0) and ``roll`` (left side up > 0) are signed; ``rocker`` and
    ``bogie`` (worse side) are absolute angles; ``wheel_z`` (K, 6) the wheel-centre heights
    in ``WHEEL_NAMES`` order; ``z_origin`` the body origin height.
    """

    pitch: np.ndarray
    roll: np.ndarray
    tilt: np.ndarray
    rocker: np.ndarray
    bogie: np.ndarray
    clearance: np.ndarray
    off_map: np.ndarray  # a footprint cell is off the terrain or unknown
    wheel_z: np.ndarray
    z_origin: np.ndarray
    violations: list[list[str]]

    @property
    def safe(self) -> np.ndarray:
        return np.array([not v for v in self.violations], bool)


# --- rocker-bogie kinematics (side view, rigid triangles) --------------------------------


@dataclass(frozen=True)
class SideState:
    """One side's suspension from its wheel-centre heights (arrays of the input shape)."""

    kappa_b: np.ndarray  # elevation of the bogie's M→B line above the backward horizontal
    kappa_d: np.ndarray  # elevation of the rocker's F→D line above the backward horizontal
    z_bogie: np.ndarray  # bogie pivot height
    z_diff: np.ndarray  # differential (rocker) pivot height
    overstretched: np.ndarray  # a height difference exceeds its rigid link


def _turn_triangle(dz_link, link_nominal, arm_nominal):
    """Turn a rigid side-view triangle about its first vertex until the vector to its second
    vertex rises by ``dz_link``; returns the turned arm vector (x, z) to its third vertex.

    ``link_nominal``, ``arm_nominal`` are the (x, z) vectors from the first vertex to the
    second and third in the nominal (flat-ground) pose. Beyond the link length the link is
    held vertical (flagged by the caller).
    """
    lx, lz = link_nominal
    length = math.hypot(lx, lz)
    dz = np.clip(dz_link, -length, length)
    # The link keeps its horizontal direction (backward) and length.
    cx = math.copysign(1.0, lx) * np.sqrt(length * length - dz * dz)
    angle = np.arctan2(lx * dz - lz * cx, lx * cx + lz * dz)  # nominal → current link
    ax, az = arm_nominal
    c, s = np.cos(angle), np.sin(angle)
    return c * ax - s * az, s * ax + c * az


def side_state(rover: Rover, z_front, z_middle, z_rear) -> SideState:
    """Bogie and rocker of one side from its front, middle and rear wheel-centre heights (m)."""
    r = rover.wheel_radius
    bx, _, bz = rover.bogie_pivot
    dx, _, dzp = rover.diff_pivot
    xf, xm, xr = rover.x_front, rover.x_middle, rover.x_rear
    # Bogie M-B-R turns about M until R is at z_rear.
    mb_x, mb_z = _turn_triangle(z_rear - z_middle, (xr - xm, 0.0), (bx - xm, bz - r))
    z_bogie = z_middle + mb_z
    kappa_b = np.arctan2(mb_z, -mb_x)
    # Rocker F-D-B turns about F until B is at z_bogie.
    fd_x, fd_z = _turn_triangle(z_bogie - z_front, (bx - xf, bz - r), (dx - xf, dzp - r))
    z_diff = z_front + fd_z
    kappa_d = np.arctan2(fd_z, -fd_x)
    over = (np.abs(z_rear - z_middle) > xm - xr) | (
        np.abs(z_bogie - z_front) > math.hypot(bx - xf, bz - r)
    )
    return SideState(kappa_b, kappa_d, z_bogie, z_diff, over)


def nominal_angles(rover: Rover) -> tuple[float, float]:
    """(κb0, κd0): the bogie and rocker angles on flat ground (rad)."""
    r = rover.wheel_radius
    bx, _, bz = rover.bogie_pivot
    dx, _, dzp = rover.diff_pivot
    return math.atan2(bz - r, rover.x_middle - bx), math.atan2(dzp - r, rover.x_front - dx)


@lru_cache(maxsize=16)
def roll_lever(rover: Rover) -> float:
    """Lateral lever (m) turning zD_left − zD_right into roll: ``rover.roll_lever`` selects it.

    ``diff_pivot``: the pivots' track 2·y_D. ``wheel_plane``: 2 · d zD / dα at flat ground,
    with every wheel of a side raised by α·y_wheel (the wheels' plane tilted about the x axis
    by a small α), here by a central difference (error ~1e-11 m).
    """
    if rover.roll_lever == "diff_pivot":
        return 2.0 * rover.diff_pivot[1]
    r = rover.wheel_radius
    y = (rover.y_front, rover.y_middle, rover.y_rear)
    eps = 1e-5
    up = side_state(rover, *(r + eps * yi for yi in y)).z_diff
    down = side_state(rover, *(r - eps * yi for yi in y)).z_diff
    return float(2.0 * (up - down) / (2.0 * eps))


@dataclass(frozen=True)
class Attitude:
    """Body attitude and suspension from six wheel-centre heights (arrays of the batch shape)."""

    pitch: np.ndarray
    roll: np.ndarray
    rocker: np.ndarray  # signed δ_left = (κd_right − κd_left) / 2
    bogie_left: np.ndarray
    bogie_right: np.ndarray
    z_origin: np.ndarray
    z_diff: np.ndarray  # (..., 2) left, right
    geometry: np.ndarray  # wheel heights admit no configuration

    @property
    def tilt(self) -> np.ndarray:
        return np.arccos(np.clip(np.cos(self.pitch) * np.cos(self.roll), -1.0, 1.0))


def attitude(rover: Rover, wheel_z: np.ndarray) -> Attitude:
    """Point kinematics from wheel-centre heights ``wheel_z`` (..., 6), ``WHEEL_NAMES`` order."""
    z = np.asarray(wheel_z, np.float64)
    left = side_state(rover, z[..., 0], z[..., 1], z[..., 2])
    right = side_state(rover, z[..., 3], z[..., 4], z[..., 5])
    kb0, kd0 = nominal_angles(rover)
    pitch = kd0 - 0.5 * (left.kappa_d + right.kappa_d)
    roll = np.arcsin(np.clip((left.z_diff - right.z_diff) / roll_lever(rover), -1.0, 1.0))
    # The pivots' mean is the body point (xD, 0, zD): invert the body-point height formula.
    dx, _, dzp = rover.diff_pivot
    z_mean = 0.5 * (left.z_diff + right.z_diff)
    z_origin = z_mean - dx * np.sin(pitch) - dzp * np.cos(pitch) * np.cos(roll)
    return Attitude(
        pitch=pitch,
        roll=roll,
        rocker=0.5 * (right.kappa_d - left.kappa_d),
        bogie_left=left.kappa_d - left.kappa_b - kd0 + kb0,
        bogie_right=right.kappa_d - right.kappa_b - kd0 + kb0,
        z_origin=z_origin,
        z_diff=np.stack([left.z_diff, right.z_diff], axis=-1),
        geometry=left.overstretched | right.overstretched,
    )


# --- swept motion ---------------------------------------------------------------------------


def densify_motion(
    poses: np.ndarray,
    max_step_m: float = 0.05,
    max_step_rad: float = math.radians(2.0),
    reach_m: float = 1.6,
) -> np.ndarray:
    """Poses (M, 3) along the motion ``poses`` (K, 3), consecutive ones no further apart than
    ``max_step_m`` for every body point within ``reach_m`` of the origin, and ``max_step_rad``
    in heading. Position is interpolated linearly, heading along the shorter way round; the
    given poses are kept (headings unwrapped: continuous, equal to the given ones mod 2π).

    A body point at distance ρ moves at most |Δp| + ρ·|Δψ| between two poses, so each
    segment is split into ``ceil(max((|Δp| + reach·|Δψ|) / max_step_m, |Δψ| / max_step_rad))``
    steps (Perseverance's farthest wheel is 1.59 m out: a turn in place steps ≤ 1.8°).
    """
    poses = np.atleast_2d(np.asarray(poses, np.float64))
    if len(poses) < 2:
        return poses.copy()
    d_xy = np.diff(poses[:, :2], axis=0)
    d_psi = wrap_angle(np.diff(poses[:, 2]))
    dist = np.hypot(d_xy[:, 0], d_xy[:, 1]) + reach_m * np.abs(d_psi)
    n = np.maximum(np.ceil(dist / max_step_m), np.ceil(np.abs(d_psi) / max_step_rad))
    n = np.maximum(n, 1).astype(np.int64)
    psi = poses[0, 2] + np.concatenate([[0.0], np.cumsum(d_psi)])  # unwrapped
    seg = np.repeat(np.arange(len(n)), n)
    frac = (np.arange(len(seg)) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
    out = np.empty((len(seg) + 1, 3))
    out[:-1, :2] = poses[seg, :2] + frac[:, None] * d_xy[seg]
    out[:-1, 2] = psi[seg] + frac * d_psi[seg]
    out[-1] = poses[-1, 0], poses[-1, 1], psi[-1]
    return out


# --- the checker ----------------------------------------------------------------------------


def _disk_offsets(radius_m: float, resolution: float) -> np.ndarray:
    """(N, 2) cell offsets (dr, dc) that can hold a cell centre within ``radius_m`` of a point
    in the centre cell (the point lies at most res/√2 from that cell's centre)."""
    n = int(math.ceil(radius_m / resolution)) + 1
    dr, dc = np.mgrid[-n : n + 1, -n : n + 1]
    keep = np.hypot(dr, dc) * resolution <= radius_m + resolution * math.sqrt(0.5) + 1e-9
    return np.stack([dr[keep], dc[keep]], axis=1)


class TruthChecker:
    """The true rover state on a ground-truth terrain grid, vectorized over poses."""

    def __init__(self, truth: Grid, rover: Rover):
        self.truth = truth
        self.rover = rover
        self._height = np.asarray(truth.height, np.float64)
        res = truth.resolution
        r, hw = rover.wheel_radius, rover.wheel_width / 2
        self._wheel_offsets = _disk_offsets(math.hypot(r, hw), res)
        x0, x1 = rover.belly_x_range
        self._belly_centre = np.array([(x0 + x1) / 2, 0.0])
        self._belly_offsets = _disk_offsets(math.hypot((x1 - x0) / 2, rover.belly_half_width), res)
        corners = np.vstack([rover.wheel_xy, rover.belly_corners])
        self.reach_m = float(np.hypot(corners[:, 0], corners[:, 1]).max())

    def _cells(self, centre: np.ndarray, psi: np.ndarray, offsets: np.ndarray):
        """Cells around world points ``centre`` (K, M, 2) at headings ``psi`` (K,): their
        heading-frame offsets s, t from the point and heights, (K, M, N); NaN off the map."""
        g = self.truth
        r0, c0 = g.world_to_cell(centre[..., 0], centre[..., 1])
        rr = r0[..., None] + offsets[:, 0]
        cc = c0[..., None] + offsets[:, 1]
        qx, qy = g.cell_to_world(rr, cc)
        dx, dy = qx - centre[..., 0:1], qy - centre[..., 1:2]
        cos, sin = np.cos(psi)[:, None, None], np.sin(psi)[:, None, None]
        s = cos * dx + sin * dy
        t = -sin * dx + cos * dy
        rows, cols = g.shape
        inside = (rr >= 0) & (rr < rows) & (cc >= 0) & (cc < cols)
        h = self._height[np.clip(rr, 0, rows - 1), np.clip(cc, 0, cols - 1)]
        return s, t, np.where(inside, h, np.nan)

    def _chunk(self, poses: np.ndarray) -> dict[str, np.ndarray]:
        rover = self.rover
        psi = poses[:, 2]
        xy = poses[:, None, :2]
        # Wheels: the highest rest of the cylinder over its footprint's cell centres.
        R, hw = rover.wheel_radius, rover.wheel_width / 2
        wheels = xy + rotate(rover.wheel_xy[None], psi[:, None])  # (K, 6, 2)
        s, t, h = self._cells(wheels, psi, self._wheel_offsets)
        under = (np.abs(s) <= R) & (np.abs(t) <= hw)
        rest = h + np.sqrt(np.maximum(R * R - s * s, 0.0))
        off = (under & np.isnan(h)).any(axis=(1, 2))
        wheel_z = np.where(under & ~np.isnan(h), rest, -np.inf).max(axis=-1)
        att = attitude(rover, np.where(off[:, None], R, wheel_z))  # flagged; keeps maths finite
        # Belly: the pan's height over each cell centre under it, minus the terrain there.
        centre = xy + rotate(self._belly_centre[None], psi[:, None])  # (K, 1, 2)
        s, t, h = self._cells(centre, psi, self._belly_offsets)
        xb, yb = s + self._belly_centre[0], t
        x0, x1 = rover.belly_x_range
        under = (xb >= x0) & (xb <= x1) & (np.abs(yb) <= rover.belly_half_width)
        off |= (under & np.isnan(h)).any(axis=(1, 2))
        th, ph = att.pitch[:, None, None], att.roll[:, None, None]
        pan = (
            att.z_origin[:, None, None]
            + rover.belly_height * np.cos(th) * np.cos(ph)
            + xb * np.sin(th)
            + yb * np.sin(ph)
        )
        clearance = np.where(under & ~np.isnan(h), pan - h, np.inf).min(axis=(1, 2))
        return {
            "pitch": att.pitch,
            "roll": att.roll,
            "tilt": att.tilt,
            "rocker": np.abs(att.rocker),
            "bogie": np.maximum(np.abs(att.bogie_left), np.abs(att.bogie_right)),
            "clearance": clearance,
            "off_map": off,
            "geometry": att.geometry,
            "wheel_z": np.where(off[:, None], np.nan, wheel_z),
            "z_origin": att.z_origin,
        }

    def state(self, poses: np.ndarray) -> TruthState:
        """True state at (K, 3) world poses (x, y, psi)."""
        poses = np.atleast_2d(np.asarray(poses, np.float64))
        parts = [self._chunk(poses[i : i + _CHUNK]) for i in range(0, len(poses), _CHUNK)]
        if not parts:
            parts = [self._chunk(np.zeros((0, 3)))]
        v = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        lim = self.rover.limits
        failed = {
            "off_map": v["off_map"],
            "geometry": v["geometry"],
            # ``not <=`` so that NaN counts as a violation
            "pitch": ~(np.abs(v["pitch"]) <= lim.pitch),
            "roll": ~(np.abs(v["roll"]) <= lim.roll),
            "tilt": ~(v["tilt"] <= lim.tilt),
            "rocker": ~(v["rocker"] <= lim.rocker),
            "bogie": ~(v["bogie"] <= lim.bogie),
            "clearance": ~(v["clearance"] >= lim.min_clearance),
        }
        violations: list[list[str]] = [[] for _ in range(len(poses))]
        for name in VIOLATION_NAMES:
            for i in np.flatnonzero(failed[name]):
                violations[i].append(name)
        return TruthState(
            pitch=v["pitch"],
            roll=v["roll"],
            tilt=v["tilt"],
            rocker=v["rocker"],
            bogie=v["bogie"],
            clearance=v["clearance"],
            off_map=v["off_map"],
            wheel_z=v["wheel_z"],
            z_origin=v["z_origin"],
            violations=violations,
        )

    def check_motion(self, motion: np.ndarray) -> TruthState:
        """True state along a motion (K, 3), swept densely (:func:`densify_motion`)."""
        return self.state(densify_motion(motion, reach_m=self.reach_m))
