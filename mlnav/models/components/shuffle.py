"""Space-to-depth into a convolution and a 1 × 1 convolution into depth-to-space, each as
one strided (transposed) convolution: the U-Net's lossless resampling between the cells and
its working grid, without the copies that pixel_(un)shuffle would add to the graph."""

from __future__ import annotations

import torch
import torch.nn as nn


def space_to_depth_conv(x: torch.Tensor, conv: nn.Conv2d, s: int) -> torch.Tensor:
    """``conv(pixel_unshuffle(x, s))`` computed as one convolution of ``x`` with stride ``s``.

    Unshuffled channel ``c·s² + i·s + j`` holds cell (s·r + i, s·q + j) of channel c, so tap
    (u, v) of the working-grid kernel on that channel is tap (s·u + i, s·v + j) of an
    ``s·k × s·k`` kernel on the cells, and padding p working cells is ``s·p`` cells. (B, C, H, W)
    → (B, conv.out_channels, H/s, W/s); ``conv`` must have stride 1, no dilation or groups.
    """
    w = conv.weight
    o, cs2, kh, kw = w.shape
    w = w.view(o, cs2 // (s * s), s, s, kh, kw).permute(0, 1, 4, 2, 5, 3)
    w = w.reshape(o, cs2 // (s * s), kh * s, kw * s)
    pad = (conv.padding[0] * s, conv.padding[1] * s)
    return nn.functional.conv2d(x, w, conv.bias, stride=s, padding=pad)


def conv_depth_to_space(
    y: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None, s: int, groups: int = 1
) -> torch.Tensor:
    """``pixel_shuffle(conv2d(y, weight, bias, groups=groups), s)`` for a 1 × 1 ``weight``
    (o·s², C/groups, 1, 1), as one transposed convolution of kernel and stride ``s`` plus a
    bias that repeats every ``s`` cells.

    Shuffled input channel ``o·s² + i·s + j`` lands on cell (s·r + i, s·q + j) of output
    channel o, so that channel's 1 × 1 weights are tap (i, j) of the transposed kernel; its
    bias differs per (i, j), which a transposed conv's per-channel bias cannot hold. The bias
    is added as one row pattern of ``s`` rows × W cells per channel (small, contiguous
    broadcast). (B, C, H, W) → (B, o, s·H, s·W).
    """
    os2, c = weight.shape[:2]  # c: input channels per group
    o = os2 // (s * s)
    # (groups·c, o/groups, s, s): in, out per group, tap row, tap col
    kernel = weight.view(groups, o // groups, s, s, c).permute(0, 4, 1, 2, 3)
    kernel = kernel.reshape(groups * c, o // groups, s, s)
    out = nn.functional.conv_transpose2d(y, kernel, stride=s, groups=groups)
    if bias is None:
        return out
    b, _, h, width = out.shape
    # bias[o, i, j] on rows i (mod s), columns j (mod s): one (s, W) pattern per channel
    pattern = bias.view(o, s, 1, s).expand(o, s, width // s, s).reshape(1, o, 1, s * width)
    pattern = pattern.to(out.dtype)  # under autocast as a conv's bias: bfloat16 out stays so
    return (out.reshape(b, o, h // s, s * width) + pattern).reshape(b, o, h, width)
