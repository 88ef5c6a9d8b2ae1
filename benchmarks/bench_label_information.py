"""What the heuristic's input must carry: how well ACE recomputed from a dataset sample's
input layers reproduces its labels, inside the footprint mask.

    python benchmarks/bench_label_information.py [--dataset data/dataset] [--n 16] [--json PATH]

Labels are ACE on the perceived map, whose occluded cells hold a ceiling (the sight line's
height) that ACE's upper bounds read. Recomputed from the heights alone, ACE disagrees with
most labels; from heights + ceilings it comes closer, short only of what the map's noise σ
(not an input) changes. Hence the network's third input channel
(:mod:`mlnav.heuristic_contract`).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks.common import parser, print_table, write_json  # noqa: E402


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    ap.add_argument("--dataset", type=Path, default=Path("data/dataset"))
    ap.add_argument("--n", type=int, default=16, help="validation samples")
    args = ap.parse_args()

    import json

    import h5py
    import numpy as np

    from mlnav.ace.ace import Ace, AceParams
    from mlnav.ace.rover import rover_from_config
    from mlnav.data import schema
    from mlnav.data.datamodule import footprint_mask
    from mlnav.grid import CEILING_LAYER, Grid

    if not (args.dataset / "index.json").is_file():
        sys.exit(
            f"error: no dataset at {args.dataset}; make one first "
            "(python -m pipelines.make_dataset) or pass --dataset DIR"
        )
    res = float(schema.read_index(args.dataset)["resolution"])
    agree = {"heights only": [], "heights + ceilings": []}
    fail_frac, occluded = [], []
    done = 0
    for shard in schema.list_shards(args.dataset, "val"):
        with h5py.File(shard, "r") as f:
            cfg = json.loads(f.attrs["config"])
            ace = Ace(rover_from_config(cfg["rover"]), AceParams.from_config(cfg.get("ace")), res)
            for i in range(int(f.attrs["n_samples"])):
                if done >= args.n:
                    break
                h, c = f["height"][i], f["ceiling"][i]
                y = f["fail"][i].astype(bool)
                m = footprint_mask(cfg["rover"], cfg.get("ace"), res, h.shape[0])
                bare = ace.map(Grid(h, res), bounds=False).fail
                full = ace.map(Grid(h, res, layers={CEILING_LAYER: c}), bounds=False).fail
                agree["heights only"].append(float((bare == y)[m].mean()))
                agree["heights + ceilings"].append(float((full == y)[m].mean()))
                fail_frac.append(float(y[m].mean()))
                occluded.append(float((~np.isfinite(h) & np.isfinite(c)).mean()))
                done += 1
        if done >= args.n:
            break
    rows = [
        [name, 100 * float(np.mean(v)), 100 * float(np.min(v)), 100 * float(np.max(v))]
        for name, v in agree.items()
    ]
    print_table(
        f"ACE from the sample's layers vs its labels, {done} validation samples of "
        f"{args.dataset} (fail share {100 * np.mean(fail_frac):.1f} %, occluded cells "
        f"{100 * np.mean(occluded):.1f} %)",
        ["recomputed from", "agree % mean", "min", "max"],
        rows,
    )
    write_json(
        args.json,
        {
            "samples": done,
            "agree_heights_only_pct": rows[0][1],
            "agree_with_ceilings_pct": rows[1][1],
            "fail_pct": 100 * float(np.mean(fail_frac)),
            "occluded_cells_pct": 100 * float(np.mean(occluded)),
        },
    )


if __name__ == "__main__":
    main()
