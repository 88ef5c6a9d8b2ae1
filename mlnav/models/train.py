"""Train one heuristic architecture on the ACE-map dataset (``pipelines.train``).

Writes to ``out_dir``: ``best.ckpt`` (lowest val_loss) and ``last.ckpt``, ``logs/`` (CSV and
TensorBoard), ``curves.csv`` (per-epoch validation metrics of every start: DVC plots) and
``metrics.json`` (final train/val metrics, parameters, wall time). A run killed mid-way
resumes from ``last.ckpt`` when started again with the same config and ``out_dir``; the
folder is claimed for one config and dataset (:func:`mlnav.runs.claim_run_dir`), so a
changed config never resumes another's checkpoint (``train.on_config_change``).
"""

from __future__ import annotations

import json
import math
import os
import time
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
    from lightning.pytorch.callbacks import EarlyStopping, EMAWeightAveraging, ModelCheckpoint
    from lightning.pytorch.loggers import CSVLogger, TensorBoardLogger

    from mlnav.data.datamodule import AceMapDataModule
    from mlnav.heuristic_contract import InputNormalization
    from mlnav.io import write_json_atomic
    from mlnav.models.lightning_module import (
        HeuristicModule,
        WholeCropBatchNorm,
        check_defer_tau,
        check_lr_schedule,
        check_margin_config,
    )
    from mlnav.runs import code_version

    cfg = as_dict(cfg, "train")
    tcfg, dcfg, mcfg = cfg["train"], cfg["data"], cfg["model"]
    ema_decay = tcfg.get("ema_decay")
    ema_decay = None if ema_decay is None else check_ema_decay(ema_decay)  # before any output
    margin_weight, margin_scale = check_margin_config(
        mcfg["name"], tcfg.get("margin_weight", 0.0), tcfg.get("margin_scale", 0.25)
    )
    lr_schedule = check_lr_schedule(tcfg.get("lr_schedule", "epoch"))
    defer_tau = check_defer_tau(tcfg.get("defer_tau", 0.0))
    if (mcfg.get("kwargs") or {}).get("refine"):
        raise ValueError(
            "model.kwargs.refine is not trained here: train the U-Net without it, then fit "
            "the refiner on its best.ckpt with `python -m pipelines.refine checkpoint=...`"
        )
    out = Path(cfg["out_dir"])
    if tcfg["accelerator"] == "cpu":
        torch.set_num_threads(int(tcfg["threads"]))
        warn_emulated_bf16(tcfg["precision"])
    L.seed_everything(int(tcfg["seed"]), workers=True)

    max_epochs = int(tcfg["max_epochs"])
    full_crop_epochs = int(dcfg.get("full_crop_epochs") or 0)
    dm = AceMapDataModule(
        dcfg["dir"],
        batch_size=int(dcfg["batch_size"]),
        num_workers=int(dcfg["num_workers"]),
        augment=bool(dcfg["augment"]),
        normalization=InputNormalization(),
        limit_train=dcfg.get("limit_train"),
        limit_val=dcfg.get("limit_val"),
        train_crop=dcfg.get("train_crop"),
        full_crop_from_epoch=full_crop_from_epoch(max_epochs, full_crop_epochs),
        val_subset=dcfg.get("val_subset"),
        margin_targets=margin_weight > 0,
        margin_cache=dcfg.get("margin_cache"),
    )
    dm.setup("fit")
    # What decides the weights: the model, the optimisation and the data (not thread counts).
    decisive = {
        "model": mcfg,
        "train": {
            k: v
            for k, v in tcfg.items()
            if k not in ("threads", "compile", "on_config_change", "max_time", "init_from")
        },
        # margin_cache: where the margins are kept, not what they are (float16 of the same)
        "data": {k: v for k, v in dcfg.items() if k not in ("num_workers", "dir", "margin_cache")},
        "dataset_hash": dm.dataset_hash,
        "code": source_hash("models", "data", "grid.py", "heuristic_contract.py"),
    }
    init_from = tcfg.get("init_from")
    if init_from:
        # The starting weights decide the result too: the file's hash, not its path.
        decisive["init_from"] = _checkpoint_hash(init_from)
    pos_weight = tcfg["pos_weight"]
    if pos_weight == "auto":
        f = dm.fail_fraction()
        pos_weight = (1.0 - f) / max(f, 1e-6)  # n_pass / n_fail: both classes weigh the same
    model_kwargs = dict(mcfg.get("kwargs") or {})
    if mcfg["name"] == "unet" and model_kwargs.get("footprint_hidden"):
        # where the dataset's rover puts its wheels, per heading, on this dataset's grid
        model_kwargs.update(footprint_kwargs(dm.ace))
    if mcfg["name"] == "unet" and model_kwargs.get("morph_occluded") == "ace":
        model_kwargs.update(occluded_rule_kwargs(dm.ace))
    module = HeuristicModule(
        model_name=mcfg["name"],
        model_kwargs=model_kwargs,
        lr=float(tcfg["lr"]),
        weight_decay=float(tcfg["weight_decay"]),
        loss=tcfg["loss"],
        pos_weight=float(pos_weight),
        max_epochs=max_epochs,
        normalization=dm.normalization.to_json(),
        resolution=dm.resolution,
        crop_size=dm.crop_size,
        dataset_hash=dm.dataset_hash,
        code_version=code_version(),
        margin_weight=margin_weight,
        margin_scale=margin_scale,
        lr_schedule=lr_schedule,
        lr_scales={str(k): float(v) for k, v in (tcfg.get("lr_scales") or {}).items()},
        defer_tau=defer_tau,
    )
    if init_from:
        # Before any output: a checkpoint that does not fit this model is refused with the
        # output folder untouched. A resumed run then continues from its own last.ckpt
        # (trainer.fit restores those weights over these).
        warm_start(module, init_from)
    if tcfg.get("compile"):
        compile_network(module.model)
    out.mkdir(parents=True, exist_ok=True)  # config, data and starting weights checked
    policy = tcfg.get("on_config_change", "error")
    claim_run_dir(out, fingerprint(decisive), policy, key="train.on_config_change")
    resume = out / "last.ckpt"
    n_params = sum(p.numel() for p in module.model.parameters())
    ckpt = ModelCheckpoint(dirpath=out, filename="best", monitor="val_loss", mode="min")
    # last.ckpt after every epoch, improved or not: Lightning's save_last writes it only beside
    # a new best.ckpt (2.6), so a run stopped after an epoch that did not improve val_loss
    # resumed from an earlier epoch and trained it again, and the final epoch was lost.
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
        callbacks.append(WholeCropBatchNorm(dm.whole_crop_loader()))
    trainer = L.Trainer(
        max_epochs=max_epochs,
        # Whole-crop epochs: the datamodule picks the epoch's loader when asked for it.
        reload_dataloaders_every_n_epochs=1 if full_crop_epochs else 0,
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
    t0 = time.perf_counter()
    trainer.fit(module, datamodule=dm, ckpt_path=str(resume) if resume.is_file() else None)
    wall = time.perf_counter() - t0

    best = HeuristicModule.load_from_checkpoint(ckpt.best_model_path or str(resume))
    if tcfg.get("compile"):
        compile_network(best.model)
    # The final figures see the whole validation split, whatever limit_val_batches let the
    # per-epoch validations see (5 min per epoch at paper scale on this 2-core CPU).
    val, train_acc = final_figures(
        best,
        dm,
        dm.whole_val_dataloader(),
        out,
        accelerator=tcfg["accelerator"],
        devices=tcfg["devices"],
        deterministic=bool(tcfg["deterministic"]),
    )
    metrics = {
        "model": mcfg["name"],
        "model_kwargs": mcfg.get("kwargs") or {},
        "params": n_params,
        "train_acc": train_acc,
        **{k: float(v) for k, v in val.items()},
        "epochs": int(trainer.current_epoch),
        "train_seconds": wall,
        "device": str(trainer.strategy.root_device),
        "threads": torch.get_num_threads(),
        "best_checkpoint": str(Path(ckpt.best_model_path).resolve())
        if ckpt.best_model_path
        else None,
        "pos_weight": float(pos_weight),
        "dataset_hash": dm.dataset_hash,
        "n_train": len(dm.train_set),
        "n_val": len(dm.val_set),
        "cpu_count": os.cpu_count(),
    }
    write_curves(out)
    write_json_atomic(out / "metrics.json", metrics)
    return metrics


def compile_network(model: Any) -> None:
    """``train.compile=true``: torch.compile ``model`` in place, one graph per input shape.
    In place, the parameters and state_dict keys stay those of the eager net, so checkpoints,
    EMA copies, warm starts and the export see no difference."""
    model.compile(dynamic=False)


BF16_CPU_FLAGS = ("amx_bf16", "avx512_bf16")


def warn_emulated_bf16(precision: Any, flags: set[str] | None = None) -> bool:
    """Warn (and return True) when ``precision`` asks for bfloat16 autocast on a CPU without
    bfloat16 arithmetic (no AMX or AVX-512 BF16 flag): oneDNN then emulates it, many times
    slower than float32, where AMX makes it faster (``benchmarks/bench_training.py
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


def _checkpoint_hash(path: str | Path) -> str:
    from mlnav.io import file_sha256

    if not Path(path).is_file():
        raise FileNotFoundError(
            f"train.init_from={path}: no such checkpoint; give the best.ckpt or last.ckpt of "
            "an earlier pipelines.train run, or null to start from random weights"
        )
    return file_sha256(path)


def warm_start(module: Any, path: str | Path) -> None:
    """Copy the network weights of checkpoint ``path`` into ``module`` (optimiser, schedule and
    epoch count start afresh: a warm restart). The checkpoint must hold the same architecture
    with the same input normalization, crop size and resolution, else ValueError says which
    differs."""
    from mlnav.models.lightning_module import HeuristicModule

    try:
        src = HeuristicModule.load_from_checkpoint(str(path), map_location="cpu")
    except Exception as e:  # a corrupt or foreign file: say which and how to fix it
        raise ValueError(
            f"train.init_from={path} is not a pipelines.train checkpoint ({e}); give the "
            "best.ckpt or last.ckpt of an earlier run"
        ) from e
    # A U-Net may grow parts over a trained one, each starting as the identity on its
    # function (context blocks, an MLP head); a checkpoint from before a key existed has none.
    mine_kw, mine_grown = _split_growth(module.hparams)
    their_kw, their_grown = _split_growth(src.hparams)
    grown = {k for k in _GROWN if mine_grown[k] and not their_grown[k]}
    if "footprint_belly" in grown and "footprint_hidden" not in grown:
        raise ValueError(
            f"train.init_from={path} has a footprint correction without the belly windows: "
            "footprint_belly grows only with the correction itself; warm-start from the run "
            "before it (without footprint_hidden), or keep footprint_belly=false"
        )
    for k in set(_GROWN) - grown:
        mine_kw[k], their_kw[k] = mine_grown[k], their_grown[k]
    # ... and widen its levels (UNet.widen_from: each as wide as the source's or wider), or
    # narrow them (UNet.narrow_from: each as narrow or narrower, the important channels kept).
    mine_w = _pop_level_widths(module.hparams.get("model_name"), mine_kw)
    their_w = _pop_level_widths(src.hparams.get("model_name"), their_kw)
    widened = narrowed = False
    if mine_w != their_w and (
        mine_w is None or their_w is None or len(mine_w) != len(their_w)
    ):  # another model or depth: the comparison below names it
        mine_kw["widths"], their_kw["widths"] = mine_w, their_w
    elif mine_w != their_w:
        pairs = list(zip(mine_w, their_w, strict=True))
        widened, narrowed = all(a >= b for a, b in pairs), all(a <= b for a, b in pairs)
        if not (widened or narrowed):
            raise ValueError(
                f"train.init_from={path} has level widths {their_w}, this run {mine_w}: a "
                "warm start widens every level or narrows every level, not both; go there in "
                f"two warm starts (first model.kwargs.widths with every level ≤ {their_w})"
            )
    if narrowed and grown:
        raise ValueError(
            f"train.init_from={path}: narrow the levels and grow {' and '.join(sorted(grown))} "
            "in two warm starts (first model.kwargs.widths, then the growth over that run)"
        )
    if widened and "head_hidden" in grown:
        raise ValueError(
            f"train.init_from={path}: widen the levels and grow the MLP head in two warm "
            "starts (first model.kwargs.widths, then model.kwargs.head_hidden over that run)"
        )
    mine = {**module.hparams, "model_kwargs": mine_kw}
    theirs = {**src.hparams, "model_kwargs": their_kw}
    for key in ("model_name", "model_kwargs", "normalization", "crop_size", "resolution"):
        if mine.get(key) != theirs.get(key):
            raise ValueError(
                f"train.init_from={path} has {key}={theirs.get(key)!r}, this run "
                f"{mine.get(key)!r}: warm-start only from the same model config and dataset "
                f"geometry, optionally adding {' or '.join(_GROWN)} or widening its levels "
                "with model.kwargs.widths (or train from scratch with train.init_from=null)"
            )
    state = src.model.state_dict()
    if "head_hidden" in grown:
        module.model.grow_head_from(state.pop("head.weight"), state.pop("head.bias"))
    if widened:
        missing, unexpected = module.model.widen_from(state)
    elif narrowed:  # every key mapped, or narrow_from raised
        module.model.narrow_from(state)
        missing, unexpected = [], []
    else:
        missing, unexpected = module.model.load_state_dict(state, strict=False)
    # the parameters a growth sets itself (the blocks' own init, grow_head_from)
    allowed = tuple(p for k in sorted(grown) for p in _GROWN[k])
    if unexpected or any(not k.startswith(allowed) for k in missing):
        raise ValueError(
            f"train.init_from={path}: its weights do not fit this model (missing {missing}, "
            f"unexpected {unexpected}); warm-start from a run of the same architecture"
        )


# The model_kwargs keys a warm start may add to a U-Net trained without them (a falsy value:
# none of that part), each with the parameter prefixes that the growth sets itself.
_GROWN = {
    "context_dilations": ("context.",),
    "head_hidden": ("head.", "head_mlp."),
    "footprint_hidden": ("footprint.",),
    "footprint_belly": ("footprint.",),  # only together with footprint_hidden (warm_start)
}
# Derived from the dataset a run trains on (footprint_kwargs, occluded_rule_kwargs), not
# chosen: a warm start keeps this run's (the source's dataset may be another rover's; its
# weights still apply).
_DERIVED = (
    "footprint_wheels",
    "footprint_window",
    "footprint_belly_offsets",
    "footprint_belly_window",
    "morph_bridges",
    "morph_hole_depth",
)
# Fixed filters a warm start may switch: no weight depends on them.
_FIXED_FEATURES = ("morph_occluded",)


def footprint_kwargs(ace: Any) -> dict[str, Any]:
    """The U-Net's ``footprint_wheels``, ``footprint_window`` and its belly counterparts for
    the ACE of a dataset."""
    fp = ace.footprint
    return {
        "footprint_wheels": [wheel.tolist() for wheel, _ in ace.heading_offsets],
        "footprint_window": 2 * fp.wheel_half + 1,
        "footprint_belly_offsets": [belly.tolist() for _, belly in ace.heading_offsets],
        "footprint_belly_window": 2 * fp.belly_half + 1,
    }


def occluded_rule_kwargs(ace: Any) -> dict[str, Any]:
    """The U-Net's ``morph_bridges`` and ``morph_hole_depth`` (``morph_occluded="ace"``): the
    occluded-cell rules of the ACE that labelled a dataset."""
    return {
        "morph_bridges": [[int(r), float(s)] for r, s in ace.bridges],
        "morph_hole_depth": float(ace.params.occluded_hole_depth),
    }


def _pop_level_widths(model_name: Any, kwargs: dict[str, Any]) -> list[int] | None:
    """A U-Net's channels per level, with ``widths`` and ``base_channels`` taken out of its
    ``kwargs`` (they are two spellings of one thing); None for another model."""
    if model_name != "unet":
        return None
    import inspect

    from mlnav.models.components.unet import UNet, level_widths

    default = {k: p.default for k, p in inspect.signature(UNet).parameters.items()}
    base = kwargs.pop("base_channels", default["base_channels"])
    widths = kwargs.pop("widths", None)
    return level_widths(base, kwargs.get("depth", default["depth"]), widths)


def _split_growth(hparams: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """(model_kwargs without the ``_GROWN``, ``_DERIVED`` and ``_FIXED_FEATURES`` keys, {``_GROWN``
    key: its value, or None where unset})."""
    kwargs = dict(hparams.get("model_kwargs") or {})
    for k in _DERIVED + _FIXED_FEATURES:
        kwargs.pop(k, None)
    grown = {k: kwargs.pop(k, None) or None for k in _GROWN}
    if grown["context_dilations"] is not None:
        grown["context_dilations"] = list(grown["context_dilations"])
    return kwargs, grown


CURVE_FIELDS = (
    "epoch",
    "val_loss",
    "val_acc_pixel",
    "val_balanced_acc",
    "val_f1_fail",
    "val_auroc",
)


def training_log(run_dir: str | Path) -> list[dict[str, str]]:
    """Rows of every CSV log version of a run (one per start, a resumed run adds one)."""
    import csv

    rows: list[dict[str, str]] = []
    for f in sorted((Path(run_dir) / "logs" / "csv").glob("version_*/metrics.csv")):
        with f.open() as fh:
            rows += list(csv.DictReader(fh))
    return rows


def write_curves(out_dir: str | Path) -> Path:
    """``curves.csv``: one row per validated epoch (all CSV log versions, last value wins)."""
    import csv
    import io

    from mlnav.io import write_atomic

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


def read_metrics(out_dir: str | Path) -> dict[str, Any]:
    return json.loads((Path(out_dir) / "metrics.json").read_text())
