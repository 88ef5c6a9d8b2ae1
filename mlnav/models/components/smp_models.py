"""DeepLabV3+ and PSPNet from segmentation_models_pytorch, the paper's comparison architectures.

Thin wrappers so that every architecture has the same interface as ``UNet``: constructor
``(in_channels=3, out_channels=8, **own kwargs)``, ``required_divisor``, and
(B, in_channels, H, W) float32 → (B, out_channels, H, W) raw logits (no activation).

Encoders are always randomly initialized (``encoder_weights=None``): pretrained weights would
be downloaded at build time, which offline training and CI cannot do, and ImageNet RGB filters
do not transfer to a 3-channel (relative height, known and occluded masks) input anyway.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import segmentation_models_pytorch as smp
import torch
import torch.nn as nn
from segmentation_models_pytorch.encoders.mobilenet import MobileNetV2Encoder

from mlnav.models.components.input_size import DivisibleInputMixin


def _no_pretrained_weights(encoder_weights: str | None, model: str) -> None:
    if encoder_weights is not None:
        raise ValueError(
            f"{model}: encoder_weights={encoder_weights!r} is not supported; it must be None "
            "(no downloads, and pretrained RGB filters do not fit a 3-channel heightmap input)"
        )


def _drop_unused_encoder_blocks(encoder: nn.Module) -> None:
    """Cut a MobileNetV2 encoder after the last block its ``depth`` uses.

    smp keeps all 19 blocks whatever the depth and stops its forward early, so PSPNet's
    default (depth 3) would carry 2.2 M parameters that never get a gradient, inflating the
    parameter count and checkpoints and tripping DDP's unused-parameter check. Other encoders
    are left as smp builds them.
    """
    if not isinstance(encoder, MobileNetV2Encoder):
        return
    last_used = encoder._out_indexes[encoder._depth - 1]
    encoder.features = encoder.features[: last_used + 1]


class _SmpWrapper(DivisibleInputMixin, nn.Module):
    """Holds an smp model in ``self.model``; checks the input size with a ValueError first."""

    model: smp.base.SegmentationModel

    @property
    def required_divisor(self) -> int:
        # smp's own check uses the same number; ours raises ValueError naming the padded size.
        return int(self.model.encoder.output_stride)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, in_channels, H, W) float32 → (B, out_channels, H, W) logits."""
        self.check_input(x)
        return self.model(x)


class DeepLabV3Plus(_SmpWrapper):
    """DeepLabV3+ (Chen et al. 2018): (B, in_channels, H, W) → (B, out_channels, H, W) logits.

    Args:
        in_channels: input channels (3: relative height or ceiling, known and occluded masks).
        out_channels: output channels (8: one logit of P(ACE fails) per heading channel).
        encoder_name: any smp encoder; ``mobilenet_v2`` keeps the model near U-Net's size.
        encoder_output_stride: 16 or 8 (dilated last stages); H and W must be multiples of it.
        decoder_channels: ASPP and decoder width.
        decoder_atrous_rates: ASPP dilations in cells of the stride-``encoder_output_stride``
            feature map.
        encoder_weights: must be None (see module docstring).
        **smp_kwargs: passed on to ``smp.DeepLabV3Plus``.
    """

    def __init__(
        self,
        in_channels: int = 3,
        out_channels: int = 8,
        encoder_name: str = "mobilenet_v2",
        encoder_output_stride: int = 16,
        decoder_channels: int = 128,
        decoder_atrous_rates: Sequence[int] = (6, 12, 18),
        encoder_weights: str | None = None,
        **smp_kwargs: Any,
    ) -> None:
        super().__init__()
        _no_pretrained_weights(encoder_weights, "DeepLabV3Plus")
        self.model = smp.DeepLabV3Plus(
            encoder_name=encoder_name,
            encoder_weights=None,
            encoder_output_stride=encoder_output_stride,
            decoder_channels=decoder_channels,
            decoder_atrous_rates=tuple(decoder_atrous_rates),
            in_channels=in_channels,
            classes=out_channels,
            activation=None,
            **smp_kwargs,
        )
        _drop_unused_encoder_blocks(self.model.encoder)


class PSPNet(_SmpWrapper):
    """PSPNet (Zhao et al. 2017): (B, in_channels, H, W) → (B, out_channels, H, W) logits.

    The pyramid pooling works at stride ``2**encoder_depth`` and the logits are bilinearly
    upsampled from there, so the output is smooth at that scale.

    Args:
        in_channels: input channels (3: relative height or ceiling, known and occluded masks).
        out_channels: output channels (8: one logit of P(ACE fails) per heading channel).
        encoder_name: any smp encoder; ``mobilenet_v2`` keeps the model near U-Net's size.
        encoder_depth: encoder stages used (3 to 5); H and W must be multiples of
            ``2**encoder_depth``, and the final upsampling is by that factor.
        psp_out_channels: width after the pyramid pooling module.
        psp_dropout: dropout before the segmentation head.
        encoder_weights: must be None (see module docstring).
        **smp_kwargs: passed on to ``smp.PSPNet``.
    """

    def __init__(
        self,
        in_channels: int = 3,
        out_channels: int = 8,
        encoder_name: str = "mobilenet_v2",
        encoder_depth: int = 3,
        psp_out_channels: int = 512,
        psp_dropout: float = 0.2,
        encoder_weights: str | None = None,
        **smp_kwargs: Any,
    ) -> None:
        super().__init__()
        _no_pretrained_weights(encoder_weights, "PSPNet")
        self.model = smp.PSPNet(
            encoder_name=encoder_name,
            encoder_weights=None,
            encoder_depth=encoder_depth,
            psp_out_channels=psp_out_channels,
            psp_dropout=psp_dropout,
            in_channels=in_channels,
            classes=out_channels,
            activation=None,
            # The logits must come back at the input's resolution, one per heightmap cell.
            upsampling=2**encoder_depth,
            **smp_kwargs,
        )
        _drop_unused_encoder_blocks(self.model.encoder)
