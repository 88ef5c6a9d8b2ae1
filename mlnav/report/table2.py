"""Paper Table II, the trained heuristics compared: ``reports/models.{md,csv}`` and two pictures.

For every ``models/<name>/metrics.json`` trained on the same dataset: parameters, ONNX size,
train/val pixel accuracy, balanced accuracy, AUROC, F1 of the fail class, median ONNX Runtime
latency on one thread at the deployment size, training time. A U-Net refined by
``pipelines.refine`` is a row of its own ("U-Net + refiner"). Latency is measured on the
dataset's validation crops taken in turn, not on noise: a refined net's cost grows with the
share of poses it decides, which depends on the terrain. Pictures: validation curves of every
model, and predictions beside labels on validation samples.

Run by ``python -m pipelines.compare`` (dvc.yaml's compare stage) or, after a training
multirun, by :class:`CompareCallback` (``conf/train.yaml``'s ``hydra.callbacks``).
"""

from __future__ import annotations

import csv
import io
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from mlnav.io import write_atomic
from mlnav.models.runs import collect_runs, is_refined, training_log
from mlnav.report.document import Table, markdown_table
from mlnav.report.pictures import save_figure

# Paper Table II (Daftry et al.): size (MB) and accuracy (%); train accuracy given for U-Net.
PAPER_TABLE_II = {
    "unet": {"size_mb": 130, "val_acc": 95.1, "train_acc": 97.8},
    "segnet": {"size_mb": 110, "val_acc": 81.7},
    "deeplabv3plus": {"size_mb": 190, "val_acc": 82.8},
    "pspnet": {"size_mb": 280, "val_acc": 85.2},
}
LATENCY_CROPS = 8  # validation crops the latency is measured on, in turn
LATENCY_RUNS = 24  # timed single-thread inferences per model (after 3 warm-up runs)
DISPLAY = {"unet": "U-Net", "segnet": "SegNet", "deeplabv3plus": "DeepLabV3+", "pspnet": "PSPNet"}


def run_label(run: dict[str, Any]) -> str:
    """The run's name in tables and pictures: the model's, "+ refiner" for a refined U-Net."""
    name = DISPLAY.get(run["model"], run["model"])
    return f"{name} + refiner" if is_refined(run) else name


def ort_latency_ms(
    onnx_path: Path,
    crops: list[tuple[np.ndarray, np.ndarray]],
    threads: int = 1,
    runs: int = LATENCY_RUNS,
) -> tuple[float, float]:
    """(median, p95) ms of one inference through the planner-side loader, on ``crops``
    ((height, ceiling) pairs) taken in turn."""
    from mlnav.planner.heuristic_onnx import OnnxHeuristic

    h = OnnxHeuristic(onnx_path, threads=threads)
    for height, ceiling in crops[:3]:
        h.predict_logits(height, ceiling)
    times = []
    for i in range(runs):
        height, ceiling = crops[i % len(crops)]
        t0 = time.perf_counter()
        h.predict_logits(height, ceiling)
        times.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(times)), float(np.percentile(times, 95))


def measure_deployment(
    run: dict[str, Any], workdir: Path, crops: list[tuple[np.ndarray, np.ndarray]]
) -> dict[str, float]:
    """Export the run's best checkpoint to ONNX in ``workdir``: size and ORT latency on
    ``crops``."""
    from mlnav.models.export import export_onnx, load_model_from_checkpoint

    model, meta = load_model_from_checkpoint(run["best_checkpoint"])
    path = export_onnx(
        model, workdir / f"{Path(run['dir']).name}.onnx", input_size=meta.crop_size, metadata=meta
    )
    med, p95 = ort_latency_ms(path, crops)
    return {"onnx_mb": path.stat().st_size / 1e6, "ort1_ms": med, "ort1_p95_ms": p95}


def table_rows(
    runs: list[dict[str, Any]], deploy: dict[str, dict[str, float]]
) -> list[dict[str, Any]]:
    rows = []
    for r in runs:
        paper = {} if is_refined(r) else PAPER_TABLE_II.get(r["model"], {})
        d = deploy.get(r["dir"], {})
        rows.append(
            {
                "model": run_label(r),
                "params": r["params"],
                "onnx_mb": d.get("onnx_mb", float("nan")),
                "train_acc": 100 * r["train_acc"],
                "val_acc": 100 * r["val_acc_pixel"],
                "val_balanced_acc": 100 * r["val_balanced_acc"],
                "val_auroc": r["val_auroc"],
                "val_f1_fail": r["val_f1_fail"],
                "ort1_ms": d.get("ort1_ms", float("nan")),
                "train_minutes": r["train_seconds"] / 60,
                "epochs": r.get("epochs"),
                "device": r.get("device", "cpu"),
                "paper_size_mb": paper.get("size_mb"),
                "paper_val_acc": paper.get("val_acc"),
            }
        )
    return rows


