"""How well a per-epoch validation subset stands for the whole split: a checkpoint's accuracy
on consecutive blocks of the split's first pairs (what ``train.limit_val_batches`` reads)
against the same number of pairs spread evenly over it (``data.val_subset``).

    python benchmarks/bench_val_subset.py --checkpoint models/unet_paper_ctx/best.ckpt \
        [--dataset data/dataset_paper] [--block 64] [--blocks 2] [--spread 160]

Shards run terrain by terrain, so the first pairs are a few terrains. Pixel accuracy at the
calibrated decision (p > 0.5, as ``val_acc_pixel``) inside the footprint mask, float32, one
thread. Compare the rows with the checkpoint's ``metrics.json`` (all pairs).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks.common import parser, print_table, write_json  # noqa: E402


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", type=Path, required=True, help="a pipelines.train ckpt")
    ap.add_argument("--dataset", type=Path, default=Path("data/dataset_paper"))
    ap.add_argument("--block", type=int, default=64, help="pairs per block of the first ones")
    ap.add_argument("--blocks", type=int, default=2, help="consecutive blocks from pair 0")
    ap.add_argument("--spread", type=int, default=160, help="pairs spread over the split")
    args = ap.parse_args()
    if not args.checkpoint.is_file():
        ap.error(f"--checkpoint {args.checkpoint}: no such file; train one with pipelines.train")

    import torch

    from mlnav.data.datamodule import AceMapDataModule, spread_indices
    from mlnav.models.lightning_module import HeuristicModule

    torch.set_num_threads(1)
    dm = AceMapDataModule(args.dataset)
    dm.setup("fit")
    ds = dm.val_set
    module = HeuristicModule.load_from_checkpoint(str(args.checkpoint), map_location="cpu").eval()

    def accuracy(indices: list[int]) -> float:
        right = total = 0
        with torch.no_grad():
            for i in indices:
                x, y, mask = (t.unsqueeze(0) for t in ds[i])
                pred = module(x) > module.decision_logit
                right += int((pred == y.bool())[mask].sum())
                total += int(mask.sum())
        return right / max(total, 1)

    rows, figures = [], {}
    for b in range(args.blocks):
        picks = list(range(b * args.block, min((b + 1) * args.block, len(ds))))
        acc = accuracy(picks)
        rows.append([f"pairs {picks[0]}-{picks[-1]} (first ones)", len(picks), f"{100 * acc:.2f}"])
        figures[f"block{b}_acc"] = acc
    picks = spread_indices(len(ds), args.spread)
    acc = accuracy(picks)
    rows.append([f"{len(picks)} spread over all {len(ds)}", len(picks), f"{100 * acc:.2f}"])
    figures["spread_acc"] = acc
    print_table(
        f"Validation pixel accuracy of {args.checkpoint} by subset",
        ["subset", "pairs", "acc %"],
        rows,
    )
    write_json(args.json, figures)


if __name__ == "__main__":
    main()
