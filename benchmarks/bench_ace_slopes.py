"""ACE's conservatism against slope: bounds on clean planes and pass rates on rocky terrain.

    python benchmarks/bench_ace_slopes.py [--json reports/bench_ace_slopes.json]

Planes of 0-20°, uphill heading: ACE's pitch bounds (they contain the slope) and its
belly-clearance bound (0.60 m on flat ground). Benign-style terrains (k = 5 %, fractal 3 cm) at
the same slopes: the share of poses (8 headings, interior of a 12 m crop, 3 seeds) that pass
ACE on the true terrain.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks.common import parser, print_table, write_json  # noqa: E402


def main() -> None:
    args = parser(__doc__.splitlines()[0]).parse_args()
    from mlnav.ace.ace import Ace
    from mlnav.ace.rover import load_rover
    from mlnav.grid import Grid
    from mlnav.terrain.synthetic import generate_terrain, load_preset

    ace = Ace(load_rover())
    rows, figures = [], {}
    base = load_preset("benign")
    for slope in (0, 4, 8, 12, 14, 16, 18, 20):
        t = math.tan(math.radians(slope))
        plane = Grid(np.tile(t * np.arange(120) * 0.05, (120, 1)).astype(np.float32), 0.05)
        x, y = plane.cell_to_world(60, 60)
        r = ace.poses(plane, np.array([[x, y, 0.0]]))
        rates = []
        for seed in range(3):
            spec = dataclasses.replace(base, slope_deg=(slope, slope), k=(0.05, 0.05))
            grid = generate_terrain(spec, seed).grid.crop_centered(20.0, 20.0, 240)
            rates.append(float(ace.map(grid, bounds=False).passed[:, 40:-40, 40:-40].mean()))
        rows.append(
            [
                slope,
                math.degrees(r.pitch_min[0]),
                math.degrees(r.pitch_max[0]),
                f"{float(r.clearance[0]):.3f}",
                100 * float(np.mean(rates)),
            ]
        )
        figures[f"plane_{slope}deg_clearance_m"] = float(r.clearance[0])
        figures[f"k5_{slope}deg_pass_pct"] = 100 * float(np.mean(rates))
    print_table(
        "ACE against slope (plane: uphill heading; terrain: k = 5 %, 3 seeds)",
        [
            "slope°",
            "ACE pitch min°",
            "ACE pitch max°",
            "plane clearance m",
            "k=5% pass %",
        ],
        rows,
    )
    write_json(args.json, figures)


if __name__ == "__main__":
    main()
