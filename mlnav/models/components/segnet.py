"""SegNet (Badrinarayanan et al. 2017), written here because segmentation_models_pytorch has none.

Encoder: ``depth`` stages of (conv 3×3 → BatchNorm → ReLU) × ``convs_per_stage`` followed by a
2×2 max-pool that remembers where each max came from; decoder: mirrored stages that first
*unpool* (put each value back at its argmax position, zeros elsewhere) and then convolve.
Unlike U-Net no feature maps are skipped across, only the pooling indices, so the decoder
sharpens boundaries from the encoder's choice of positions at a fraction of U-Net's memory.

Input (B, in_channels, H, W) float32 with H and W multiples of ``2**depth``;
output (B, out_channels, H, W) float32 logits.
"""

from __future__ import annotations

import torch
import torch.nn as nn

from mlnav.models.components.input_size import DivisibleInputMixin


def _conv_bn_relu(c_in: int, c_out: int) -> list[nn.Module]:
    # No conv bias: the BatchNorm right after it has its own shift.
    return [
        nn.Conv2d(c_in, c_out, 3, padding=1, bias=False),
        nn.BatchNorm2d(c_out),
        nn.ReLU(inplace=True),
    ]


def _conv_stack(c_in: int, c_out: int, n: int) -> nn.Sequential:
    """n × (conv 3×3 → BN → ReLU); the first conv maps c_in → c_out."""
    layers = _conv_bn_relu(c_in, c_out)
    for _ in range(n - 1):
        layers += _conv_bn_relu(c_out, c_out)
    return nn.Sequential(*layers)


def max_unpool2x2(values: torch.Tensor, indices: torch.Tensor) -> torch.Tensor:
    """Inverse of a 2×2/stride-2 max-pool: (B, C, h, w) values and argmax indices → (B, C, 2h, 2w).

    ``indices`` are ``MaxPool2d(return_indices=True)``'s: flat positions in each (2h × 2w)
    plane. Equal to ``nn.MaxUnpool2d(2)`` (tested), written as a scatter along the flattened
    plane because that exports with both ONNX exporters (one ScatterElements, opset ≥ 11):
    ``nn.MaxUnpool2d`` fails the legacy TorchScript exporter (torch 2.14: its size check
    raises on traced tensors), and the dynamo exporter decomposes it into a ScatterND anyway.
    """
    b, c, h, w = values.shape
    out = values.new_zeros(b, c, 4 * h * w)
    out = out.scatter(2, indices.flatten(2), values.flatten(2))
    return out.view(b, c, 2 * h, 2 * w)


class SegNet(DivisibleInputMixin, nn.Module):
    """SegNet: (B, in_channels, H, W) → (B, out_channels, H, W) logits.

    Args:
        in_channels: input channels (3: relative height or ceiling, known and occluded masks).
        out_channels: output channels (8: one logit of P(ACE fails) per heading channel).
        base_channels: width of the first stage; stage ``s`` has ``base_channels · 2**s``.
        depth: number of pool/unpool pairs; H and W must be multiples of ``2**depth``.
        convs_per_stage: convolutions per encoder (and per decoder) stage; the VGG-16 SegNet
            uses 2 in the first two stages and 3 after, one number keeps the config short.
    """

    def __init__(
        self,
        in_channels: int = 3,
        out_channels: int = 8,
        base_channels: int = 16,
        depth: int = 4,
        convs_per_stage: int = 2,
    ) -> None:
        super().__init__()
        if depth < 1 or convs_per_stage < 1:
            raise ValueError(
                f"depth and convs_per_stage must be ≥ 1, got {depth}, {convs_per_stage}"
            )
        widths = [base_channels * 2**s for s in range(depth)]
        self.depth = depth
        self.encoder = nn.ModuleList(
            _conv_stack(c_in, c_out, convs_per_stage)
            for c_in, c_out in zip([in_channels, *widths[:-1]], widths, strict=True)
        )
        self.pool = nn.MaxPool2d(2, stride=2, return_indices=True)
        # Decoder stage s works at stage s's width and ends at stage s-1's (as in SegNet), so
        # after the last unpool the features have base_channels channels.
        self.decoder = nn.ModuleList(
            nn.Sequential(
                _conv_stack(widths[s], widths[s], convs_per_stage - 1)
                if convs_per_stage > 1
                else nn.Identity(),
                *_conv_bn_relu(widths[s], widths[max(s - 1, 0)]),
            )
            for s in reversed(range(depth))
        )
        self.head = nn.Conv2d(widths[0], out_channels, kernel_size=1)

    @property
    def required_divisor(self) -> int:
        return 2**self.depth

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, in_channels, H, W) float32 → (B, out_channels, H, W) logits."""
        self.check_input(x)
        indices = []
        for stage in self.encoder:
            x, idx = self.pool(stage(x))
            indices.append(idx)
        for stage in self.decoder:
            x = stage(max_unpool2x2(x, indices.pop()))
        return self.head(x)
