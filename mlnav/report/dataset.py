"""The dataset stage's report: a summary table of an ACE-map dataset and a picture of a few samples.

python -m mlnav.report.dataset data/dataset [--png reports/dataset_samples.png] [--n 4]
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from mlnav.data import schema
from mlnav.report.pictures import save_figure


def summarize(root: str | Path) -> dict[str, Any]:
    """Counts and ACE pass rates per split, heading and terrain class."""
    root = Path(root)
    index = schema.read_index(root)
    out: dict[str, Any] = {"root": str(root), "resolution": index["resolution"], "splits": {}}
    for split in schema.SPLITS:
        shards = schema.list_shards(root, split)
        if not shards:
            continue
        pass_sum = np.zeros(8)
        cells = 0
        by_class: dict[str, list[float]] = {c: [0.0, 0.0, 0] for c in schema.TERRAIN_CLASSES}
        terrains: set[int] = set()
        n = 0
        known = 0.0
        for path in shards:
            with h5py.File(path, "r") as f:
                cls = f["meta/terrain_class"][:]
                terrains.update(f["meta/terrain_index"][:].tolist())
                for i in range(f["fail"].shape[0]):
                    fail = f["fail"][i].astype(bool)  # one sample at a time: bounded memory
                    p = (~fail).reshape(8, -1).mean(axis=1)
                    pass_sum += p
                    name = schema.TERRAIN_CLASSES[int(cls[i])]
                    by_class[name][0] += float(p.mean())
                    by_class[name][2] += 1
                    known += float(f["meta/known_fraction"][i])
                    n += 1
                cells = f["fail"].shape[-1] ** 2
        out["splits"][split] = {
            "pairs": n,
            "terrains": len(terrains),
            "cells_per_pair": cells,
            "known_fraction": known / max(n, 1),
            "pass_rate_per_heading": (pass_sum / max(n, 1)).tolist(),
            "pass_rate": float(pass_sum.sum() / max(8 * n, 1)),
            "per_class": {
                c: {"pairs": v[2], "pass_rate": v[0] / v[2] if v[2] else float("nan")}
                for c, v in by_class.items()
            },
        }
    return out


def format_summary(s: dict[str, Any]) -> str:
    """The summary as plain-text tables."""
    lines = [f"ACE-map dataset {s['root']} ({s['resolution']} m/cell)", ""]
    head = "split  pairs  terrains  known   pass   " + "  ".join(
        f"h{k}({k * 45}°)" for k in range(8)
    )
    lines.append(head)
    for split, v in s["splits"].items():
        per = "  ".join(f"{p:>9.3f}" for p in v["pass_rate_per_heading"])
        lines.append(
            f"{split:<6} {v['pairs']:>5}  {v['terrains']:>8}  {v['known_fraction']:.3f}  "
            f"{v['pass_rate']:.3f}  {per}"
        )
    lines += ["", "split  class     pairs  pass"]
    for split, v in s["splits"].items():
        for c, cv in v["per_class"].items():
            lines.append(f"{split:<6} {c:<8} {cv['pairs']:>6}  {cv['pass_rate']:.3f}")
    return "\n".join(lines)


def plot_samples(root: str | Path, out_png: str | Path, n: int = 4, split: str = "val") -> Path:
    """PNG: per sample, the relative height, the known mask and the 8 ACE-fail channels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shards = schema.list_shards(root, split) or schema.list_shards(root)
    if not shards:
        raise FileNotFoundError(f"no shards under {root}; generate the dataset first")
    rows = []  # one sample per shard first (different terrains), then the next ones
    for i in range(n):
        for path in shards:
            with h5py.File(path, "r") as f:
                res = float(f.attrs["resolution"])
                if i < f["height"].shape[0]:
                    cls = int(f["meta/terrain_class"][i])
                    rows.append((f["height"][i], f["known"][i], f["fail"][i], path.name, i, cls))
            if len(rows) == n:
                break
        if len(rows) == n:
            break
    fig, axes = plt.subplots(len(rows), 10, figsize=(20, 2.2 * len(rows)), squeeze=False)
    for ax_row, (h, known, fail, name, i, cls) in zip(axes, rows, strict=True):
        c = h.shape[0]
        ext = (-c * res / 2, c * res / 2, -c * res / 2, c * res / 2)  # metres, rover at 0
        im = ax_row[0].imshow(h, origin="lower", extent=ext, cmap="terrain")
        ax_row[0].set_title(f"{name}#{i} {schema.TERRAIN_CLASSES[cls]}\nheight (m)", fontsize=8)
        plt.colorbar(im, ax=ax_row[0], fraction=0.046)
        ax_row[1].imshow(known, origin="lower", extent=ext, cmap="gray", vmin=0, vmax=1)
        ax_row[1].set_title("known", fontsize=8)
        for k in range(8):
            ax = ax_row[2 + k]
            ax.imshow(fail[k], origin="lower", extent=ext, cmap="Reds", vmin=0, vmax=1)
            ax.set_title(f"ACE fail, heading {k * 45}°", fontsize=8)
            ax.arrow(
                0,
                0,
                2 * np.cos(np.radians(45 * k)),
                2 * np.sin(np.radians(45 * k)),
                width=0.2,
                color="tab:blue",
            )
        for ax in ax_row:
            ax.set_xticks([])
            ax.set_yticks([])
    fig.suptitle("ACE-map dataset samples (north up, rover at the centre, arrow = heading)")
    fig.tight_layout()
    return save_figure(fig, out_png, dpi=80)


def main(argv: list[str] | None = None) -> int:
    from mlnav.cli import run_stage

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", help="dataset directory (holds index.json)")
    ap.add_argument("--png", help="write a picture of a few samples here")
    ap.add_argument("--n", type=int, default=4, help="samples in the picture")
    args = ap.parse_args(argv)
    print(format_summary(run_stage(lambda: summarize(args.root))))
    if args.png:
        print(f"samples: {run_stage(lambda: plot_samples(args.root, args.png, args.n))}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
