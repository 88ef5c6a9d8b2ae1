"""Fusion of local maps into the rover's accumulated map (heights, layers, ceilings)."""

from __future__ import annotations

from typing import Literal

import numpy as np

from mlnav.grid import CEILING_LAYER, Grid
from mlnav.perception.viewshed import VARIANCE_LAYER

# How the rover's map merges views (simulator and dataset alike): heights seen several times
# are averaged by inverse variance, so the map sharpens as the rover approaches.
MAP_FUSION = "inverse_variance"


FusionMethod = Literal["latest", "inverse_variance"]


def fuse(
    global_map: Grid,
    local: Grid,
    *,
    method: FusionMethod = "latest",
    inplace: bool = False,
) -> Grid:
    """Merge a local map into an accumulated map of the same resolution and lattice.

    ``method="latest"``: where the local map has a height, it overwrites the old height and
    every layer the local map carries. ``method="inverse_variance"``: where both maps have a
    height and the old cell has a finite variance, heights are averaged with weights 1/variance
    and the variance shrinks accordingly (a variance-0 cell stays exact); elsewhere the new
    observation is taken. Cells the local map did not see keep their old values in both
    methods; local cells outside the accumulated map are dropped.

    The ``"ceiling"`` layer (upper bound on the height of an unseen cell) follows its own rules
    in both methods: a cell with a height (seen now or before) has no ceiling (NaN); a cell
    still without a height where the local map has a finite ceiling takes the lower of the old
    and the new ceiling (``fmin``: both bound the same terrain); every other cell keeps its old
    ceiling. The layer is created (NaN) on an accumulated map that lacks it.

    Returns a new ``Grid`` (or ``global_map`` itself, updated, when ``inplace``).
    """
    if method not in ("latest", "inverse_variance"):
        raise ValueError(f"fuse method {method!r} unknown; use 'latest' or 'inverse_variance'")
    row0, col0 = _lattice_offset(global_map, local)
    if method == "inverse_variance" and VARIANCE_LAYER not in local.layers:
        raise ValueError(
            f"inverse_variance fusion needs a {VARIANCE_LAYER!r} layer on the local map "
            "(perceive() sets it); use method='latest' otherwise"
        )

    res = global_map.resolution
    height = global_map.height if inplace else global_map.height.copy()
    layers = global_map.layers if inplace else {k: v.copy() for k, v in global_map.layers.items()}
    for name, layer in local.layers.items():
        if name not in layers:
            dtype = np.result_type(np.asarray(layer).dtype, np.float32)  # room for NaN
            layers[name] = np.full(global_map.shape, np.nan, dtype=dtype)
    out = global_map if inplace else Grid(height, res, global_map.origin, layers)

    gh, gw = global_map.shape
    lh, lw = local.shape
    r_lo, r_hi = max(row0, 0), min(row0 + lh, gh)
    c_lo, c_hi = max(col0, 0), min(col0 + lw, gw)
    if r_lo >= r_hi or c_lo >= c_hi:
        return out
    g_sl = np.s_[r_lo:r_hi, c_lo:c_hi]
    l_sl = np.s_[r_lo - row0 : r_hi - row0, c_lo - col0 : c_hi - col0]

    old_h = height[g_sl]  # a view: updated in place
    seen = np.isfinite(local.height[l_sl])
    if method == "inverse_variance":
        _fuse_inverse_variance(old_h, layers[VARIANCE_LAYER][g_sl], local, l_sl, seen)
        others = [n for n in local.layers if n != VARIANCE_LAYER]
    else:
        old_h[seen] = local.height[l_sl][seen]
        others = list(local.layers)
    for name in others:
        if name != CEILING_LAYER:
            layers[name][g_sl][seen] = local.layers[name][l_sl][seen]
    if CEILING_LAYER in layers:
        _fuse_ceiling(layers[CEILING_LAYER][g_sl], old_h, local, l_sl)
    return out


def _lattice_offset(global_map: Grid, local: Grid) -> tuple[int, int]:
    """(row, col) of the local map's cell (0, 0) in the accumulated map; ValueError unless
    both maps share resolution and lattice."""
    res = global_map.resolution
    if abs(local.resolution - res) > 1e-9 * res:
        raise ValueError(
            f"cannot fuse a local map at {local.resolution} m/cell into a map at {res} m/cell; "
            "perceive on a truth of the map's resolution or resample with Grid.resampled()"
        )
    col_f = (local.origin[0] - global_map.origin[0]) / res
    row_f = (local.origin[1] - global_map.origin[1]) / res
    col0, row0 = int(round(col_f)), int(round(row_f))
    if abs(col_f - col0) > 1e-6 or abs(row_f - row0) > 1e-6:
        raise ValueError(
            f"local map origin {local.origin} is not on the lattice of the accumulated map "
            f"(origin {global_map.origin}, {res} m/cell): it is offset by "
            f"({col_f - col0:+.3f}, {row_f - row0:+.3f}) cells; build both maps from the "
            "same truth lattice"
        )
    return row0, col0


def _fuse_inverse_variance(
    old_h: np.ndarray, old_var: np.ndarray, local: Grid, l_sl: tuple, seen: np.ndarray
) -> None:
    """Average the local heights ``local.height[l_sl]`` into ``old_h`` by inverse variance,
    updating ``old_var`` (both views of the accumulated map, written in place) on ``seen``."""
    new_h = local.height[l_sl]
    new_v = local.layers[VARIANCE_LAYER][l_sl].astype(np.float64)
    old_v = old_var.astype(np.float64)
    both = seen & np.isfinite(old_h) & np.isfinite(old_v) & (old_v + new_v > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        total = old_v + new_v
        fused_h = (old_h * new_v + new_h * old_v) / total
        fused_v = old_v * new_v / total
    merged_h = np.where(both, fused_h, new_h)
    merged_v = np.where(both, fused_v, new_v)
    old_h[seen] = merged_h[seen]
    old_var[seen] = merged_v[seen]


def _fuse_ceiling(ceil: np.ndarray, fused_h: np.ndarray, local: Grid, l_sl: tuple) -> None:
    """Update the accumulated ceiling ``ceil`` (a view, in place) after the heights were fused
    into ``fused_h``: the lower bound where a cell is still unknown, none where it is known."""
    if CEILING_LAYER in local.layers:
        new_c = local.layers[CEILING_LAYER][l_sl]
        tighten = np.isfinite(new_c) & ~np.isfinite(fused_h)
        ceil[tighten] = np.fmin(ceil[tighten], new_c[tighten])
    ceil[np.isfinite(fused_h)] = np.nan  # a known height needs no bound
