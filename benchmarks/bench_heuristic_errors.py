"""Where a trained heuristic is wrong: pixel accuracy by the ACE check that decides each label.

    python benchmarks/bench_heuristic_errors.py --checkpoint models/unet_paper_morph_ft/best.ckpt \
        [--dataset data/dataset_paper] [--samples 32] [--json reports/bench_errors.json]

ACE is recomputed on each validation crop (evenly spread over the split) to get the failure
bits of every label (``mlnav/ace/ace.py``: unknown, roll, pitch, bogie, clearance, ...); the
network's calibrated decision (p > 0.5, as ``val_acc_pixel``) is scored inside the footprint
mask. Three tables: cells by outcome (pass, fail by the unknown rule, fail by geometry), the
missed failures by their exact combination of failed checks (what the network has not
learned), and the geometry-decided cells by their distance to ACE's decision boundary (whether
the errors are coarse or only a matter of precision near a limit).
"""

from __future__ import annotations

import os
import sys
from collections import Counter

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks.common import (  # noqa: E402
    add_checkpoint_args,
    load_checkpoint,
    parser,
    print_table,
    write_json,
)

# Bin edges of a cell's distance to ACE's decision boundary (|decision_margin|, a share of the
# nearest limit).
MARGIN_EDGES = (0.0, 0.02, 0.05, 0.10, 0.25, np.inf)


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    add_checkpoint_args(ap)
    ap.add_argument("--samples", type=int, default=32, help="validation crops")
    ap.add_argument("--top", type=int, default=6, help="failure combinations listed")
    args = ap.parse_args()
    module, dm = load_checkpoint(ap, args)

    import torch

    from mlnav.ace.ace import FAIL_NAMES, FAIL_UNKNOWN
    from mlnav.ace.margin import decision_margin
    from mlnav.data.datamodule import spread_indices
    from mlnav.grid import CEILING_LAYER, Grid

    ds, ace = dm.val_set, dm.ace

    outcome = Counter()  # (class, wrong) -> cells
    missed, failing = Counter(), Counter()  # failure-bit combination -> cells
    by_margin = Counter()  # (margin bin, label, wrong) -> cells
    with torch.no_grad():
        for i in spread_indices(len(ds), args.samples):
            x, _, mask = ds[i]
            height, ceiling, fail = ds.read(i)
            grid = Grid(height, dm.resolution, layers={CEILING_LAYER: ceiling})
            result = ace.map(grid).result
            bits = result.fail_bits
            pred = (module(x[None])[0] > module.decision_logit).numpy()
            m = mask.numpy()
            wrong = pred != fail
            cls = np.where(~fail, 0, np.where(bits & FAIL_UNKNOWN, 1, 2))
            for c in range(3):
                sel = m & (cls == c)
                outcome[(c, False)] += int((sel & ~wrong).sum())
                outcome[(c, True)] += int((sel & wrong).sum())
            sel = m & fail
            for v, n in zip(*np.unique(bits[sel], return_counts=True), strict=True):
                failing[int(v)] += int(n)
            for v, n in zip(*np.unique(bits[sel & wrong], return_counts=True), strict=True):
                missed[int(v)] += int(n)
            margin = decision_margin(result, ace.rover)
            decided = m & np.isfinite(margin)
            b = np.digitize(np.abs(margin[decided]), MARGIN_EDGES[1:-1])
            keys = np.stack([b, fail[decided], wrong[decided]], axis=1)
            for key, n in zip(*np.unique(keys, axis=0, return_counts=True), strict=True):
                by_margin[tuple(int(k) for k in key)] += int(n)

    total = sum(outcome.values())
    errors = sum(n for (_, w), n in outcome.items() if w)
    names = ("pass", "fail: unknown cell", "fail: geometry only")
    rows, figures = [], {"accuracy": 1 - errors / total, "cells": total}
    for c, name in enumerate(names):
        n = outcome[(c, False)] + outcome[(c, True)]
        acc = outcome[(c, False)] / max(n, 1)
        share = outcome[(c, True)] / max(errors, 1)
        rows.append([name, f"{n / total:.3f}", f"{100 * acc:.1f}", f"{100 * share:.1f}"])
        figures[name] = {"share": n / total, "accuracy": acc, "share_of_errors": share}
    print_table(
        f"{args.checkpoint}: {args.samples} validation crops, pixel accuracy "
        f"{100 * figures['accuracy']:.2f} % over {total:,} cells",
        ["label", "share of cells", "accuracy %", "share of errors %"],
        rows,
    )

    n_missed = sum(missed.values())
    combos = []
    for v, n in missed.most_common(args.top):
        checks = "+".join(FAIL_NAMES[b] for b in FAIL_NAMES if v & b)
        combos.append(
            [
                checks,
                f"{failing[v]:,}",
                f"{100 * n / failing[v]:.1f}",
                f"{100 * n / max(n_missed, 1):.1f}",
            ]
        )
        figures.setdefault("missed_failures", {})[checks] = {
            "cells": failing[v],
            "miss_rate": n / failing[v],
            "share_of_misses": n / n_missed,
        }
    print_table(
        f"missed failures ({n_missed:,} cells) by the checks that fail",
        ["failed checks", "failing cells", "missed %", "share of misses %"],
        combos,
    )

    rows = []
    n_decided = sum(by_margin.values())
    n_wrong = sum(n for (_, _, w), n in by_margin.items() if w)
    for i, (lo, hi) in enumerate(zip(MARGIN_EDGES[:-1], MARGIN_EDGES[1:], strict=True)):
        name = f"{100 * lo:.0f}-{100 * hi:.0f} %" if np.isfinite(hi) else f"> {100 * lo:.0f} %"
        row, fig = [name], {}
        for label, key in ((0, "pass"), (1, "fail")):
            cells = by_margin[(i, label, 0)] + by_margin[(i, label, 1)]
            acc = by_margin[(i, label, 0)] / max(cells, 1)
            row += [f"{cells / max(n_decided, 1):.3f}", f"{100 * acc:.1f}"]
            fig[key] = {"share": cells / max(n_decided, 1), "accuracy": acc}
        bin_wrong = by_margin[(i, 0, 1)] + by_margin[(i, 1, 1)]
        row.append(f"{100 * bin_wrong / max(n_wrong, 1):.1f}")
        fig["share_of_errors"] = bin_wrong / max(n_wrong, 1)
        rows.append(row)
        figures.setdefault("by_margin", {})[name] = fig
    print_table(
        f"cells decided by a limit ({n_decided:,}), by distance to the nearest limit "
        "(pass: least slack; fail: largest violation; share of the limit)",
        ["margin", "pass share", "pass acc %", "fail share", "fail acc %", "share of errors %"],
        rows,
    )
    write_json(args.json, figures)


if __name__ == "__main__":
    main()
