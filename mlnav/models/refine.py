"""Fit a :class:`~mlnav.models.components.pose_refiner.PoseRefiner` on a trained U-Net
(``python -m pipelines.refine``).

1. ``tau``: the band of U-Net logits around its decision that holds ``fraction`` of the
   interior poses of ``train_crops`` training crops spread over the split (a quantile of
   |z − center|).
2. Poses: every pose the refiner selects on those crops (at most ``max_poses_per_crop`` per
   crop, drawn with ``seed``), its features read by the refiner's own ``pose_features``, so
   fitting and deployment read the same values, and its ACE label. An unknown pose (a
   window holding a cell ACE cannot bound) fails ACE whatever its heights, and the refiner
   gives it the fail logit; the MLP is fitted on the others.
3. The MLP: standardized features, Adam with a per-step cosine schedule, BCE on the
   calibrated logit (the refiner adds the U-Net's decision logit back).
4. The refined network, the U-Net's weights and the MLP, is written as a checkpoint of the
   same form as ``pipelines.train``'s (``best.ckpt``: ``model.kwargs.refine`` holds the
   refiner), so ``pipelines.export`` and ``pipelines.compare`` read it unchanged; its
   ``metrics.json`` has the same keys as a training run's, on the whole validation split.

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
    import lightning as L
    import numpy as np
    import torch
    from tqdm import tqdm

    from mlnav.data.datamodule import AceMapDataModule, spread_indices
    from mlnav.heuristic_contract import InputNormalization
    from mlnav.io import write_atomic, write_json_atomic
    from mlnav.models.components.pose_refiner import (
        PoseRefiner,
        check_max_poses,
        refiner_geometry,
    )
    from mlnav.models.lightning_module import HeuristicModule
    from mlnav.models.train import final_figures

    cfg = as_dict(cfg, "refine")
    src, out = Path(str(cfg["checkpoint"])), Path(str(cfg["out_dir"]))
    if not src.is_file():
        raise FileNotFoundError(
            f"no checkpoint at {src}; train a U-Net with `python -m pipelines.train model=unet` "
            "and pass checkpoint=<out_dir>/best.ckpt"
        )
    fraction = float(cfg["fraction"])
    if not 0 < fraction < 1:
        raise ValueError(f"fraction must lie in (0, 1), got {fraction}")
    max_poses = check_max_poses(cfg.get("max_poses"))  # before any work
    torch.set_num_threads(int(cfg["threads"]))
    base = HeuristicModule.load_from_checkpoint(str(src), map_location="cpu").eval()
    hp = dict(base.hparams)
    kwargs = dict(hp.get("model_kwargs") or {})
    if hp["model_name"] != "unet" or kwargs.get("refine"):
        raise ValueError(
            f"{src}: a refiner is fitted on a U-Net without one (this checkpoint: "
            f"{hp['model_name']}{', already refined' if kwargs.get('refine') else ''}); pass "
            "the best.ckpt of `python -m pipelines.train model=unet`"
        )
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
    dm.setup("fit", progress=False)
    t0 = time.perf_counter()
    center = base.decision_logit
    geometry = refiner_geometry(dm.ace)
    picks = spread_indices(len(dm.train_set), int(cfg["train_crops"]))
    refiner_args = {
        **geometry,
        "center": center,
        "hidden": int(cfg["hidden"]),
        "layers": int(cfg["layers"]),
        "height_scale": float(dm.normalization.height_scale),
        "max_poses": max_poses,
    }
    torch.manual_seed(int(cfg["seed"]))  # the MLP's initial weights: a seed repeats a fit
    refiner = PoseRefiner(**refiner_args, tau=1.0)  # its band is set below, from the crops

    def logits(x: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return base(x[None])

    # 1. The band: a quantile of |z − center| over the interior poses of the training crops.
    distances, crops = [], []
    for i in tqdm(picks, desc="refine: U-Net on training crops", unit="crop"):
        x, y = dm.train_set[i][:2]
        z = logits(x)
        distances.append((z - center).abs()[refiner.interior(z).expand_as(z)].numpy())
        crops.append((x, y, z))
    refiner.tau = tau = float(np.quantile(np.concatenate(distances), fraction))

    # 2. The poses it selects, with their features and labels.
    rng = np.random.default_rng(int(cfg["seed"]))
    cap = int(cfg["max_poses_per_crop"])
    feats, labels = [], []
    with torch.no_grad():
        for x, y, z in crops:
            idx = refiner.selected(z)
            if len(idx) > cap:
                idx = idx[torch.from_numpy(np.sort(rng.choice(len(idx), cap, replace=False)))]
            feats.append(refiner.pose_features(x[None], idx))
            labels.append(y.reshape(-1)[idx])
    features, target = torch.cat(feats), torch.cat(labels).float()
    del crops
    # ACE fails an unknown pose whatever its heights (NaN features), and so does the refiner:
    # the MLP is fitted on the others
    known = features[:, -1] < 0.5
    n_unknown = int((~known).sum())
    features, target = features[known], target[known]

    # 3. The MLP.
    fit = fit_refiner_mlp(
        refiner,
        features,
        target,
        int(cfg["epochs"]),
        int(cfg["fit_batch"]),
        float(cfg["lr"]),
        int(cfg["seed"]),
    )

    # 4. The refined network and its figures on the whole validation split.
    module = HeuristicModule(
        **{**hp, "model_kwargs": {**kwargs, "refine": {**refiner_args, "tau": tau}}}
    )
    state = dict(base.state_dict())
    state.update({f"model.refiner.{k}": v for k, v in refiner.state_dict().items()})
    module.load_state_dict(state, strict=True)
    module.eval()
    val_loader = dm.val_dataloader()  # the whole split, or val_subset pairs spread over it
    val, train_acc = final_figures(module, dm, val_loader, out)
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
    ckpt = write_atomic(out / "best.ckpt", buffer.getvalue())
    n_poses = int(len(target))
    metrics = {
        "model": "unet",
        "model_kwargs": module.hparams.model_kwargs,
        "params": sum(p.numel() for p in module.model.parameters()),
        "train_acc": train_acc,
        **val,
        "refine_tau": tau,
        "refine_fraction": fraction,
        "refine_fit_poses": n_poses,
        "refine_unknown_poses": n_unknown,  # selected, decided by ACE's rule, not fitted
        "refine_fit_fail_share": float(target.mean()),
        "refine_fit_acc": fit["accuracy"],
        "val_pairs": len(val_loader.dataset),
        "refined_from": str(src.resolve()),
        "train_seconds": time.perf_counter() - t0,  # the fit's, with its validation
        "epochs": int(cfg["epochs"]),  # of the MLP's fit
        "device": "cpu",
        "threads": torch.get_num_threads(),
        "best_checkpoint": str(ckpt.resolve()),
        "pos_weight": float(hp["pos_weight"]),
        "dataset_hash": dm.dataset_hash,
        "n_train": len(dm.train_set),
        "n_val": len(dm.val_set),
        "cpu_count": os.cpu_count(),
    }
    write_json_atomic(out / "metrics.json", metrics)
    return metrics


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
