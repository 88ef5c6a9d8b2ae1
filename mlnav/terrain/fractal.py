"""Base relief of a synthetic terrain: fractal (power-law spectrum) noise plus a planar slope.

Arrays are indexed ``[row, col]`` in the ``Grid`` convention (``mlnav.grid``): row grows with
y (north), col grows with x (east), cell size ``resolution`` metres. Heights are metres.

Slope convention: ``slope_deg`` is the angle between the plane and the horizontal;
``azimuth_deg`` is the *uphill* direction, measured like a rover heading: counter-clockwise
from +x (east). So azimuth 0 rises towards +x (along columns), azimuth 90 rises towards +y
(along rows), and a rover with heading psi = azimuth drives straight uphill.
"""

from __future__ import annotations

import numpy as np


def fractal_relief(
    shape: tuple[int, int],
    resolution: float,
    rms_height_m: float,
    hurst: float,
    rng: np.random.Generator,
    rolloff_wavelength_m: float = 5.0,
) -> np.ndarray:
    """Self-affine random relief with a power-law spectrum, float64 metres, shape ``shape``.

    The 2-D power spectral density is ``P(f) ∝ (f² + f_c²)^-(H+1)`` with ``f_c = 1 /
    rolloff_wavelength_m``: above ``f_c`` it is the fractional-Brownian law ``f^-(2H+2)``
    (spectral exponent beta = 2H + 2, Hurst exponent H in (0, 1]; larger H = smoother), below
    ``f_c`` it is flat. The roll-off keeps the few longest waves of the map from dominating
    the relief, so the map-scale tilt stays the planar slope that the terrain class is
    defined by.

    White Gaussian noise is filtered in the Fourier domain (``rfft2`` keeps the result real),
    then the least-squares plane is removed and the result is scaled to exactly
    ``rms_height_m`` (so the rms is a parameter, not a random outcome). The field is periodic
    across the map edges, a property of the FFT method; nothing downstream relies on it.
    """
    if rms_height_m == 0.0:
        return np.zeros(shape, dtype=np.float64)
    rows, cols = shape
    white = rng.standard_normal(shape)
    fy = np.fft.fftfreq(rows, d=resolution)[:, None]  # cycles per metre along y (rows)
    fx = np.fft.rfftfreq(cols, d=resolution)[None, :]  # cycles per metre along x (cols)
    f_c = 1.0 / rolloff_wavelength_m
    amplitude = (fx**2 + fy**2 + f_c**2) ** (-(hurst + 1.0) / 2.0)
    spectrum = np.fft.rfft2(white) * amplitude
    spectrum[0, 0] = 0.0  # zero mean
    relief = np.fft.irfft2(spectrum, s=shape)
    relief -= _best_fit_plane(relief, resolution)
    rms = float(np.sqrt(np.mean(relief**2)))
    if rms == 0.0:  # a 1x1 or 1-row map has no relief left after detrending
        return relief
    return relief * (rms_height_m / rms)


def planar_slope(
    shape: tuple[int, int], resolution: float, slope_deg: float, azimuth_deg: float
) -> np.ndarray:
    """Heights (float64, m) of a plane through z = 0 at the map centre.

    The plane rises at ``slope_deg`` towards ``azimuth_deg`` (uphill direction, CCW from +x):
    ``z = tan(slope) * (dx cos(az) + dy sin(az))`` with (dx, dy) the cell centre relative to
    the map centre.
    """
    x, y = _centred_cell_coords(shape, resolution)
    gradient = np.tan(np.radians(slope_deg))
    az = np.radians(azimuth_deg)
    return gradient * (np.cos(az) * x + np.sin(az) * y)


def fit_plane_slope(height: np.ndarray, resolution: float) -> tuple[float, float]:
    """Least-squares plane of a heightmap: ``(slope_deg, uphill azimuth_deg in [0, 360))``.

    NaN cells are ignored. Uses the same conventions as :func:`planar_slope`, so
    ``fit_plane_slope(planar_slope(s, r, a, b), r) == (a, b mod 360)``.
    """
    x, y = np.broadcast_arrays(*_centred_cell_coords(height.shape, resolution))
    known = np.isfinite(height)
    if known.sum() < 3:
        raise ValueError("need at least 3 known cells to fit a plane")
    design = np.stack([np.ones(known.sum()), x[known], y[known]], axis=1)
    (_, gx, gy), *_ = np.linalg.lstsq(design, height[known].astype(np.float64), rcond=None)
    slope = float(np.degrees(np.arctan(np.hypot(gx, gy))))
    azimuth = float(np.degrees(np.arctan2(gy, gx)) % 360.0)
    return slope, azimuth


def _centred_cell_coords(shape: tuple[int, int], resolution: float) -> tuple[np.ndarray, ...]:
    """(x, y) of every cell centre relative to the map centre, metres, each broadcastable."""
    rows, cols = shape
    x = (np.arange(cols) + 0.5 - cols / 2.0) * resolution
    y = (np.arange(rows) + 0.5 - rows / 2.0) * resolution
    return x[None, :], y[:, None]


def _best_fit_plane(height: np.ndarray, resolution: float) -> np.ndarray:
    """Least-squares plane of a complete grid (centred coordinates are orthogonal: no solve)."""
    x, y = _centred_cell_coords(height.shape, resolution)
    mean = height.mean()
    sxx = float((x**2).sum()) * height.shape[0]
    syy = float((y**2).sum()) * height.shape[1]
    gx = float((height * x).sum()) / sxx if sxx > 0 else 0.0
    gy = float((height * y).sum()) / syy if syy > 0 else 0.0
    return mean + gx * x + gy * y
