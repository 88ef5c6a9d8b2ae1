"""The shipped heuristic (``pretrained/``): the deployed ONNX file, its model card and its
``metrics.json``, made from a finished pipeline run (``python -m pipelines.release``).

What goes in, all of it outputs of the same ``dvc repro``:

- the exported model (``models/heuristic.onnx``) and its metadata (map conventions, the ACE
  version of its labels, the dataset and the code it was trained with);
- its Table II row (``reports/models.csv``) and the training run's ``metrics.json``;
- the closed-loop results of the evaluations (``reports/eval`` for Table I, and the real-
  terrain suite's folder for Table III when it ran): success and ACE checks per cycle of
  MLNav†, Baseline, Baseline† and Oracle† per class, and the paired ratios with their
  bootstrap intervals.

The three files are written to a temporary folder beside ``out_dir`` and moved into place
together, so a failed release leaves the previous one whole.
"""

from __future__ import annotations

import csv
import json
import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from mlnav.heuristic_contract import HeuristicMetadata, load_heuristic_file
from mlnav.io import file_sha256
from mlnav.report.document import Table, markdown_table
from mlnav.report.evaluations import (
    VARIANT_LABELS,
    fmt,
    fmt_ratio,
    load_runs,
    paired_checks,
    run_classes,
)
from mlnav.report.table2 import DISPLAY
from mlnav.sim.montecarlo import json_safe

MODEL_FILE = "heuristic.onnx"
MAX_MB = 5.0
# The variants whose rows the card quotes, MLNav† first.
CARD_VARIANTS = ("mlnav_dagger", "baseline", "baseline_dagger", "oracle_dagger")
LICENSE = "Apache-2.0"


def _table2_row(models_csv: Path, metadata: HeuristicMetadata, refined: bool) -> dict[str, str]:
    """The deployed model's row of Table II (``reports/models.csv``). A refined U-Net's
    epochs are the U-Net's training and the refiner's fit ("14 + 6 (refiner)"), its network
    row's and its own."""
    if not models_csv.is_file():
        raise FileNotFoundError(
            f"no Table II at {models_csv}: run the pipeline's compare stage first (dvc repro)"
        )
    network = DISPLAY.get(metadata.model, metadata.model)
    label = network + (" + refiner" if refined else "")
    with models_csv.open() as f:
        rows = list(csv.DictReader(f))
    by = {r.get("model"): r for r in rows}
    if label in by:
        row = dict(by[label])
        base = by.get(network)
        if refined and base is not None:
            row["epochs"] = f"{base.get('epochs', '?')} + {row.get('epochs', '?')} (refiner)"
        return row
    raise ValueError(
        f"{models_csv} has no row for the deployed model {label!r} (rows: "
        f"{', '.join(r.get('model', '?') for r in rows)}): rerun the compare stage"
    )


def _closed_loop(eval_dirs: Sequence[Path]) -> dict[str, dict[str, Any]]:
    """terrain class -> {variant -> {success, checks}, ratios}: every class of every
    evaluation folder that holds MLNav†."""
    out: dict[str, dict[str, Any]] = {}
    for d in eval_dirs:
        if not Path(d).is_dir():
            continue
        runs = {r.name: r for r in load_runs(d) if r.name in CARD_VARIANTS}
        ml = runs.get("mlnav_dagger")
        if ml is None:
            continue
        for cls in run_classes(list(runs.values())):
            block: dict[str, Any] = {
                "variants": {
                    n: {
                        "success_rate_pct": r.metric(cls, "success_rate_pct"),
                        "ace_checks_per_cycle": r.metric(cls, "ace_checks_per_cycle"),
                        "trials": len(r.trials_of(cls)),
                        "drives": int(r.metric(cls, "trials")),
                    }
                    for n, r in runs.items()
                },
                "ratios": {},
            }
            for other in ("baseline", "baseline_dagger", "oracle_dagger"):
                if other in runs:
                    block["ratios"][f"mlnav_dagger/{other}"] = paired_checks(ml, runs[other], cls)
            out[cls] = block
    return out


