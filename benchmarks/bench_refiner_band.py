"""Where a U-Net's errors lie against its logit: the share of them that a pose refiner's band
would hold, for bands of each size.

    python benchmarks/bench_refiner_band.py --checkpoint models/unet_paper_s17_measured/best.ckpt \
        [--dataset data/dataset_paper] [--val-crops 16] [--shares 0.05 0.1 0.2 0.3] \
        [--json reports/bench_refiner_band.json]

A :class:`~mlnav.models.components.pose_refiner.PoseRefiner` decides the interior poses whose
U-Net logit lies nearest the decision (``pipelines.refine``'s ``fraction``). On validation crops
spread over the split, this ranks the interior poses of each crop by |z − decision logit| and
prints, per band share, the share of the U-Net's wrong poses inside the band and the U-Net's
accuracy there: what a refiner of that ``fraction`` could at best correct, and how hard those
poses are. Session 18, ``unet_paper_s17_measured``, 16 crops: 5 / 10 / 20 / 30 % of the poses
hold 26.9 / 48.5 / 76.2 / 89.6 % of its errors, and it is right on 55 / 60 / 68 / 75 % of them.
"""

from __future__ import annotations

import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks.common import (  # noqa: E402
    add_checkpoint_args,
    load_checkpoint,
    parser,
    print_table,
    write_json,
)


def interior_mask(ace, size: int) -> np.ndarray:
    """(8, size, size) bool: the poses whose ACE windows all lie on the crop (``Ace.interior``),
    the ones a refiner may decide."""
    mask = np.zeros((8, size, size), bool)
    for k in range(8):
        r0, r1, c0, c1 = ace.interior(k, size, size)
        mask[k, r0:r1, c0:c1] = True
    return mask


def band_shares(network, ds, indices, shares, inside) -> dict[float, tuple[float, float]]:
    """Per band share: (share of the wrong poses of the ``inside`` mask (8, H, W) that lie in
    the band, the network's accuracy in it), over the crops ``indices`` of ``ds``."""
    import torch

    center = network.decision_logit
    inside = torch.from_numpy(np.asarray(inside, bool))
    dist, wrong = [], []
    with torch.no_grad():
        for i in indices:
            x, y = ds[i][:2]
            z = network(x[None])
            dist.append((z[0] - center).abs()[inside].numpy())
            wrong.append(((z[0] > center) != (y > 0.5))[inside].numpy())
    d, w = np.concatenate(dist), np.concatenate(wrong)
    order = np.argsort(d, kind="stable")
    w_sorted = w[order]
    out = {}
    for q in shares:
        n = int(round(q * len(d)))
        held = w_sorted[:n]
        out[q] = (float(held.sum() / max(w.sum(), 1)), float(1.0 - held.mean()) if n else 1.0)
    return out


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    add_checkpoint_args(ap)
    ap.add_argument("--val-crops", type=int, default=16)
    ap.add_argument("--shares", type=float, nargs="+", default=[0.05, 0.1, 0.2, 0.3])
    args = ap.parse_args()
    if not args.dataset.is_dir():
        ap.error(f"--dataset {args.dataset}: no dataset; make one with pipelines.make_dataset")
    if any(not 0 < q < 1 for q in args.shares):
        ap.error("--shares must lie in (0, 1)")

    from mlnav.data.datamodule import spread_indices

    network, dm = load_checkpoint(ap, args)
    picks = spread_indices(len(dm.val_set), args.val_crops)
    inside = interior_mask(dm.ace, dm.crop_size)
    result = band_shares(network, dm.val_set, picks, args.shares, inside)
    rows = [
        [f"{100 * q:.0f} %", f"{100 * h:.1f}", f"{100 * a:.2f}"] for q, (h, a) in result.items()
    ]
    print_table(
        f"{args.checkpoint}: interior poses of {len(picks)} validation crops, ranked by "
        "|logit − decision|",
        ["band (share of poses)", "errors held %", "network accuracy in the band %"],
        rows,
    )
    write_json(
        args.json,
        {f"band_{q:g}": {"errors_held": h, "accuracy": a} for q, (h, a) in result.items()},
    )


if __name__ == "__main__":
    main()
