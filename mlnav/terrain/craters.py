"""Optional small impact craters: a parabolic bowl with a raised rim, Poisson-placed.

Size-frequency: the cumulative number of craters with diameter >= D per m² follows a power
law ``N(>=D) = n0 * (D / d_min)^-b`` on [d_min, d_max] (b ≈ 2 for small craters near
equilibrium, Hartmann 2005), with ``n0 = density_per_100m2 / 100``. The count over an area is
Poisson; diameters follow the truncated power law; centres are uniform.

Radial profile, added to the pre-crater surface (R = D / 2, depth d, rim height h_r, m):

- inside (r <= R): a parabolic bowl from -d at the centre up to +h_r at the rim crest,
  ``z = h_r - (d + h_r) (1 - (r/R)^2)``;
- outside (R < r < 3R): the rim and ejecta decay like ``(R/r)^3`` (McGetchin et al. 1973),
  shifted and scaled so the profile is continuous at R and reaches 0 at 3R.

Depth/diameter of fresh small Martian craters is ≈ 0.2 and falls as they degrade; the
defaults draw 0.05-0.15 (degraded craters that a rover meets on plains). Rim height is
≈ 0.04 D fresh (Pike 1977); the default draws 0.01-0.04 D.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

# Outer radius of the rim/ejecta blanket, in crater radii: where the profile reaches 0.
_EJECTA_OUTER_RADII = 3.0


@dataclass(frozen=True)
class CraterParams:
    """How craters are drawn (config group ``terrain.craters``). Per-crater ranges are uniform."""

    enabled: bool = False
    density_per_100m2: float = 0.5  # craters with D >= d_min per 100 m^2
    d_min_m: float = 1.0
    d_max_m: float = 8.0
    sfd_exponent: float = 2.0  # b in N(>=D) ∝ D^-b
    depth_ratio: tuple[float, float] = (0.05, 0.15)  # depth / diameter
    rim_height_ratio: tuple[float, float] = (0.01, 0.04)  # rim height / diameter


@dataclass(frozen=True, eq=False)
class Craters:
    """A crater population, one entry per crater (float64 arrays, metres, world frame)."""

    x: np.ndarray
    y: np.ndarray
    diameter: np.ndarray
    depth: np.ndarray  # bowl floor below the pre-crater surface
    rim_height: np.ndarray  # rim crest above the pre-crater surface

    def __len__(self) -> int:
        return int(self.x.shape[0])

    @staticmethod
    def empty() -> Craters:
        return Craters(**{f.name: np.zeros(0) for f in fields(Craters)})


def sample_craters(
    extent: tuple[float, float, float, float],
    rng: np.random.Generator,
    params: CraterParams = CraterParams(),  # noqa: B008 - frozen dataclass, safe default
) -> Craters:
    """Draw craters over ``extent`` = (x0, x1, y0, y1) in metres (see module doc)."""
    x0, x1, y0, y1 = extent
    area = (x1 - x0) * (y1 - y0)
    ratio = params.d_max_m / params.d_min_m
    # Expected count of craters with d_min <= D <= d_max: n0 * (1 - ratio^-b) * area.
    mean = params.density_per_100m2 / 100.0 * (1.0 - ratio ** (-params.sfd_exponent)) * area
    n = int(rng.poisson(max(mean, 0.0)))
    # Inverse CDF of the truncated power law: D = d_min * (1 - u (1 - ratio^-b))^(-1/b).
    u = rng.random(n)
    diameter = params.d_min_m * (1.0 - u * (1.0 - ratio ** (-params.sfd_exponent))) ** (
        -1.0 / params.sfd_exponent
    )
    x = rng.uniform(x0, x1, n)
    y = rng.uniform(y0, y1, n)
    depth = diameter * rng.uniform(*params.depth_ratio, n)
    rim = diameter * rng.uniform(*params.rim_height_ratio, n)
    return Craters(x, y, diameter, depth, rim)


def crater_profile(r_over_radius: np.ndarray, depth: float, rim_height: float) -> np.ndarray:
    """Height change (m) at normalised radius r/R >= 0 (see module doc)."""
    s = np.asarray(r_over_radius, dtype=np.float64)
    bowl = rim_height - (depth + rim_height) * (1.0 - s**2)
    tail_at_outer = _EJECTA_OUTER_RADII**-3
    with np.errstate(divide="ignore"):
        ejecta = rim_height * (s**-3.0 - tail_at_outer) / (1.0 - tail_at_outer)
    return np.where(s <= 1.0, bowl, np.where(s < _EJECTA_OUTER_RADII, ejecta, 0.0))


def crater_relief(
    shape: tuple[int, int], resolution: float, origin: tuple[float, float], craters: Craters
) -> np.ndarray:
    """Summed height change (float64 m) of all craters on a Grid-convention ``[row, col]`` map.

    Overlapping craters add (a younger crater on an older one's rim is still a bowl). The
    loop runs over craters, which number tens on a rover-scale map; each writes only its
    own window.
    """
    rows, cols = shape
    out = np.zeros(shape, dtype=np.float64)
    x0, y0 = origin
    for xc, yc, d, depth, rim in zip(
        craters.x, craters.y, craters.diameter, craters.depth, craters.rim_height, strict=True
    ):
        radius = 0.5 * d
        reach = _EJECTA_OUTER_RADII * radius
        c_lo = max(int(np.floor((xc - reach - x0) / resolution)), 0)
        c_hi = min(int(np.ceil((xc + reach - x0) / resolution)) + 1, cols)
        r_lo = max(int(np.floor((yc - reach - y0) / resolution)), 0)
        r_hi = min(int(np.ceil((yc + reach - y0) / resolution)) + 1, rows)
        if c_lo >= c_hi or r_lo >= r_hi:
            continue
        cx = x0 + (np.arange(c_lo, c_hi) + 0.5) * resolution - xc
        cy = y0 + (np.arange(r_lo, r_hi) + 0.5) * resolution - yc
        s = np.hypot(cx[None, :], cy[:, None]) / radius
        out[r_lo:r_hi, c_lo:c_hi] += crater_profile(s, depth, rim)
    return out
