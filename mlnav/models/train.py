"""Train one heuristic architecture on the ACE-map dataset (``pipelines.train``).

Writes to ``out_dir``: ``best.ckpt`` (lowest val_loss) and ``last.ckpt``, ``logs/`` (CSV and
TensorBoard), ``curves.csv`` (per-epoch validation metrics of every start: DVC plots) and
``metrics.json`` (final train/val metrics, parameters, wall time). A run killed mid-way
resumes from ``last.ckpt`` when started again with the same config and ``out_dir``; the
folder is claimed for one config and dataset (:func:`mlnav.runs.claim_run_dir`), so a
changed config never resumes another's checkpoint (``train.on_config_change``).
"""

from __future__ import annotations

import math
import os
import warnings
from pathlib import Path
from typing import Any

from mlnav.config import as_dict
from mlnav.hardware import cpu_flags
from mlnav.runs import claim_run_dir, fingerprint, source_hash


def train(cfg: Any) -> dict[str, Any]:
    """Train the model of ``cfg`` (``conf/train.yaml``); returns the metrics written."""
    import lightning as L
    import torch

    from mlnav.io import write_json_atomic

    cfg = as_dict(cfg, "train")
    tcfg, dcfg, mcfg = cfg["train"], cfg["data"], cfg["model"]
    ema_decay = tcfg.get("ema_decay")
    ema_decay = None if ema_decay is None else check_ema_decay(ema_decay)  # before any output
    bn_crops = int(dcfg["bn_crops"])
    if bn_crops < 1:
        raise ValueError(f"data.bn_crops must be a whole number >= 1, got {dcfg['bn_crops']!r}")
    out = Path(cfg["out_dir"])
    if tcfg["accelerator"] == "cpu":
        torch.set_num_threads(int(tcfg["threads"]))
        warn_emulated_bf16(tcfg["precision"])
    L.seed_everything(int(tcfg["seed"]), workers=True)
    dm = _datamodule(dcfg, int(tcfg["max_epochs"]))
    decisive = _run_identity(cfg, dm)
    module = _heuristic_module(mcfg, tcfg, dm)
    if tcfg.get("compile"):
        compile_network(module.model)
    out.mkdir(parents=True, exist_ok=True)  # config and data checked
    claim_run_dir(
        out,
        fingerprint(decisive),
        tcfg.get("on_config_change", "error"),
        key="train.on_config_change",
    )
    ckpt, clock, callbacks = _callbacks(out, tcfg, ema_decay, dm, bn_crops)
    trainer = _trainer(out, tcfg, dcfg, callbacks)
    resume = out / "last.ckpt"
    trainer.fit(module, datamodule=dm, ckpt_path=str(resume) if resume.is_file() else None)
    metrics = _final_metrics(ckpt, resume, module, trainer, dm, cfg, clock.seconds)
    write_curves(out)
    write_json_atomic(out / "metrics.json", metrics)
    return metrics


def _datamodule(dcfg: dict[str, Any], max_epochs: int) -> Any:
    """The data module of ``data`` (set up for fitting): windows, whole-crop epochs, the
    per-epoch validation subset."""
    from mlnav.data.datamodule import AceMapDataModule
    from mlnav.heuristic_contract import InputNormalization

    full_crop_epochs = int(dcfg.get("full_crop_epochs") or 0)
    dm = AceMapDataModule(
        dcfg["dir"],
        batch_size=int(dcfg["batch_size"]),
        num_workers=int(dcfg["num_workers"]),
        augment=bool(dcfg["augment"]),
        normalization=InputNormalization(),
        train_crop=dcfg.get("train_crop"),
        full_crop_from_epoch=full_crop_from_epoch(max_epochs, full_crop_epochs),
        val_subset=dcfg.get("val_subset"),
    )
    dm.setup("fit")
    return dm


