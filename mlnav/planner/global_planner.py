"""Global planner: cost-to-go from anywhere on the rover's map to the goal (docs/concepts.md, The
planner).

The rover's map is reduced to a coarse grid (``coarse_resolution``, rounded to a whole number
``f`` of map cells: each coarse cell is an exact f × f block). Each coarse cell gets a
traversal cost per metre (m-equivalent per m):

    known block  : 1 + slope_weight · tan(slope) + roughness_weight · residual RMS (m),
                   from a least-squares plane fitted to the block's known cells;
                   slopes steeper than max_slope_deg cost max_cost
    unknown block: unknown_cost (> 1: unexplored ground is dearer than flat known ground,
                   but not forbidden — the rover will see it before it drives it)

and everything is capped at max_cost, so every cell stays reachable (finite cost-to-go).
Dijkstra (scipy.sparse.csgraph) runs once from the goal over the 8-connected grid, an edge
between neighbours a, b costing step length (res or √2·res) × (cost_a + cost_b) / 2.

A goal off the map is reached over unexplored ground: every border cell on a side that faces
the goal is a source, starting at unknown_cost × its straight-line distance to the goal
(segments from a facing side to the goal never cross the map). :meth:`CostToGoMap.lookup`
interpolates the cost-to-go bilinearly between coarse cell centres; a point off the map pays
the value at the nearest map point plus ``off_map_cost`` per metre beyond the border (large
but finite: ACE cannot check such a pose, so it should rank last).

Flat known map, goal inside: the cost-to-go is the 8-connected (octile) distance
max(|dx|, |dy|) + (√2 − 1)·min(|dx|, |dy|) between cells, at most 8.24 % above the Euclidean
distance (worst at 22.5°: cos 22.5° + (√2 − 1)·sin 22.5° = 1.0824).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.ndimage import map_coordinates
from scipy.sparse.csgraph import dijkstra

from mlnav.config import as_dict, check_keys
from mlnav.grid import Grid
from mlnav.planner.plane_fit import plane_fit_from_moments


@dataclass(frozen=True)
class GlobalPlannerParams:
    """Coarse cost grid parameters (``conf/planner/default.yaml: global_planner``)."""

    coarse_resolution: float = 0.5  # m; rounded to a whole number of map cells
    unknown_cost: float = 1.5  # per m of unknown ground (flat known ground: 1)
    slope_weight: float = 2.0  # per unit tan(slope): 15° → +0.54
    roughness_weight: float = 10.0  # per m of plane-fit residual RMS: 5 cm → +0.5
    max_slope_deg: float = 25.0  # steeper blocks cost max_cost (ACE's pitch/roll limit)
    max_cost: float = 50.0  # cap of any cell's cost: high, finite
    off_map_cost: float = 50.0  # per m beyond the map border, for lookups off the map
    min_known_fraction: float = 0.5  # a block is known if this share of its cells is

    def __post_init__(self) -> None:
        if not (self.coarse_resolution > 0 and math.isfinite(self.coarse_resolution)):
            raise ValueError(f"coarse_resolution must be positive, got {self.coarse_resolution}")
        if not (1.0 <= self.unknown_cost <= self.max_cost and math.isfinite(self.max_cost)):
            raise ValueError(
                f"need 1 <= unknown_cost <= max_cost < inf (unknown ground costs at least flat "
                f"known ground, and is passable); got unknown_cost={self.unknown_cost}, "
                f"max_cost={self.max_cost}"
            )
        for k in ("slope_weight", "roughness_weight", "off_map_cost"):
            v = getattr(self, k)
            if not (v >= 0 and math.isfinite(v)):
                raise ValueError(f"{k} must be a finite number >= 0, got {v!r}")
        if not 0 < self.min_known_fraction <= 1:
            raise ValueError(f"min_known_fraction must be in (0, 1], got {self.min_known_fraction}")

    @staticmethod
    def from_config(cfg: Mapping[str, Any] | None) -> GlobalPlannerParams:
        if cfg is None:
            return GlobalPlannerParams()
        cfg = as_dict(cfg, "planner.global_planner")
        check_keys(cfg, [f.name for f in fields(GlobalPlannerParams)], "planner.global_planner")
        return GlobalPlannerParams(**{k: float(v) for k, v in cfg.items() if k != "_target_"})


def coarse_cell_cost(
    grid: Grid, factor: int, params: GlobalPlannerParams
) -> tuple[np.ndarray, np.ndarray]:
    """(R, C) traversal cost per metre of each factor × factor block, and its known mask.

    The map is padded with unknown cells to a multiple of ``factor``. The in-block
    coordinates u (along a row) and v (along a column) are the same in every block, so each
    moment is separable: a block's Σ vᵖ uᵠ a over its cells contracts a ∈ {w, z, z²} with the
    powers [1, u, u²] along its rows (one matrix product over the contiguous axis), then that
    3 / f as large result with [1, v, v²] along its columns: no full-size product per moment.
    The plane fit is :func:`~mlnav.planner.plane_fit.plane_fit_from_moments`.
    """
    f = int(factor)
    h = np.asarray(grid.height, dtype=np.float64)
    rows, cols = -(-h.shape[0] // f), -(-h.shape[1] // f)
    known = np.isfinite(h)
    # Heights about their mean (conditioning of the moments' differences), unknown cells 0.
    z = np.zeros((rows * f, cols * f))
    if known.any():
        np.subtract(h, h[known].mean(), out=z[: h.shape[0], : h.shape[1]], where=known)
    w = np.zeros_like(z)
    w[: h.shape[0], : h.shape[1]] = known
    # Powers 0, 1, 2 of the coordinates inside a block (m), centred on the block.
    c = (np.arange(f) - (f - 1) / 2) * grid.resolution
    powers = np.stack([np.ones(f), c, c * c])  # (3, f)

    def block_moments(a: np.ndarray) -> np.ndarray:
        """(3, 3, R, C): [p, q] = block mean of vᵖ uᵠ a."""
        along_u = (a.reshape(-1, f) @ powers.T).reshape(rows, f, cols, 3)  # [..., q]
        m = np.tensordot(powers, along_u, axes=([1], [1]))  # (3 p, R, C, 3 q)
        return m.transpose(0, 3, 1, 2) * (1.0 / (f * f))

    mw, mz = block_moments(w), block_moments(z)
    mzz = block_moments(z * z)[0, 0]
    # E[w], E[wu], E[wv], E[wz], E[wuu], E[wuv], E[wvv], E[wuz], E[wvz], E[wzz]
    moments = [mw[0, 0], mw[0, 1], mw[1, 0], mz[0, 0], mw[0, 2], mw[1, 1], mw[2, 0]]
    moments += [mz[0, 1], mz[1, 0], mzz]
    slope, rms = plane_fit_from_moments(moments)
    known_block = moments[0] >= params.min_known_fraction - 1e-9
    slope = np.nan_to_num(slope, nan=0.0)
    rms = np.nan_to_num(rms, nan=0.0)
    cost = 1.0 + params.slope_weight * slope + params.roughness_weight * rms
    cost = np.where(slope > math.tan(math.radians(params.max_slope_deg)), params.max_cost, cost)
    cost = np.where(known_block, cost, params.unknown_cost)
    return np.minimum(cost, params.max_cost), known_block


def _grid_edges(cost: np.ndarray, res: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(src, dst, weight) of the 8-connected grid, both directions, weight = step × mean cost."""
    rows, cols = cost.shape
    ids = np.arange(rows * cols).reshape(rows, cols)
    src, dst, wts = [], [], []
    # E, N, NE, NW: each undirected edge once, then mirrored.
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = (slice(0, rows - dr), slice(max(0, -dc), cols - max(0, dc)))
        b = (slice(dr, rows), slice(max(0, dc), cols - max(0, -dc)))
        step = res * math.hypot(dr, dc)
        src.append(ids[a].ravel())
        dst.append(ids[b].ravel())
        wts.append((step * 0.5 * (cost[a] + cost[b])).ravel())
    s, d, w = np.concatenate(src), np.concatenate(dst), np.concatenate(wts)
    return np.concatenate([s, d]), np.concatenate([d, s]), np.concatenate([w, w])


