"""Pictures shared by the stages: hillshaded terrain maps (north up, metres on the axes)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mlnav.grid import Grid


def hillshade(
    height: np.ndarray, resolution: float, azimuth_deg: float = 315.0, altitude_deg: float = 45.0
) -> np.ndarray:
    """Lambertian hillshade in [0, 1] of a heightmap (rows grow north); NaN where unknown.

    ``azimuth_deg`` is the light's compass direction (315 = from the north-west, the
    cartographic convention), ``altitude_deg`` its elevation.
    """
    h = np.where(
        np.isfinite(height), height, np.nanmean(height) if np.isfinite(height).any() else 0
    )
    dz_dy, dz_dx = np.gradient(h.astype(np.float64), resolution)
    slope = np.arctan(np.hypot(dz_dx, dz_dy))
    aspect = np.arctan2(-dz_dx, -dz_dy)  # direction the surface faces, from +y (north)
    az = np.radians(azimuth_deg)
    alt = np.radians(altitude_deg)
    shade = np.sin(alt) * np.cos(slope) + np.cos(alt) * np.sin(slope) * np.cos(az - aspect)
    return np.where(np.isfinite(height), np.clip(shade, 0, 1), np.nan)


def save_figure(fig, path: str | Path, dpi: int = 100) -> Path:
    """Save a matplotlib figure atomically (temp file, then rename) and close it."""
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    fig.savefig(tmp, dpi=dpi)
    plt.close(fig)
    tmp.replace(path)
    return path


def plot_terrain(grid: Grid, title: str, path: str | Path) -> Path:
    """Hillshade with height contours-by-colour of a terrain, axes in metres, north up."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 6))
    ax.imshow(
        hillshade(grid.height, grid.resolution), origin="lower", extent=grid.extent, cmap="gray"
    )
    im = ax.imshow(grid.height, origin="lower", extent=grid.extent, cmap="terrain", alpha=0.35)
    fig.colorbar(im, ax=ax, label="height (m)")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)
