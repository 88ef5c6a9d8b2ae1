"""The mast cameras' sensor model (docs/concepts.md, Perception): range limits, field of view,
stereo height noise and the slack of the occlusion test and of the ceiling bound (see
:mod:`.viewshed`)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from mlnav.config import dataclass_from_config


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
        return dataclass_from_config(cls, cfg, "perception")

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
