"""Least-squares plane fits of a heightmap (NaN unknown) from its moments: the slope and the
residual roughness that the path costs (:class:`~mlnav.planner.costs.Roughness`) and the global
planner's coarse cell costs (:func:`~mlnav.planner.global_planner.coarse_cell_cost`) read.
Vectorized: box filters or block sums of ten moments, then one closed-form solve per cell."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np


def known_block_mean(height: np.ndarray, f: int) -> np.ndarray:
    """Mean of the known cells of every f × f block (NaN if none); edge blocks may be partial."""
    h, w = height.shape
    pad = ((0, -h % f), (0, -w % f))
    z = np.pad(height, pad, constant_values=np.nan).reshape((h + pad[0][1]) // f, f, -1, f)
    known = np.isfinite(z)
    n = known.sum(axis=(1, 3))
    total = np.where(known, z, 0.0).sum(axis=(1, 3))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, total / np.maximum(n, 1), np.nan)


def plane_fit_from_moments(m: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares plane z = a + b·u + c·v from weighted mean moments.

    ``m`` = E[w], E[wu], E[wv], E[wz], E[wuu], E[wuv], E[wvv], E[wuz], E[wvz], E[wzz] (any
    common shape; w the known mask, u, v metres). Returns (slope = |∇ plane| = tan of its
    inclination, residual RMS in m), NaN where E[w] = 0; slope 0 and RMS = std(z) where the
    known cells are collinear (no unique plane).
    """
    w, wu, wv, wz, wuu, wuv, wvv, wuz, wvz, wzz = (np.asarray(a, np.float64) for a in m)
    with np.errstate(invalid="ignore", divide="ignore"):
        inv = 1.0 / w
        mu, mv, mz = wu * inv, wv * inv, wz * inv
        cuu, cuv, cvv = wuu * inv - mu * mu, wuv * inv - mu * mv, wvv * inv - mv * mv
        cuz, cvz, czz = wuz * inv - mu * mz, wvz * inv - mv * mz, wzz * inv - mz * mz
        det = cuu * cvv - cuv * cuv
        ok = det > 1e-9 * np.maximum(cuu * cvv, 1e-300)
        det = np.where(ok, det, 1.0)
        b = np.where(ok, (cvv * cuz - cuv * cvz) / det, 0.0)
        c = np.where(ok, (cuu * cvz - cuv * cuz) / det, 0.0)
        var = czz - b * cuz - c * cvz
    none = ~(w > 0)
    slope = np.where(none, np.nan, np.hypot(b, c))
    rms = np.where(none, np.nan, np.sqrt(np.maximum(var, 0.0)))
    return slope, rms


def plane_fit_map(
    height: np.ndarray,
    resolution: float,
    window_cells: int,
    min_known_fraction: float = 0.5,
    at: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Plane fit over the ``window_cells``² window around every cell of ``height`` (NaN unknown).

    Returns (slope tan, residual RMS m), each (H, W) float64 — or, with ``at=(rows, cols)``,
    only at those cells (the solve then costs per queried cell, not per map cell) — NaN where
    fewer than ``min_known_fraction`` of the window is known (off-map cells count as unknown).
    Ten box filters of the moments (cv2.boxFilter, float64), no loop over cells.
    """
    if window_cells < 1 or window_cells % 2 == 0:
        raise ValueError(f"window_cells must be a positive odd number, got {window_cells}")
    h = np.asarray(height, dtype=np.float64)
    known = np.isfinite(h)
    if not known.any():
        nan = np.full(h.shape, np.nan)
        return nan, nan.copy()
    # Heights about their median and coordinates in metres about the centre: the moments'
    # differences (covariances) then lose little to cancellation.
    z = np.where(known, h - np.median(h[known]), 0.0)
    w = known.astype(np.float64)
    rows, cols = np.indices(h.shape, dtype=np.float64)
    u = (cols - h.shape[1] / 2) * resolution
    v = (rows - h.shape[0] / 2) * resolution
    stack = np.stack(
        [w, w * u, w * v, z, w * u * u, w * u * v, w * v * v, u * z, v * z, z * z], axis=-1
    )
    k = int(window_cells)
    means = cv2.boxFilter(stack, cv2.CV_64F, (k, k), normalize=True, borderType=cv2.BORDER_CONSTANT)
    moments = np.moveaxis(means[at] if at is not None else means, -1, 0)
    slope, rms = plane_fit_from_moments(moments)
    enough = moments[0] >= min_known_fraction - 1e-9
    return np.where(enough, slope, np.nan), np.where(enough, rms, np.nan)
