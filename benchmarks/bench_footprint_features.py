"""How well ACE's own first-stage values predict its label, read at exact or rounded offsets.

    python benchmarks/bench_footprint_features.py [--dataset data/dataset_paper] \
        [--train-crops 48] [--val-crops 16] [--checkpoint models/unet_paper_s16/best.ckpt] \
        [--json reports/bench_footprint_features.json]

ACE decides a pose from a few order statistics read at the heading's wheel and belly offsets
(``mlnav/ace/ace.py``): per wheel window the lowest and highest cell, per belly window the
highest, and whether any window holds a cell it cannot bound. This benchmark gathers those
values for sampled (cell, heading) pairs of training and validation crops, in the rover's body
frame (so one classifier serves the eight headings), relative to the mean of the wheel minima,
and fits small per-pose MLPs to the labels. Three sources of the values:

- ``ace``: ACE's own filtered maps at the exact cell offsets (wheel minima with the bridging
  and hole-depth rules for occluded cells): a classifier on these can in principle be exact;
- ``morph``: the same at exact offsets, but the wheel minimum over measured cells only, as
  the network's ``MorphFeatures`` computes it (occluded cells enter only the maxima);
- ``coarse``: ``morph`` max- and min-pooled to the U-Net's 0.1 m working grid and read at
  offsets rounded to working cells, as ``FootprintCorrection`` reads them (plus the cell's
  position in its working cell).

Each source is scored with the wheels alone and with the belly windows too. Every classifier
sees the same cells; ``--checkpoint`` also scores a trained network's calibrated decision on
them. What it measures is how much of ACE's decision survives each way of reading the
features, i.e. what accuracy a per-heading head on such features could reach at best.

Measured (session 17, paper-scale dataset, ``--per-heading 3000 --hidden 16 64 --epochs 6
--checkpoint models/unet_paper_s16n2/best.ckpt``: 1.15 M training poses, 0.38 M validation
poses), hidden 16 / 64: ace wheels + belly 95.05 / 96.54 %, morph 94.31 / 95.70, coarse
93.28 / 94.20; wheels alone at most 92.11 (ace), 91.37 (morph), 90.69 (coarse); the
92.18 % U-Net on the same poses 91.54 %. With 6,000 poses per crop and heading (the
default; 2.3 M poses) and ``--epochs 8`` ace wheels + belly reached 96.14 / 97.76 %, and
98.86 % with 256 units.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks.common import parser, print_table, write_json  # noqa: E402

SOURCES = ("ace", "morph", "coarse")
SCALE_M = 0.1  # feature unit: heights relative to the wheel minima's mean, in 0.1 m


def source_maps(source: str, fm, height: np.ndarray) -> dict[str, np.ndarray]:
    """(lo, hi, belly, wheel_unknown, belly_unknown) maps of one crop for a source; ``coarse``
    maps are on the 2× working grid."""
    import cv2

    maps = {
        "lo": fm.wheel_min,
        "hi": fm.wheel_max,
        "belly": fm.belly_max,
        "wunk": fm.wheel_unknown,
        "bunk": fm.belly_unknown,
    }
    if source == "ace":
        return maps
    known = np.isfinite(height)
    lower = np.where(known, height, np.float32(1e6)).astype(np.float32)
    kw = np.ones((2 * fm.footprint.wheel_half + 1,) * 2, np.uint8)
    lo = cv2.erode(lower, kw, borderType=cv2.BORDER_REPLICATE)
    maps["lo"] = np.where(lo >= 5e5, 0.0, lo).astype(np.float32)
    if source == "morph":
        return maps
    h, w = height.shape

    def pool(a: np.ndarray, reduce) -> np.ndarray:
        return reduce(reduce(a.reshape(h // 2, 2, w // 2, 2), axis=3), axis=1)

    return {
        "lo": pool(maps["lo"], np.min),
        "hi": pool(maps["hi"], np.max),
        "belly": pool(maps["belly"], np.max),
        "wunk": pool(maps["wunk"], np.max),
        "bunk": pool(maps["bunk"], np.max),
    }


def gather(
    source: str,
    maps: dict[str, np.ndarray],
    rows: np.ndarray,
    cols: np.ndarray,
    wheel_off: np.ndarray,
    belly_off: np.ndarray,
) -> np.ndarray:
    """(N, 6 + 6 + M + 1 [+ 2]) features of the poses at (rows, cols): wheel minima, wheel
    maxima, belly maxima (relative, in SCALE_M), the unknown flag [, sub-cell position]."""
    if source == "coarse":
        r, c = rows // 2, cols // 2
        wheel_off = np.round(wheel_off / 2).astype(int)
        belly_off = np.round(belly_off / 2).astype(int)
    else:
        r, c = rows, cols
    hgt, wid = maps["lo"].shape

    def tap(name: str, off: np.ndarray) -> np.ndarray:
        rr = np.clip(r[:, None] + off[None, :, 0], 0, hgt - 1)
        cc = np.clip(c[:, None] + off[None, :, 1], 0, wid - 1)
        return maps[name][rr, cc]

    lo, hi, belly = tap("lo", wheel_off), tap("hi", wheel_off), tap("belly", belly_off)
    unknown = tap("wunk", wheel_off).any(axis=1) | tap("bunk", belly_off).any(axis=1)
    ref = lo.mean(axis=1, keepdims=True)
    parts = [(lo - ref) / SCALE_M, (hi - ref) / SCALE_M, (belly - ref) / SCALE_M, unknown[:, None]]
    if source == "coarse":
        parts += [(rows % 2)[:, None], (cols % 2)[:, None]]
    return np.concatenate(parts, axis=1).astype(np.float32)


def collect(dm, ds, indices, per_heading: int, seed: int, network=None):
    """Per source and feature set: (X, y) of sampled poses of the crops ``indices``; plus the
    network's decisions on the same poses if ``network`` is given."""
    from mlnav.grid import CEILING_LAYER, Grid

    ace = dm.ace
    rng = np.random.default_rng(seed)
    feats = {s: [] for s in SOURCES}
    labels, decisions = [], []
    for i in indices:
        height, ceiling, fail = ds.read(i)
        grid = Grid(height, dm.resolution, layers={CEILING_LAYER: ceiling})
        fm = ace.filtered(grid)
        maps = {s: source_maps(s, fm, height) for s in SOURCES}
        decided = None
        if network is not None:
            import torch

            x, _, _ = ds[i]
            with torch.no_grad():
                decided = (network(x[None])[0] > network.decision_logit).numpy()
        for k in range(8):
            r0, r1, c0, c1 = ace.interior(k, *height.shape)
            rows = rng.integers(r0, r1, per_heading)
            cols = rng.integers(c0, c1, per_heading)
            wheel_off, belly_off = ace.heading_offsets[k]
            for s in SOURCES:
                feats[s].append(gather(s, maps[s], rows, cols, wheel_off, belly_off))
            labels.append(fail[k, rows, cols])
            if decided is not None:
                decisions.append(decided[k, rows, cols])
    y = np.concatenate(labels).astype(np.float32)
    out = {s: np.concatenate(v) for s, v in feats.items()}
    return out, y, (np.concatenate(decisions) if decisions else None)


