"""The trained-model folders under ``models/``: their ``metrics.json`` and training logs.

Each ``pipelines.train`` or ``pipelines.refine`` run writes ``<out_dir>/metrics.json`` (final
figures, the model and its arguments, the dataset hash) and, for training, CSV logs under
``<out_dir>/logs/csv/version_*/``. Training reads the logs to write its curves; the model
comparison (Table II) reads every run of one dataset.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

from mlnav.models.factory import MODEL_NAMES  # the paper's order: the runs' in tables


def read_metrics(out_dir: str | Path) -> dict[str, Any]:
    """The ``metrics.json`` of the run in ``out_dir``."""
    return json.loads((Path(out_dir) / "metrics.json").read_text())


def is_refined(run: dict[str, Any]) -> bool:
    """Whether the run is a U-Net with a pose refiner (``pipelines.refine``)."""
    return bool(run.get("refiner"))


def collect_runs(models_dir: str | Path, dataset_hash: str | None = None) -> list[dict[str, Any]]:
    """metrics.json of every trained model under ``models_dir`` (same dataset if given), each
    with its folder as ``dir``; in ``MODEL_NAMES``' order, a refined U-Net after the U-Net."""
    runs = []
    for d in sorted(Path(models_dir).iterdir()) if Path(models_dir).is_dir() else []:
        if (d / "metrics.json").is_file():
            m = read_metrics(d)
            if dataset_hash is None or m.get("dataset_hash") == dataset_hash:
                runs.append({**m, "dir": str(d)})
    order = {n: i for i, n in enumerate(MODEL_NAMES)}
    return sorted(runs, key=lambda r: (order.get(r["model"], 99), is_refined(r), r["dir"]))


def training_log(run_dir: str | Path) -> list[dict[str, str]]:
    """Rows of every CSV log version of a run (one per start, a resumed run adds one)."""
    rows: list[dict[str, str]] = []
    for f in sorted((Path(run_dir) / "logs" / "csv").glob("version_*/metrics.csv")):
        with f.open() as fh:
            rows += list(csv.DictReader(fh))
    return rows
