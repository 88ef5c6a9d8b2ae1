"""One drive from a config (``pipelines.drive``): build the planner of an experiment, draw a
start and goal on a seeded synthetic terrain or a real DEM and drive.
:mod:`mlnav.report.drives` draws the drive."""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from mlnav.ace.ace import Ace, AceParams
from mlnav.ace.rover import rover_from_config
from mlnav.config import as_dict
from mlnav.grid import Grid, Pose
from mlnav.io import file_sha256
from mlnav.perception import PerceptionConfig
from mlnav.planner.costs import PlannerCosts
from mlnav.planner.enav import SearchParams
from mlnav.planner.heuristics import build_heuristic
from mlnav.planner.planner import Planner
from mlnav.planner.tree import PathTree
from mlnav.sim.closed_loop import SimParams, TrialResult, first_map, run_trial


def build_planner(cfg: dict[str, Any], resolution: float) -> Planner:
    """The planner an experiment config describes (tree, costs, heuristic, search)."""
    ace = Ace(rover_from_config(cfg["rover"]), AceParams.from_config(cfg.get("ace")), resolution)
    search = SearchParams(**as_dict(cfg.get("search") or {}, "search"))
    return Planner(
        PathTree.from_config(cfg["tree"]),
        ace,
        PlannerCosts.from_config(cfg["planner"]),
        build_heuristic(cfg["heuristic"], ace=ace),
        search,
    )


class NoStartError(ValueError):
    """A terrain offers no start and goal the rover can stand on at the asked distance."""


def sample_start_goal(
    truth: Grid,
    ace: Ace,
    rng: np.random.Generator,
    d_min: float,
    d_max: float,
    margin: float,
    accept_start: Callable[[Pose], bool] | None = None,
) -> tuple[Pose, tuple[float, float]]:
    """A start where the rover can stand (ACE passes on the truth, and ``accept_start`` if
    given) and a goal ``d_min``-``d_max`` metres away where it can stand at some heading, both
    ``margin`` inside the map; the start faces the goal. Deterministic for a given ``rng``
    state."""
    x0, x1, y0, y1 = truth.extent
    filtered = ace.filtered(truth)
    for _ in range(500):
        sx, sy = rng.uniform(x0 + margin, x1 - margin), rng.uniform(y0 + margin, y1 - margin)
        d, a = rng.uniform(d_min, d_max), rng.uniform(-math.pi, math.pi)
        gx, gy = sx + d * math.cos(a), sy + d * math.sin(a)
        if not (x0 + margin <= gx <= x1 - margin and y0 + margin <= gy <= y1 - margin):
            continue
        # The rover can stand at the start facing the goal, and at the goal at some heading
        # (a goal on a rock is unreachable for every variant and measures nothing).
        headings = np.linspace(-math.pi, math.pi, 8, endpoint=False)
        poses = np.concatenate(
            [[[sx, sy, a]], np.stack([np.full(8, gx), np.full(8, gy), headings], axis=1)]
        )
        ok = ace.poses(truth, poses, filtered=filtered).passed
        if ok[0] and ok[1:].any():
            start = Pose(sx, sy, a)
            if accept_start is None or accept_start(start):
                return start, (gx, gy)
    raise NoStartError(
        f"no start/goal {d_min}-{d_max} m apart fits a {x1 - x0:.0f} m terrain with a {margin} m "
        "margin where the rover can stand; raise terrain.size_m (a DEM: a larger terrain.crop or "
        "terrain.window) or lower drive.min_distance_m"
    )


def passes_on_first_map(
    truth: Grid,
    ace: Ace,
    perception: PerceptionConfig,
    params: SimParams,
    rng: np.random.Generator,
) -> Callable[[Pose], bool]:
    """``accept_start`` for :func:`sample_start_goal`: the start pose passes ACE on the map the
    rover first perceives there (:func:`~mlnav.sim.closed_loop.first_map`, drawn from a copy
    of ``rng`` in its state at the call: the trial's own stream). On the truth a start can sit
    within the perceived map's noise of a limit; such a start fails every planner's first
    cycle alike and measures nothing."""

    def accept(start: Pose) -> bool:
        seen = first_map(truth, start, perception, copy.deepcopy(rng), params)
        return bool(ace.poses(seen, start.as_array()[None]).passed[0])

    return accept


