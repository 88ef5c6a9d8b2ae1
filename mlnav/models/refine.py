"""Fit a :class:`~mlnav.models.components.pose_refiner.PoseRefiner` on a trained U-Net
(``python -m pipelines.refine``; its settings: ``conf/refiner/``).

1. ``tau``: the band of U-Net logits around its decision that holds ``refiner.fraction`` of
   the interior poses of ``refiner.train_crops`` training crops spread over the split (a
   quantile of |z − center|).
2. Poses: every pose the refiner selects on those crops (at most
   ``refiner.max_poses_per_crop`` per crop, drawn with ``seed``), its features read by the
   refiner's own ``pose_features``, so fitting and deployment read the same values, and its
   ACE label. An unknown pose (a window holding a cell ACE cannot bound) fails ACE whatever
   its heights, and the refiner gives it the fail logit; the MLP is fitted on the others.
3. The MLP: standardized features, Adam with a per-step cosine schedule, BCE on the
   calibrated logit (the refiner adds the U-Net's decision logit back).
4. The refined network, a :class:`~mlnav.models.components.refined_unet.RefinedUNet` of the
   U-Net and the refiner, is written as a checkpoint of the same form as ``pipelines.train``'s
   (``best.ckpt``, whose hyper-parameter ``refiner`` holds the refiner's arguments), so
   ``pipelines.export`` and ``pipelines.compare`` read it as any checkpoint; its
   ``metrics.json`` has the same keys as a training run's, on the whole validation split, and
   the refiner's own (``refiner``, ``refine_*``).

Only the U-Net takes a refiner (it needs the U-Net's input and logits at full resolution).
"""

from __future__ import annotations

import io
import math
import os
import time
from pathlib import Path
from typing import Any

from mlnav.config import as_dict


def refine(cfg: Any) -> dict[str, Any]:
    """Fit the refiner of ``cfg`` (``conf/refine.yaml``); returns the metrics written."""
    import torch

    from mlnav.data.datamodule import spread_indices
    from mlnav.io import write_json_atomic
    from mlnav.models.components.pose_refiner import PoseRefiner, refiner_geometry

    cfg = as_dict(cfg, "refine")
    rcfg = cfg["refiner"]
    src, out = Path(str(cfg["checkpoint"])), Path(str(cfg["out_dir"]))
    fraction = _check_settings(src, rcfg)  # before any work
    torch.set_num_threads(int(cfg["threads"]))
    base = _load_unet(src)
    dm = _datamodule(cfg, base.hparams, src)
    t0 = time.perf_counter()
    refiner_args = {
        **refiner_geometry(dm.ace),
        "center": base.decision_logit,
        "hidden": int(rcfg["hidden"]),
        "layers": int(rcfg["layers"]),
        "height_scale": float(dm.normalization.height_scale),
        "max_poses": rcfg.get("max_poses"),
    }
    torch.manual_seed(int(cfg["seed"]))  # the MLP's initial weights: a seed repeats a fit
    refiner = PoseRefiner(**refiner_args, tau=1.0)  # its band is set below, from the crops
    picks = spread_indices(len(dm.train_set), int(rcfg["train_crops"]))
    crops = [dm.train_set[i][:2] for i in picks]
    refiner.tau = tau = _band(base, refiner, crops, fraction)
    features, target, n_unknown = _fit_poses(
        refiner, crops, int(rcfg["max_poses_per_crop"]), int(cfg["seed"])
    )
    del crops
    fit = fit_refiner_mlp(
        refiner,
        features,
        target,
        int(rcfg["epochs"]),
        int(rcfg["fit_batch"]),
        float(rcfg["lr"]),
        int(cfg["seed"]),
    )
    module = _refined_module(base, refiner, {**refiner_args, "tau": tau})
    val_loader = dm.val_dataloader()  # the whole split, or val_subset pairs spread over it
    val, train_acc = _final_figures(module, dm, val_loader, out)
    ckpt = _save_checkpoint(module, out / "best.ckpt", src)
    metrics = {
        "model": "unet",
        "model_kwargs": module.hparams.model_kwargs,
        "refiner": module.hparams.refiner,
        "params": sum(p.numel() for p in module.model.parameters()),
        "train_acc": train_acc,
        **val,
        "refine_tau": tau,
        "refine_fraction": fraction,
        "refine_fit_poses": int(len(target)),
        "refine_unknown_poses": n_unknown,  # selected, decided by ACE's rule, not fitted
        "refine_fit_fail_share": float(target.mean()),
        "refine_fit_acc": fit["accuracy"],
        "val_pairs": len(val_loader.dataset),
        "refined_from": str(src.resolve()),
        "train_seconds": time.perf_counter() - t0,  # the fit's, with its validation
        "epochs": int(rcfg["epochs"]),  # of the MLP's fit
        "device": "cpu",
        "threads": torch.get_num_threads(),
        "best_checkpoint": str(ckpt.resolve()),
        "pos_weight": float(base.hparams["pos_weight"]),
        "dataset_hash": dm.dataset_hash,
        "n_train": len(dm.train_set),
        "n_val": len(dm.val_set),
        "cpu_count": os.cpu_count(),
    }
    write_json_atomic(out / "metrics.json", metrics)
    return metrics


