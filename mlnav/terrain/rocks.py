"""Golombek rock model: sampling rock populations and stamping them onto a heightmap.

Golombek & Rapp (1997), Golombek et al. (2003): the cumulative fractional area covered by
rocks of diameter >= D (m) is ``F_k(D) = k * exp(-q(k) * D)`` with
``q(k) = 1.79 + 0.152 / k``; ``k`` is the total rock abundance (the CFA of all rocks).

Rock geometry (all lengths metres, world frame x east / y north):

- ``diameter`` D is the *equivalent* diameter of the rock's exposed footprint on the base
  surface: its footprint is an ellipse of area ``pi D^2 / 4`` (what a CFA counts), with
  semi-axes ``D/2 * sqrt(aspect)`` and ``D/2 / sqrt(aspect)``, major axis at ``orientation``
  (rad, CCW from +x).
- ``height`` h is the visible height above the base surface (h/D drawn in 0.25-0.5).
- The rock is an ellipsoid whose centre lies below the base surface by ``burial_ratio`` times
  its vertical semi-axis c (so c = h / (1 - burial_ratio)). ``burial_ratio`` 0 is a
  half-buried ellipsoid with vertical sides at the footprint edge; towards 1 the rock is a
  low, mostly buried lens. Height above the base at normalised footprint radius u <= 1:
  ``c * (sqrt(1 - (1 - e^2) u^2) - e)``, which is h at the centre and 0 at the edge.
- Rocks are draped on the local base height (the dome is added to the base under every cell),
  and overlapping rocks are max-composited. Draping keeps each rock's footprint and visible
  height exactly as sampled on any slope, so the rasterised rock area is the sampled CFA.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

# Upper bound on the elements of one batch of stamp windows (rocks x window cells), ~16 MiB
# per float32 temporary: keeps memory flat when a size group has many rocks.
_STAMP_BATCH_ELEMENTS = 1 << 22


def q_of_k(k: np.ndarray | float) -> np.ndarray | float:
    """Golombek exponent q(k) = 1.79 + 0.152 / k (1/m) for rock abundance k in (0, 1)."""
    return 1.79 + 0.152 / k


def cumulative_fractional_area(diameter: np.ndarray | float, k: float) -> np.ndarray | float:
    """F_k(D) = k exp(-q(k) D): fraction of the ground covered by rocks of diameter >= D (m)."""
    return k * np.exp(-q_of_k(k) * np.asarray(diameter, dtype=np.float64))


@dataclass(frozen=True)
class RockParams:
    """How a rock population is drawn (config group ``terrain.rocks``).

    The per-rock ranges (``height_ratio``, ``burial_ratio``, ``aspect_ratio``) are drawn
    uniformly and independently for every rock.
    """

    enabled: bool = True
    d_min_m: float = 0.1  # smallest rock diameter (m): 2 cells at 0.05 m/cell
    d_max_m: float = 3.0  # largest rock diameter (m): F_k(3 m) < 1e-4 for every k <= 0.2
    n_bins: int = 60  # log-spaced diameter bins between d_min and d_max
    height_ratio: tuple[float, float] = (0.25, 0.5)  # visible height / diameter
    burial_ratio: tuple[float, float] = (0.0, 0.5)  # ellipsoid centre depth / vertical semi-axis
    aspect_ratio: tuple[float, float] = (1.0, 1.5)  # footprint major / minor axis


@dataclass(frozen=True, eq=False)
class Rocks:
    """A rock population, one entry per rock (float64 arrays of equal length; see module doc)."""

    x: np.ndarray  # footprint centre, world x (m)
    y: np.ndarray  # footprint centre, world y (m)
    diameter: np.ndarray  # equivalent footprint diameter (m)
    height: np.ndarray  # visible height above the base surface (m)
    aspect_ratio: np.ndarray  # footprint major / minor axis (>= 1)
    orientation: np.ndarray  # major axis direction, CCW from +x (rad)
    burial_ratio: np.ndarray  # ellipsoid centre depth / vertical semi-axis, in [0, 1)

    def __len__(self) -> int:
        return int(self.x.shape[0])

    @property
    def semi_major(self) -> np.ndarray:
        return 0.5 * self.diameter * np.sqrt(self.aspect_ratio)

    @property
    def semi_minor(self) -> np.ndarray:
        return 0.5 * self.diameter / np.sqrt(self.aspect_ratio)

    @property
    def footprint_area(self) -> np.ndarray:
        """Exposed footprint area of each rock (m^2): pi D^2 / 4."""
        return 0.25 * np.pi * self.diameter**2

    def cumulative_fractional_area(self, diameter: np.ndarray, area_m2: float) -> np.ndarray:
        """Sampled CFA: summed footprint of rocks with diameter >= D, over ``area_m2``."""
        order = np.argsort(self.diameter)
        d_sorted = self.diameter[order]
        # Suffix sums: area of all rocks at or above each sorted position.
        suffix = np.concatenate([np.cumsum(self.footprint_area[order][::-1])[::-1], [0.0]])
        first = np.searchsorted(d_sorted, np.asarray(diameter, dtype=np.float64), side="left")
        return suffix[first] / area_m2

    def count_at_least(self, diameter: np.ndarray) -> np.ndarray:
        """Number of rocks with diameter >= D."""
        d_sorted = np.sort(self.diameter)
        return len(self) - np.searchsorted(d_sorted, np.asarray(diameter), side="left")

    def select(self, mask: np.ndarray) -> Rocks:
        return Rocks(**{f.name: getattr(self, f.name)[mask] for f in fields(self)})

    @staticmethod
    def empty() -> Rocks:
        return Rocks(**{f.name: np.zeros(0) for f in fields(Rocks)})


def sample_rocks(
    k: float,
    extent: tuple[float, float, float, float],
    rng: np.random.Generator,
    params: RockParams = RockParams(),  # noqa: B008 - frozen dataclass, safe default
) -> Rocks:
    """Draw a Golombek rock population of abundance ``k`` over ``extent`` (x0, x1, y0, y1), m.

    Diameters are binned log-uniformly in [d_min, d_max]; each bin [D1, D2] gets a Poisson
    count whose mean makes its expected covered area exactly ``(F(D1) - F(D2)) * area``:
    ``mean = (F(D1) - F(D2)) * area / E[pi D^2 / 4]``, the expectation taken over the
    log-uniform diameter drawn inside the bin. (The bin-midpoint area ``pi D_mid^2 / 4`` is the same
    to first order; using the in-bin expectation keeps the CFA unbiased at every bin edge.)
    Centres are uniform over the extent. The expected sampled CFA at D is therefore
    ``F(D) - F(d_max)`` (rocks above d_max are not drawn; < 1e-4 for the defaults).
    """
    if not 0.0 < k < 1.0:
        raise ValueError(f"rock abundance k must be in (0, 1), got {k!r}")
    x0, x1, y0, y1 = extent
    area = (x1 - x0) * (y1 - y0)
    if area <= 0.0:
        return Rocks.empty()
    edges = np.geomspace(params.d_min_m, params.d_max_m, params.n_bins + 1)
    d_lo, d_hi = edges[:-1], edges[1:]
    bin_area = cumulative_fractional_area(d_lo, k) - cumulative_fractional_area(d_hi, k)
    # E[D^2] for D log-uniform on [d_lo, d_hi]: (d_hi^2 - d_lo^2) / (2 ln(d_hi / d_lo)).
    mean_d2 = (d_hi**2 - d_lo**2) / (2.0 * np.log(d_hi / d_lo))
    mean_counts = bin_area * area / (0.25 * np.pi * mean_d2)

    counts = rng.poisson(mean_counts)
    n = int(counts.sum())
    bin_of_rock = np.repeat(np.arange(params.n_bins), counts)
    log_lo, log_hi = np.log(d_lo[bin_of_rock]), np.log(d_hi[bin_of_rock])
    diameter = np.exp(log_lo + (log_hi - log_lo) * rng.random(n))
    x = rng.uniform(x0, x1, n)
    y = rng.uniform(y0, y1, n)
    height = diameter * rng.uniform(*params.height_ratio, n)
    aspect = rng.uniform(*params.aspect_ratio, n)
    orientation = rng.uniform(0.0, np.pi, n)  # an ellipse is symmetric under a half turn
    burial = rng.uniform(*params.burial_ratio, n)
    return Rocks(x, y, diameter, height, aspect, orientation, burial)


def rock_height_map(
    shape: tuple[int, int], resolution: float, origin: tuple[float, float], rocks: Rocks
) -> np.ndarray:
    """Height of rocks above the base surface on a grid (float32 m, 0 where there is no rock).

    A cell belongs to a rock when its centre lies strictly inside the rock's footprint
    ellipse; overlapping rocks keep the highest (max-compositing). Vectorised: rocks are
    grouped by the half-width (cells) of their square stamp window, and each group is
    stamped at once with fancy indexing and ``np.maximum.at`` (a loop over ~30 window sizes,
    never over rocks). Rocks partly or wholly outside the grid are clipped.
    """
    rows, cols = shape
    out = np.zeros(rows * cols, dtype=np.float32)
    if len(rocks) == 0:
        return out.reshape(shape)
    x0, y0 = origin
    # Continuous cell coordinates of the rock centres, measured so that cell centres are
    # integers: a centre at col_f = 3.2 lies 0.2 cell east of the centre of column 3.
    col_f = (rocks.x - x0) / resolution - 0.5
    row_f = (rocks.y - y0) / resolution - 0.5
    centre_col = np.rint(col_f).astype(np.int64)
    centre_row = np.rint(row_f).astype(np.int64)
    a = rocks.semi_major
    # Window half-width: every cell centre within a of the rock centre (|offset| <= a/res
    # + 0.5 cell of rounding) is inside the window.
    half = np.ceil(a / resolution + 0.5).astype(np.int64)
    # Skip rocks whose window misses the grid entirely.
    on_grid = (
        (centre_col + half >= 0)
        & (centre_col - half < cols)
        & (centre_row + half >= 0)
        & (centre_row - half < rows)
    )
    b = rocks.semi_minor
    e = rocks.burial_ratio
    c = rocks.height / (1.0 - e)  # vertical semi-axis of the ellipsoid
    cos_t, sin_t = np.cos(rocks.orientation), np.sin(rocks.orientation)

    for h in np.unique(half[on_grid]):
        members = np.flatnonzero(on_grid & (half == h))
        width = 2 * int(h) + 1
        offsets = np.arange(-h, h + 1)
        batch = max(1, _STAMP_BATCH_ELEMENTS // (width * width))
        for start in range(0, members.size, batch):
            i = members[start : start + batch]
            win_cols = centre_col[i, None] + offsets  # (n, w)
            win_rows = centre_row[i, None] + offsets  # (n, w)
            # Metric offsets of window cell centres from the rock centre; separable in x, y.
            dx = ((win_cols - col_f[i, None]) * resolution).astype(np.float32)[:, None, :]
            dy = ((win_rows - row_f[i, None]) * resolution).astype(np.float32)[:, :, None]
            ct = cos_t[i, None, None].astype(np.float32)
            st = sin_t[i, None, None].astype(np.float32)
            along = (dx * ct + dy * st) / a[i, None, None].astype(np.float32)
            across = (-dx * st + dy * ct) / b[i, None, None].astype(np.float32)
            u2 = along**2 + across**2  # (n, w, w): row offset on axis 1, col offset on axis 2
            inside = (
                (u2 < 1.0)
                & ((win_rows >= 0) & (win_rows < rows))[:, :, None]
                & ((win_cols >= 0) & (win_cols < cols))[:, None, :]
            )
            # Evaluate the dome only inside footprints (outside, the sqrt argument is < 0).
            which, r_off, c_off = np.nonzero(inside)
            ei = e[i][which].astype(np.float32)
            dome = c[i][which].astype(np.float32) * (
                np.sqrt(1.0 - (1.0 - ei**2) * u2[which, r_off, c_off]) - ei
            )
            linear = win_rows[which, r_off] * cols + win_cols[which, c_off]
            np.maximum.at(out, linear, dome)
    return out.reshape(shape)


def rasterize_rocks(
    height: np.ndarray, resolution: float, origin: tuple[float, float], rocks: Rocks
) -> np.ndarray:
    """Base heightmap with rocks draped on it (float32 m): ``height + rock_height_map``.

    ``height`` is a ``[row, col]`` heightmap in the Grid convention with cell size
    ``resolution`` (m) and lower-left corner ``origin`` (world x, y). Unknown (NaN) cells stay
    unknown: there is no base for a rock to sit on.
    """
    domes = rock_height_map(np.shape(height), resolution, origin, rocks)
    return (np.asarray(height, dtype=np.float32) + domes).astype(np.float32)
