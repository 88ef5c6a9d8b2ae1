"""ACE throughput: pose checks per second for (a) per-pose, (b) whole 8-heading map, (c) the
plain reference, on 128² and 256² maps of rough synthetic terrain, one core.

    python benchmarks/bench_ace.py [--json reports/bench_ace.json]

Flight hardware (RAD750) does ≈ 80 pose checks/s (12 ms each, paper §V).
"""

from __future__ import annotations

import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core, as the target states
os.environ.setdefault("OPENCV_FOR_THREADS_NUM", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks.common import best_of, parser, print_table, write_json  # noqa: E402


def main() -> None:
    args = parser(__doc__.splitlines()[0]).parse_args()
    import cv2

    cv2.setNumThreads(1)
    from mlnav.ace.ace import Ace
    from mlnav.ace.reference import ace_pose_reference
    from mlnav.ace.rover import load_rover
    from mlnav.terrain.synthetic import generate_terrain, load_preset

    ace = Ace(load_rover(), resolution=0.05)
    terrain = generate_terrain(load_preset("mixed"), seed=1).grid
    rng = np.random.default_rng(0)
    rows, figures = [], {}
    for size in (128, 256):
        grid = terrain.crop_centered(20.0, 20.0, size)
        n_map = 8 * size * size
        # (b) as the dataset and the oracle use it: pass/fail and cost per cell and heading.
        t_map = best_of(lambda grid=grid: ace.map(grid, bounds=False), repeats=3)
        t_map_bounds = best_of(lambda grid=grid: ace.map(grid), repeats=3)
        x0, x1, y0, y1 = grid.extent
        n = 20_000
        poses = np.stack(
            [rng.uniform(x0, x1, n), rng.uniform(y0, y1, n), rng.uniform(-np.pi, np.pi, n)], axis=1
        )
        fm = ace.filtered(grid)
        t_pose = best_of(
            lambda grid=grid, fm=fm, poses=poses: ace.poses(grid, poses, filtered=fm), repeats=3
        )
        t_filter = best_of(lambda grid=grid: ace.filtered(grid), repeats=3)
        n_ref = 40
        t_ref = best_of(
            lambda grid=grid, sub=poses[:n_ref]: [ace_pose_reference(ace, grid, *p) for p in sub],
            repeats=1,
            min_time=0.0,
        )
        boxes = [ace.interior(k, size, size) for k in range(8)]
        n_inner = sum(max(0, b - a) * max(0, d - c) for a, b, c, d in boxes)
        map_rate, pose_rate, ref_rate = n_map / t_map, n / t_pose, n_ref / t_ref
        rows += [
            [f"{size}²", "(b) map, 8 headings: pass + cost", n_map, t_map * 1e3, map_rate / 1e6],
            [
                f"{size}²",
                f"    of which computed ({n_inner / n_map:.0%}; rest off-map)",
                n_inner,
                t_map * 1e3,
                n_inner / t_map / 1e6,
            ],
            [
                f"{size}²",
                "(b) map, 8 headings: + all bounds",
                n_map,
                t_map_bounds * 1e3,
                n_map / t_map_bounds / 1e6,
            ],
            [f"{size}²", "(a) poses (filters reused)", n, t_pose * 1e3, pose_rate / 1e6],
            [f"{size}²", "    + filters once per map", 1, t_filter * 1e3, float("nan")],
            [f"{size}²", "(c) plain reference", n_ref, t_ref * 1e3, ref_rate / 1e6],
        ]
        figures[f"map_poses_per_s_{size}"] = map_rate
        figures[f"map_computed_poses_per_s_{size}"] = n_inner / t_map
        figures[f"pose_poses_per_s_{size}"] = pose_rate
        figures[f"reference_poses_per_s_{size}"] = ref_rate
    figures["pose_poses_per_s"] = figures["pose_poses_per_s_256"]
    figures["reference_poses_per_s"] = figures["reference_poses_per_s_256"]
    print_table(
        "ACE pose checks, one core (target: (b) >= 10 M/s at 256²; RAD750 ≈ 80/s)",
        ["map", "front end", "poses", "ms", "M poses/s"],
        [[r[0], r[1], r[2], r[3], f"{r[4]:.3f}" if r[4] == r[4] else "-"] for r in rows],
    )
    write_json(args.json, figures)


if __name__ == "__main__":
    main()
