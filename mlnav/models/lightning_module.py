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

import time
from typing import Any

import lightning as L
import torch
import torch.nn.functional as F
from torchmetrics import Metric

from mlnav.heuristic_contract import decision_logit
from mlnav.models.factory import build_network


def masked_loss(
    logits: torch.Tensor, target: torch.Tensor, mask: torch.Tensor, pos_weight: float = 1.0
) -> torch.Tensor:
    """Mean class-weighted BCE over the masked cells: the fail class weighs ``pos_weight``.

    BCE rather than focal loss: the labels are exact (ACE is deterministic), so there is no
    label noise for focal loss to discount, and the planner ranks paths by the predicted
    probability (C_proxy), which focal loss miscalibrates. The mask enters as a 0/1 weight of
    every cell's loss, not as an index: selecting the masked cells would copy them and scatter
    the gradient back, several times the time of the weighted sum. A batch without a masked
    cell has loss 0.
    """
    w = mask.to(logits.dtype)
    n = w.sum().clamp_min(1.0)
    weight = torch.tensor(pos_weight, dtype=logits.dtype, device=logits.device)
    total = F.binary_cross_entropy_with_logits(
        logits, target, weight=w, pos_weight=weight, reduction="sum"
    )
    return total / n


class BinnedAUROC(Metric):
    """AUROC from score histograms of the two classes (``bins`` equal bins on [0, 1]).

    Constant memory over millions of pixels and deterministic on CPU (``torch.bincount``);
    torchmetrics' binned AUROC falls back to a Python loop over thresholds in deterministic
    mode, which dominates a validation batch. Ties inside a bin count half, as in the exact
    AUROC.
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
    ``torch.unique`` over every cell, which costs more than the network's forward pass.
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
    see less of the crop's unknown periphery than the whole crop the planner feeds, and the
    shifted normalization moves the logits of every cell. The statistics are a plain average
    over ``loader`` (``torch.optim.swa_utils.update_bn``); validation, checkpoints and the
    ONNX export all carry them, and training goes on with batch statistics.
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


class TrainClock(L.Callback):
    """Training seconds over every sitting of a run: the checkpoints carry the time trained
    before them, so a run resumed from ``last.ckpt`` reports its whole training time (work
    lost to a kill after the last checkpoint is not counted; the resumed sitting redoes it)."""

    def __init__(self) -> None:
        super().__init__()
        self.before = 0.0  # seconds trained in earlier sittings (from the checkpoint)
        self.start = time.perf_counter()

    @property
    def seconds(self) -> float:
        return self.before + time.perf_counter() - self.start

    def state_dict(self) -> dict[str, float]:
        return {"seconds": self.seconds}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        # Restored at the start of a resumed fit: this sitting's time counts from here.
        self.before = float(state_dict["seconds"])
        self.start = time.perf_counter()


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
    (normalization, resolution, crop size, dataset hash) for the ONNX export. ``refiner``:
    a :class:`~mlnav.models.components.pose_refiner.PoseRefiner`'s arguments, set by
    ``pipelines.refine`` (the network is then a
    :class:`~mlnav.models.components.refined_unet.RefinedUNet`); training leaves it None."""

    def __init__(
        self,
        model_name: str,
        model_kwargs: dict[str, Any] | None = None,
        lr: float = 1e-3,
        weight_decay: float = 1e-4,
        pos_weight: float = 1.0,
        max_epochs: int = 20,
        normalization: str = "{}",
        resolution: float = 0.05,
        crop_size: int = 320,
        dataset_hash: str = "",
        code_version: str = "unknown",
        refiner: dict[str, Any] | None = None,
        ace_version: int = 0,
    ):
        super().__init__()
        self.save_hyperparameters()
        self.model = build_network(model_name, model_kwargs, refiner)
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
        """(label loss, float32 logits) of an (x, y, mask) batch."""
        x, y, mask = batch
        # float32 logits for the loss and the metrics, also under bf16 autocast
        # (train.precision=bf16-mixed), where the network's output is bfloat16
        logits = self(x).float()
        return masked_loss(logits, y, mask, self.hparams.pos_weight), logits

    def training_step(self, batch, batch_idx: int) -> torch.Tensor:
        _, y, mask = batch
        loss, logits = self._loss(batch)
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
        """AdamW with a cosine decay of the learning rate stepped at each epoch's end, to 0
        after ``max_epochs`` (a 1-epoch run stays at ``lr`` throughout)."""
        opt = torch.optim.AdamW(
            self.parameters(), lr=self.hparams.lr, weight_decay=self.hparams.weight_decay
        )
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(
            opt, T_max=max(self.hparams.max_epochs, 1)
        )
        return {"optimizer": opt, "lr_scheduler": sched}
