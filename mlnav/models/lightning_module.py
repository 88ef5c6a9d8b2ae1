"""LightningModule of the learned ACE heuristic: loss, metrics, optimizer around any
architecture of :mod:`mlnav.models.factory`.

The network outputs 8 logits per cell, one per heading channel: logit of P(ACE fails).
Loss and metrics use only the cells of the footprint mask (see
:mod:`mlnav.data.datamodule`).
"""

from __future__ import annotations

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
            "acc": BinaryAccuracy(),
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
        self.val_metrics = _metrics()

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
        self.train_acc.update(logits[mask].detach(), y[mask].int())
        self.log("train_loss", loss, on_step=True, on_epoch=True, prog_bar=True, batch_size=len(y))
        return loss

    def on_train_epoch_end(self) -> None:
        self.log("train_acc", self.train_acc.compute(), prog_bar=True)
        self.train_acc.reset()

    def validation_step(self, batch, batch_idx: int) -> None:
        loss, logits = self._loss(batch)
        _, y, mask = batch
        self.val_metrics.update(torch.sigmoid(logits[mask]), y[mask].int())
        self.log("val_loss", loss, on_epoch=True, prog_bar=True, batch_size=len(y))

    def on_validation_epoch_end(self) -> None:
        m = self.val_metrics.compute()
        self.val_metrics.reset()
        self.log_dict({f"val_{k}": v for k, v in m.items()})
        # Balanced accuracy: mean of the two classes' recalls, blind to class frequency.
        self.log("val_balanced_acc", (m["recall"] + m["specificity"]) / 2, prog_bar=True)
        self.log("val_acc_pixel", m["acc"], prog_bar=True)

    def configure_optimizers(self):
        opt = torch.optim.AdamW(
            self.parameters(), lr=self.hparams.lr, weight_decay=self.hparams.weight_decay
        )
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(
            opt, T_max=max(self.hparams.max_epochs, 1)
        )
        return {"optimizer": opt, "lr_scheduler": sched}