def truth_from_config(cfg: dict[str, Any]) -> tuple[Grid, dict[str, Any]]:
    """The drive's ground truth and a summary of it: a synthetic terrain drawn from ``seed``,
    or with ``terrain=dem`` a real DEM loaded as the evaluation loads it
    (:func:`mlnav.terrain.dem.load_dem_truth`)."""
    terrain = cfg["terrain"]
    if terrain["name"] == "dem":
        from mlnav.terrain.dem import dem_summary, load_dem_truth

        summary = {**dem_summary(terrain), "path": str(terrain["path"])}
        summary.update({k: terrain[k] for k in ("crop", "window") if terrain.get(k) is not None})
        return load_dem_truth(terrain), summary
    from mlnav.terrain.synthetic import generate_terrain, spec_from_config

    generated = generate_terrain(spec_from_config(terrain), int(cfg["seed"]))
    return generated.grid, generated.meta.summary()


def _check_on_map(truth: Grid, start: Pose, goal: tuple[float, float]) -> None:
    """ValueError naming the map's extent if a given start or goal lies off the terrain."""
    x0, x1, y0, y1 = truth.extent
    for name, (x, y) in (("drive.start", (start.x, start.y)), ("drive.goal", goal)):
        if not (x0 <= x <= x1 and y0 <= y <= y1):
            raise ValueError(
                f"{name} ({x:g}, {y:g}) m lies off the terrain, which covers x {x0:g}-{x1:g} m, "
                f"y {y0:g}-{y1:g} m (a DEM crop keeps the file's frame: metres from its "
                "south-west corner); pick a point inside, or leave drive.start and drive.goal "
                "null to draw them"
            )


def learned_model(cfg: Mapping[str, Any]) -> Path | None:
    """The ONNX file a learned variant plans with (``heuristic.model_path``, ``auto``
    resolved: :func:`mlnav.planner.heuristics.resolve_model_path`); None for other variants."""
    from mlnav.planner.heuristics import resolve_model_path

    h = cfg.get("heuristic") or {}
    return resolve_model_path(h.get("model_path", "auto")) if h.get("kind") == "learned" else None


def model_provenance(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """Which heuristic file a learned variant used (``model_path``, ``model_sha256``), for the
    records of a drive or a run; empty for other variants."""
    model = learned_model(cfg)
    if model is None or not model.is_file():
        return {}
    return {"model_path": str(model), "model_sha256": file_sha256(model)}


def drive_from_config(cfg: Any) -> tuple[TrialResult, Planner, Grid, dict[str, Any]]:
    """Run the drive of a ``conf/drive.yaml`` config on a synthetic terrain or a DEM; returns
    (trial, planner, truth, meta)."""
    cfg = as_dict(cfg, "drive")
    seed = int(cfg["seed"])
    truth, terrain_summary = truth_from_config(cfg)
    planner = build_planner(cfg, truth.resolution)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 7]))
    perception, params = PerceptionConfig.from_config(cfg["perception"]), SimParams(**cfg["sim"])
    d = cfg["drive"]
    if (d.get("start") is None) != (d.get("goal") is None):
        raise ValueError(
            "drive.start and drive.goal go together: give both ([x, y, psi] and [x, y], m and "
            "rad in the terrain's frame) or neither (drawn from the seed)"
        )
    if d.get("start") is not None:
        start = Pose(*map(float, d["start"]))
        goal = (float(d["goal"][0]), float(d["goal"][1]))
        _check_on_map(truth, start, goal)
    else:
        start, goal = sample_start_goal(
            truth,
            planner.ace,
            rng,
            d["min_distance_m"],
            d["max_distance_m"],
            d["edge_margin_m"],
            passes_on_first_map(truth, planner.ace, perception, params, rng),
        )
    trial = run_trial(truth, start, goal, planner, perception, rng, params)
    meta = {
        "seed": seed,
        "terrain": terrain_summary,
        "experiment": cfg.get("experiment_name"),
        "start": [start.x, start.y, start.psi],
        "goal": list(goal),
        **model_provenance(cfg),
    }
    return trial, planner, truth, meta
