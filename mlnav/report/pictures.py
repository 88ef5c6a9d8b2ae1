"""Pictures shared by the stages: hillshaded terrain maps (north up, metres on the axes)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mlnav.grid import Grid

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.cm import ScalarMappable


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


# Cells with no height (NaN): a neutral grey, apart from every colour of the elevation map.
NO_DATA_RGB = (0.6, 0.6, 0.6)


def shaded_relief(
    height: np.ndarray,
    resolution: float,
    azimuth_deg: float = 315.0,
    altitude_deg: float = 45.0,
) -> tuple[np.ndarray, ScalarMappable]:
    """A heightmap (rows grow north, metres) as (rows, cols, 3) RGB in [0, 1]: elevation
    colours (``gist_earth`` without its near-black and near-white ends, where shading would not
    show) blended with a hillshade lit from ``azimuth_deg`` (compass, 315 = north-west) at
    ``altitude_deg`` (``matplotlib.colors.LightSource``, true vertical scale), NaN cells in
    :data:`NO_DATA_RGB`. Returns the image and the ``ScalarMappable`` of its colours (heights
    in metres, the map's own range), for a colour bar."""
    import matplotlib as mpl
    from matplotlib.colors import LightSource, ListedColormap, Normalize

    cmap = ListedColormap(mpl.colormaps["gist_earth"](np.linspace(0.1, 0.9, 256)))
    known = np.isfinite(height)
    lo, hi, mean = 0.0, 1.0, 0.0
    if known.any():
        lo, hi, mean = (float(f(height[known])) for f in (np.min, np.max, np.mean))
    norm = Normalize(lo, max(hi, lo + 1e-3))  # a flat map gets one colour, not a zero range
    # Unknown cells take the mean height, so that the shading around them has no gradient.
    filled = np.where(known, height, mean)
    light = LightSource(azdeg=azimuth_deg, altdeg=altitude_deg)
    # LightSource takes row 0 as the northern edge: shade the rows north up, then flip back.
    rgb = light.shade(
        filled[::-1].astype(np.float64),
        cmap=cmap,
        norm=norm,
        blend_mode="soft",
        dx=resolution,
        dy=resolution,
    )[::-1, :, :3]
    rgb[~known] = NO_DATA_RGB
    return rgb, mpl.cm.ScalarMappable(norm=norm, cmap=cmap)


def add_scale_bar(ax: Axes) -> None:
    """A metre scale bar in the lower left of ``ax`` (axes in metres), on a pale box that keeps
    it legible on any colour: 1, 2 or 5 × 10^n m, the longest within a quarter of the width."""
    from matplotlib import font_manager
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    x0, x1 = ax.get_xlim()
    quarter = abs(x1 - x0) / 4
    decade = 10.0 ** np.floor(np.log10(quarter))
    length = max(m * decade for m in (1, 2, 5) if m * decade <= quarter)
    bar = AnchoredSizeBar(
        ax.transData,
        length,
        f"{length:g} m",
        "lower left",
        pad=0.3,
        color="black",
        frameon=True,
        size_vertical=abs(x1 - x0) / 150,
        fontproperties=font_manager.FontProperties(size=8),
    )
    bar.patch.set_alpha(0.7)
    ax.add_artist(bar)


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
