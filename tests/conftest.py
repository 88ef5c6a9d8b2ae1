"""Shared fixtures: small synthetic terrains made here, independent of mlnav.terrain."""

from __future__ import annotations

import os

import cv2
import numpy as np
import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
# pytest -n 2 runs two workers on 2 cores: one intra-op thread each, or torch and OpenCV
# oversubscribe the cores and slow down many times over.
os.environ.setdefault("OMP_NUM_THREADS", "1")
cv2.setNumThreads(1)


def rough_terrain(
    rng: np.random.Generator,
    shape: tuple[int, int] = (160, 160),
    resolution: float = 0.05,
    relief: float = 0.10,
    n_rocks: int = 25,
    slope_deg: float = 0.0,
    unknown_fraction: float = 0.0,
) -> np.ndarray:
    """Smooth relief + a plane + box/dome rocks (+ optional unknown blobs), float32 heights."""
    h, w = shape
    base = cv2.GaussianBlur(rng.normal(size=shape).astype(np.float32), (0, 0), 20)
    base *= relief / max(float(base.std()), 1e-6)
    yy, xx = np.mgrid[0:h, 0:w] * resolution
    az = rng.uniform(0, 2 * np.pi)
    base += np.tan(np.radians(slope_deg)) * (np.cos(az) * xx + np.sin(az) * yy)
    for _ in range(n_rocks):
        r, c = rng.integers(0, h), rng.integers(0, w)
        rad = rng.uniform(0.05, 0.4) / resolution
        height = rng.uniform(0.05, 0.45)
        d2 = ((yy / resolution - r) ** 2 + (xx / resolution - c) ** 2) / rad**2
        dome = height * np.sqrt(np.clip(1 - d2, 0, None))
        base = np.maximum(base, np.where(d2 < 1, base[r, c] + dome, -np.inf))
    if unknown_fraction > 0:
        blobs = cv2.GaussianBlur(rng.normal(size=shape).astype(np.float32), (0, 0), 3)
        base = np.where(blobs > np.quantile(blobs, 1 - unknown_fraction), np.nan, base)
    return base.astype(np.float32)


def random_poses(rng: np.random.Generator, grid, n: int, margin: float) -> np.ndarray:
    """(n, 3) poses (x, y, psi) drawn uniformly ``margin`` metres inside the grid."""
    x0, x1, y0, y1 = grid.extent
    return np.stack(
        [
            rng.uniform(x0 + margin, x1 - margin, n),
            rng.uniform(y0 + margin, y1 - margin, n),
            rng.uniform(-np.pi, np.pi, n),
        ],
        axis=1,
    )


@pytest.fixture(scope="session")
def rover():
    from mlnav.ace.rover import load_rover

    return load_rover()


@pytest.fixture(scope="session")
def ace(rover):
    from mlnav.ace.ace import Ace, AceParams

    return Ace(rover, AceParams(), resolution=0.05)
