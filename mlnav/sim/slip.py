"""Imperfect execution (docs/concepts.md, The closed loop): wheel slip, heading error and
localization error.

Each cycle the rover believes it stands at an *estimate* of its true pose
(:meth:`SlipModel.localize`) and plans from there. Executing, it replays the planned motion's
steps from where it truly is (the planned motion carried rigidly from the estimate to the
true pose), and the ground perturbs every step (:meth:`SlipModel.execute`):

- along-track slip: a drive step of arc length L covers (1 − s)·L of the same arc, s growing
  with the uphill slope along the direction of travel on the true terrain;
- lateral slip: a sideways drift of a fraction of the step, downhill, growing with the side
  slope;
- heading drift: a constant heading rate error per executed metre;
- turns in place: an error proportional to the turn angle.

Every random part is uniform and every term is clipped, so the displacement of the true
wheel centres from the planned ones has a hard bound
(:meth:`SlipModel.wheel_displacement_bound`), the margin ACE's wheel windows must cover.
All randomness comes from the caller's generator (a trial is deterministic per seed).
Frames: world (x, y) in metres, headings in radians; body frame x forward, y left.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from mlnav.ace.rover import Rover
from mlnav.config import dataclass_from_config
from mlnav.grid import Grid, Pose, rotate

_STILL_M = 1e-9  # a step shorter than this moves no wheel along the ground: a turn in place


@dataclass(frozen=True)
class SlipParams:
    """Execution error parameters (conf/sim/default.yaml ``slip``; sources there).

    Slip fractions are dimensionless, gains per degree of slope; ``enabled`` false makes
    execution exact and the pose estimate the true pose.
    """

    enabled: bool = True
    along_per_slope_deg: float = 0.01  # along-track slip fraction per degree uphill
    along_noise: float = 0.02  # ± uniform, added before clipping
    along_max: float = 0.5
    lateral_per_slope_deg: float = 0.0005  # downhill drift per metre, per degree of side slope
    lateral_max: float = 0.008  # m of drift per executed metre
    heading_per_m_deg: float = 0.2  # ± uniform heading rate error (degrees per metre)
    turn_error_frac: float = 0.001  # ± uniform, fraction of the turn angle
    loc_xy_m: float = 0.01  # pose estimate within this disk of the true position
    loc_heading_deg: float = 0.1  # and within ± this of the true heading

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name != "enabled" and not (isinstance(v, int | float) and v >= 0):
                raise ValueError(f"slip.{f.name} must be a number ≥ 0, got {v!r}")
        if not self.along_max < 1:
            raise ValueError(f"slip.along_max must be < 1 (1 = no progress), got {self.along_max}")

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any] | SlipParams | None) -> SlipParams:
        """Build from a dict or Hydra ``DictConfig``; missing keys take the defaults."""
        return dataclass_from_config(cls, cfg, "sim.slip")


@dataclass(frozen=True)
class Execution:
    """One executed motion: the true poses (K, 3) and what the ground did to them.

    ``on_path`` (K, 3) are the poses of the planned motion, carried rigidly to the true start,
    at the same along-path progress as ``poses`` (the planned path shortened by the slip
    alone): ``poses`` minus ``on_path`` is the execution error without the localization error.
    """

    poses: np.ndarray
    on_path: np.ndarray
    planned_m: float  # drive length of the planned motion
    executed_m: float  # drive length actually covered (arc length)
    drift_m: float  # max distance between ``poses`` and ``on_path`` (rover centre)

    @property
    def slip(self) -> float:
        """Along-track slip fraction of this motion's drive (0 without a drive)."""
        return 1.0 - self.executed_m / self.planned_m if self.planned_m > 0 else 0.0