@dataclass(frozen=True)
class CostToGoMap:
    """Cost-to-go (m-equivalent) to ``goal_xy`` at the centres of a coarse grid.

    ``cost_to_go[R, C]`` at the centre of coarse cell (R, C), whose corner (0, 0) is
    ``origin`` (the map's); ``cell_cost`` the per-metre traversal cost used; ``extent`` the
    map's (x_min, x_max, y_min, y_max).
    """

    cost_to_go: np.ndarray
    cell_cost: np.ndarray
    resolution: float
    origin: tuple[float, float]
    extent: tuple[float, float, float, float]
    goal_xy: tuple[float, float]
    params: GlobalPlannerParams

    @staticmethod
    def build(
        grid: Grid,
        goal_xy: tuple[float, float],
        params: GlobalPlannerParams | None = None,
        **overrides: float,
    ) -> CostToGoMap:
        """Coarse costs of ``grid`` and one Dijkstra from the goal; ``overrides`` replace
        fields of ``params`` (e.g. ``coarse_resolution=0.5, unknown_cost=2.0``)."""
        params = replace(params or GlobalPlannerParams(), **overrides)
        factor = max(1, int(round(params.coarse_resolution / grid.resolution)))
        res = factor * grid.resolution
        cost, _ = coarse_cell_cost(grid, factor, params)
        rows, cols = cost.shape
        n = rows * cols
        gx, gy = float(goal_xy[0]), float(goal_xy[1])
        x0, y0 = grid.origin
        x_min, x_max, y_min, y_max = grid.extent
        cx = x0 + (np.arange(cols) + 0.5) * res
        cy = y0 + (np.arange(rows) + 0.5) * res
        inside = x_min <= gx < x_max and y_min <= gy < y_max
        if inside:
            r = min(int((gy - y0) // res), rows - 1)
            c = min(int((gx - x0) // res), cols - 1)
            seeds = np.array([r * cols + c])
            # From the goal to its cell's centre, at that cell's cost.
            start = np.array([math.hypot(cx[c] - gx, cy[r] - gy) * cost[r, c]])
        else:
            facing = np.zeros((rows, cols), bool)
            facing[:, 0] |= gx < x_min
            facing[:, -1] |= gx >= x_max
            facing[0, :] |= gy < y_min
            facing[-1, :] |= gy >= y_max
            rr, cc = np.nonzero(facing)
            seeds = rr * cols + cc
            start = params.unknown_cost * np.hypot(cx[cc] - gx, cy[rr] - gy)
        src, dst, wts = _grid_edges(cost, res)
        # Node n is a virtual source joined to the seeds by their start costs.
        src = np.concatenate([src, np.full(len(seeds), n)])
        dst = np.concatenate([dst, seeds])
        wts = np.concatenate([wts, start])
        graph = sp.csr_matrix((wts, (src, dst)), shape=(n + 1, n + 1))
        dist = dijkstra(graph, directed=True, indices=n)[:n].reshape(rows, cols)
        return CostToGoMap(
            cost_to_go=dist,
            cell_cost=cost,
            resolution=res,
            origin=grid.origin,
            extent=grid.extent,
            goal_xy=(gx, gy),
            params=params,
        )

    def lookup(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Cost-to-go (m-equivalent) at world points: bilinear between coarse cell centres
        (clamped at the outer half cells); off the map, the value at the nearest map point +
        ``off_map_cost`` × the distance to it."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        x_min, x_max, y_min, y_max = self.extent
        xc, yc = np.clip(x, x_min, x_max), np.clip(y, y_min, y_max)
        outside = np.hypot(x - xc, y - yc)
        cf = (xc - self.origin[0]) / self.resolution - 0.5
        rf = (yc - self.origin[1]) / self.resolution - 0.5
        coords = np.stack([rf.ravel(), cf.ravel()])
        value = map_coordinates(self.cost_to_go, coords, order=1, mode="nearest")
        return value.reshape(x.shape) + self.params.off_map_cost * outside