def _check_settings(src: Path, rcfg: dict[str, Any]) -> float:
    """``refiner.fraction`` checked, with ``refiner.max_poses`` and the checkpoint's path, or
    the error naming the fix."""
    from mlnav.models.components.pose_refiner import check_max_poses

    if not src.is_file():
        raise FileNotFoundError(
            f"no checkpoint at {src}; train a U-Net with `python -m pipelines.train model=unet` "
            "and pass checkpoint=<out_dir>/best.ckpt"
        )
    fraction = float(rcfg["fraction"])
    if not 0 < fraction < 1:
        raise ValueError(f"refiner.fraction must lie in (0, 1), got {fraction}")
    check_max_poses(rcfg.get("max_poses"))
    return fraction


def _load_unet(src: Path) -> Any:
    """The trained U-Net's HeuristicModule (eval mode, CPU), or a ValueError where the
    checkpoint holds another network."""
    from mlnav.models.lightning_module import HeuristicModule

    base = HeuristicModule.load_from_checkpoint(str(src), map_location="cpu").eval()
    hp = base.hparams
    if hp["model_name"] != "unet" or hp.get("refiner"):
        raise ValueError(
            f"{src}: a refiner is fitted on a U-Net without one (this checkpoint: "
            f"{hp['model_name']}{', already refined' if hp.get('refiner') else ''}); pass "
            "the best.ckpt of `python -m pipelines.train model=unet`"
        )
    return base


def _datamodule(cfg: dict[str, Any], hp: Any, src: Path) -> Any:
    """The network's own dataset (its hash checked), unaugmented, set up for fitting."""
    from mlnav.data.datamodule import AceMapDataModule
    from mlnav.heuristic_contract import InputNormalization

    dm = AceMapDataModule(
        cfg["dataset_dir"],
        batch_size=int(cfg["batch_size"]),
        num_workers=0,
        augment=False,
        normalization=InputNormalization.from_json(hp["normalization"]),
        val_subset=cfg.get("val_subset"),
    )
    if dm.dataset_hash != hp.get("dataset_hash"):
        raise ValueError(
            f"{src} was trained on dataset {hp.get('dataset_hash')}, {cfg['dataset_dir']} is "
            f"{dm.dataset_hash}: fit the refiner on the network's own dataset"
        )
    dm.setup("fit")
    return dm


def _band(base: Any, refiner: Any, crops: list, fraction: float) -> float:
    """``tau``: the ``fraction`` quantile of |z − center| over the interior poses of
    ``crops`` ((x, y) pairs), whose U-Net logits z are kept beside them (``crops`` becomes
    (x, y, z) triples)."""
    import numpy as np
    import torch
    from tqdm import tqdm

    center = refiner.center
    distances = []
    for i, (x, y) in enumerate(tqdm(crops, desc="refine: U-Net on training crops", unit="crop")):
        with torch.no_grad():
            z = base(x[None])
        distances.append((z - center).abs()[refiner.interior(z).expand_as(z)].numpy())
        crops[i] = (x, y, z)
    return float(np.quantile(np.concatenate(distances), fraction))


