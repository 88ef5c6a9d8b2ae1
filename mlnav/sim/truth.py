"""The rover's true state on the ground-truth terrain, and the safety check after a motion.

Where ACE bounds the state over every way the wheels *could* rest inside their windows, this
computes how they *do* rest: each wheel sits on the highest terrain inside its contact patch
(width × contact length, oriented with the heading), the point kinematics
(:func:`mlnav.ace.kinematics.rover_state`) gives the attitude and suspension angles, and the
belly clearance is the lowest belly-pan point minus the highest terrain under the pan. A
limit exceeded here is a **safety violation** (SPEC §8): the worst outcome there is.

The contact patch lies inside ACE's wheel window and the pan inside its belly windows, so on
the same map ACE passing implies this check passing (tested); violations can only come from
the rover's map differing from the truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mlnav.ace.ace import AceParams
from mlnav.ace.kinematics import rover_state
from mlnav.ace.rover import Rover
from mlnav.grid import Grid, rotate


@dataclass(frozen=True)
class TruthState:
    """True state at K poses (arrays (K,)): radians and metres; ``violations`` per pose."""

    pitch: np.ndarray
    roll: np.ndarray
    tilt: np.ndarray
    rocker: np.ndarray
    bogie: np.ndarray  # max |bogie| of both sides
    clearance: np.ndarray
    off_map: np.ndarray  # a footprint point left the terrain or hit an unknown cell
    violations: list[list[str]]

    @property
    def safe(self) -> np.ndarray:
        return np.array([not v for v in self.violations], bool)


def _patch_points(half_x: float, half_y: float, spacing: float) -> np.ndarray:
    """Body-frame sample points (N, 2) covering the rectangle [-hx, hx] × [-hy, hy]."""
    nx = max(2, int(np.ceil(2 * half_x / spacing)) + 1)
    ny = max(2, int(np.ceil(2 * half_y / spacing)) + 1)
    xs, ys = np.linspace(-half_x, half_x, nx), np.linspace(-half_y, half_y, ny)
    return np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)


class TruthChecker:
    """Evaluates the true rover state on a ground-truth terrain grid (vectorized over poses)."""

    def __init__(self, truth: Grid, rover: Rover, params: AceParams | None = None):
        params = params or AceParams()
        self.truth = truth
        self.rover = rover
        spacing = truth.resolution / 2  # every cell the patch overlaps gets a sample
        patch = _patch_points(params.wheel_contact_length / 2, rover.wheel_width / 2, spacing)
        # (6, N, 2): sample points of every wheel's contact patch in the body frame
        self._wheel_pts = rover.wheel_xy[:, None, :] + patch[None]
        x0, x1 = rover.belly_x_range
        belly = _patch_points((x1 - x0) / 2, rover.belly_half_width, spacing)
        self._belly_pts = belly + np.array([(x0 + x1) / 2, 0.0])

    def _ground(self, poses: np.ndarray, pts: np.ndarray) -> np.ndarray:
        """Terrain height under the body points ``pts`` (..., 2) at each pose: (K, ...), NaN
        off the map or unknown."""
        world = poses[:, None, :2] + rotate(pts.reshape(-1, 2)[None], poses[:, 2:3])
        z = self.truth.height_at(world[..., 0], world[..., 1])
        return z.reshape(len(poses), *pts.shape[:-1]).astype(np.float64)

    def state(self, poses: np.ndarray) -> TruthState:
        """True state at (K, 3) world poses (x, y, psi)."""
        poses = np.atleast_2d(np.asarray(poses, np.float64))
        lim = self.rover.limits
        wheel_z = self._ground(poses, self._wheel_pts)  # (K, 6, N)
        belly_z = self._ground(poses, self._belly_pts)  # (K, M)
        off = ~np.isfinite(wheel_z).all(axis=(1, 2)) | ~np.isfinite(belly_z).all(axis=1)
        # Each wheel rests on the highest terrain of its patch.
        wheel_ground = np.where(np.isfinite(wheel_z), wheel_z, -np.inf).max(axis=-1)
        wheel_ground = np.where(off[:, None], 0.0, wheel_ground)  # flagged; keeps maths finite
        s = rover_state(self.rover, wheel_ground + self.rover.wheel_radius)
        # Clearance point by point: the pan's height over each sample minus the ground there.
        xb, yb = self._belly_pts[:, 0], self._belly_pts[:, 1]
        c0 = self.rover.belly_height
        pan = (
            s.z_origin[:, None]
            + c0 * (np.cos(s.pitch) * np.cos(s.roll))[:, None]
            + xb[None] * np.sin(s.pitch)[:, None]
            + yb[None] * np.sin(s.roll)[:, None]
        )
        clearance = np.where(np.isfinite(belly_z), pan - belly_z, np.inf).min(axis=1)
        bogie = np.maximum(np.abs(s.bogie_left), np.abs(s.bogie_right))
        tilt = s.tilt
        violations = []
        for i in range(len(poses)):
            v = []
            if off[i]:
                v.append("off_map")
            if s.link_overstretched[i]:
                v.append("geometry")
            for name, value, limit in (
                ("pitch", abs(s.pitch[i]), lim.pitch),
                ("roll", abs(s.roll[i]), lim.roll),
                ("tilt", tilt[i], lim.tilt),
                ("rocker", abs(s.rocker[i]), lim.rocker),
                ("bogie", bogie[i], lim.bogie),
            ):
                if not value <= limit:  # NaN counts as a violation
                    v.append(name)
            if not clearance[i] >= lim.min_clearance:
                v.append("clearance")
            violations.append(v)
        return TruthState(
            pitch=s.pitch,
            roll=s.roll,
            tilt=tilt,
            rocker=np.abs(s.rocker),
            bogie=bogie,
            clearance=clearance,
            off_map=off,
            violations=violations,
        )
