"""Training throughput on this machine: seconds per optimizer step of the deployed U-Net for
whole crops and for random training windows (``data.train_crop``).

    python benchmarks/bench_training.py [--dataset data/dataset] [--windows none,160,224]
        [--batch 16] [--threads 2] [--precisions 32,bf16] [--modes eager,compile] [--json PATH]

Per window size: a batch of that dataset through forward, masked class-weighted BCE,
backward, an AdamW step and the training-accuracy counts (what a Lightning step does; the
median of ``--steps`` after 2 warm-up steps), the samples per second, and the *labelled* cells
per second (cells of the loss mask: a window loses the footprint margin on every side, so it
carries fewer labels per pixel than the whole crop), plus the data loader's time per
sample. ``--precisions`` times each window in fp32 (``32``,
``train.precision=32-true``) and/or under bfloat16 autocast (``bf16``,
``train.precision=bf16-mixed``: Lightning's CPU autocast; fast where the CPU has AMX or
AVX-512 BF16 (``lscpu`` flags amx_bf16, avx512_bf16). ``--modes`` times the network eager
and/or under ``torch.compile`` (``train.compile=true``; its compile time is excluded: two more
warm-up steps, reported apart).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks.common import parser, print_table, write_json  # noqa: E402


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    ap.add_argument("--dataset", type=Path, default=Path("data/dataset"))
    ap.add_argument("--windows", default="none,160,224")
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--precisions", default="32", help="comma list of 32, bf16")
    ap.add_argument("--modes", default="eager", help="comma list of eager, compile")
    ap.add_argument("--model-config", type=Path, default=Path("conf/model/unet.yaml"))
    args = ap.parse_args()

    import numpy as np
    import torch
    from omegaconf import OmegaConf

    from mlnav.data.datamodule import AceMapDataModule
    from mlnav.models.lightning_module import HeuristicModule, masked_loss
    from mlnav.models.train import compile_network

    if not (args.dataset / "index.json").is_file():
        sys.exit(
            f"error: no dataset at {args.dataset}; make one first "
            "(python -m pipelines.make_dataset) or pass --dataset DIR"
        )
    torch.set_num_threads(args.threads)
    precisions = [p.strip() for p in args.precisions.split(",")]
    bad = sorted(set(precisions) - {"32", "bf16"})
    if bad:
        sys.exit(f"error: unknown precision(s) {', '.join(bad)}; valid: 32, bf16")
    modes = [m.strip() for m in args.modes.split(",")]
    bad = sorted(set(modes) - {"eager", "compile"})
    if bad:
        sys.exit(f"error: unknown mode(s) {', '.join(bad)}; valid: eager, compile")
    mcfg = OmegaConf.to_container(OmegaConf.load(args.model_config), resolve=True)
    rows, figures = [], {}
    for w in args.windows.split(","):
        window = None if w.strip().lower() in ("none", "null", "") else int(w)
        dm = AceMapDataModule(args.dataset, batch_size=args.batch, train_crop=window)
        dm.setup("fit")
        ds = dm.train_set
        n = min(len(ds), 4 * args.batch)
        t0 = time.perf_counter()
        samples = [ds[i % len(ds)] for i in range(n)]
        load_ms = (time.perf_counter() - t0) / n * 1e3
        batch = samples[: args.batch]
        x, y, mask = (torch.stack([sample[j] for sample in batch]) for j in range(3))
        labelled = float(mask.sum()) / 8 / args.batch  # labelled cells per sample and heading
        for precision, mode in [(p, m) for p in precisions for m in modes]:
            torch.manual_seed(0)
            module = HeuristicModule(mcfg["name"], mcfg.get("kwargs") or {}, pos_weight=4.0)
            if mode == "compile":
                compile_network(module.model)  # what train.compile=true does
            opt = torch.optim.AdamW(module.parameters(), lr=1e-3)
            times = []
            warmup = 2 if mode == "eager" else 4  # the first steps compile (graphs, autotuning)
            t_start = time.perf_counter()
            for step in range(args.steps + warmup):
                if step == warmup:
                    first_s = time.perf_counter() - t_start
                t0 = time.perf_counter()
                with torch.autocast("cpu", torch.bfloat16, enabled=precision == "bf16"):
                    logits = module(x)
                logits = logits.float()
                loss = masked_loss(logits, y, mask, pos_weight=4.0)
                opt.zero_grad()
                loss.backward()
                opt.step()
                module.train_counts.update(logits, y, mask)  # the step's training accuracy
                if step >= warmup:
                    times.append(time.perf_counter() - t0)
            s_step = float(np.median(times))
            name = "whole crop" if window is None else f"{window}² window"
            rows.append(
                [
                    name,
                    precision,
                    mode,
                    x.shape[-1],
                    f"{s_step:.3f}",
                    args.batch / s_step,
                    labelled,
                    args.batch * labelled / s_step / 1e3,
                    f"{load_ms:.1f}",
                    f"{first_s:.1f}",
                ]
            )
            key = (
                ("whole" if window is None else f"w{window}")
                + ("" if precision == "32" else f"_{precision}")
                + ("" if mode == "eager" else f"_{mode}")
            )
            figures[f"{key}_s_per_step"] = s_step
            figures[f"{key}_samples_per_s"] = args.batch / s_step
            figures[f"{key}_labelled_kcells_per_s"] = args.batch * labelled / s_step / 1e3
            figures[f"{key}_load_ms_per_sample"] = load_ms
            figures[f"{key}_warmup_s"] = first_s
    print_table(
        f"{mcfg['name']} training step, batch {args.batch}, {args.threads} threads, {args.dataset}",
        [
            "input",
            "precision",
            "mode",
            "cells",
            "s/step",
            "samples/s",
            "labelled cells",
            "labelled k/s",
            "load ms",
            "warm-up s",
        ],
        rows,
    )
    write_json(args.json, figures)


if __name__ == "__main__":
    main()