def fit_and_score(xtr, ytr, xva, yva, hidden: int, epochs: int, seed: int) -> float:
    """Validation accuracy of an MLP (two hidden layers of ``hidden``; 0: logistic regression)
    trained with Adam and a cosine schedule on standardized features."""
    import torch
    import torch.nn as nn

    torch.manual_seed(seed)
    mean, std = xtr.mean(0), xtr.std(0) + 1e-6
    xt = torch.from_numpy((xtr - mean) / std)
    xv = torch.from_numpy((xva - mean) / std)
    yt = torch.from_numpy(ytr)
    d = xt.shape[1]
    if hidden == 0:
        net = nn.Linear(d, 1)
    else:
        net = nn.Sequential(
            nn.Linear(d, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, 1),
        )
    batch = 4096
    steps = epochs * ((len(xt) + batch - 1) // batch)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    loss_fn = nn.BCEWithLogitsLoss()
    gen = torch.Generator().manual_seed(seed)
    for _ in range(epochs):
        for idx in torch.randperm(len(xt), generator=gen).split(batch):
            opt.zero_grad()
            loss_fn(net(xt[idx])[:, 0], yt[idx]).backward()
            opt.step()
            sched.step()
    with torch.no_grad():
        pred = net(xv)[:, 0] > 0
    return float((pred.numpy() == (yva > 0.5)).mean())


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    ap.add_argument("--dataset", type=Path, default=Path("data/dataset_paper"))
    ap.add_argument("--train-crops", type=int, default=48)
    ap.add_argument("--val-crops", type=int, default=16)
    ap.add_argument("--per-heading", type=int, default=6000, help="poses per crop and heading")
    ap.add_argument("--hidden", type=int, nargs="+", default=[0, 16, 64])
    ap.add_argument("--epochs", type=int, default=6)
    ap.add_argument("--checkpoint", type=Path, default=None, help="also score this network")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if not args.dataset.is_dir():
        ap.error(f"--dataset {args.dataset}: no dataset; make one with pipelines.make_dataset")
    if args.checkpoint is not None and not args.checkpoint.is_file():
        ap.error(f"--checkpoint {args.checkpoint}: no such file; train one with pipelines.train")

    import torch

    from mlnav.data.datamodule import AceMapDataModule, spread_indices

    torch.set_num_threads(1)
    dm = AceMapDataModule(args.dataset, augment=False)
    dm.setup("fit", progress=False)
    network = None
    if args.checkpoint is not None:
        from mlnav.models.lightning_module import HeuristicModule

        network = HeuristicModule.load_from_checkpoint(str(args.checkpoint), map_location="cpu")
        network.eval()
    t0 = time.perf_counter()
    tr_idx = spread_indices(len(dm.train_set), args.train_crops)
    va_idx = spread_indices(len(dm.val_set), args.val_crops)
    xtr, ytr, _ = collect(dm, dm.train_set, tr_idx, args.per_heading, args.seed)
    xva, yva, net_dec = collect(dm, dm.val_set, va_idx, args.per_heading, args.seed + 1, network)
    print(
        f"{len(ytr):,} training and {len(yva):,} validation poses gathered in "
        f"{time.perf_counter() - t0:.0f} s (fail share {ytr.mean():.3f} / {yva.mean():.3f})"
    )
    n_wheel = 12
    n_belly = xtr["ace"].shape[1] - n_wheel - 1
    figures: dict = {"poses_train": len(ytr), "poses_val": len(yva)}
    rows = []
    for s in SOURCES:
        for with_belly in (False, True):
            cols = list(range(n_wheel)) + (
                list(range(n_wheel, n_wheel + n_belly)) if with_belly else []
            )
            cols += list(range(n_wheel + n_belly, xtr[s].shape[1]))  # unknown [, sub-cell]
            name = f"{s}, wheels{' + belly' if with_belly else ''}"
            row = [name, str(len(cols))]
            for h in args.hidden:
                acc = fit_and_score(
                    xtr[s][:, cols], ytr, xva[s][:, cols], yva, h, args.epochs, args.seed
                )
                row.append(f"{100 * acc:.2f}")
                figures.setdefault(name, {})[f"hidden_{h}"] = acc
            rows.append(row)
            print(f"  {name}: {row[2:]} ({time.perf_counter() - t0:.0f} s)", flush=True)
    title = (
        f"validation accuracy % of per-pose classifiers on ACE's first-stage values "
        f"({len(ytr):,} training poses from {len(tr_idx)} crops, {len(yva):,} validation poses "
        f"from {len(va_idx)} crops; hidden 0 = logistic regression)"
    )
    if net_dec is not None:
        acc = float((net_dec == (yva > 0.5)).mean())
        figures["network"] = acc
        title += f"; {args.checkpoint} on the same poses: {100 * acc:.2f} %"
    print_table(
        title,
        ["source, windows", "features"] + [f"hidden {h}" for h in args.hidden],
        rows,
    )
    write_json(args.json, figures)


if __name__ == "__main__":
    main()