# Keys that do not change the weights a run trains (threads, compile, where the data lives):
# left out of the run's identity, so a run resumes whatever they are.
_NOT_DECISIVE = {
    "train": ("threads", "compile", "on_config_change", "max_time"),
    "data": ("num_workers", "dir"),
}


def _run_identity(cfg: dict[str, Any], dm: Any) -> dict[str, Any]:
    """What decides the weights: the model, the optimisation, the data and the code."""

    def decisive(section: str) -> dict[str, Any]:
        return {k: v for k, v in cfg[section].items() if k not in _NOT_DECISIVE[section]}

    return {
        "model": cfg["model"],
        "train": decisive("train"),
        "data": decisive("data"),
        "dataset_hash": dm.dataset_hash,
        "code": source_hash("models", "data", "grid.py", "heuristic_contract.py"),
    }


def _heuristic_module(mcfg: dict[str, Any], tcfg: dict[str, Any], dm: Any) -> Any:
    """The LightningModule of ``model`` with its optimisation settings and the dataset's
    metadata; ``train.pos_weight: auto`` weighs the two classes alike (n_pass / n_fail)."""
    from mlnav.models.lightning_module import HeuristicModule
    from mlnav.runs import code_version

    pos_weight = tcfg["pos_weight"]
    if pos_weight == "auto":
        f = dm.fail_fraction()
        pos_weight = (1.0 - f) / max(f, 1e-6)
    return HeuristicModule(
        model_name=mcfg["name"],
        model_kwargs=dict(mcfg.get("kwargs") or {}),
        lr=float(tcfg["lr"]),
        weight_decay=float(tcfg["weight_decay"]),
        pos_weight=float(pos_weight),
        max_epochs=int(tcfg["max_epochs"]),
        normalization=dm.normalization.to_json(),
        resolution=dm.resolution,
        crop_size=dm.crop_size,
        dataset_hash=dm.dataset_hash,
        code_version=code_version(),
        ace_version=dm.ace_version,
    )


def _callbacks(
    out: Path, tcfg: dict[str, Any], ema_decay: float | None, dm: Any, bn_crops: int
) -> tuple:
    """(the best-checkpoint callback, the training clock, every callback in hook order):
    best.ckpt, last.ckpt, early stopping, the weight average, whole-crop BatchNorm
    statistics, the clock (its seconds ride in the checkpoints)."""
    import lightning as L
    from lightning.pytorch.callbacks import EarlyStopping, EMAWeightAveraging, ModelCheckpoint

    from mlnav.models.lightning_module import TrainClock, WholeCropBatchNorm

    ckpt = ModelCheckpoint(dirpath=out, filename="best", monitor="val_loss", mode="min")
    # last.ckpt after every epoch, improved or not: Lightning's save_last writes it only beside
    # a new best.ckpt, so a run stopped after an epoch that did not improve val_loss would
    # resume from an earlier epoch and train it again.
    last = ModelCheckpoint(
        dirpath=out, filename="last", monitor=None, save_top_k=1, enable_version_counter=False
    )
    callbacks: list[L.Callback] = [
        ckpt,
        last,
        EarlyStopping("val_loss", patience=int(tcfg["patience"])),
    ]
    if ema_decay is not None:
        # Validation, checkpoints (hence the export) and the final figures see the average.
        callbacks.append(EMAWeightAveraging(decay=ema_decay))
    if dm.window_mask is not None:
        # After the average: hooks run in list order, so the statistics are re-estimated
        # for the weights that are validated and saved, the average's when there is one.
        callbacks.append(WholeCropBatchNorm(dm.whole_crop_loader(bn_crops)))
    clock = TrainClock()
    return ckpt, clock, [*callbacks, clock]


