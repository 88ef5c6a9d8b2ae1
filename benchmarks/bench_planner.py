"""Planning-cycle time: median ms per cycle for Baseline, MLNav and the oracle, †-variants,
on benign and complex maps, with the default tree and the VLT; and the ranking alone.

    python benchmarks/bench_planner.py [--json reports/bench_planner.json] [--cycles 12]

Each case plans repeatedly on a rover map built the way the simulator builds it (a view fused
over an approach view on a seeded terrain). The learned heuristic is the planner's own file
(``models/heuristic.onnx``, else the shipped ``pretrained/heuristic.onnx``), else an untrained
U-Net at the deployment defaults exported on the fly (its latency does not depend on its
weights; its ranking does, so the ACE-check part of an untrained model's cycle is not
representative — the column says which was used).
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks.common import parser, print_table, write_json  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def learned_model(tmp: Path) -> tuple[Path, str]:
    """The planner's own file (``heuristic.model_path=auto``: this checkout's trained model,
    else the shipped one), or an untrained U-Net at the deployment defaults."""
    from mlnav.planner.heuristics import TRAINED_MODEL, resolve_model_path

    try:
        path = resolve_model_path("auto")
        return path, "trained" if path == TRAINED_MODEL else "pretrained"
    except FileNotFoundError:
        pass
    from mlnav.ace import ACE_VERSION
    from mlnav.heuristic_contract import HeuristicMetadata, InputNormalization
    from mlnav.models.export import export_onnx
    from mlnav.models.factory import build_model
    from mlnav.runs import code_version

    meta = HeuristicMetadata(
        resolution=0.05,
        crop_size=320,
        model="unet",
        normalization=InputNormalization(),
        dataset_hash="untrained",
        code_version=code_version(),
        ace_version=ACE_VERSION,
    )
    return export_onnx(
        build_model("unet").eval(), tmp / "u.onnx", input_size=320, metadata=meta
    ), "untrained"


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=12)
    args = ap.parse_args()
    import cv2
    import torch

    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    from omegaconf import OmegaConf

    from mlnav.ace.ace import Ace
    from mlnav.ace.rover import load_rover
    from mlnav.grid import Pose
    from mlnav.perception import MAP_FUSION, PerceptionConfig, fuse, perceive
    from mlnav.planner.costs import PlannerCosts
    from mlnav.planner.enav import SearchParams
    from mlnav.planner.global_planner import CostToGoMap
    from mlnav.planner.heuristics import build_heuristic
    from mlnav.planner.planner import Planner
    from mlnav.planner.tree import load_tree
    from mlnav.sim.closed_loop import empty_map
    from mlnav.terrain.synthetic import generate_terrain, load_preset

    ace = Ace(load_rover())
    tmp = Path(tempfile.mkdtemp())
    onnx_path, model_kind = learned_model(tmp)
    heuristics = {
        "none": build_heuristic({"kind": "none"}, ace=ace),
        "learned": build_heuristic(
            {
                "kind": "learned",
                "model_path": str(onnx_path),
                "threads": 1,
                "crop_size": 320,
                "resolution": 0.05,
            },
            ace=ace,
        ),
        "oracle": build_heuristic(
            {"kind": "oracle", "crop_size": 320, "resolution": 0.05}, ace=ace
        ),
    }
    variants = {  # name: (heuristic, beta, min ACE checks)
        "baseline": ("none", 0.0, 275),
        "baseline_dagger": ("none", 0.0, 0),
        "mlnav": ("learned", 60.0, 275),
        "mlnav_dagger": ("learned", 60.0, 0),
        "oracle_dagger": ("oracle", 60.0, 0),
    }
    base_cfg = OmegaConf.to_container(OmegaConf.load(ROOT / "conf" / "planner" / "default.yaml"))
    perception = PerceptionConfig()
    rows, figures = [], {}
    for terrain in ("benign", "complex"):
        truth = generate_terrain(load_preset(terrain, size_m=40.0), 11).grid
        # A start where the rover can stand: the first ACE-passing pose near the map centre.
        grid_poses = np.array(
            [[x, y, 0.6] for x in np.arange(14, 26, 0.5) for y in np.arange(14, 26, 0.5)]
        )
        ok = ace.poses(truth, grid_poses).passed
        pose, goal = Pose(*grid_poses[int(np.argmax(ok))]), (35.0, 33.0)
        rng = np.random.default_rng(0)
        rover_map = empty_map(truth)
        for back in (2.0, 0.0):
            view = Pose(
                pose.x - back * np.cos(pose.psi), pose.y - back * np.sin(pose.psi), pose.psi
            )
            rover_map = fuse(
                rover_map, perceive(truth, view, perception, rng), inplace=True, method=MAP_FUSION
            )
        for tree_name in ("default", "vlt"):
            tree = load_tree(tree_name)
            for name, (h, beta, mn) in variants.items():
                costs = PlannerCosts.from_config({**base_cfg, "beta": beta})
                cost_to_go = CostToGoMap.build(rover_map, goal, costs.global_planner)
                planner = Planner(tree, ace, costs, heuristics[h], SearchParams(min_ace_checks=mn))
                logs = []
                for _ in range(args.cycles):
                    # Every cycle sees a new map in a drive: drop the heuristic's score cache.
                    planner.heuristic.clear_cache()
                    logs.append(planner.plan(rover_map, pose, goal, cost_to_go))
                t = {
                    k: float(np.median([c.timings_ms[k] for c in logs])) for k in logs[0].timings_ms
                }
                key = f"{name}_{terrain}" + ("" if tree_name == "default" else f"_{tree_name}")
                figures[f"{key}_cycle_ms"] = t["total"]
                rows.append(
                    [
                        terrain,
                        tree_name,
                        name,
                        logs[0].ace_checks,
                        t["heuristic"],
                        t["ranking"],
                        t["ace_search"],
                        t["total"],
                    ]
                )
        # ranking alone (C_goal + C_proxy + sort) of the default tree's 1,694 paths
        import time

        costs = PlannerCosts.from_config({**base_cfg, "beta": 60.0})
        planner = Planner(load_tree("default"), ace, costs, heuristics["none"])
        poses_w = planner.tree.to_world(pose)
        scores = np.random.default_rng(1).uniform(0, 1, len(poses_w))
        cost_to_go = CostToGoMap.build(rover_map, goal, costs.global_planner)
        times = []
        for _ in range(20):
            t0 = time.perf_counter()
            ctx = planner.cost_context(rover_map, pose, goal, cost_to_go, scores, poses_w)
            _, total = costs.rank(ctx)
            np.argsort(total.cost, kind="stable")
            times.append((time.perf_counter() - t0) * 1e3)
        figures[f"ranking_ms_{terrain}"] = float(np.median(times))
    figures["ranking_ms"] = figures["ranking_ms_benign"]
    figures["learned_model"] = model_kind
    print_table(
        f"planning cycle, one core, median of {args.cycles} (targets: mlnav_dagger ≤ 100 ms, "
        f"ranking 1,694 paths ≤ 5 ms; learned model: {model_kind})",
        [
            "terrain",
            "tree",
            "variant",
            "ACE checks",
            "heuristic ms",
            "ranking ms",
            "ACE+search ms",
            "cycle ms",
        ],
        rows,
    )
    print(
        f"\nranking alone, default tree: {figures['ranking_ms']:.1f} ms (benign map), "
        f"{figures['ranking_ms_complex']:.1f} ms (complex map)"
    )
    write_json(args.json, figures)


if __name__ == "__main__":
    main()