def _compose(pose: np.ndarray, dx: float, dy: float, dpsi: float) -> np.ndarray:
    """``pose`` (3,) moved by a body-frame step (dx, dy) and turned by ``dpsi``."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.array([pose[0] + c * dx - s * dy, pose[1] + s * dx + c * dy, pose[2] + dpsi])


def _arc_chord(length: float, dpsi: float) -> tuple[float, float]:
    """Body-frame chord (dx, dy) of a constant-curvature arc of ``length`` turning ``dpsi``."""
    return length * float(np.sinc(dpsi / (2 * math.pi)) * math.cos(dpsi / 2)), length * float(
        np.sinc(dpsi / (2 * math.pi)) * math.sin(dpsi / 2)
    )


def _steps(start: np.ndarray, motion: np.ndarray) -> np.ndarray:
    """Body-frame steps (K, 3) of arc length (signed), heading change, and a turn flag: step k
    goes from pose k − 1 (``start`` for k = 0) to pose k of ``motion``."""
    prev = np.vstack([start[None], motion[:-1]])
    d_world = motion[:, :2] - prev[:, :2]
    d_body = rotate(d_world, -prev[:, 2])
    dpsi = np.angle(np.exp(1j * (motion[:, 2] - prev[:, 2])))
    chord = np.hypot(d_body[:, 0], d_body[:, 1])
    # chord = L · sinc(dpsi / 2): the arc length of a constant-curvature step
    length = np.sign(d_body[:, 0]) * chord / np.sinc(dpsi / (2 * np.pi))
    return np.stack([length, dpsi, chord < _STILL_M], axis=1)


class SlipModel:
    """Draws pose estimates and executes planned motions with bounded errors."""

    def __init__(self, params: SlipParams, rover: Rover):
        self.params = params
        self.rover = rover
        # Plane fit z = a + b·x + c·y through the wheel centres (body frame): (3, 6) solver.
        xy = rover.wheel_xy
        self._fit = np.linalg.pinv(np.column_stack([np.ones(len(xy)), xy]))

    @property
    def enabled(self) -> bool:
        return self.params.enabled

    # --- terrain under the rover -----------------------------------------------------------
    def slopes(self, truth: Grid, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Slope of the true terrain under the wheels at (K, 3) poses: (forward, left), the
        rise per metre along body x and y from a plane fit at the six wheel centres (0 where a
        wheel is off the map)."""
        poses = np.atleast_2d(poses)
        world = poses[:, None, :2] + rotate(self.rover.wheel_xy[None], poses[:, 2:3])
        z = truth.height_at(world[..., 0], world[..., 1]).astype(np.float64)  # (K, 6)
        coef = z @ self._fit.T  # (K, 3): a, b, c
        coef = np.where(np.isfinite(coef), coef, 0.0)
        return coef[:, 1], coef[:, 2]

    def along_slip(self, uphill_deg: float, noise: float) -> float:
        """Along-track slip fraction at ``uphill_deg`` of slope up the direction of travel
        (negative downhill) with the drawn ``noise`` term, clipped to [0, along_max]."""
        p = self.params
        s = p.along_per_slope_deg * max(uphill_deg, 0.0) + noise
        return min(max(s, 0.0), p.along_max)

    def lateral_slip(self, side_deg: float) -> float:
        """Downhill drift (m per executed metre) at ``side_deg`` of side slope."""
        p = self.params
        return min(p.lateral_per_slope_deg * abs(side_deg), p.lateral_max)

    # --- one cycle ---------------------------------------------------------------------------
    def localize(self, true_pose: Pose, rng: np.random.Generator) -> Pose:
        """The rover's pose estimate: uniform in the disk of radius ``loc_xy_m`` around the
        true position, heading uniform within ± ``loc_heading_deg`` (redrawn every call)."""
        p = self.params
        if not p.enabled or (p.loc_xy_m == 0 and p.loc_heading_deg == 0):
            return true_pose
        r = p.loc_xy_m * math.sqrt(rng.uniform())
        a = rng.uniform(-math.pi, math.pi)
        dpsi = math.radians(p.loc_heading_deg) * rng.uniform(-1.0, 1.0)
        return Pose(
            true_pose.x + r * math.cos(a), true_pose.y + r * math.sin(a), true_pose.psi + dpsi
        )

    def execute(
        self,
        truth: Grid,
        motion: np.ndarray,
        estimate: Pose,
        true_pose: Pose,
        rng: np.random.Generator,
    ) -> Execution:
        """The true poses of executing ``motion`` (K, 3 world poses planned from
        ``estimate``) from ``true_pose`` on the true terrain."""
        motion = np.asarray(motion, np.float64)
        steps = _steps(estimate.as_array(), motion)
        planned_m = float(np.abs(steps[:, 0]).sum())
        if not self.enabled:
            return Execution(motion, motion, planned_m, planned_m, 0.0)
        p = self.params
        along_noise = p.along_noise * rng.uniform(-1.0, 1.0)
        heading_rate = math.radians(p.heading_per_m_deg) * rng.uniform(-1.0, 1.0)  # rad/m
        turn_error = p.turn_error_frac * rng.uniform(-1.0, 1.0)
        pose = true_pose.as_array()
        ref = pose.copy()
        poses, on_path = np.empty_like(motion), np.empty_like(motion)
        executed = 0.0
        for k, (length, dpsi, still) in enumerate(steps):
            if still:  # a turn in place (or no motion): only the turn error
                pose = _compose(pose, 0.0, 0.0, dpsi * (1.0 + turn_error))
                ref = _compose(ref, 0.0, 0.0, dpsi)
            else:
                fwd, left = self.slopes(truth, pose[None])
                travel = math.copysign(1.0, length)
                uphill = math.degrees(math.atan(travel * fwd[0]))
                side = math.degrees(math.atan(left[0]))
                s = self.along_slip(uphill, along_noise)
                done, turned = (1.0 - s) * length, (1.0 - s) * dpsi
                dx, dy = _arc_chord(done, turned)
                ref = _compose(ref, dx, dy, turned)
                # drift downhill: towards −y where the ground rises to the left
                dy -= math.copysign(self.lateral_slip(side), left[0]) * abs(done)
                pose = _compose(pose, dx, dy, turned + heading_rate * abs(done))
                executed += abs(done)
            poses[k], on_path[k] = pose, ref
        poses[:, 2] = np.angle(np.exp(1j * poses[:, 2]))
        on_path[:, 2] = np.angle(np.exp(1j * on_path[:, 2]))
        drift = float(np.hypot(*(poses[:, :2] - on_path[:, :2]).T).max()) if len(poses) else 0.0
        return Execution(poses, on_path, planned_m, executed, drift)

    # --- the margin ACE must cover ------------------------------------------------------------
    def wheel_displacement_bound(
        self, rover: Rover, execute_m: float, turn_max_rad: float
    ) -> tuple[float, float]:
        """Upper bounds over one cycle (a turn of up to ``turn_max_rad``, then a drive of
        ``execute_m``) on (1) the horizontal distance (m) between a wheel centre of a pose of
        the planned motion and the same wheel of the true pose at the same along-path
        position, and (2) their heading difference (rad).

        Along-track slip keeps the rover on the planned arc (it comes up short), so it does not
        count. A rotation by a about a point r away moves it at most r·a; with the wheel at
        most ρ from the rover centre (ρ = max |wheel_xy|) and the centre at most d =
        ``execute_m`` from the start, the terms add (triangle inequality):

        - localization: loc_xy + (d + ρ)·loc_heading (the motion is carried from the estimate);
        - turn error: (d + ρ)·turn_error_frac·turn_max (it rotates the drive after it);
        - heading drift h per metre: the centre strays h·d²/2, the wheel arm turns by h·d: ρ·h·d;
        - lateral slip: lateral_max·d.
        """
        p = self.params
        if not p.enabled:
            return 0.0, 0.0
        rho = float(np.hypot(*rover.wheel_xy.T).max())
        d = float(execute_m)
        loc_h = math.radians(p.loc_heading_deg)
        turn = p.turn_error_frac * float(turn_max_rad)
        h = math.radians(p.heading_per_m_deg)
        displacement = (
            p.loc_xy_m
            + (d + rho) * (loc_h + turn)
            + h * d * d / 2
            + rho * h * d
            + p.lateral_max * d
        )
        return displacement, loc_h + turn + h * d