def _trainer(out: Path, tcfg: dict[str, Any], dcfg: dict[str, Any], callbacks: list) -> Any:
    """The Lightning trainer of ``train``, logging to ``out/logs`` (CSV and TensorBoard)."""
    import lightning as L
    from lightning.pytorch.loggers import CSVLogger, TensorBoardLogger

    return L.Trainer(
        max_epochs=int(tcfg["max_epochs"]),
        # Whole-crop epochs: the datamodule picks the epoch's loader when asked for it.
        reload_dataloaders_every_n_epochs=1 if int(dcfg.get("full_crop_epochs") or 0) else 0,
        accelerator=tcfg["accelerator"],
        devices=tcfg["devices"],
        precision=tcfg["precision"],
        deterministic=bool(tcfg["deterministic"]),
        max_time=tcfg.get("max_time"),
        limit_train_batches=tcfg["limit_train_batches"],
        limit_val_batches=tcfg["limit_val_batches"],
        log_every_n_steps=int(tcfg["log_every_n_steps"]),
        # A new version directory per (re)start: a resumed run keeps the earlier curves.
        logger=[
            CSVLogger(out / "logs", name="csv"),
            TensorBoardLogger(out / "logs", name="tensorboard"),
        ],
        callbacks=callbacks,
        enable_progress_bar=True,
        default_root_dir=out,
    )


def _final_metrics(
    ckpt: Any,
    last: Path,
    module: Any,
    trainer: Any,
    dm: Any,
    cfg: dict[str, Any],
    wall: float,
) -> dict[str, Any]:
    """``metrics.json`` of a finished run: the best checkpoint's figures (``last`` where
    no epoch ran, as in a resumed finished run) on the whole validation split, whatever the
    per-epoch validations saw, and the run's model, data and ``wall`` time (training seconds
    over every sitting of the run)."""
    import torch

    from mlnav.models.lightning_module import HeuristicModule

    tcfg, mcfg = cfg["train"], cfg["model"]
    best = HeuristicModule.load_from_checkpoint(ckpt.best_model_path or str(last))
    if tcfg.get("compile"):
        compile_network(best.model)
    val, train_acc = final_figures(
        best,
        dm,
        dm.whole_val_dataloader(),
        Path(cfg["out_dir"]),
        accelerator=tcfg["accelerator"],
        devices=tcfg["devices"],
        deterministic=bool(tcfg["deterministic"]),
    )
    return {
        "model": mcfg["name"],
        "model_kwargs": mcfg.get("kwargs") or {},
        "params": sum(p.numel() for p in module.model.parameters()),
        "train_acc": train_acc,
        **{k: float(v) for k, v in val.items()},
        "epochs": int(trainer.current_epoch),
        "train_seconds": wall,
        "device": str(trainer.strategy.root_device),
        "threads": torch.get_num_threads(),
        "best_checkpoint": str(Path(ckpt.best_model_path).resolve())
        if ckpt.best_model_path
        else None,
        "pos_weight": float(module.hparams.pos_weight),
        "dataset_hash": dm.dataset_hash,
        "n_train": len(dm.train_set),
        "n_val": len(dm.val_set),
        "cpu_count": os.cpu_count(),
    }


def compile_network(model: Any) -> None:
    """``train.compile=true``: torch.compile ``model`` in place, one graph per input shape.
    In place, the parameters and state_dict keys stay those of the eager net, so checkpoints,
    the weight average and the export see no difference."""
    model.compile(dynamic=False)


BF16_CPU_FLAGS = ("amx_bf16", "avx512_bf16")


def warn_emulated_bf16(precision: Any, flags: set[str] | None = None) -> bool:
    """Warn (and return True) when ``precision`` asks for bfloat16 autocast on a CPU without
    bfloat16 arithmetic (no AMX or AVX-512 BF16 flag): oneDNN then emulates it, several times
    slower than float32, where such a CPU runs it faster (``benchmarks/bench_training.py
    --precisions 32,bf16`` measures both). Unknown flags: no warning."""
    if "bf16" not in str(precision):
        return False
    flags = cpu_flags() if flags is None else flags
    if flags is None or flags & set(BF16_CPU_FLAGS):
        return False
    warnings.warn(
        f"train.precision={precision} on a CPU without {' or '.join(BF16_CPU_FLAGS)}: "
        "bfloat16 is emulated here and trains several times slower than float32; "
        "use train.precision=32-true (benchmarks/bench_training.py --precisions 32,bf16 "
        "measures both)",
        stacklevel=2,
    )
    return True


