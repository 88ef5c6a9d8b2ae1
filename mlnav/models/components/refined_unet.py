"""A trained U-Net followed by a pose refiner: one network for the checkpoint, the ONNX export
and the planner.

:class:`RefinedUNet` runs the U-Net, then hands its logits and input to a
:class:`~mlnav.models.components.pose_refiner.PoseRefiner`, which decides the poses whose logit
lies near the decision and keeps every other logit. Where the U-Net's morph features include
the refiner's wheel window, the refiner reads the U-Net's max and unknown flag of that window
instead of computing them again. ``pipelines.refine`` fits the refiner on a trained U-Net and
writes the pair as a checkpoint (hyper-parameter ``refiner``: the refiner's arguments).
"""

from __future__ import annotations

import torch
import torch.nn as nn

from mlnav.models.components.pose_refiner import PoseRefiner, SharedMorph
from mlnav.models.components.unet import UNet


class RefinedUNet(nn.Module):
    """(B, 3, H, W) → (B, 8, H, W) logits: the U-Net's, with the refiner's on the poses it
    decides."""

    def __init__(self, unet: UNet, refiner: PoseRefiner) -> None:
        super().__init__()
        self.unet = unet
        self.refiner = refiner
        # first channel of the wheel window's (max, min, unknown) in the U-Net's morph
        # output, or None where the U-Net has no filter of that window
        self._wheel_channel = unet.morph.first_channel(refiner.filters.wheel.kernels[0])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        logits, morph = self.unet.logits_and_morph(x)
        return self.refiner(x, logits, self._shared(morph))

    def _shared(self, morph: torch.Tensor) -> SharedMorph | None:
        """The U-Net's max and unknown flag of the refiner's wheel window, or None."""
        c = self._wheel_channel
        if c is None:
            return None
        return morph[:, c : c + 1], morph[:, c + 2 : c + 3]

    def parity_exclusions(self, x: torch.Tensor, eps: float) -> torch.Tensor:
        """Poses an export parity check must skip (bool, like the output): those within
        ``eps`` of the refiner's band edge, where torch and ONNX Runtime may decide them on
        different sides (:meth:`PoseRefiner.near_edge`)."""
        return self.refiner.near_edge(self.unet(x), eps)