def _or_dash(value: Any) -> str:
    return "–" if value is None else str(value)


def format_markdown(rows: list[dict[str, Any]], note: str) -> str:
    """models.md: Table II in the paper's columns, then ``note``."""
    header = [
        "Model", "Params", "Size (MB) ours / paper", "Train acc (%)", "Val acc (%) ours / paper",
        "Val balanced acc (%)", "Val AUROC", "Val F1 (fail)", "ORT 1-thread (ms)", "Train (min)",
    ]  # fmt: skip
    cells = [
        [
            r["model"],
            f"{r['params']:,}",
            f"{r['onnx_mb']:.1f} / {_or_dash(r['paper_size_mb'])}",
            f"{r['train_acc']:.1f}",
            f"{r['val_acc']:.1f} / {_or_dash(r['paper_val_acc'])}",
            f"{r['val_balanced_acc']:.1f}",
            f"{r['val_auroc']:.3f}",
            f"{r['val_f1_fail']:.3f}",
            f"{r['ort1_ms']:.1f}",
            f"{r['train_minutes']:.1f}",
        ]
        for r in rows
    ]
    table = Table(header, cells, ["l"] + ["r"] * (len(header) - 1))
    return f"# Heuristic models (paper Table II)\n\n{markdown_table(table)}\n\n{note}\n"


def plot_curves(runs: list[dict[str, Any]], path: Path) -> Path:
    """Validation loss and balanced accuracy per epoch of every run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for r in runs:
        rows = training_log(r["dir"])
        for ax, key in zip(axes, ("train_loss_epoch", "val_loss", "val_balanced_acc"), strict=True):
            pts = [(int(x["epoch"]), float(x[key])) for x in rows if x.get(key)]
            if pts:
                ax.plot(*zip(*pts, strict=True), marker="o", label=run_label(r))
    for ax, title in zip(
        axes, ("train loss", "validation loss", "validation balanced accuracy"), strict=True
    ):
        ax.set_title(title)
        ax.set_xlabel("epoch")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    return save_figure(fig, path)


def plot_predictions(
    runs: list[dict[str, Any]], dataset_dir: str | Path, path: Path, n: int = 2
) -> Path:
    """Validation samples: height, ACE label and each model's P(fail) at headings 0 and 90°."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import torch

    from mlnav.data.datamodule import AceMapDataModule
    from mlnav.models.lightning_module import HeuristicModule

    dm = AceMapDataModule(dataset_dir, augment=False)
    dm.setup("validate")
    modules = [HeuristicModule.load_from_checkpoint(r["best_checkpoint"]).eval() for r in runs]
    headings = (0, 2)
    cols = 2 + len(modules)
    fig, axes = plt.subplots(
        n * len(headings), cols, figsize=(2.6 * cols, 2.6 * n * len(headings)), squeeze=False
    )
    for s in range(n):
        x, y, mask = dm.val_set[s]
        with torch.no_grad():
            # Calibrated P(fail), as the planner reads it (sigmoid(logit - ln w)).
            probs = [torch.sigmoid(m(x[None]) - m.decision_logit)[0].numpy() for m in modules]
        for j, k in enumerate(headings):
            row = axes[s * len(headings) + j]
            row[0].imshow(
                np.where(x[1].numpy() > 0, x[0].numpy(), np.nan), origin="lower", cmap="terrain"
            )
            row[0].set_title(f"val #{s}: height", fontsize=8)
            label = np.where(mask[k].numpy(), y[k].numpy(), np.nan)
            row[1].imshow(label, origin="lower", cmap="Reds", vmin=0, vmax=1)
            row[1].set_title(f"ACE fails, heading {45 * k}°", fontsize=8)
            for c, (r, p) in enumerate(zip(runs, probs, strict=True)):
                row[2 + c].imshow(
                    np.where(mask[k].numpy(), p[k], np.nan),
                    origin="lower",
                    cmap="Reds",
                    vmin=0,
                    vmax=1,
                )
                row[2 + c].set_title(f"{run_label(r)} P(fail)", fontsize=8)
            for ax in row:
                ax.set_xticks([])
                ax.set_yticks([])
    fig.suptitle(
        "Validation predictions vs ACE labels (north up; grey = outside the footprint mask)"
    )
    fig.tight_layout()
    return save_figure(fig, path, dpi=80)


