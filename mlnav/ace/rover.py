"""Perseverance rover model: geometry, ACE limits, and the derived rocker-bogie constants.

Body frame: x forward, y left, z up, origin on the ground under the middle axle (docs/concepts.md,
Conventions). Everything in metres and radians; the YAML may give angles in keys ending ``_deg``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mlnav.config import as_dict

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"

# Wheel order used by every array of six wheels in this package.
WHEEL_NAMES = (
    "front_left",
    "middle_left",
    "rear_left",
    "front_right",
    "middle_right",
    "rear_right",
)


class RoverConfigError(ValueError):
    """A rover configuration value is missing or physically impossible."""


@dataclass(frozen=True)
class Limits:
    """ACE pass/fail limits (radians and metres)."""

    roll: float
    pitch: float
    tilt: float
    rocker: float
    bogie: float
    min_clearance: float
    max_wheel_drop: float | None = None


@dataclass(frozen=True)
class Rover:
    """Rocker-bogie geometry plus limits; build with :func:`load_rover` / :func:`rover_from_config`.

    The side-view link lengths and angles (docs/concepts.md, ACE) are derived from the pivot and
    wheel positions, not typed in, so a different rover only needs a different YAML.
    """

    name: str
    wheel_radius: float
    wheel_width: float
    x_front: float
    x_middle: float
    x_rear: float
    y_front: float
    y_middle: float
    y_rear: float
    diff_pivot: tuple[float, float, float]
    bogie_pivot: tuple[float, float, float]
    belly_x_range: tuple[float, float]
    belly_half_width: float
    belly_height: float
    limits: Limits
    roll_lever: str = "wheel_plane"  # see mlnav.ace.kinematics.roll_separation

    # --- wheel layout -----------------------------------------------------------------
    @property
    def wheel_xy(self) -> np.ndarray:
        """(6, 2) nominal wheel contact points in the body frame, in ``WHEEL_NAMES`` order."""
        return np.array(
            [
                [self.x_front, self.y_front],
                [self.x_middle, self.y_middle],
                [self.x_rear, self.y_rear],
                [self.x_front, -self.y_front],
                [self.x_middle, -self.y_middle],
                [self.x_rear, -self.y_rear],
            ]
        )

    # --- side-view constants of the rocker-bogie (docs/concepts.md, ACE) ---------------
    @property
    def l_mr(self) -> float:
        """Middle-to-rear wheel distance (m)."""
        return self.x_middle - self.x_rear

    @property
    def l_bm(self) -> float:
        """Bogie pivot to middle wheel centre (m)."""
        bx, _, bz = self.bogie_pivot
        return math.hypot(bx - self.x_middle, bz - self.wheel_radius)

    @property
    def phi_m(self) -> float:
        """Angle at the middle wheel between the M→R line and the M→B line (rad)."""
        bx, _, bz = self.bogie_pivot
        return math.atan2(bz - self.wheel_radius, self.x_middle - bx)

    @property
    def l_fb(self) -> float:
        """Front wheel centre to bogie pivot (m)."""
        bx, _, bz = self.bogie_pivot
        return math.hypot(self.x_front - bx, bz - self.wheel_radius)

    @property
    def l_df(self) -> float:
        """Differential pivot to front wheel centre (m)."""
        dx, _, dz = self.diff_pivot
        return math.hypot(self.x_front - dx, dz - self.wheel_radius)

    @property
    def phi_f(self) -> float:
        """Angle at the front wheel between the F→B line and the F→D line (rad)."""
        bx, _, bz = self.bogie_pivot
        dx, _, dz = self.diff_pivot
        r = self.wheel_radius
        return math.atan2(dz - r, self.x_front - dx) - math.atan2(bz - r, self.x_front - bx)

    @property
    def kappa_b0(self) -> float:
        """Bogie angle kappa_b on flat ground (rad)."""
        return self.phi_m

    @property
    def kappa_d0(self) -> float:
        """Rocker angle kappa_d on flat ground (rad)."""
        return self.phi_f + math.asin((self.bogie_pivot[2] - self.wheel_radius) / self.l_fb)

    @property
    def diff_separation(self) -> float:
        """Lateral distance between the two differential pivots (m)."""
        return 2.0 * self.diff_pivot[1]

    @property
    def belly_corners(self) -> np.ndarray:
        """(4, 2) body-frame corners (x, y) of the belly-pan rectangle."""
        x0, x1 = self.belly_x_range
        w = self.belly_half_width
        return np.array([[x0, -w], [x0, w], [x1, -w], [x1, w]])


def _vec(cfg: Mapping[str, Any], key: str, n: int) -> tuple[float, ...]:
    v = cfg.get(key)
    if v is None or len(v) != n:
        raise RoverConfigError(f"rover config: '{key}' must be a list of {n} numbers, got {v!r}")
    return tuple(float(x) for x in v)


def _positive(name: str, value: float) -> float:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise RoverConfigError(
            f"rover config: '{name}' must be a positive length in metres, got {value!r}"
        )
    return float(value)


def _angle_limit(name: str, value_deg: Any, hi: float) -> float:
    if not (isinstance(value_deg, int | float) and 0 < value_deg <= hi):
        raise RoverConfigError(
            f"rover config: limits.{name} must be in (0, {hi}] degrees, got {value_deg!r}; "
            "limits are angles from nominal, e.g. 15-30 for a Mars rover"
        )
    return math.radians(float(value_deg))


def rover_from_config(cfg: Mapping[str, Any]) -> Rover:
    """Build and validate a :class:`Rover` from a mapping shaped like ``conf/rover/*.yaml``."""
    cfg = as_dict(cfg, "rover")
    try:
        wheels = cfg["wheels"]
        belly = cfg["belly"]
        lim = cfg["limits"]
    except KeyError as e:
        raise RoverConfigError(
            f"rover config is missing section {e}; see conf/rover/perseverance.yaml"
        ) from None
    r = _positive("wheel_radius", cfg.get("wheel_radius"))
    w = _positive("wheel_width", cfg.get("wheel_width"))
    xf, yf = _vec(wheels, "front", 2)
    xm, ym = _vec(wheels, "middle", 2)
    xr, yr = _vec(wheels, "rear", 2)
    for name, y in (("front", yf), ("middle", ym), ("rear", yr)):
        _positive(f"wheels.{name}[1] (half track)", y)
    if not xf > xm > xr:
        raise RoverConfigError(
            f"rover config: wheel x positions must satisfy front > middle > rear, got "
            f"{xf}, {xm}, {xr}; x is forward in the body frame"
        )
    diff, bogie = _pivots(cfg, r, xm, xr)
    bx, bw, bh = _belly(belly)
    limits = _limits(lim, bh)
    roll_lever = str(cfg.get("roll_lever", "wheel_plane"))
    if roll_lever not in ("wheel_plane", "diff_pivot"):
        raise RoverConfigError(
            f"rover config: roll_lever must be 'wheel_plane' or 'diff_pivot', got {roll_lever!r}"
        )
    return Rover(
        roll_lever=roll_lever,
        name=str(cfg.get("name", "rover")),
        wheel_radius=r,
        wheel_width=w,
        x_front=xf,
        x_middle=xm,
        x_rear=xr,
        y_front=yf,
        y_middle=ym,
        y_rear=yr,
        diff_pivot=diff,  # type: ignore[arg-type]
        bogie_pivot=bogie,  # type: ignore[arg-type]
        belly_x_range=bx,  # type: ignore[arg-type]
        belly_half_width=bw,
        belly_height=bh,
        limits=limits,
    )


def _pivots(
    cfg: Mapping[str, Any], wheel_radius: float, x_middle: float, x_rear: float
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The differential and bogie pivots (x, y, z), above the wheel centres; the bogie pivot
    between the rear and middle wheels."""
    diff = _vec(cfg, "diff_pivot", 3)
    bogie = _vec(cfg, "bogie_pivot", 3)
    for name, p in (("diff_pivot", diff), ("bogie_pivot", bogie)):
        if p[2] <= wheel_radius:
            raise RoverConfigError(
                f"rover config: {name} height {p[2]} m must be above the wheel centres "
                f"({wheel_radius} m)"
            )
        _positive(f"{name}[1] (half track)", p[1])
    if not x_rear < bogie[0] < x_middle:
        raise RoverConfigError(
            f"rover config: bogie pivot x={bogie[0]} must lie between the rear ({x_rear}) and "
            f"middle ({x_middle}) wheels"
        )
    return diff, bogie


def _belly(belly: Mapping[str, Any]) -> tuple[tuple[float, ...], float, float]:
    """(x_range [rear, front], half_width, height) of the belly box (m)."""
    bx = _vec(belly, "x_range", 2)
    if not bx[0] < bx[1]:
        raise RoverConfigError(f"rover config: belly.x_range must be [rear, front], got {bx}")
    bw = _positive("belly.half_width", belly.get("half_width"))
    bh = _positive("belly.height", belly.get("height"))
    return bx, bw, bh


def _limits(lim: Mapping[str, Any], belly_height: float) -> Limits:
    """The ACE limits of the ``limits`` section (angles given in degrees)."""
    min_clear = lim.get("min_clearance")
    if not (isinstance(min_clear, int | float) and 0 <= min_clear < belly_height):
        raise RoverConfigError(
            f"rover config: limits.min_clearance must be in [0, belly.height={belly_height}) "
            f"m, got {min_clear!r}"
        )
    drop = lim.get("max_wheel_drop")
    if drop is not None:
        drop = _positive("limits.max_wheel_drop", drop)
    return Limits(
        roll=_angle_limit("roll_deg", lim.get("roll_deg"), 60),
        pitch=_angle_limit("pitch_deg", lim.get("pitch_deg"), 60),
        tilt=_angle_limit("tilt_deg", lim.get("tilt_deg"), 60),
        rocker=_angle_limit("rocker_deg", lim.get("rocker_deg"), 45),
        bogie=_angle_limit("bogie_deg", lim.get("bogie_deg"), 45),
        min_clearance=float(min_clear),
        max_wheel_drop=drop,
    )


def load_rover(path: str | Path | None = None) -> Rover:
    """Load a rover YAML (default: ``conf/rover/perseverance.yaml``)."""
    from omegaconf import OmegaConf

    path = Path(path) if path is not None else CONF_DIR / "rover" / "perseverance.yaml"
    if not path.is_file():
        raise RoverConfigError(f"rover config file {path} not found; see conf/rover/")
    return rover_from_config(OmegaConf.to_container(OmegaConf.load(path), resolve=True))
