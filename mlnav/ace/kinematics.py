"""Rocker-bogie point kinematics: the exact rover state from six wheel-centre heights.

One side of the rover in its side view (docs/concepts.md, ACE). Heights are wheel *centre* heights
(terrain contact height + wheel radius), metres; angles in radians. Every function is
vectorized over leading axes. The ACE bound propagation (:mod:`mlnav.ace.ace`) and the
simulator's truth check both use these equations, so there is one place to read them.

    bogie:   kappa_b = phi_M + asin((zR - zM) / l_MR);   zB = zM + l_BM sin(kappa_b)
    rocker:  kappa_d = phi_F + asin((zB - zF) / l_FB);   zD = zF + l_DF sin(kappa_d)
    pitch (nose up > 0)   theta   = kappa_d0 - (kappa_d_left + kappa_d_right) / 2
    rocker vs body        delta_l = (kappa_d_right - kappa_d_left) / 2 = -delta_r
    bogie vs rocker       beta    = kappa_d - kappa_b - kappa_d0 + kappa_b0   (each side)
    roll (left up > 0)    phi     = asin((zD_left - zD_right) / roll_separation)
    body origin height    zO = mean(zD) - dx sin(theta) - dz cos(theta) cos(phi)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from mlnav.ace.rover import Rover


def _asin(u: np.ndarray) -> np.ndarray:
    # Clipped: a height difference beyond a link length is no configuration at all; callers
    # flag it (`link_overstretched`, ACE's FAIL_GEOMETRY) and such poses fail.
    return np.arcsin(np.clip(u, -1.0, 1.0))


def _link_height(z0: np.ndarray, z1: np.ndarray, length: float, lever: float, phi: float):
    """z0 + lever · sin(phi + asin((z1 - z0) / length)), the pivot height of a link pair.

    Expanded as sin(phi)·sqrt(1 - u²) + cos(phi)·u and with the constants folded, so it costs
    no transcendental call. math (not np) constants keep float32 inputs in float32 (NEP 50).
    """
    d = z1 - z0
    a = lever * math.sin(phi) / length
    b = lever * math.cos(phi) / length
    # Beyond the link length the square root's argument goes negative: clamp (flagged above).
    return z0 + a * np.sqrt(np.maximum(length * length - d * d, 0.0)) + b * d


def bogie_pivot_height(rover: Rover, z_mid: np.ndarray, z_rear: np.ndarray) -> np.ndarray:
    """Bogie pivot height zB from the middle and rear wheel-centre heights (m)."""
    return _link_height(z_mid, z_rear, rover.l_mr, rover.l_bm, rover.phi_m)


def bogie_angle(rover: Rover, z_mid: np.ndarray, z_rear: np.ndarray) -> np.ndarray:
    """kappa_b: angle of the bogie's M→B line above the backward horizontal (rad)."""
    return rover.phi_m + _asin((z_rear - z_mid) * (1.0 / rover.l_mr))


def rocker_angle(rover: Rover, z_front: np.ndarray, z_bogie: np.ndarray) -> np.ndarray:
    """kappa_d: angle of the rocker's F→D line above the backward horizontal (rad)."""
    return rover.phi_f + _asin((z_bogie - z_front) * (1.0 / rover.l_fb))


def diff_pivot_height(rover: Rover, z_front: np.ndarray, z_bogie: np.ndarray) -> np.ndarray:
    """Differential pivot height zD from the front wheel and bogie pivot heights (m)."""
    return _link_height(z_front, z_bogie, rover.l_fb, rover.l_df, rover.phi_f)


