"""Plain per-cell numpy versions of the refiner's window statistics (morph.py with occluded
rules, pose_refiner.WindowFilters), written loop by loop from their docstrings: the tests hold
the max-pool implementations to them."""

from __future__ import annotations

import numpy as np


def window_cells(shape, r: int, c: int, half: int):
    """The on-map (row, col) cells of the square window of half-size ``half`` around (r, c)."""
    h, w = shape
    for rr in range(max(r - half, 0), min(r + half + 1, h)):
        for cc in range(max(c - half, 0), min(c + half + 1, w)):
            yield rr, cc


def bridged_bound(value, known, r: int, c: int, bridges) -> float | None:
    """Lower bound of occluded cell (r, c) by its best bridge: max over (rho, sag) with a
    measured cell within rho cells (dr² + dc² ≤ rho², on the map) of (that disk's lowest
    measured height − sag); None where no bridge reaches measured terrain."""
    h, w = known.shape
    best = None
    for rho, sag in bridges:
        lows = [
            value[r + dr, c + dc]
            for dr in range(-rho, rho + 1)
            for dc in range(-rho, rho + 1)
            if dr * dr + dc * dc <= rho * rho
            and 0 <= r + dr < h
            and 0 <= c + dc < w
            and known[r + dr, c + dc]
        ]
        if lows:
            bound = min(lows) - sag
            best = bound if best is None else max(best, bound)
    return best


def wheel_window(value, known, occluded, r: int, c: int, window: int, bridges, hole_depth):
    """(min, max, unknown) of the wheel window of ``window`` cells around (r, c).

    max: over measured and occluded cells of ``value`` (height, or ceiling where occluded).
    min: over measured cells; an occluded cell adds its bridged bound, or with no bridge the
    window's lowest measured height − ``hole_depth``. unknown: an unknown, unoccluded cell in
    the window, or no measured one (min is then None)."""
    cells = list(window_cells(known.shape, r, c, window // 2))
    measured = [value[q] for q in cells if known[q]]
    top = max((value[q] for q in cells if known[q] or occluded[q]), default=None)
    unknown = any(not (known[q] or occluded[q]) for q in cells) or not measured
    if not measured:
        return None, top, True
    low = min(measured)
    bottom = low
    for q in cells:
        if occluded[q] and not known[q]:
            b = bridged_bound(value, known, *q, bridges)
            bottom = min(bottom, low - hole_depth if b is None else b)
    return bottom, top, unknown


def belly_window(value, known, occluded, r: int, c: int, window: int):
    """(max, unknown) of the belly window of ``window`` cells around (r, c): the max over
    measured and occluded cells, and whether an unknown, unoccluded cell is in it."""
    cells = list(window_cells(known.shape, r, c, window // 2))
    top = max((value[q] for q in cells if known[q] or occluded[q]), default=None)
    return top, any(not (known[q] or occluded[q]) for q in cells)


def input_layers(x: np.ndarray):
    """(3, H, W) network input → (value, known, occluded) as float64 and bool arrays."""
    return x[0].astype(np.float64), x[1] > 0.5, x[2] > 0.5
