"""The whole planning cycle in closed-loop drives, one core: the global planner's cost-to-go,
the learned heuristic's one inference, the ranking and the ACE search, median and p95 over
every cycle of the drives.

    python benchmarks/bench_cycle.py [--json reports/bench/bench_cycle.json]
        [--experiment mlnav_dagger] [--terrains 3] [--model auto] [--scale demo]

Drives ``--terrains`` test terrains per class of the scale's suite (conf/eval/<scale>.yaml's
seeds, the first ones) with ``--experiment`` on one core (ONNX Runtime, OpenCV and BLAS at 1
thread), as the Monte Carlo drives them, and times each cycle: what a rover computes per step
between perceiving and driving. ``--model``: the ONNX file (``auto``: the planner's own, this
checkout's ``models/heuristic.onnx`` else the shipped ``pretrained/heuristic.onnx``).
Targets (MLNav†): heuristic ≤ 25 ms median, whole cycle ≤ 100 ms median; p95 reported.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks.common import parser, print_table, write_json  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PARTS = ("global", "heuristic", "ranking", "ace_search")


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    ap.add_argument("--experiment", default="mlnav_dagger")
    ap.add_argument("--terrains", type=int, default=3, help="test terrains per class")
    ap.add_argument("--model", default="auto", help="heuristic.model_path")
    ap.add_argument("--scale", default="demo", help="its test suite (conf/eval/<scale>.yaml)")
    args = ap.parse_args()
    import cv2
    from hydra import compose, initialize_config_dir

    from mlnav.config import as_dict
    from mlnav.planner.heuristics import resolve_model_path
    from mlnav.sim.montecarlo import TrialWorker, plan_trials

    cv2.setNumThreads(1)
    overrides = [f"experiment={args.experiment}", f"scale={args.scale}", "eval.progress=false"]
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        probe = compose("evaluate", overrides=overrides)
        learned = probe.heuristic.kind == "learned"
        if learned:
            overrides += [f"heuristic.model_path={args.model}", "heuristic.threads=1"]
        cfg = as_dict(compose("evaluate", overrides=overrides), "evaluate")
    model = str(resolve_model_path(args.model)) if learned else "-"
    specs = [s for s in plan_trials(cfg) if s.terrain_index < args.terrains]
    worker = TrialWorker(cfg)
    times = {k: [] for k in (*PARTS, "cycle")}
    drives = 0
    for spec in specs:
        trial = worker.drive(spec)[0]
        if trial is None:  # no_start: nowhere to stand
            continue
        drives += 1
        for c in trial.cycles:
            t = c.timings_ms
            for k in PARTS:
                times[k].append(t.get(k, 0.0))
            times["cycle"].append(t["total"] + t["global"])
    rows, figures = [], {"experiment": args.experiment, "model": model, "drives": drives}
    for k, v in times.items():
        a = np.asarray(v, float)
        med, p95 = float(np.median(a)), float(np.percentile(a, 95))
        rows.append([k, len(a), med, p95, float(a.max())])
        figures[f"{k}_ms_median"], figures[f"{k}_ms_p95"] = med, p95
    print_table(
        f"{args.experiment}: ms per planning cycle over {drives} drives, one core "
        f"(targets: heuristic ≤ 25 ms, cycle ≤ 100 ms median; model {model})",
        ["part", "cycles", "median ms", "p95 ms", "max ms"],
        rows,
    )
    met = figures["cycle_ms_median"] <= 100 and (
        not learned or figures["heuristic_ms_median"] <= 25
    )
    print(f"\ntargets {'met' if met else 'NOT met'}")
    write_json(args.json, figures)


if __name__ == "__main__":
    main()