@lru_cache(maxsize=16)
def roll_separation(rover: Rover) -> float:
    """Lateral lever (m) that turns the left-right difference of zD into body roll.

    A roll lever equal to the differential pivots' track (2 × 0.7996 m) overestimates roll: the
    side-view zD is computed from the wheel heights as if the pivot sat in the wheels' vertical
    plane, so on a side slope zD_left - zD_right grows with the *wheel* track (≈ 2 × 1.10 m),
    and the pivot track reads 1.38× the roll. ``roll_lever: wheel_plane`` (default) uses the lateral
    position of that plane, linearised at flat ground: a uniform side slope α then reads
    roll ≈ α (tested); ``roll_lever: diff_pivot`` keeps the pivot track, the more cautious
    lever.
    """
    if rover.roll_lever == "diff_pivot":
        return rover.diff_separation
    # d zD / d(tilt of the wheel plane about the x axis) = sum_i (d zD / d z_i) · y_i.
    eps = 1e-6
    r = rover.wheel_radius
    wy = rover.wheel_xy[:3, 1]
    zf, zm, zr = r + eps * wy[0], r + eps * wy[1], r + eps * wy[2]
    zd = diff_pivot_height(rover, zf, bogie_pivot_height(rover, zm, zr))
    zd0 = diff_pivot_height(rover, r, bogie_pivot_height(rover, r, r))
    return float(2.0 * (zd - zd0) / eps)


@dataclass(frozen=True)
class RoverState:
    """Rover attitude and suspension state (radians, metres), arrays of the input batch shape."""

    pitch: np.ndarray  # nose up > 0
    roll: np.ndarray  # left side up > 0
    rocker: np.ndarray  # delta_left = -delta_right
    bogie_left: np.ndarray
    bogie_right: np.ndarray
    z_origin: np.ndarray  # body origin (ground under the middle axle) height
    z_diff: np.ndarray  # (..., 2) differential pivot heights, left and right
    link_overstretched: np.ndarray  # True where wheel heights admit no configuration

    @property
    def tilt(self) -> np.ndarray:
        """Angle between the body z axis and the vertical (rad)."""
        return np.arccos(np.clip(np.cos(self.pitch) * np.cos(self.roll), -1.0, 1.0))

    def body_point_height(self, rover: Rover, xb: float, yb: float, zb: float) -> np.ndarray:
        """World height of body-frame point (xb, yb, zb) (m)."""
        return (
            self.z_origin
            + zb * np.cos(self.pitch) * np.cos(self.roll)
            + xb * np.sin(self.pitch)
            + yb * np.sin(self.roll)
        )

    def belly_corner_heights(self, rover: Rover) -> np.ndarray:
        """(..., 4) heights of the belly-pan corners (order of ``rover.belly_corners``)."""
        return np.stack(
            [
                self.body_point_height(rover, x, y, rover.belly_height)
                for x, y in rover.belly_corners
            ],
            axis=-1,
        )


def rover_state(rover: Rover, z: np.ndarray) -> RoverState:
    """Point kinematics: the state from wheel-centre heights ``z`` (..., 6), WHEEL_NAMES order."""
    z = np.asarray(z, dtype=np.float64)
    zf, zm, zr = z[..., [0, 3]], z[..., [1, 4]], z[..., [2, 5]]  # (..., 2): left, right
    over = (np.abs(zr - zm) > rover.l_mr).any(axis=-1)
    zb = bogie_pivot_height(rover, zm, zr)
    over |= (np.abs(zb - zf) > rover.l_fb).any(axis=-1)
    kb = bogie_angle(rover, zm, zr)
    kd = rocker_angle(rover, zf, zb)
    zd = diff_pivot_height(rover, zf, zb)
    pitch = rover.kappa_d0 - kd.mean(axis=-1)
    roll = _asin((zd[..., 0] - zd[..., 1]) / roll_separation(rover))
    dx, _, dz = rover.diff_pivot
    z_origin = zd.mean(axis=-1) - dx * np.sin(pitch) - dz * np.cos(pitch) * np.cos(roll)
    bogie = kd - kb - rover.kappa_d0 + rover.kappa_b0
    return RoverState(
        pitch=pitch,
        roll=roll,
        rocker=(kd[..., 1] - kd[..., 0]) / 2.0,
        bogie_left=bogie[..., 0],
        bogie_right=bogie[..., 1],
        z_origin=z_origin,
        z_diff=zd,
        link_overstretched=over,
    )
