"""Classic U-Net (Ronneberger et al. 2015), the architecture MLNav deploys.

Encoder: ``depth`` times (2×2 max-pool, double conv), widths ``base_channels · 2**level``;
decoder: upsample ×2 (learned 2×2 transposed conv), concatenate the encoder feature of the
same level (the skip), double conv; a 1×1 head gives one logit of P(ACE fails) per heading
channel at every input cell.

Input (B, in_channels, H, W) float32, with H and W multiples of ``2**depth · input_stride``
(every pooling halves exactly, so each skip matches its decoder feature without cropping);
output (B, out_channels, H, W) float32 logits, no activation.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn as nn

from mlnav.models.components.input_size import DivisibleInputMixin
from mlnav.models.components.morph import MorphFeatures
from mlnav.models.components.shuffle import conv_depth_to_space, space_to_depth_conv


class DoubleConv(nn.Sequential):
    """(conv 3×3 → BatchNorm → ReLU) × 2: (B, c_in, H, W) → (B, c_out, H, W)."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__(
            # No conv bias: the BatchNorm right after it has its own shift.
            nn.Conv2d(c_in, c_out, 3, padding=1, bias=False),
            nn.BatchNorm2d(c_out),
            nn.ReLU(inplace=True),
            nn.Conv2d(c_out, c_out, 3, padding=1, bias=False),
            nn.BatchNorm2d(c_out),
            nn.ReLU(inplace=True),
        )


class Down(nn.Sequential):
    """Max-pool 2×2 → double conv: (B, c_in, H, W) → (B, c_out, H/2, W/2)."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__(nn.MaxPool2d(2), DoubleConv(c_in, c_out))


class Up(nn.Module):
    """Learned 2×2 transposed-conv upsampling, concatenate the skip, double conv.

    (B, c_in, H/2, W/2) and skip (B, c_out, H, W) → (B, c_out, H, W).
    """

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.up = nn.ConvTranspose2d(c_in, c_out, kernel_size=2, stride=2)
        self.conv = DoubleConv(2 * c_out, c_out)

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        return self.conv(torch.cat([self.up(x), skip], dim=1))


def level_widths(base_channels: int, depth: int, widths: Sequence[int] | None) -> list[int]:
    """Channels per level, finest first: ``widths`` checked, or ``base_channels · 2**l``."""
    if widths is None:
        return [base_channels * 2**level for level in range(depth + 1)]
    widths = [int(w) for w in widths]
    if len(widths) != depth + 1 or min(widths) < 1:
        raise ValueError(
            f"widths must give depth + 1 = {depth + 1} positive channel counts (finest level "
            f"first), got {widths}; e.g. {[16 * 2 ** min(level, 2) for level in range(depth + 1)]}"
            " or null for base_channels · 2**level"
        )
    return widths


class UNet(DivisibleInputMixin, nn.Module):
    """U-Net: (B, in_channels, H, W) → (B, out_channels, H, W) logits.

    Args:
        in_channels: input channels (3: relative height or ceiling, known and occluded masks).
        out_channels: output channels (8: one logit of P(ACE fails) per heading channel).
        base_channels: width of the full-resolution level; level ``l`` has
            ``base_channels · 2**l`` channels, the bottleneck ``base_channels · 2**depth``.
            Parameters and compute grow as ``base_channels**2``.
        depth: number of poolings. At 0.05 m/cell and stride 2, depth 4 gives a 1.6 m
            bottleneck stride and a receptive field wider than the rover's wheelbase, which
            ACE's bogie and belly checks span.
        input_stride: run the U-Net on a grid coarser by this factor (1 = the classic
            U-Net). ACE's answer changes over a wheel's footprint (±0.3 m = ±6 cells at
            0.05 m), so a 0.1 m working grid (stride 2) keeps the label's structure at a
            quarter of the compute. The resampling is lossless both ways: space-to-depth folds each
            ``s × s`` block of cells into ``s²·in_channels`` channels (a rock's one-cell peak,
            which ACE's wheel and belly maxima read, survives), and the head predicts
            ``s²·out_channels`` logits that depth-to-space unfolds into one logit per cell.
        morph_kernels: window sizes (cells, odd) of fixed max / min / unknown filters of the
            height added to the input before the stem (:class:`MorphFeatures`: wheel and
            belly window statistics); ``()`` = none. 13 cells at 0.05 m/cell: a wheel's
            footprint at any of the 8 headings, ACE's belly window, and the pose refiner's
            wheel window.
        widths: channels of each level, ``depth + 1`` of them, finest first; overrides
            ``base_channels · 2**l`` when given. ONNX Runtime's x86 convolutions work on
            blocks of channels (16 on AVX-512, 8 on AVX2), so widths that are multiples of
            the block cost no more than narrower ones (``benchmarks/bench_heuristic.py
            --set``).
    """

    def __init__(
        self,
        in_channels: int = 3,
        out_channels: int = 8,
        base_channels: int = 12,
        depth: int = 4,
        input_stride: int = 2,
        morph_kernels: Sequence[int] = (13,),
        widths: Sequence[int] | None = None,
    ) -> None:
        super().__init__()
        if depth < 1:
            raise ValueError(f"depth must be ≥ 1, got {depth}")
        if input_stride < 1:
            raise ValueError(f"input_stride must be ≥ 1, got {input_stride}")
        self.input_stride = input_stride
        self.shuffle = input_stride > 1
        fold = input_stride**2  # cells per working-grid cell
        widths = level_widths(base_channels, depth, widths)
        self.widths = widths
        self.depth = depth
        self.morph = MorphFeatures(morph_kernels)
        self.stem = DoubleConv((in_channels + self.morph.extra_channels) * fold, widths[0])
        self.downs = nn.ModuleList(Down(widths[i], widths[i + 1]) for i in range(depth))
        self.ups = nn.ModuleList(Up(widths[i + 1], widths[i]) for i in reversed(range(depth)))
        self.head = nn.Conv2d(widths[0], out_channels * fold, kernel_size=1)

    @property
    def required_divisor(self) -> int:
        return 2**self.depth * self.input_stride

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, in_channels, H, W) float32 → (B, out_channels, H, W) logits."""
        return self.logits_and_morph(x)[0]

    def logits_and_morph(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(the logits, the input with its morph channels appended): a
        :class:`~mlnav.models.components.refined_unet.RefinedUNet` reads the wheel window's
        morph channels instead of computing them again."""
        y, morph = self._trunk(x)
        return self._head(y), morph

    def _trunk(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(the last decoder feature on the working grid, the input with its morph channels)."""
        self.check_input(x)
        x = self.morph(x)
        if self.shuffle:
            # pixel_unshuffle then the stem's first conv, as one strided conv on the cells: the
            # same arithmetic without the space-to-depth copy
            y = space_to_depth_conv(x, self.stem[0], self.input_stride)
            for layer in list(self.stem)[1:]:
                y = layer(y)
            skips = [y]
        else:
            skips = [self.stem(x)]
        for down in self.downs:
            skips.append(down(skips[-1]))
        y = skips.pop()
        for up in self.ups:
            y = up(y, skips.pop())
        return y, x

    def _head(self, y: torch.Tensor) -> torch.Tensor:
        """The 1 × 1 head on the working grid → one logit per cell and heading channel."""
        if self.shuffle:
            # the head's 1 × 1 conv then depth-to-space, as one transposed conv: the same
            # arithmetic without the depth-to-space copy
            return conv_depth_to_space(y, self.head.weight, self.head.bias, self.input_stride)
        return self.head(y)
