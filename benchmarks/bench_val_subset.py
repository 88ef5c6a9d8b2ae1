"""How well a per-epoch validation subset stands for the whole split: a checkpoint's accuracy
on consecutive blocks of the split's first pairs (what ``train.limit_val_batches`` reads)
against the same number of pairs spread evenly over it (``data.val_subset``).

    python benchmarks/bench_val_subset.py --checkpoint models/unet_paper_ctx/best.ckpt \
        [--dataset data/dataset_paper] [--block 64] [--blocks 2] [--spread 160] [--bf16]

Shards run terrain by terrain, so the first pairs are a few terrains. Pixel accuracy at the
calibrated decision (p > 0.5, as ``val_acc_pixel``) inside the footprint mask, float32, one
thread. Compare the rows with the checkpoint's ``metrics.json`` (all pairs). ``--bf16`` adds
each row under bfloat16 autocast, as ``train.precision=bf16-mixed`` validates every epoch:
whether the training precision is coarser than the net's decisions near ACE's limits.
"""

from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks.common import (  # noqa: E402
    add_checkpoint_args,
    load_checkpoint,
    parser,
    print_table,
    write_json,
)


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    add_checkpoint_args(ap)
    ap.add_argument("--block", type=int, default=64, help="pairs per block of the first ones")
    ap.add_argument("--blocks", type=int, default=2, help="consecutive blocks from pair 0")
    ap.add_argument("--spread", type=int, default=160, help="pairs spread over the split")
    ap.add_argument("--bf16", action="store_true", help="also score under bfloat16 autocast")
    args = ap.parse_args()
    module, dm = load_checkpoint(ap, args)

    import torch
    from torch.utils.data import DataLoader, Subset

    from mlnav.data.datamodule import spread_indices
    from mlnav.models.train import pixel_accuracy

    ds = dm.val_set

    def accuracy(indices: list[int], bf16: bool = False) -> float:
        with torch.autocast("cpu", torch.bfloat16, enabled=bf16):
            return pixel_accuracy(module, DataLoader(Subset(ds, indices), batch_size=1))

    rows, figures = [], {}
    subsets = []  # (row label, figure key, pair indices)
    for b in range(args.blocks):
        picks = list(range(b * args.block, min((b + 1) * args.block, len(ds))))
        subsets.append((f"pairs {picks[0]}-{picks[-1]} (first ones)", f"block{b}", picks))
    picks = spread_indices(len(ds), args.spread)
    subsets.append((f"{len(picks)} spread over all {len(ds)}", "spread", picks))
    for label, key, picks in subsets:
        acc = accuracy(picks)
        row = [label, len(picks), f"{100 * acc:.2f}"]
        figures[f"{key}_acc"] = acc
        if args.bf16:
            acc16 = accuracy(picks, bf16=True)
            row.append(f"{100 * acc16:.3f} / {100 * acc:.3f}")
            figures[f"{key}_acc_bf16"] = acc16
        rows.append(row)
    print_table(
        f"Validation pixel accuracy of {args.checkpoint} by subset",
        ["subset", "pairs", "acc %"] + (["bf16 / fp32 acc %"] if args.bf16 else []),
        rows,
    )
    write_json(args.json, figures)


if __name__ == "__main__":
    main()