def _fit_poses(refiner: Any, crops: list, cap: int, seed: int) -> tuple[Any, Any, int]:
    """(features, labels, the number of unknown poses left out) of the poses ``refiner``
    selects on ``crops`` ((x, y, z) triples), at most ``cap`` per crop drawn with ``seed``.
    ACE fails an unknown pose whatever its heights (NaN features), and so does the refiner:
    the MLP is fitted on the others."""
    import numpy as np
    import torch

    rng = np.random.default_rng(seed)
    feats, labels = [], []
    with torch.no_grad():
        for x, y, z in crops:
            idx = refiner.selected(z)
            if len(idx) > cap:
                idx = idx[torch.from_numpy(np.sort(rng.choice(len(idx), cap, replace=False)))]
            feats.append(refiner.pose_features(x[None], idx))
            labels.append(y.reshape(-1)[idx])
    features, target = torch.cat(feats), torch.cat(labels).float()
    known = features[:, -1] < 0.5
    return features[known], target[known], int((~known).sum())


def _refined_module(base: Any, refiner: Any, refiner_args: dict[str, Any]) -> Any:
    """The HeuristicModule of the U-Net with ``refiner`` (eval mode): the U-Net's
    hyper-parameters with ``refiner``, its weights and the fitted refiner's."""
    from mlnav.models.lightning_module import HeuristicModule

    module = HeuristicModule(**{**dict(base.hparams), "refiner": refiner_args})
    module.model.unet.load_state_dict(base.model.state_dict(), strict=True)
    module.model.refiner.load_state_dict(refiner.state_dict(), strict=True)
    return module.eval()


def _final_figures(module: Any, dm: Any, val_loader: Any, out: Path) -> tuple[dict, float]:
    from mlnav.models.train import final_figures

    return final_figures(module, dm, val_loader, out)


def _save_checkpoint(module: Any, path: Path, src: Path) -> Path:
    """``module`` as a Lightning-style checkpoint at ``path`` (written whole or not at all)."""
    import lightning as L
    import torch

    from mlnav.io import write_atomic

    buffer = io.BytesIO()
    torch.save(
        {
            "state_dict": module.state_dict(),
            "hyper_parameters": dict(module.hparams),
            "pytorch-lightning_version": L.__version__,
            "refined_from": str(src.resolve()),
        },
        buffer,
    )
    return write_atomic(path, buffer.getvalue())


def fit_refiner_mlp(
    refiner: Any, features: Any, target: Any, epochs: int, batch: int, lr: float, seed: int
) -> dict[str, float]:
    """Fit ``refiner``'s MLP to (N, F) ``features`` and (N,) 0/1 ``target`` in place: its
    standardization buffers from the features, then Adam with a per-step cosine schedule on the
    BCE of the calibrated logit. Returns the final training accuracy at calibrated p > 0.5."""
    import torch
    from tqdm import tqdm

    if len(target) == 0:
        raise ValueError(
            "the refiner selected no pose on the training crops; raise fraction or train_crops"
        )
    if not bool(torch.isfinite(features).all()):
        raise ValueError(
            "the refiner's fit features hold NaN or inf: fit known poses only (pose_features "
            "gives an unknown pose NaN heights; drop the rows whose last column is 1)"
        )
    torch.manual_seed(seed)
    std = features.std(dim=0)
    refiner.feature_mean.copy_(features.mean(dim=0))
    refiner.feature_std.copy_(torch.where(std > 1e-6, std, torch.ones_like(std)))
    params = list(refiner.mlp.parameters())
    opt = torch.optim.Adam(params, lr=lr)
    steps = max(epochs * math.ceil(len(target) / batch), 1)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    loss_fn = torch.nn.BCEWithLogitsLoss()
    gen = torch.Generator().manual_seed(seed)
    refiner.train()
    bar = tqdm(total=steps, desc="refine: MLP", unit="step")
    for _ in range(epochs):
        for idx in torch.randperm(len(target), generator=gen).split(batch):
            opt.zero_grad()
            loss = loss_fn(refiner.decide(features[idx]) - refiner.center, target[idx])
            loss.backward()
            opt.step()
            sched.step()
            bar.update()
            bar.set_postfix(loss=f"{float(loss.detach()):.4f}", refresh=False)
    bar.close()
    refiner.eval()
    with torch.no_grad():
        right = sum(
            int(((refiner.decide(features[i]) > refiner.center) == (target[i] > 0.5)).sum())
            for i in torch.arange(len(target)).split(65536)
        )
    return {"accuracy": right / len(target)}
