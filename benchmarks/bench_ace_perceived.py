"""How much ACE loses on the rover's *perceived* map against the true terrain: the share of
the default tree's 1,694 paths that pass from a drive start, on seeded terrains.

    python benchmarks/bench_ace_perceived.py [--json PATH] [--slopes 0,8,12] [--k 0.04,0.10]

Maps, per terrain (4 seeds per slope × k, 24 m, a start where ACE passes on the truth): the
truth; the map the simulator builds (a view 2 m back fused with the view at the start); the
same with exact heights; and with 1.7-2.5× the noise and the last view only (no fusion).
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks.common import parser, print_table, write_json  # noqa: E402


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    ap.add_argument("--slopes", default="0,8,12")
    ap.add_argument("--k", default="0.04,0.10")
    ap.add_argument("--seeds", type=int, default=4)
    args = ap.parse_args()

    import numpy as np

    from mlnav.ace.ace import Ace
    from mlnav.ace.rover import load_rover
    from mlnav.grid import Pose
    from mlnav.perception import MAP_FUSION, PerceptionConfig, fuse, perceive
    from mlnav.planner.tree import load_tree
    from mlnav.sim.closed_loop import empty_map
    from mlnav.sim.drive import sample_start_goal
    from mlnav.terrain.synthetic import generate_terrain, load_preset

    rover = load_rover()
    ace = Ace(rover, resolution=0.05)
    tree = load_tree("default")
    valid = np.arange(tree.path_pose_index.shape[1])[None, :] < tree.n_poses[:, None]
    noisy = PerceptionConfig()
    exact = dataclasses.replace(noisy, noise_sigma0=0.0, noise_sigma_per_m2=0.0)
    noisier = dataclasses.replace(noisy, noise_sigma0=0.005, noise_sigma_per_m2=2.5e-4)

    def seen(truth, start, cfg, method, rng):
        m = empty_map(truth)
        c, s = math.cos(start.psi), math.sin(start.psi)
        for view in (Pose(start.x - 2 * c, start.y - 2 * s, start.psi), start):
            m = fuse(m, perceive(truth, view, cfg, rng), inplace=True, method=method)
        return m

    def paths_pass(a, grid, poses):
        ok = a.poses(grid, poses).passed
        return float((ok[tree.path_pose_index] | ~valid).all(axis=1).mean())

    cols = ["truth", "seen", "seen, exact heights", "seen, noisier, last view"]
    rows, figures = [], {}
    for slope in (float(v) for v in args.slopes.split(",")):
        for k in (float(v) for v in args.k.split(",")):
            acc = {c: [] for c in cols}
            for seed in range(args.seeds):
                spec = load_preset("complex", slope_deg=slope, k=k, size_m=24.0)
                truth = generate_terrain(spec, seed).grid
                rng = np.random.default_rng(seed)
                try:
                    start, _ = sample_start_goal(truth, ace, rng, 3.0, 5.0, 8.0)
                except ValueError:
                    continue
                poses = tree.to_world(start)
                new = seen(truth, start, noisy, MAP_FUSION, np.random.default_rng(seed))
                acc["truth"].append(paths_pass(ace, truth, poses))
                acc["seen"].append(paths_pass(ace, new, poses))
                m = seen(truth, start, exact, MAP_FUSION, np.random.default_rng(seed))
                acc["seen, exact heights"].append(paths_pass(ace, m, poses))
                m = seen(truth, start, noisier, "latest", np.random.default_rng(seed))
                acc["seen, noisier, last view"].append(paths_pass(ace, m, poses))
            means = [100.0 * float(np.mean(acc[c])) if acc[c] else float("nan") for c in cols]
            rows.append([f"{slope:.0f}", f"{k:.2f}", *means])
            for c, v in zip(cols, means, strict=True):
                figures[f"slope{slope:.0f}_k{k:.2f}_{c}"] = v
    print_table(
        f"% of the default tree's paths passing ACE from a start ({args.seeds} seeds each)",
        ["slope°", "k", *cols],
        rows,
    )
    write_json(args.json, figures)


if __name__ == "__main__":
    main()
