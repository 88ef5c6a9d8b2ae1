"""LightningModule of the learned ACE heuristic: loss, metrics, optimizer around any
architecture of :mod:`mlnav.models.factory`.

The network outputs 8 logits per cell, one per heading channel: logit of P(ACE fails).
Loss and metrics use only the cells of the footprint mask (see
:mod:`mlnav.data.datamodule`).

Decisions behind the threshold metrics. Class-weighted BCE (fail weight w) makes the raw
sigmoid estimate w·p / (w·p + 1 − p) rather than p, so the calibrated probability is
sigmoid(logit − ln w) (what the planner's ``predict_proba`` returns). Each metric is read at
its own Bayes decision of that one calibrated probability:

- pixel accuracy (the paper's metric; ``val_acc_pixel``, ``train_acc``): fail iff
  calibrated p > 0.5, i.e. logit > ln w: the rule with the fewest wrong cells;
- balanced accuracy, recall, specificity, F1 of the fail class: fail iff logit > 0, i.e.
  calibrated p > the fail prior 1/(1+w): the rule with the best mean of the two recalls;
- AUROC: threshold-free.

Auxiliary margin regression (``margin_weight`` > 0, U-Net). ACE thresholds continuous bounds
at hard limits; most of a trained net's wrong cells lie within a few percent of a limit
(``benchmarks/bench_heuristic_errors.py``), where a binary label says only which side a cell
is on. A second 1 × 1 head on the U-Net's last feature regresses each label's decision margin
(:mod:`mlnav.ace.margin`, scaled by ``margin_scale`` and clipped to ±1), so the shared
features must also encode how far each cell is from its limit. The head is for training only:
it is not part of the network (``self.model``), the export, or the planner's inference.
"""

from __future__ import annotations

import math
from typing import Any

import lightning as L
import torch
import torch.nn.functional as F
from torch import nn
from torchmetrics import Metric

from mlnav.heuristic_contract import decision_logit
from mlnav.models.factory import build_model


def masked_loss(
    logits: torch.Tensor,
    target: torch.Tensor,
    mask: torch.Tensor,
    kind: str = "bce",
    pos_weight: float = 1.0,
    gamma: float = 2.0,
) -> torch.Tensor:
    """Mean loss over the masked cells. ``kind``: "bce" (class-weighted: the fail class
    weighs ``pos_weight``) or "focal" (Lin et al. 2017, focusing parameter ``gamma``).

    The mask enters as a 0/1 weight of every cell's loss, not as an index: selecting the
    masked cells copies them and scatters the gradient back, 3.5x the time of the weighted
    sum on a paper-scale batch (16 × 8 × 320², 0.75 s against 0.21 s per step on 2 cores).
    A batch without a masked cell has loss 0.
    """
    w = mask.to(logits.dtype)
    n = w.sum().clamp_min(1.0)
    if kind == "bce":
        weight = torch.tensor(pos_weight, dtype=logits.dtype, device=logits.device)
        total = F.binary_cross_entropy_with_logits(
            logits, target, weight=w, pos_weight=weight, reduction="sum"
        )
        return total / n
    if kind == "focal":
        bce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
        p_true = torch.exp(-bce)
        return ((1 - p_true) ** gamma * bce * w).sum() / n
    raise ValueError(f"unknown loss {kind!r}; valid: 'bce', 'focal'")


def masked_margin_loss(
    pred: torch.Tensor, margin: torch.Tensor, mask: torch.Tensor, scale: float
) -> torch.Tensor:
    """Mean squared error of ``pred`` against ``clip(margin / scale, -1, 1)`` over the masked
    cells whose margin is defined (finite). Beyond ``scale`` a label is far from its limit,
    and the target saturates there: the regression spends its capacity near the boundary.
    Weights, not an index (see :func:`masked_loss`); no defined cell gives 0."""
    defined = mask & torch.isfinite(margin)
    w = defined.to(pred.dtype)
    target = torch.nan_to_num(margin / scale, nan=0.0).clamp(-1.0, 1.0)
    return (w * (pred - target) ** 2).sum() / w.sum().clamp_min(1.0)


# Networks whose last feature a second head can read (logits_and_features / cell_outputs).
MARGIN_MODELS = ("unet",)


def check_margin_config(model_name: str, weight: Any, scale: Any) -> tuple[float, float]:
    """(weight, scale) of the auxiliary margin regression as floats, or ValueError naming
    the fix: weight >= 0 (0 = off), scale > 0, and a weight > 0 only for ``MARGIN_MODELS``."""
    try:
        w, s = float(weight), float(scale)
    except (TypeError, ValueError):
        w = s = math.nan
    if not (w >= 0 and s > 0):
        raise ValueError(
            f"train.margin_weight={weight!r} must be a number >= 0 (0 = off) and "
            f"train.margin_scale={scale!r} a number > 0 (e.g. 0.25: a quarter of a limit)"
        )
    if w > 0 and model_name not in MARGIN_MODELS:
        raise ValueError(
            f"train.margin_weight={weight} needs a network whose last feature a second head "
            f"can read ({', '.join(MARGIN_MODELS)}), not {model_name}; or train.margin_weight=0"
        )
    return w, s


