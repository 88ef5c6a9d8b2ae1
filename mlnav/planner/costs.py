"""Path costs of ENav and MLNav (docs/concepts.md, The planner), one small plugin per term.

Every C_goal term is a dataclass with its own parameters and the same method
``score(ctx: CostContext) -> (P,) float64`` (nav2 MPPI critics habit); :class:`GoalCost` sums
them. All terms are in **seconds** (C_goal is "the estimated time to reach the final goal,
with an additional penalty based on terrain roughness", MLNav paper §III):

- :class:`TraverseTime`: driven length / speed + |turn in place| / turn rate;
- :class:`Roughness`: ``weight`` (s per m of RMS residual) × the mean, over the path's poses,
  of the residual RMS of a least-squares plane fitted to the known map around each pose;
- :class:`CostToGo`: ``weight`` (s per m-equivalent) × the global planner's cost-to-go
  (:class:`~mlnav.planner.global_planner.CostToGoMap`) from the path's end to the goal.

A path that enters the goal circle is cut at its first pose inside it (the planner's
``goal_radius_m``; :meth:`~mlnav.planner.tree.PathTree.cut_at`): the drive ends there, so
its traverse time, roughness and C_proxy count only the poses up to it and its cost-to-go is
0. Costed whole, the default tree's 6 m paths all end ≥ 5 m from their start, so ≥ 3 m from a
goal 2 m away: every path would overshoot such a goal and the rover would circle it.

:class:`ProxyCost` is MLNav's C_proxy from per-pose failure scores p (sum of −log(1 − p),
or of p, over a path's poses) and :func:`total_cost` is C_total = α·C_goal + β·C_proxy,
which falls back to the C_goal ordering (and says so) when the heuristic's scores are garbage:
a heuristic may change what ACE checks first, never break the planner.

Candidate paths arrive as unique world poses ``poses_world`` (U, 3) = (x, y, psi) and
``path_pose_index`` (P, L) int indices into them in driving order, −1 = padding.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from mlnav.config import as_dict, check_keys
from mlnav.grid import Grid
from mlnav.planner.global_planner import CostToGoMap, GlobalPlannerParams
from mlnav.planner.plane_fit import known_block_mean, plane_fit_map

log = logging.getLogger(__name__)

# Largest failure probability used by the proxies: -log(1 - p) stays finite (13.8 at 1 - 1e-6).
P_MAX = 1.0 - 1e-6


@dataclass
class CostContext:
    """Everything a cost term may read in one planning cycle (world frame, SI units).

    ``poses_world`` (U, 3) unique poses (x, y, psi); ``path_pose_index`` (P, L) int into them
    (−1 padding); ``n_poses`` (P,) valid poses per path; ``length`` (P,) driven metres;
    ``turn_angle`` (P,) rad turned in place (sign ignored); ``end_pose_world`` (P, 3);
    ``grid`` the rover's accumulated map (NaN unknown); ``goal_xy`` (x, y) m;
    ``cost_to_go`` the cycle's global planner map; ``failure_scores`` (U,) per-pose heuristic
    scores in [0, 1] (MLNav only); ``reached_goal`` (P,) bool, paths that end inside the goal
    circle (cut there by the planner: the drive ends at their end pose, so no cost-to-go).
    ``cache`` holds maps derived from ``grid`` during the cycle (e.g. the roughness map), so
    two terms or two calls compute them once.
    """

    poses_world: np.ndarray
    path_pose_index: np.ndarray
    n_poses: np.ndarray
    length: np.ndarray
    turn_angle: np.ndarray
    end_pose_world: np.ndarray
    grid: Grid
    goal_xy: tuple[float, float]
    cost_to_go: CostToGoMap | None = None
    failure_scores: np.ndarray | None = None
    reached_goal: np.ndarray | None = None
    cache: dict[Any, Any] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self.poses_world = np.asarray(self.poses_world, dtype=np.float64).reshape(-1, 3)
        self.path_pose_index = np.asarray(self.path_pose_index, dtype=np.int64)
        if self.path_pose_index.ndim != 2:
            raise ValueError(
                f"path_pose_index must be (P, L) int, got shape {self.path_pose_index.shape}"
            )
        p = self.path_pose_index.shape[0]
        for name in ("n_poses", "length", "turn_angle"):
            a = np.asarray(getattr(self, name), dtype=np.float64 if name != "n_poses" else None)
            if a.shape != (p,):
                raise ValueError(f"{name} must have shape ({p},) (one per path), got {a.shape}")
            setattr(self, name, a)
        self.end_pose_world = np.asarray(self.end_pose_world, dtype=np.float64)
        if self.end_pose_world.shape != (p, 3):
            raise ValueError(
                f"end_pose_world must have shape ({p}, 3), got {self.end_pose_world.shape}"
            )
        u = len(self.poses_world)
        if self.path_pose_index.size and self.path_pose_index.max(initial=-1) >= u:
            raise ValueError(
                f"path_pose_index refers to pose {self.path_pose_index.max()} but there are "
                f"only {u} unique poses"
            )
        self.goal_xy = (float(self.goal_xy[0]), float(self.goal_xy[1]))
        if self.reached_goal is not None:
            self.reached_goal = np.asarray(self.reached_goal, dtype=bool)
            if self.reached_goal.shape != (p,):
                raise ValueError(
                    f"reached_goal must have shape ({p},) (one per path), "
                    f"got {self.reached_goal.shape}"
                )

    @property
    def n_paths(self) -> int:
        return self.path_pose_index.shape[0]

    @property
    def valid(self) -> np.ndarray:
        """(P, L) bool: entries of ``path_pose_index`` that are poses (not padding)."""
        return self.path_pose_index >= 0


class CostTerm(Protocol):
    """A C_goal term: (P,) float64 seconds per path."""

    def score(self, ctx: CostContext) -> np.ndarray: ...


def per_path(values: np.ndarray, ctx: CostContext, reduce: str = "sum") -> np.ndarray:
    """Reduce per-pose ``values`` (U,) over each path's valid poses → (P,) float64.

    ``reduce``: "sum" or "mean" (a path without poses gets 0). One gather, no loop.
    """
    values = np.asarray(values, dtype=np.float64)
    idx, valid = ctx.path_pose_index, ctx.valid
    if values.size == 0:
        gathered = np.zeros(idx.shape, np.float64)
    else:
        gathered = np.where(valid, values[np.where(valid, idx, 0)], 0.0)
    total = gathered.sum(axis=1)
    if reduce == "sum":
        return total
    if reduce == "mean":
        return total / np.maximum(valid.sum(axis=1), 1)
    raise ValueError(f"unknown reduce {reduce!r}; valid: sum, mean")


# --- C_goal terms -------------------------------------------------------------------------
@dataclass(frozen=True)
class TraverseTime:
    """length / speed + |turn angle| / turn rate (s).

    ``speed_m_s`` driving speed (m/s); ``turn_rate_rad_s`` turn-in-place rate (rad/s).
    """

    speed_m_s: float = 0.042
    turn_rate_rad_s: float = 0.0264

    def __post_init__(self) -> None:
        for k in ("speed_m_s", "turn_rate_rad_s"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"traverse_time.{k} must be a positive number, got {v!r}")

    def score(self, ctx: CostContext) -> np.ndarray:
        return ctx.length / self.speed_m_s + np.abs(ctx.turn_angle) / self.turn_rate_rad_s


@dataclass(frozen=True)
class Roughness:
    """``weight`` (s/m) × mean over the path's poses of the plane-fit residual RMS (m).

    The residual RMS of a least-squares plane over the known cells of a ``window_m`` square
    around every cell is computed once per cycle (box filters of the moments, see
    :func:`~mlnav.planner.plane_fit.plane_fit_map`) on the part of the map the poses cover, and
    read at each pose's cell. Where fewer than ``min_known_fraction`` of the window is known,
    or off the map, the pose counts ``unknown_roughness_m`` (a fixed, moderate roughness:
    unknown ground is neither free nor forbidden here; ACE decides).
    """

    weight: float = 500.0
    window_m: float = 1.0
    min_known_fraction: float = 0.5
    unknown_roughness_m: float = 0.03
    # Evaluate on a grid this coarse (m) by averaging blocks of the map first; None = the map's
    # own resolution. The residual of a 1 m plane fit barely changes at 0.1 m, a quarter of
    # the work of 0.05 m: what keeps the ranking of the whole path tree within its budget.
    resolution_m: float | None = None

    def __post_init__(self) -> None:
        if not (self.window_m > 0):
            raise ValueError(f"roughness.window_m must be positive, got {self.window_m!r}")
        if not 0 < self.min_known_fraction <= 1:
            raise ValueError(
                f"roughness.min_known_fraction must be in (0, 1], got {self.min_known_fraction}"
            )

    def window_cells(self, resolution: float) -> int:
        """Odd window side (cells) closest to ``window_m``, at least 3."""
        half = max(1, int(round(self.window_m / resolution / 2)))
        return 2 * half + 1

    def pose_roughness(self, ctx: CostContext) -> np.ndarray:
        """(U,) residual RMS (m) at every unique pose (``unknown_roughness_m`` if undefined)."""
        key = ("roughness", self.window_m, self.min_known_fraction, self.unknown_roughness_m)
        if key in ctx.cache:
            return ctx.cache[key]
        grid, poses = ctx.grid, ctx.poses_world
        out = np.full(len(poses), self.unknown_roughness_m, np.float64)
        k = self.window_cells(grid.resolution)
        if len(poses):
            # Only the part of the map the poses cover (plus half a window) is filtered.
            r, c = grid.world_to_cell(poses[:, 0], poses[:, 1])
            h = k // 2
            r0, c0 = int(r.min()) - h, int(c.min()) - h
            r1, c1 = int(r.max()) + h + 1, int(c.max()) + h + 1
            r0, c0 = max(r0, 0), max(c0, 0)
            r1, c1 = min(r1, grid.shape[0]), min(c1, grid.shape[1])
            if r0 < r1 and c0 < c1:
                rr, cc = r - r0, c - c0
                inside = (rr >= 0) & (rr < r1 - r0) & (cc >= 0) & (cc < c1 - c0)
                height, res, f = grid.height[r0:r1, c0:c1], grid.resolution, 1
                if self.resolution_m and self.resolution_m >= 1.5 * res:
                    f = int(round(self.resolution_m / res))
                    height, res = known_block_mean(height, f), res * f
                    k = self.window_cells(res)
                # The plane is solved only at the poses' cells, not at every cell of the crop.
                _, vals = plane_fit_map(
                    height,
                    res,
                    k,
                    self.min_known_fraction,
                    at=(rr[inside] // f, cc[inside] // f),
                )
                out[inside] = np.where(np.isfinite(vals), vals, self.unknown_roughness_m)
        ctx.cache[key] = out
        return out

    def score(self, ctx: CostContext) -> np.ndarray:
        return self.weight * per_path(self.pose_roughness(ctx), ctx, reduce="mean")


@dataclass(frozen=True)
class CostToGo:
    """``weight`` (s per m-equivalent) × global cost-to-go from the path's end to the goal;
    0 for a path that reaches the goal circle (``ctx.reached_goal``: the drive ends there).

    The default weight is 1 / speed (0.042 m/s): a metre of flat known ground ahead costs the
    time to drive it, like :class:`TraverseTime` inside the horizon.
    """

    weight: float = 1.0 / 0.042

    def score(self, ctx: CostContext) -> np.ndarray:
        if ctx.cost_to_go is None:
            raise ValueError(
                "CostToGo needs the cycle's global planner map: build "
                "CostToGoMap.build(grid, goal_xy) and pass it as CostContext(cost_to_go=...)"
            )
        end = ctx.end_pose_world
        ctg = self.weight * np.asarray(ctx.cost_to_go.lookup(end[:, 0], end[:, 1]), np.float64)
        return ctg if ctx.reached_goal is None else np.where(ctx.reached_goal, 0.0, ctg)


COST_TERMS: dict[str, type] = {
    "traverse_time": TraverseTime,
    "roughness": Roughness,
    "cost_to_go": CostToGo,
}


@dataclass(frozen=True)
class GoalCost:
    """C_goal = Σ weights[name] · terms[name].score(ctx), seconds.

    ``weights`` are dimensionless multipliers (ablations: 0 switches a term off; missing
    names weigh 1); each term's own ``weight`` carries its units.
    """

    terms: Mapping[str, CostTerm]
    weights: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        extra = sorted(set(self.weights) - set(self.terms))
        if extra:
            raise ValueError(
                f"goal cost weights name unknown term(s) {', '.join(extra)}; "
                f"terms: {', '.join(self.terms)}"
            )

    def breakdown(self, ctx: CostContext) -> dict[str, np.ndarray]:
        """Weighted (P,) contribution of every term (for logs and pictures)."""
        out = {}
        for name, term in self.terms.items():
            w = float(self.weights.get(name, 1.0))
            out[name] = w * term.score(ctx) if w != 0 else np.zeros(ctx.n_paths)
        return out

    def score(self, ctx: CostContext) -> np.ndarray:
        total = np.zeros(ctx.n_paths, np.float64)
        for part in self.breakdown(ctx).values():
            total += part
        return total

    @staticmethod
    def from_config(cfg: Mapping[str, Any]) -> GoalCost:
        """From ``planner.goal_cost``: one section per term (its parameters) + ``weights``."""
        cfg = as_dict(cfg, "planner.goal_cost")
        weights = as_dict(cfg.pop("weights", {}) or {}, "planner.goal_cost.weights")
        unknown = sorted(set(cfg) - set(COST_TERMS) - {"_target_"})
        if unknown:
            raise ValueError(
                f"unknown goal cost term(s) {', '.join(unknown)}; "
                f"valid terms: {', '.join(COST_TERMS)}"
            )
        terms = {}
        for name, params in cfg.items():
            if name == "_target_":
                continue
            cls = COST_TERMS[name]
            params = as_dict(params or {}, f"planner.goal_cost.{name}")
            check_keys(params, cls.__dataclass_fields__, f"planner.goal_cost.{name}")
            terms[name] = cls(**{k: float(v) for k, v in params.items() if k != "_target_"})
        return GoalCost(terms, {k: float(v) for k, v in weights.items()})


# --- C_proxy and C_total ------------------------------------------------------------------
@dataclass(frozen=True)
class ProxyCost:
    """C_proxy from ``ctx.failure_scores`` p (U,): per path Σ −log(1 − p) ("neglog", −log of
    P(the path passes) for independent poses) or Σ p ("sum") over its valid poses; p clipped
    to [0, 1 − 1e-6].

    Never raises on bad scores: non-finite or wrongly shaped scores give NaN for the paths
    that use them, which :func:`total_cost` turns into a fallback to C_goal.
    """

    kind: str = "neglog"

    def __post_init__(self) -> None:
        if self.kind not in ("sum", "neglog"):
            raise ValueError(f"unknown proxy kind {self.kind!r}; valid kinds: sum, neglog")

    def pose_cost(self, p: Any, n_poses: int) -> np.ndarray:
        """(U,) per-pose proxy; NaN where the score is not a finite number."""
        try:
            p = np.asarray(p, dtype=np.float64)
        except (TypeError, ValueError):
            log.warning("heuristic scores are not numbers; ignoring them")
            return np.full(n_poses, np.nan)
        if p.shape != (n_poses,):
            log.warning("heuristic scores have shape %s, expected (%d,)", p.shape, n_poses)
            return np.full(n_poses, np.nan)
        p = np.where(np.isfinite(p), np.clip(p, 0.0, P_MAX), np.nan)
        return p if self.kind == "sum" else -np.log1p(-p)

    def score(self, ctx: CostContext) -> np.ndarray:
        if ctx.failure_scores is None:
            return np.zeros(ctx.n_paths, np.float64)
        return per_path(self.pose_cost(ctx.failure_scores, len(ctx.poses_world)), ctx, "sum")


@dataclass(frozen=True)
class TotalCost:
    """The ranking cost of one cycle: ``cost`` (P,), and whether the proxy was dropped.

    ``fallback`` is True when C_proxy was unusable and ``cost`` orders the paths by C_goal
    alone; ``reason`` says why (for the planner's log), None otherwise.
    """

    cost: np.ndarray
    fallback: bool = False
    reason: str | None = None


def total_cost(
    c_goal: np.ndarray, c_proxy: np.ndarray | None, alpha: float = 1.0, beta: float = 0.0
) -> TotalCost:
    """C_total = α·C_goal + β·C_proxy (docs/concepts.md, The planner); C_goal's ordering if C_proxy
    is garbage.

    Garbage: any NaN/±inf in C_proxy (or in the sum), a shape that is not C_goal's, or a
    constant C_proxy over more than one path (an uninformative heuristic). β = 0 or
    ``c_proxy`` None is the baseline, not a fallback. The fallback cost is α·C_goal (C_goal
    itself when α = 0). ``alpha`` and ``beta`` must be finite and ≥ 0 (a config error raises).
    """
    for name, v in (("alpha", alpha), ("beta", beta)):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
    if alpha == 0 and beta == 0:
        raise ValueError("alpha and beta are both 0: nothing would rank the paths")
    c_goal = np.asarray(c_goal, dtype=np.float64)
    goal_only = alpha * c_goal if alpha > 0 else c_goal.copy()
    if beta == 0 or c_proxy is None:
        return TotalCost(goal_only)

    def fallback(reason: str) -> TotalCost:
        return TotalCost(goal_only, fallback=True, reason=reason)

    try:
        c_proxy = np.asarray(c_proxy, dtype=np.float64)
    except (TypeError, ValueError):
        return fallback("C_proxy is not numeric")
    if c_proxy.shape != c_goal.shape:
        return fallback(f"C_proxy has shape {c_proxy.shape}, C_goal {c_goal.shape}")
    bad = ~np.isfinite(c_proxy)
    if bad.any():
        return fallback(f"C_proxy is NaN/inf on {int(bad.sum())} of {bad.size} paths")
    if c_proxy.size > 1 and np.ptp(c_proxy) == 0:
        return fallback(f"C_proxy is constant ({c_proxy.flat[0]:g}) over every path")
    total = alpha * c_goal + beta * c_proxy
    overflow = ~np.isfinite(total) & np.isfinite(c_goal)
    if overflow.any():
        return fallback(f"α·C_goal + β·C_proxy overflows on {int(overflow.sum())} paths")
    return TotalCost(total)


# --- the planner's cost section -----------------------------------------------------------
@dataclass(frozen=True)
class PlannerCosts:
    """Everything ``conf/planner/default.yaml`` sets about ranking: C_goal, C_proxy, α, β and
    the global planner's parameters (a ``GlobalPlannerParams``)."""

    goal_cost: GoalCost
    proxy: ProxyCost = ProxyCost()
    alpha: float = 1.0
    beta: float = 0.0
    global_planner: Any = None

    @staticmethod
    def from_config(cfg: Mapping[str, Any]) -> PlannerCosts:
        """From the ``planner`` config; reads only ``goal_cost``, ``global_planner``,
        ``alpha``, ``beta`` and ``proxy`` (the search's keys belong to it)."""
        cfg = as_dict(cfg, "planner")
        return PlannerCosts(
            goal_cost=GoalCost.from_config(cfg.get("goal_cost") or {}),
            proxy=ProxyCost(str(cfg.get("proxy", "neglog"))),
            alpha=float(cfg.get("alpha", 1.0)),
            beta=float(cfg.get("beta", 0.0)),
            global_planner=GlobalPlannerParams.from_config(cfg.get("global_planner")),
        )

    def rank(self, ctx: CostContext) -> tuple[np.ndarray, TotalCost]:
        """(C_goal, C_total) of the cycle's paths; C_total.fallback says whether the
        heuristic's scores were dropped (log ``C_total.reason``)."""
        c_goal = self.goal_cost.score(ctx)
        c_proxy = None if ctx.failure_scores is None else self.proxy.score(ctx)
        return c_goal, total_cost(c_goal, c_proxy, self.alpha, self.beta)
