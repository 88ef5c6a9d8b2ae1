"""Monte Carlo throughput: trials per minute per core, and the speed-up from 1 to 2 workers
with the local process pool and with Ray (a local 2-CPU cluster).

    python benchmarks/bench_montecarlo.py [--json reports/bench_montecarlo.json]
        [--scale demo] [--experiment baseline_dagger] [--terrains 2]

The same trials (``--terrains`` per class of the suite, one start/goal pair each, the
scale's eval section) run four times, in fresh output folders: local 1 worker, local 2, Ray
1 CPU, Ray 2 CPUs. The wall time includes each backend's start-up (pool spawn, Ray cluster
start), as a user sees it. Every run must give the same trial outcomes (checked).
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks.common import parser, print_table, write_json  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def compose(scale: str, experiment: str, terrains: int, out: Path) -> dict:
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        cfg = hydra_compose(
            "evaluate",
            overrides=[
                f"scale={scale}",
                f"experiment={experiment}",
                f"eval.n_terrains={terrains}",
                "eval.pairs_per_terrain=1",
                f"eval.out_dir={out}",
                "eval.progress=false",
            ],
        )
    return OmegaConf.to_container(cfg, resolve=True)


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    ap.add_argument("--scale", default="demo")
    ap.add_argument("--experiment", default="baseline_dagger")
    ap.add_argument("--terrains", type=int, default=2, help="test terrains per class")
    args = ap.parse_args()

    from mlnav.sim.montecarlo import TIMING_FIELDS, evaluate, read_trials_csv
    from mlnav.sim.runners import LocalRunner, RayRunner

    runs = {
        "local, 1 worker": LocalRunner(1),
        "local, 2 workers": LocalRunner(2),
        "ray, 1 CPU": RayRunner(num_cpus=1, batch_size=1),
        "ray, 2 CPUs": RayRunner(num_cpus=2, batch_size=1),
    }
    wall, outcomes = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for i, (name, runner) in enumerate(runs.items()):
            cfg = compose(args.scale, args.experiment, args.terrains, Path(tmp) / str(i))
            t0 = time.perf_counter()
            s = evaluate(cfg, runner)
            wall[name] = time.perf_counter() - t0
            rows = read_trials_csv(s.out_dir / "trials.csv")
            outcomes[name] = [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in rows]
            n = len(rows)
    # NaN-safe comparison (inefficiency is NaN for failed trials)
    same = {json.dumps(o, sort_keys=True, default=str) for o in outcomes.values()}
    assert len(same) == 1, "backends disagree on trial outcomes"
    per_min = 60.0 * n / wall["local, 1 worker"]
    figures = {
        "trials": n,
        "scale": args.scale,
        "experiment": args.experiment,
        "trials_per_min_per_core": per_min,
        "speedup_2_workers_local": wall["local, 1 worker"] / wall["local, 2 workers"],
        "speedup_2_workers_ray": wall["ray, 1 CPU"] / wall["ray, 2 CPUs"],
        **{f"wall_s[{k}]": v for k, v in wall.items()},
    }
    print_table(
        f"Monte Carlo, {n} trials of {args.experiment} at scale={args.scale}",
        ["backend", "wall s", "trials/min", "speed-up vs 1"],
        [
            [
                k,
                v,
                60.0 * n / v,
                (wall["local, 1 worker"] if k.startswith("local") else wall["ray, 1 CPU"]) / v,
            ]
            for k, v in wall.items()
        ],
    )
    print(
        f"trials_per_min_per_core {per_min:.2f}; speedup_2_workers_local "
        f"{figures['speedup_2_workers_local']:.2f}; speedup_2_workers_ray "
        f"{figures['speedup_2_workers_ray']:.2f}"
    )
    write_json(args.json, figures)


if __name__ == "__main__":
    main()
