"""What a pose refiner costs per decided pose: ONNX Runtime latency of a refined U-Net against
its U-Net alone, crop by crop, with the number of poses the refiner decides on each.

    python benchmarks/bench_refiner_cost.py --checkpoint models/unet_paper_s18_refined/best.ckpt \
        [--dataset data/dataset_paper] [--val-crops 16] [--runs 5] \
        [--json reports/bench_refiner_cost.json]

A refined net's cost depends on the terrain: it decides the poses whose U-Net logit lies in
its band, from a handful on a flat crop to a fifth of them and more on a rock field. This
exports the checkpoint twice (with its refiner, and its U-Net alone), times both through the
planner's loader on one thread on each validation crop (the best of ``--runs`` calls, taken
in turn: the two files see the same machine state), counts the poses the refiner decides on
each crop (torch), and fits refined − U-Net = fixed + per-pose × poses by least squares: the
cost model behind ``pipelines.refine``'s ``fraction``.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks.common import add_checkpoint_args, parser, print_table, write_json  # noqa: E402


def decided_poses(unet, x) -> int:
    """Poses the U-Net's refiner decides on the network input ``x`` (1, 3, H, W): the band
    of its own logits, or the band's nearest ``max_poses``."""
    import torch

    with torch.no_grad():
        z = unet.logits_and_features(x)[0]  # the U-Net's logits, before the refiner
    return len(unet.refiner.selected(z))


def cost_fit(poses: np.ndarray, extra_ms: np.ndarray) -> tuple[float, float]:
    """(fixed ms, µs per decided pose) of the least-squares line extra = a + b · poses."""
    a = np.stack([np.ones_like(poses, dtype=float), poses.astype(float)], axis=1)
    (fixed, per_pose), *_ = np.linalg.lstsq(a, extra_ms.astype(float), rcond=None)
    return float(fixed), float(per_pose * 1e3)


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    add_checkpoint_args(ap)
    ap.add_argument("--val-crops", type=int, default=16)
    ap.add_argument("--runs", type=int, default=5, help="calls per crop and file (best kept)")
    args = ap.parse_args()
    if not args.dataset.is_dir():
        ap.error(f"--dataset {args.dataset}: no dataset; make one with pipelines.make_dataset")
    if args.val_crops < 2 or args.runs < 1:
        ap.error("--val-crops must be ≥ 2 (a line needs two points) and --runs ≥ 1")

    if not args.checkpoint.is_file():
        ap.error(f"--checkpoint {args.checkpoint}: no such file; fit one with pipelines.refine")
    import torch

    from mlnav.data.datamodule import spread_val_crops
    from mlnav.models.export import export_onnx, load_model_from_checkpoint
    from mlnav.planner.heuristic_onnx import OnnxHeuristic

    torch.set_num_threads(1)
    unet, meta = load_model_from_checkpoint(args.checkpoint)
    if getattr(unet, "refiner", None) is None:
        ap.error(f"--checkpoint {args.checkpoint}: no pose refiner; fit one with pipelines.refine")
    crops = spread_val_crops(args.dataset, args.val_crops)
    poses = np.array(
        [decided_poses(unet, torch.from_numpy(meta.normalization.apply(*c)[None])) for c in crops]
    )
    with tempfile.TemporaryDirectory() as tmp:
        refined_path = export_onnx(
            unet, Path(tmp) / "refined.onnx", input_size=meta.crop_size, metadata=meta
        )
        refiner, unet.refiner = unet.refiner, None
        try:
            base_path = export_onnx(
                unet, Path(tmp) / "unet.onnx", input_size=meta.crop_size, metadata=meta
            )
        finally:
            unet.refiner = refiner
        sessions = [OnnxHeuristic(p, threads=1) for p in (base_path, refined_path)]
        best = np.full((2, len(crops)), np.inf)
        for s in sessions:
            s.predict_logits(*crops[0])  # warm-up
        for _ in range(args.runs):
            for i, crop in enumerate(crops):
                for j, s in enumerate(sessions):
                    t0 = time.perf_counter()
                    s.predict_logits(*crop)
                    best[j, i] = min(best[j, i], (time.perf_counter() - t0) * 1e3)
    extra = best[1] - best[0]
    fixed, per_pose_us = cost_fit(poses, extra)
    interior = 8 * meta.crop_size**2
    rows = [
        [i, f"{p:,}", f"{100 * p / interior:.1f}", f"{b:.1f}", f"{r:.1f}", f"{r - b:.1f}"]
        for i, (p, b, r) in enumerate(zip(poses, best[0], best[1], strict=True))
    ]
    print_table(
        f"{args.checkpoint}: ORT 1 thread at {meta.crop_size}², best of {args.runs} per crop",
        ["crop", "poses decided", "% of poses", "U-Net ms", "refined ms", "refiner ms"],
        rows,
    )
    print(
        f"refiner ms ≈ {fixed:.2f} + {per_pose_us:.3f} µs × poses decided "
        f"(least squares over {len(crops)} crops); medians: U-Net {np.median(best[0]):.1f} ms, "
        f"refined {np.median(best[1]):.1f} ms, {int(np.median(poses)):,} poses"
    )
    write_json(
        args.json,
        {
            "fixed_ms": fixed,
            "per_pose_us": per_pose_us,
            "unet_median_ms": float(np.median(best[0])),
            "refined_median_ms": float(np.median(best[1])),
            "median_poses": float(np.median(poses)),
            "poses": poses.tolist(),
        },
    )


if __name__ == "__main__":
    main()