def write_rows_csv(rows: list[dict[str, Any]], path: Path) -> Path:
    """The table's rows (every key a column) as CSV, written to a temporary file and renamed."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, list(rows[0]), lineterminator="\r\n")
    w.writeheader()
    w.writerows(rows)
    return write_atomic(path, buf.getvalue())


def table_note(n_crops: int) -> str:
    """How the table's figures are measured, with the CPU that timed them."""
    from mlnav.hardware import describe_cpu

    return (
        f"Measured on {describe_cpu()}; pixel accuracies inside "
        "the footprint mask (cells whose ACE windows lie in the crop), of the calibrated "
        "P(fail) > 0.5; balanced accuracy and F1 at the balanced decision (raw logit > 0); "
        f"ORT latency = median of {LATENCY_RUNS} single-thread runs at the deployment size "
        f"through mlnav.planner.heuristic_onnx, on {n_crops} validation crops taken in turn (a "
        "refiner's cost depends on the terrain); a refiner is fitted, not trained: its train "
        "time is the fit's. "
        "Paper sizes are TensorFlow models; ours are ONNX fp32."
    )


def compare_models(models_dir: str | Path, dataset_dir: str | Path, report_dir: str | Path) -> Path:
    """Write ``report_dir/models.{md,csv}``, ``model_curves.png``, ``model_predictions.png``."""
    from mlnav.data.datamodule import spread_val_crops
    from mlnav.data.schema import read_index

    dataset_hash = read_index(dataset_dir)["config_hash"]
    runs = collect_runs(models_dir, dataset_hash)
    if not runs:
        raise FileNotFoundError(
            f"no trained model under {models_dir} for the dataset at {dataset_dir}; run "
            "python -m pipelines.train -m model=unet,segnet,deeplabv3plus,pspnet"
        )
    report_dir = Path(report_dir)
    report_dir.mkdir(parents=True, exist_ok=True)
    crops = spread_val_crops(dataset_dir, LATENCY_CROPS)
    with tempfile.TemporaryDirectory() as tmp:
        deploy = {r["dir"]: measure_deployment(r, Path(tmp), crops) for r in runs}
    rows = table_rows(runs, deploy)
    write_rows_csv(rows, report_dir / "models.csv")
    md = write_atomic(report_dir / "models.md", format_markdown(rows, table_note(len(crops))))
    plot_curves(runs, report_dir / "model_curves.png")
    plot_predictions(runs, dataset_dir, report_dir / "model_predictions.png")
    return md


# The README's compact Table II: these columns of models.md.
HEADLINE_COLUMNS = (
    "Model",
    "Params",
    "Size (MB) ours / paper",
    "Val acc (%) ours / paper",
    "Val AUROC",
    "ORT 1-thread (ms)",
)


def headline_table(models_md: str):
    """Compact Table II: the :data:`HEADLINE_COLUMNS` of the first table in ``models_md``
    (the text :func:`format_markdown` writes); None when it holds no table."""
    from mlnav.report.document import Table, parse_markdown

    table = next((b for b in parse_markdown(models_md) if isinstance(b, Table)), None)
    if table is None:
        return None
    keep = [j for j, h in enumerate(table.header) if h in HEADLINE_COLUMNS]
    align = table.align or ["l"] * len(table.header)
    return Table(
        [table.header[j] for j in keep],
        [[r[j] for j in keep] for r in table.rows],
        [align[j] for j in keep],
    )


try:
    from hydra.experimental.callback import Callback
except ImportError:  # pragma: no cover - hydra-core is a dependency
    Callback = object  # type: ignore[assignment,misc]


class CompareCallback(Callback):
    """Hydra callback: after a multirun of ``pipelines.train``, compare what it trained."""

    def on_multirun_end(self, config, **kwargs: Any) -> None:
        out = Path(str(config.out_dir)).parent  # models/<name> → models/
        md = compare_models(out, str(config.data.dir), str(config.report_dir))
        print(f"model comparison: {md}")