class BinnedAUROC(Metric):
    """AUROC from score histograms of the two classes (``bins`` equal bins on [0, 1]).

    Constant memory over millions of pixels and deterministic on CPU (``torch.bincount``);
    torchmetrics' binned AUROC falls back to a Python loop over thresholds in deterministic
    mode, ~1 s per validation batch here. Ties inside a bin count half, as in the exact AUROC.
    """

    full_state_update = False

    def __init__(self, bins: int = 1000):
        super().__init__()
        self.bins = bins
        self.add_state("pos", default=torch.zeros(bins, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("neg", default=torch.zeros(bins, dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, probs: torch.Tensor, target: torch.Tensor) -> None:
        idx = (probs.detach().flatten().clamp(0, 1) * (self.bins - 1)).round().long()
        t = target.flatten().bool()
        # One pass: bins [0, bins) count the negatives, [bins, 2 bins) the positives.
        both = torch.bincount(idx + self.bins * t.long(), minlength=2 * self.bins).double()
        self.neg += both[: self.bins]
        self.pos += both[self.bins :]

    def compute(self) -> torch.Tensor:
        n_pos, n_neg = self.pos.sum(), self.neg.sum()
        if n_pos == 0 or n_neg == 0:
            return torch.tensor(float("nan"))
        neg_below = torch.cumsum(self.neg, 0) - self.neg  # negatives in lower bins
        wins = (self.pos * (neg_below + 0.5 * self.neg)).sum()
        return (wins / (n_pos * n_neg)).float()


class BinaryCounts(Metric):
    """Confusion counts of the decision ``logit > threshold``; ``compute`` gives accuracy,
    recall (fail class found), specificity (pass class kept) and F1 of the fail class.

    Four sums per batch: torchmetrics' classification metrics check their arguments with
    ``torch.unique`` over every cell, which cost 5x the network's forward pass per
    validation batch at paper scale.
    """

    full_state_update = False

    def __init__(self, threshold: float = 0.0):
        super().__init__()
        self.threshold = float(threshold)
        for name in ("tp", "fp", "tn", "fn"):
            self.add_state(name, default=torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")

    def update(
        self, logits: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None
    ) -> None:
        """Count the cells of ``logits`` / ``target`` (same shape), only where ``mask`` (same
        shape, bool) is true if given: elementwise, without copying the masked cells out."""
        pred = logits.detach() > self.threshold
        t = target.detach().bool()
        if mask is not None:
            pred, t = pred & mask, t & mask
            n = mask.sum()
        else:
            n = t.numel()
        tp, n_pred, n_true = (pred & t).sum(), pred.sum(), t.sum()
        self.tp += tp
        self.fp += n_pred - tp
        self.fn += n_true - tp
        self.tn += n - n_pred - n_true + tp

    def compute(self) -> dict[str, torch.Tensor]:
        tp, fp, tn, fn = (v.double() for v in (self.tp, self.fp, self.tn, self.fn))

        def ratio(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
            return (a / b if b > 0 else torch.tensor(float("nan"), dtype=torch.float64)).float()

        return {
            "acc": ratio(tp + tn, tp + fp + tn + fn),
            "recall": ratio(tp, tp + fn),
            "specificity": ratio(tn, tn + fp),
            "f1_fail": ratio(2 * tp, 2 * tp + fp + fn),
        }


class WholeCropBatchNorm(L.Callback):
    """Before each validation: BatchNorm statistics re-estimated on whole training crops.

    Training on windows (``data.train_crop``) leaves running statistics of windows, which
    see less of the crop's unknown periphery than the whole crop the planner feeds; the
    shifted normalization moved the logits of every cell (on 100 paper-scale validation
    crops after 2 epochs, balanced accuracy 79.6 % before, 87.2 % after). The statistics are
    a plain average over ``loader`` (``torch.optim.swa_utils.update_bn``);
    validation, checkpoints and the ONNX export all carry them, and training goes on with
    batch statistics as before.
    """

    def __init__(self, loader: Any):
        super().__init__()
        self.loader = loader

    def on_validation_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        # Epoch start, not validation start: a weight average (train.ema_decay) swaps its
        # weights in at this hook, and this callback, listed after it, then sees them.
        if trainer.sanity_checking:
            return
        # Lightning validates in inference mode; BatchNorm buffers must stay normal tensors.
        with torch.inference_mode(False), torch.no_grad():
            recalibrate_batchnorm(pl_module, self.loader)


def recalibrate_batchnorm(module: torch.nn.Module, loader: Any) -> int:
    """Reset every BatchNorm's running statistics to their plain average over the batches
    of ``loader`` (first element of each batch is the input; ``update_bn`` of torch's SWA
    utilities); returns the layers reset."""
    from torch.optim.swa_utils import update_bn

    norms = [m for m in module.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]
    if norms:
        update_bn(loader, module, device=next(module.parameters()).device)
    return len(norms)


class HeuristicModule(L.LightningModule):
    """Trains ``model_name`` on (x, y, mask) batches; all arguments are saved as
    hyper-parameters, so a checkpoint alone rebuilds the model and its metadata
    (normalization, resolution, crop size, dataset hash) for the ONNX export."""

    def __init__(
        self,
        model_name: str,
        model_kwargs: dict[str, Any] | None = None,
        lr: float = 1e-3,
        weight_decay: float = 1e-4,
        loss: str = "bce",
        pos_weight: float = 1.0,
        max_epochs: int = 20,
        normalization: str = "{}",
        resolution: float = 0.05,
        crop_size: int = 320,
        dataset_hash: str = "",
        code_version: str = "unknown",
        margin_weight: float = 0.0,
        margin_scale: float = 0.25,
        lr_schedule: str = "epoch",
        lr_scales: dict[str, float] | None = None,
        defer_tau: float = 0.0,
    ):
        super().__init__()
        check_lr_schedule(lr_schedule)
        check_defer_tau(defer_tau)
        self.save_hyperparameters()
        kwargs = dict(model_kwargs or {})
        if model_name == "unet":
            # A checkpoint without the key holds a U-Net without morphological features;
            # training always stores it (conf/model/unet.yaml has it).
            kwargs.setdefault("morph_kernels", ())
        self.model = build_model(model_name, **kwargs)
        self.margin_head: nn.Conv2d | None = None
        self.margin_weight, self.margin_scale = check_margin_config(
            model_name, margin_weight, margin_scale
        )
        check_lr_scales(self.model, lr_scales)
        if self.margin_weight > 0:
            head = self.model.head
            self.margin_head = nn.Conv2d(head.in_channels, head.out_channels, kernel_size=1)
            # Zero: the new loss starts with no gradient into the trained features (warm start)
            nn.init.zeros_(self.margin_head.weight)
            nn.init.zeros_(self.margin_head.bias)
        self.train_counts = BinaryCounts(self.decision_logit)  # calibrated p > 0.5
        self.val_calibrated = BinaryCounts(self.decision_logit)
        self.val_balanced = BinaryCounts(0.0)  # calibrated p > the fail prior
        self.val_auroc = BinnedAUROC()

    @property
    def decision_logit(self) -> float:
        """Logit above which calibrated P(fail) > 0.5: ln of the fail-class weight
        (:func:`mlnav.heuristic_contract.decision_logit`, as the planner reads it)."""
        return decision_logit(self.hparams.pos_weight)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.model(x)

    def _loss(self, batch: tuple[torch.Tensor, ...]) -> tuple[torch.Tensor, torch.Tensor]:
        """(label loss, float32 logits) of an (x, y, mask, ...) batch."""
        loss, logits, _ = self._losses(batch)
        return loss, logits

    def _losses(
        self, batch: tuple[torch.Tensor, ...]
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """(label loss, float32 logits, margin loss or None). The margin loss needs the margin
        head and a batch that carries margins (x, y, mask, margin); both heads read one
        forward pass of the network's features."""
        x, y, mask = batch[:3]
        size = x.shape[-2:]
        margin_loss = None
        if self.margin_head is not None and len(batch) > 3:
            logits, feats = self.model.logits_and_features(x)
            pred = self.model.cell_outputs(feats, self.margin_head, size).float()
            margin_loss = masked_margin_loss(pred, batch[3], mask, self.margin_scale)
        else:
            logits = self(x)
        # float32 logits for the loss and the metrics, also under bf16 autocast
        # (train.precision=bf16-mixed), where the network's output is bfloat16
        logits = logits.float()
        if self.hparams.get("defer_tau", 0.0) > 0:
            mask = mask & self.outside_defer_band(logits)
        loss = masked_loss(logits, y, mask, self.hparams.loss, self.hparams.pos_weight)
        return loss, logits, margin_loss

    def outside_defer_band(self, logits: torch.Tensor) -> torch.Tensor:
        """Bool, the poses whose logit lies ``defer_tau`` or more from the decision logit:
        the ones the loss reads when training a U-Net for a pose refiner (train.defer_tau).
        The band is read from the detached logits: no gradient moves a pose across its edge
        for the loss's sake."""
        return (logits.detach() - self.decision_logit).abs() >= self.hparams.defer_tau

    def training_step(self, batch, batch_idx: int) -> torch.Tensor:
        y, mask = batch[1], batch[2]
        if self.margin_head is not None and len(batch) < 4:
            raise ValueError(
                "train.margin_weight > 0 needs training batches with decision margins: "
                "build the AceMapDataModule with margin_targets=True"
            )
        loss, logits, margin_loss = self._losses(batch)
        if margin_loss is not None:
            log = {"on_step": True, "on_epoch": True, "batch_size": len(y)}
            self.log("train_margin_loss", margin_loss, **log)
            self.log("train_label_loss", loss, **log)
            loss = loss + self.margin_weight * margin_loss
        self.train_counts.update(logits, y, mask)
        self.log("train_loss", loss, on_step=True, on_epoch=True, prog_bar=True, batch_size=len(y))
        return loss

    def on_train_epoch_end(self) -> None:
        self.log("train_acc", self.train_counts.compute()["acc"], prog_bar=True)
        self.train_counts.reset()

    def validation_step(self, batch, batch_idx: int) -> None:
        loss, logits = self._loss(batch)
        _, y, mask = batch
        self.val_calibrated.update(logits, y, mask)
        self.val_balanced.update(logits, y, mask)
        self.val_auroc.update(torch.sigmoid(logits[mask]), y[mask])
        self.log("val_loss", loss, on_epoch=True, prog_bar=True, batch_size=len(y))

    def on_validation_epoch_end(self) -> None:
        m = self.val_balanced.compute()
        self.log_dict({f"val_{k}": m[k] for k in ("recall", "specificity", "f1_fail")})
        # Balanced accuracy: mean of the two classes' recalls, blind to class frequency.
        self.log("val_balanced_acc", (m["recall"] + m["specificity"]) / 2, prog_bar=True)
        self.log("val_acc_pixel", self.val_calibrated.compute()["acc"], prog_bar=True)
        self.log("val_auroc", self.val_auroc.compute())
        for metric in (self.val_balanced, self.val_calibrated, self.val_auroc):
            metric.reset()

    def configure_optimizers(self):
        lr = self.hparams.lr
        scales = self.hparams.get("lr_scales") or {}
        groups: dict[float, list[nn.Parameter]] = {}
        for name, p in self.named_parameters():
            part = name.removeprefix("model.").split(".", 1)[0]
            groups.setdefault(float(scales.get(part, 1.0)), []).append(p)
        opt = torch.optim.AdamW(
            [{"params": ps, "lr": lr * s} for s, ps in sorted(groups.items())],
            lr=lr,
            weight_decay=self.hparams.weight_decay,
        )
        if self.hparams.lr_schedule == "step":
            # cosine over the run's optimiser steps, to 0 at its last one
            steps = max(int(self.trainer.estimated_stepping_batches), 1)
            sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=steps)
            return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(
            opt, T_max=max(self.hparams.max_epochs, 1)
        )
        return {"optimizer": opt, "lr_scheduler": sched}


LR_SCHEDULES = ("epoch", "step")


def check_defer_tau(value: Any) -> float:
    """``train.defer_tau`` as a float ≥ 0, or a ValueError naming the fix."""
    try:
        tau = float(value)
    except (TypeError, ValueError):
        tau = float("nan")
    if not tau >= 0 or math.isinf(tau):
        raise ValueError(
            f"train.defer_tau={value!r} must be a finite number ≥ 0: the half-width in logits of "
            "the band a pose refiner decides (0 = off; pipelines.refine prints its refine_tau)"
        )
    return tau


def check_lr_scales(model: nn.Module, scales: dict[str, float] | None) -> None:
    """``train.lr_scales``: positive multipliers keyed by the network's top-level module
    names, or a ValueError that lists them."""
    names = [n for n, m in model.named_children() if next(m.parameters(), None) is not None]
    for key, value in (scales or {}).items():
        if key not in names:
            raise ValueError(
                f"train.lr_scales has {key!r}, not a part of this network with parameters; "
                f"valid: {', '.join(names)}"
            )
        if not float(value) > 0:
            raise ValueError(f"train.lr_scales.{key}={value}: a multiplier must be > 0")


def check_lr_schedule(name: Any) -> str:
    """``train.lr_schedule`` as one of ``LR_SCHEDULES``, or a ValueError that lists them."""
    if name not in LR_SCHEDULES:
        raise ValueError(
            f"train.lr_schedule={name!r} is not a schedule; valid: "
            + ", ".join(repr(n) for n in LR_SCHEDULES)
        )
    return name
