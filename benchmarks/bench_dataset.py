"""Dataset generation throughput at demo settings (0.05 m, 320² crops): pairs per second on
2 worker processes end to end, and where one pair's time goes (single process).

    python benchmarks/bench_dataset.py [--json reports/bench_dataset.json] [--pairs 64]
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks.common import parser, print_table, write_json  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def demo_config(out_dir: Path, pairs: int, workers: int) -> dict:
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    terrains = max(2, pairs // 8)
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(
            "make_dataset",
            overrides=[
                "scale=demo",
                f"dataset.out_dir={out_dir}",
                f"dataset.n_terrains={terrains}",
                f"dataset.n_pairs={pairs}",
                f"dataset.n_val_pairs={pairs // 5}",
                "dataset.pairs_per_shard=8",
                f"dataset.workers={workers}",
            ],
        )
    return OmegaConf.to_container(cfg, resolve=True)


def stage_times(cfg: dict, n: int = 8) -> dict[str, float]:
    """Seconds per pair of each step, measured in this process."""
    from mlnav.data import schema
    from mlnav.data.generate import DatasetSpec, _Context, perceived_crop, sample_rover_pose
    from mlnav.terrain.synthetic import generate_terrain

    ctx = _Context(cfg, DatasetSpec.from_config(cfg["dataset"], 0.05), "bench")
    t = {
        "terrain (per terrain / 8 pairs)": 0.0,
        "pose": 0.0,
        "perception (2 views)": 0.0,
        "ACE map": 0.0,
    }
    samples = []
    for i in range(n):
        t0 = time.perf_counter()
        terrain = generate_terrain(ctx.terrain_spec, 1000 + i // 8)
        t["terrain (per terrain / 8 pairs)"] += (time.perf_counter() - t0) / 8
        rng = np.random.default_rng(i)
        t0 = time.perf_counter()
        pose, _ = sample_rover_pose(terrain.grid, ctx.ace, rng, 10.0, 30)
        t["pose"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        crop = perceived_crop(terrain.grid, pose, ctx, rng)
        t["perception (2 views)"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        amap = ctx.ace.map(crop, bounds=False)
        t["ACE map"] += time.perf_counter() - t0
        samples.append(
            schema.Sample(
                crop.height,
                crop.layers["ceiling"],
                crop.layers["variance"],
                amap.fail,
                amap.cost,
                {k: 0 for k in schema.META_FIELDS},
            )
        )
    tmp = Path(tempfile.mkdtemp())
    t0 = time.perf_counter()
    schema.write_shard(tmp / "s.h5", samples, {}, "lzf")
    t["HDF5 write (lzf)"] = time.perf_counter() - t0
    shutil.rmtree(tmp)
    return {k: v / n for k, v in t.items()}


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=64)
    args = ap.parse_args()
    from mlnav.data.generate import make_dataset

    figures = {}
    rows = []
    for workers in (1, 2):
        out = Path(tempfile.mkdtemp()) / "ds"
        cfg = demo_config(out, args.pairs, workers)
        t0 = time.perf_counter()
        make_dataset(cfg, progress=False)
        dt = time.perf_counter() - t0
        shutil.rmtree(out.parent)
        rate = args.pairs / dt
        figures[f"pairs_per_s_{workers}_workers"] = rate
        rows.append([f"{workers} worker(s), end to end", args.pairs, dt, rate])
    figures["pairs_per_s"] = figures["pairs_per_s_2_workers"]
    print_table(
        "ACE-map dataset generation, demo settings (target: >= 20 pairs/s on 2 cores)",
        ["run", "pairs", "s", "pairs/s"],
        rows,
    )
    stages = stage_times(demo_config(Path("/nonexistent"), 8, 1))
    print_table(
        "one pair, single process",
        ["step", "ms per pair"],
        [[k, v * 1e3] for k, v in stages.items()] + [["total", sum(stages.values()) * 1e3]],
    )
    figures["ms_per_pair_by_step"] = {k: v * 1e3 for k, v in stages.items()}
    write_json(args.json, figures)


if __name__ == "__main__":
    main()