def _closed_loop_table(loop: dict[str, dict[str, Any]]) -> Table:
    header = ["Terrain", "Drives"]
    header += [f"{VARIANT_LABELS[v]} success / checks" for v in CARD_VARIANTS]
    header += ["MLNav† / Baseline checks", "MLNav† / Oracle† checks"]
    rows = []
    for cls, block in loop.items():
        # MLNav†'s trials; a terrain without a start (the same for every variant) is no drive.
        ml = block["variants"]["mlnav_dagger"]
        none = ml["trials"] - ml["drives"]
        cells = [f"{ml['drives']}" + (f" ({none} without a start)" if none else "")]
        for v in CARD_VARIANTS:
            m = block["variants"].get(v)
            cells.append(
                "–"
                if m is None
                else f"{fmt(m['success_rate_pct'])} % / {fmt(m['ace_checks_per_cycle'])}"
            )
        for key in ("mlnav_dagger/baseline", "mlnav_dagger/oracle_dagger"):
            p = block["ratios"].get(key)
            cells.append("–" if p is None else fmt_ratio(p, digits=2))
        rows.append([cls, *cells])
    return Table(header, rows, ["l"] + ["r"] * (len(header) - 1))


def _card(info: dict[str, Any], loop_table: Table | None) -> str:
    m, t2 = info["metadata"], info["table2"]
    name = t2.get("model") or DISPLAY.get(m["model"], m["model"])
    dirty = (
        " (`-dirty`: the run's checkout had uncommitted changes to tracked files)"
        if str(m["code_version"]).endswith("-dirty")
        else ""
    )
    lines = [
        "# MLNav pretrained heuristic",
        "",
        "*Written by `python -m pipelines.release` from the pipeline run named below; do not "
        "edit by hand.*",
        "",
        f"`{MODEL_FILE}` ({info['size_mb']:.2f} MB, sha256 `{info['sha256'][:16]}…`) is the "
        f"learned ACE heuristic MLNav's planner ranks paths with: a {name} "
        f"that maps a {m['crop_size']}×{m['crop_size']}-cell rover-centric height crop at "
        f"{m['resolution']} m/cell (relative heights, a known and an occluded mask) to a logit "
        "per cell and heading (8 headings) whose calibrated sigmoid is the probability that ACE "
        f"rejects a pose there (`pos_weight` = {float(m['pos_weight']):.3f} in the file; "
        "[inputs and outputs](../docs/concepts.md#the-heuristics-inputs-and-outputs-"
        "mlnavheuristic_contractpy)). The planner still checks every pose it drives with ACE: "
        "a wrong prediction costs ACE checks, never safety.",
        "",
        "## Recipe",
        "",
        f"- Made by `{info['recipe']}` at scale **{info['scale']}**, code "
        f"`{m['code_version']}`{dirty}; dataset `{m['dataset_hash']}` "
        f"({info['dataset'].get('n_terrains', '?')} synthetic terrains, "
        f"{info['dataset'].get('n_pairs', '?')} ACE-map pairs); labels of ACE version "
        f"{m['ace_version']}.",
        f"- Released from `{info['source']}` by code `{info['release_code']}`.",
        "",
        "## Table II row (validation split of its dataset)",
        "",
        markdown_table(
            Table(
                [
                    "Model",
                    "Parameters",
                    "ONNX MB",
                    "Pixel acc. (%)",
                    "Balanced acc. (%)",
                    "AUROC",
                    "ORT 1-thread ms",
                    "Epochs",
                ],  # fmt: skip
                [
                    [
                        t2.get("model", "?"),
                        t2.get("params", "?"),
                        _num(t2.get("onnx_mb"), 2),
                        _num(t2.get("val_acc"), 1),
                        _num(t2.get("val_balanced_acc"), 1),
                        _num(t2.get("val_auroc"), 3),
                        _num(t2.get("ort1_ms"), 1),
                        t2.get("epochs", "?"),
                    ]
                ],  # fmt: skip
                ["l"] + ["r"] * 7,
            )
        ),
        "",
        "## Closed loop",
        "",
    ]
    if loop_table is None or not loop_table.rows:
        lines.append("No evaluation of MLNav† was found beside the model.")
    else:
        lines += [
            "Success rate and ACE checks per planning cycle of the pipeline's evaluations "
            "(Table I classes; `dem:` windows and `real` are the real-terrain suite), and "
            "MLNav†'s checks over Baseline's and Oracle†'s on the same trials with a paired "
            "95 % bootstrap interval.",
            "",
            markdown_table(loop_table),
        ]
    lines += [
        "",
        "## Use",
        "",
        "The planner, `pipelines.evaluate` and `pipelines.drive` load this file when "
        "`heuristic.model_path=auto` (the default) and no trained `models/heuristic.onnx` is "
        "present; after a run of your own, pass `heuristic.model_path=pretrained/heuristic.onnx` "
        "to use this one. It is refused with a clear error by a planner whose map resolution, "
        "crop size, heading convention or ACE version differs from the file's metadata "
        "([its keys](../docs/models.md#the-export-contract-pipelinesexport-mlnavmodelsexportpy)).",
        "",
        "## Limits",
        "",
        "- Trained on synthetic terrain only (`mlnav.terrain`); the real-terrain suite is "
        "held out, never used for training or tuning.",
        "- Its predictions are for this rover model and these ACE limits "
        "(`conf/rover/perseverance.yaml`, `conf/ace/`); with other limits it still plans "
        "safely, at more ACE checks.",
        f"- Scale **{info['scale']}** "
        "([the scales](../docs/pipeline.md#scales-confscale-confeval), "
        "[its recipe](../docs/reproduction.md)).",
        "",
        "## Licence",
        "",
        f"{LICENSE}, as the code.",
        "",
    ]
    return "\n".join(lines)


