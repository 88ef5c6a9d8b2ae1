"""ACE tightness against the simulator's truth: truly safe poses it rejects, per slope.

    python benchmarks/bench_ace_tightness.py [--json reports/bench_ace_tightness.json]

Fully known benign-style terrains (k = 5 %, fractal 3 cm, 16 m maps) with the slope fixed
per bin, 10,000 random poses per bin (2 m inside the map), ACE on the true map against
:class:`mlnav.sim.truth.TruthChecker`: the share of truly safe poses ACE rejects and which
checks reject them, ``violations`` (ACE passes, truly unsafe: must be 0) and
``bound_escapes`` (a true quantity outside ACE's bounds). Bare planes (no rocks, no relief):
the largest slope, in 0.5° steps, at which all 16 headings pass ACE, and ACE's bounds against
the truth at 14° uphill.
"""

from __future__ import annotations

import math
import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks.common import parser, print_table, write_json  # noqa: E402

SLOPE_BINS = ((0, 4), (4, 8), (8, 12), (12, 16), (16, 20), (20, 25))
POSES_PER_BIN = 10_000
MARGIN_M = 2.0


def bare_plane(slope_deg: float, size: int = 120, res: float = 0.05):
    """Plane rising along +x about the map centre, and the centre's (x, y)."""
    from mlnav.grid import Grid

    x = (np.arange(size) - size // 2) * res
    g = Grid(np.tile(math.tan(math.radians(slope_deg)) * x, (size, 1)).astype(np.float32), res)
    return g, g.cell_to_world(size // 2, size // 2)


def main() -> None:
    args = parser(__doc__.splitlines()[0]).parse_args()
    import cv2

    cv2.setNumThreads(1)
    from mlnav.ace.ace import FAIL_NAMES, Ace
    from mlnav.ace.rover import load_rover
    from mlnav.sim.ace_vs_truth import BOUND_NAMES, escapes
    from mlnav.sim.truth import TruthChecker
    from mlnav.terrain.synthetic import generate_terrain, load_preset

    rover = load_rover()
    ace = Ace(rover, resolution=0.05)
    rng = np.random.default_rng(0)
    rows, figures = [], {}
    for i, (lo, hi) in enumerate(SLOPE_BINS):
        spec = load_preset(
            "benign", slope_deg=[lo, hi], k=[0.05, 0.05], size_m=16.0, terrain_class=None
        )
        truth = generate_terrain(spec, seed=i).grid
        x0, x1, y0, y1 = truth.extent
        n = POSES_PER_BIN
        poses = np.stack(
            [
                rng.uniform(x0 + MARGIN_M, x1 - MARGIN_M, n),
                rng.uniform(y0 + MARGIN_M, y1 - MARGIN_M, n),
                rng.uniform(-np.pi, np.pi, n),
            ],
            axis=1,
        )
        result = ace.poses(truth, poses)
        state = TruthChecker(truth, rover).state(poses)
        bad = escapes(result, state)
        safe = state.safe
        rejected = safe & ~result.passed
        share = rejected.sum() / max(safe.sum(), 1)
        by_check = {
            name: float((result.fail_bits[rejected] & bit != 0).mean()) if rejected.any() else 0.0
            for bit, name in FAIL_NAMES.items()
        }
        n_escapes = int(np.any([bad[q] for q in BOUND_NAMES], axis=0).sum())
        top = sorted(((v, k) for k, v in by_check.items() if v > 0), reverse=True)[:4]
        rows.append(
            [
                f"{lo}-{hi}",
                f"{100 * safe.mean():.1f}",
                f"{100 * result.passed.mean():.1f}",
                f"{100 * share:.1f}",
                ", ".join(f"{k} {100 * v:.0f}%" for v, k in top) or "-",
                int(bad["violation"].sum()),
                n_escapes,
                " ".join(f"{q}:{int(bad[q].sum())}" for q in BOUND_NAMES if bad[q].any()) or "-",
            ]
        )
        figures[f"rejected_safe_{lo}_{hi}"] = float(share)
        figures[f"rejected_safe_by_check_{lo}_{hi}"] = by_check
        figures[f"violations_{lo}_{hi}"] = int(bad["violation"].sum())
        figures[f"bound_escapes_{lo}_{hi}"] = n_escapes
    figures["violations"] = sum(figures[f"violations_{lo}_{hi}"] for lo, hi in SLOPE_BINS)
    figures["bound_escapes"] = sum(figures[f"bound_escapes_{lo}_{hi}"] for lo, hi in SLOPE_BINS)
    print_table(
        f"ACE vs truth on known terrain (k = 5 %, {POSES_PER_BIN} poses per bin)",
        [
            "slope°",
            "truly safe %",
            "ACE pass %",
            "safe rejected %",
            "rejected by",
            "violations",
            "bound escapes",
            "escapes by quantity",
        ],
        rows,
    )

    # Bare planes: the largest slope (0.5° steps) at which every heading passes.
    headings = np.arange(16) * 2 * np.pi / 16
    pass_deg = 0.0
    for slope in np.arange(0.0, 30.01, 0.5):
        grid, (xc, yc) = bare_plane(float(slope))
        poses = np.stack([np.full(16, xc), np.full(16, yc), headings], axis=1)
        if not ace.poses(grid, poses).passed.all():
            break
        pass_deg = float(slope)
    figures["bare_plane_pass_deg"] = pass_deg
    grid, (xc, yc) = bare_plane(14.0)
    pose = np.array([[xc, yc, 0.0]])  # uphill
    r, s = ace.poses(grid, pose), TruthChecker(grid, rover).state(pose)
    plane_rows = [
        [
            "pitch °",
            math.degrees(r.pitch_min[0]),
            math.degrees(r.pitch_max[0]),
            math.degrees(s.pitch[0]),
        ],
        [
            "roll °",
            math.degrees(r.roll_min[0]),
            math.degrees(r.roll_max[0]),
            math.degrees(s.roll[0]),
        ],
        ["clearance m", float(r.clearance[0]), float("nan"), float(s.clearance[0])],
    ]
    figures["plane_14deg"] = {
        "pitch_min_deg": plane_rows[0][1],
        "pitch_max_deg": plane_rows[0][2],
        "pitch_true_deg": plane_rows[0][3],
        "clearance_bound_m": plane_rows[2][1],
        "clearance_true_m": plane_rows[2][3],
    }
    print_table(
        f"Bare planes: all 16 headings pass ACE up to {pass_deg:.1f}°; at 14° uphill:",
        ["quantity", "ACE lower", "ACE upper", "truth"],
        [[q, f"{a:.3f}", "-" if b != b else f"{b:.3f}", f"{t:.3f}"] for q, a, b, t in plane_rows],
    )
    write_json(args.json, figures)


if __name__ == "__main__":
    main()
