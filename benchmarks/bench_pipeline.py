"""Per-stage run times of the last `dvc repro` (read from what the stages wrote) and their
extrapolation to paper scale.

    python benchmarks/bench_pipeline.py [--json reports/bench_pipeline.json]

Reads ``data/dataset/index.json`` (generation time), ``models/<m>/metrics.json`` (training
time, epochs, samples), ``reports/eval/<variant>/aggregate.json`` (Table I's Monte Carlo:
wall time, trials, summed trial time) and ``reports/eval_real/<variant>/aggregate.json``
(Table III's, on the real-terrain suite's fixed windows: measured, not extrapolated). A
resumed evaluation counts its trials' summed times over the trials it ran at once. Paper
scale (conf/scale/paper.yaml, conf/eval/paper.yaml): 12,000 pairs; 9,500 training samples ×
60 epochs; 1,500 trials per variant. The extrapolation is linear in work per core (dataset
pairs and trials are independent; a training epoch is linear in samples); it says nothing
about GPU speed, which was not measured here.
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks.common import parser, print_table, write_json  # noqa: E402
from mlnav.report.evaluations import evaluation_wall_s, run_parallelism  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PAPER_PAIRS, PAPER_TRAIN, PAPER_TRIALS = 12_000, 9_500, 1_500
# (folder, figure prefix, extrapolated to the paper's 1,500 terrains): Table I's evaluations,
# then Table III's on the real-terrain suite (a fixed list of windows: nothing to extrapolate).
SUITES = (("reports/eval", "evaluate", True), ("reports/eval_real", "evaluate_real", False))


def paper_epochs(model: str) -> int:
    """Training epochs of ``model`` at paper scale, as the pipeline composes them (the scale's
    schedule, or the model's recipe in conf/recipe/)."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("train", overrides=[f"model={model}", "scale=paper"])
    return int(cfg.train.max_epochs)


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    ap.add_argument("--root", type=Path, default=ROOT, help="repository with the outputs")
    ap.add_argument("--cores", type=int, default=16, help="cores of the paper-scale machine")
    args = ap.parse_args()
    root = args.root
    rows, figures = [], {}

    index = json.loads((root / "data/dataset/index.json").read_text())
    t = float(index["generation_seconds_this_run"])
    n = int(index["pairs_generated_this_run"]) or int(index["n_pairs"])
    from omegaconf import OmegaConf

    workers = int(OmegaConf.load(root / "params.yaml").workers)  # the measured run's processes
    core_s_per_pair = t * workers / max(n, 1)
    paper = core_s_per_pair * PAPER_PAIRS / args.cores
    rows.append(["dataset", f"{n} pairs", t / 60, f"{PAPER_PAIRS} pairs", paper / 60])
    figures["dataset_min"], figures["dataset_paper_min"] = t / 60, paper / 60

    for m in sorted((root / "models").glob("*/metrics.json")):
        d = json.loads(m.read_text())
        if d.get("refiner"):  # the refine stage: a fit on a trained net, not a training run
            continue
        epochs = max(int(d["epochs"]), 1)
        per_sample_epoch = float(d["train_seconds"]) / epochs / max(int(d["n_train"]), 1)
        epochs_paper = paper_epochs(d["model"])
        paper = per_sample_epoch * PAPER_TRAIN * epochs_paper  # one process, as measured
        rows.append(
            [
                f"train {d['model']}",
                f"{d['n_train']} samples x {epochs} epochs",
                float(d["train_seconds"]) / 60,
                f"{PAPER_TRAIN} x {epochs_paper} (CPU, {d['threads']} threads)",
                paper / 60,
            ]
        )
        figures[f"train_{d['model']}_min"] = float(d["train_seconds"]) / 60
        figures[f"train_{d['model']}_paper_cpu_h"] = paper / 3600

    for folder, key, synthetic in SUITES:
        walls = []
        for a in sorted((root / folder).glob("*/aggregate.json")):
            d = json.loads(a.read_text())
            run = d.get("run") or {}
            if not run:
                continue
            trials = int(d["trials"])
            wall, work = evaluation_wall_s(d), f"{trials} trials"
            if int(run.get("trials_run", trials)) < trials:
                n = run_parallelism(run)
                how = (
                    "per-trial parallelism"
                    if math.isfinite(float(run.get("sittings_wall_s") or math.nan))
                    else f"/ {n or '? (unknown)'} at once"
                )
                work = f"{trials} trials (resumed: trial times {how})"
            if math.isfinite(wall):
                walls.append(wall)
                figures[f"{key}_{d['variant']}_min"] = wall / 60
            paper_work, paper_min = "–", "–"
            if synthetic:
                per_trial_core = float(run["trial_wall_s_sum"]) / max(trials, 1)
                paper_min = per_trial_core * PAPER_TRIALS / args.cores / 60
                paper_work = f"{PAPER_TRIALS} trials"
                figures[f"{key}_{d['variant']}_paper_min"] = paper_min
            rows.append([f"{key} {d['variant']}", work, wall / 60, paper_work, paper_min])
        if walls:
            figures[f"{key}_total_min"] = sum(walls) / 60
    print_table(
        f"pipeline stage times (measured) and paper scale (dataset and trials on "
        f"{args.cores} cores; training on one CPU process)",
        ["stage", "measured work", "min", "paper work", "paper min"],
        rows,
    )
    write_json(args.json, figures)


if __name__ == "__main__":
    main()