def _num(v: Any, digits: int) -> str:
    try:
        return f"{float(v):.{digits}f}"
    except (TypeError, ValueError):
        return "–"


def release(
    onnx_path: str | Path,
    models_csv: str | Path,
    eval_dirs: Sequence[str | Path],
    out_dir: str | Path,
    *,
    recipe: str,
    scale: str,
    dataset_index: str | Path | None = None,
    refined: bool = False,
    max_mb: float = MAX_MB,
) -> dict[str, Any]:
    """Write ``out_dir``/{heuristic.onnx, metrics.json, README.md} (module docstring); returns
    the metrics written. Refuses a file over ``max_mb`` or one the planner would refuse."""
    from mlnav.ace import ACE_VERSION
    from mlnav.runs import code_version

    onnx_path, out_dir = Path(onnx_path), Path(out_dir)
    if not onnx_path.is_file():
        raise FileNotFoundError(
            f"no exported model at {onnx_path}: run the pipeline first (dvc repro)"
        )
    size_mb = onnx_path.stat().st_size / 1e6
    if size_mb > max_mb:
        raise ValueError(
            f"{onnx_path} is {size_mb:.2f} MB, over the {max_mb:g} MB a shipped heuristic may "
            "take: deploy a smaller model (conf/scale/<scale>.yaml: deploy_model, model kwargs)"
        )
    # The planner's own checks, with this code's ACE: a stale file is not shipped.
    metadata = load_heuristic_file(onnx_path, threads=1, expected_ace_version=ACE_VERSION).metadata
    dataset: dict[str, Any] = {}
    if dataset_index is not None and Path(dataset_index).is_file():
        index = json.loads(Path(dataset_index).read_text())
        dataset = {k: index.get(k) for k in ("n_terrains", "n_pairs", "config_hash")}
    loop = _closed_loop([Path(d) for d in eval_dirs])
    info = {
        "file": MODEL_FILE,
        "sha256": file_sha256(onnx_path),
        "size_mb": size_mb,
        "metadata": asdict(metadata),  # the normalization nested as a dict too
        "table2": _table2_row(Path(models_csv), metadata, refined),
        "closed_loop": loop,
        "recipe": recipe,
        "scale": scale,
        "dataset": dataset,
        "source": str(onnx_path),
        "release_code": code_version(),
    }
    card = _card(info, _closed_loop_table(loop) if loop else None)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}-", dir=out_dir.parent))
    tmp.chmod(0o755)  # mkdtemp's 0700 would hide the shipped folder from other users
    try:
        shutil.copyfile(onnx_path, tmp / MODEL_FILE)
        (tmp / "metrics.json").write_text(json.dumps(json_safe(info), indent=2) + "\n")
        (tmp / "README.md").write_text(card)
        old = out_dir.with_name(f".{out_dir.name}-old")
        if out_dir.exists():
            out_dir.rename(old)
        tmp.rename(out_dir)
        shutil.rmtree(old, ignore_errors=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return info
