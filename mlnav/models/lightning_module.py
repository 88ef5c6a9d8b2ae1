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
"""

from __future__ import annotations

import math
from typing import Any

import lightning as L
import torch
import torch.nn.functional as F
from torchmetrics import Metric, MetricCollection
from torchmetrics.classification import (
    BinaryAccuracy,
    BinaryF1Score,
    BinaryRecall,
    BinarySpecificity,
)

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
    weighs ``pos_weight``) or "focal" (Lin et al. 2017, focusing parameter ``gamma``)."""
    logits, target = logits[mask], target[mask]
    if kind == "bce":
        weight = torch.tensor(pos_weight, dtype=logits.dtype, device=logits.device)
        return F.binary_cross_entropy_with_logits(logits, target, pos_weight=weight)
    if kind == "focal":
        bce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
        p_true = torch.exp(-bce)
        return ((1 - p_true) ** gamma * bce).mean()
    raise ValueError(f"unknown loss {kind!r}; valid: 'bce', 'focal'")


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
        self.pos += torch.bincount(idx[t], minlength=self.bins).double()
        self.neg += torch.bincount(idx[~t], minlength=self.bins).double()

    def compute(self) -> torch.Tensor:
        n_pos, n_neg = self.pos.sum(), self.neg.sum()
        if n_pos == 0 or n_neg == 0:
            return torch.tensor(float("nan"))
        neg_below = torch.cumsum(self.neg, 0) - self.neg  # negatives in lower bins
        wins = (self.pos * (neg_below + 0.5 * self.neg)).sum()
        return (wins / (n_pos * n_neg)).float()


def _metrics() -> MetricCollection:
    return MetricCollection(
        {
            "recall": BinaryRecall(),  # fail class found (true positive rate)
            "specificity": BinarySpecificity(),  # pass class kept (true negative rate)
            "f1_fail": BinaryF1Score(),
            "auroc": BinnedAUROC(),
        }
    )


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
    ):
        super().__init__()
        self.save_hyperparameters()
        self.model = build_model(model_name, **(model_kwargs or {}))
        self.train_acc = BinaryAccuracy()
        self.val_acc_pixel = BinaryAccuracy()
        self.val_metrics = _metrics()

    @property
    def decision_logit(self) -> float:
        """Logit above which calibrated P(fail) > 0.5: ln of the fail-class weight."""
        return math.log(max(float(self.hparams.pos_weight), 1e-12))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.model(x)

    def _loss(self, batch: tuple[torch.Tensor, ...]) -> tuple[torch.Tensor, torch.Tensor]:
        x, y, mask = batch
        logits = self(x)
        loss = masked_loss(logits, y, mask, self.hparams.loss, self.hparams.pos_weight)
        return loss, logits

    def training_step(self, batch, batch_idx: int) -> torch.Tensor:
        loss, logits = self._loss(batch)
        _, y, mask = batch
        self.train_acc.update((logits[mask].detach() > self.decision_logit).int(), y[mask].int())
        self.log("train_loss", loss, on_step=True, on_epoch=True, prog_bar=True, batch_size=len(y))
        return loss

    def on_train_epoch_end(self) -> None:
        self.log("train_acc", self.train_acc.compute(), prog_bar=True)
        self.train_acc.reset()

    def validation_step(self, batch, batch_idx: int) -> None:
        loss, logits = self._loss(batch)
        _, y, mask = batch
        self.val_metrics.update(torch.sigmoid(logits[mask]), y[mask].int())
        self.val_acc_pixel.update((logits[mask] > self.decision_logit).int(), y[mask].int())
        self.log("val_loss", loss, on_epoch=True, prog_bar=True, batch_size=len(y))

    def on_validation_epoch_end(self) -> None:
        m = self.val_metrics.compute()
        self.val_metrics.reset()
        self.log_dict({f"val_{k}": v for k, v in m.items()})
        # Balanced accuracy: mean of the two classes' recalls, blind to class frequency.
        self.log("val_balanced_acc", (m["recall"] + m["specificity"]) / 2, prog_bar=True)
        self.log("val_acc_pixel", self.val_acc_pixel.compute(), prog_bar=True)
        self.val_acc_pixel.reset()

    def configure_optimizers(self):
        opt = torch.optim.AdamW(
            self.parameters(), lr=self.hparams.lr, weight_decay=self.hparams.weight_decay
        )
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(
            opt, T_max=max(self.hparams.max_epochs, 1)
        )
        return {"optimizer": opt, "lr_scheduler": sched}