def check_ema_decay(decay: Any) -> float:
    """``train.ema_decay`` as a float in (0, 1), or a ValueError with the fix."""
    try:
        d = float(decay)
    except (TypeError, ValueError):
        d = math.nan
    if not 0.0 < d < 1.0:
        raise ValueError(
            f"train.ema_decay must lie strictly between 0 and 1 (the weight kept per optimiser "
            f"step), got {decay!r}; e.g. 0.999 for ~1,000 steps of memory, or null for none"
        )
    return d


def full_crop_from_epoch(max_epochs: int, full_crop_epochs: int) -> int | None:
    """The first (0-based) whole-crop epoch of a run whose last ``full_crop_epochs`` of
    ``max_epochs`` train on whole crops; None for none. ValueError if they do not fit."""
    if not 0 <= full_crop_epochs <= max_epochs:
        raise ValueError(
            f"data.full_crop_epochs={full_crop_epochs} must lie in 0..train.max_epochs "
            f"({max_epochs}): the last epochs of the run are the whole-crop ones"
        )
    return max_epochs - full_crop_epochs if full_crop_epochs else None


CURVE_FIELDS = (
    "epoch",
    "val_loss",
    "val_acc_pixel",
    "val_balanced_acc",
    "val_f1_fail",
    "val_auroc",
)


def write_curves(out_dir: str | Path) -> Path:
    """``curves.csv``: one row per validated epoch (all CSV log versions, last value wins)."""
    import csv
    import io

    from mlnav.io import write_atomic
    from mlnav.models.runs import training_log

    by_epoch: dict[int, dict[str, str]] = {}
    for row in training_log(out_dir):
        if row.get("val_loss") and row.get("epoch") not in (None, ""):
            by_epoch[int(float(row["epoch"]))] = row
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CURVE_FIELDS, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for epoch in sorted(by_epoch):
        w.writerow({**{k: by_epoch[epoch].get(k, "") for k in CURVE_FIELDS}, "epoch": epoch})
    return write_atomic(Path(out_dir) / "curves.csv", buf.getvalue())


def pixel_accuracy(module, loader) -> float:
    """Pixel accuracy of ``module`` (a HeuristicModule, put in eval mode) over the (x, y, mask)
    batches of ``loader``: the calibrated prediction (as ``val_acc_pixel``) inside the mask."""
    import torch

    module.eval()
    right = total = 0
    with torch.no_grad():
        for x, y, m in loader:
            pred = module(x).float() > module.decision_logit  # float32 also under autocast
            right += int((pred == y.bool())[m].sum())
            total += int(m.sum())
    return right / max(total, 1)


def final_figures(
    module,
    dm,
    val_loader,
    out: Path,
    accelerator: str = "cpu",
    devices: Any = 1,
    deterministic: bool = False,
) -> tuple[dict[str, float], float]:
    """(validation metrics over ``val_loader``, training pixel accuracy) of a finished
    network, in float32 whatever it trained in: the exported ONNX model runs in float32."""
    import lightning as L

    final = L.Trainer(
        accelerator=accelerator,
        devices=devices,
        precision="32-true",
        deterministic=deterministic,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=True,
        default_root_dir=out,
    )
    val = final.validate(module, dataloaders=val_loader, verbose=False)[0]
    return {k: float(v) for k, v in val.items()}, _train_accuracy(module, dm)


def _train_accuracy(module, dm, n_samples: int = 256) -> float:
    """Pixel accuracy on up to ``n_samples`` unaugmented whole training crops spread evenly
    over the split (its first samples are a few terrains only)."""
    return pixel_accuracy(module, dm.whole_crop_loader(n_samples))
