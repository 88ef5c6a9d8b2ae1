"""ACE's first stage as fixed input features: masked max and min filters of the height.

ACE reads the map through a few order statistics (``mlnav/ace/ace.py``, ``FilteredMap``):
the highest and lowest cell in each wheel window, the highest in each belly disk, and whether
a window touches a cell it cannot bound. Every later check (bogie and rocker angles, belly
clearance, roll, pitch) combines those values at the heading's wheel and belly offsets. A
convolutional net has to build each max from ReLUs; on paper-scale validation data 85 % of the
failing cells a 1.1 M-parameter U-Net missed failed belly clearance or the bogie limit alone,
the two checks that are differences of such maxima (session 7's error analysis).

:class:`MorphFeatures` hands the net those order statistics directly, for each square window
of ``k`` cells: the max of channel 0 over measured and occluded cells (a ceiling bounds the
terrain from above), the min over measured cells, and whether the window holds an unknown,
unoccluded cell (ACE's unknown rule). Square windows approximate ACE's disks: the net learns
the rest. No weights; separable max pools (1 × k then k × 1), which ONNX exports as MaxPool.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn as nn
import torch.nn.functional as F

# Stand-in value for "no cell of this kind" (channel 0 is clipped to ±4 units).
_EMPTY = 1.0e3


def _max_filter(x: torch.Tensor, k: int) -> torch.Tensor:
    """Max over a k × k window centred on each cell (k odd; off-map cells never win)."""
    p = k // 2
    x = F.max_pool2d(F.pad(x, (p, p, 0, 0), value=-_EMPTY), (1, k), stride=1)
    return F.max_pool2d(F.pad(x, (0, 0, p, p), value=-_EMPTY), (k, 1), stride=1)


class MorphFeatures(nn.Module):
    """(B, 3, H, W) network input → (B, 3 + 3·len(kernels), H, W): the input, then per
    kernel size k the max, the min and the unknown flag of its k × k windows.

    Input channels as ``InputNormalization`` makes them: 0 height (or ceiling where occluded,
    0 elsewhere unknown), 1 known mask, 2 occluded mask. A window without a cell of the kind
    a filter reads gives 0. Off-map cells are ignored (the net sees the crop edge through its
    zero padding; the labels there are masked).
    """

    def __init__(self, kernels: Sequence[int]) -> None:
        super().__init__()
        kernels = tuple(int(k) for k in kernels)
        bad = [k for k in kernels if k < 3 or k % 2 == 0]
        if bad:
            raise ValueError(
                f"morph kernel sizes must be odd and ≥ 3 cells (centred windows), got {bad}; "
                "e.g. 11 for ACE's 0.25 m wheel window at 0.05 m/cell"
            )
        self.kernels = kernels

    @property
    def extra_channels(self) -> int:
        return 3 * len(self.kernels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.kernels:
            return x
        value, known, occluded = x[:, 0:1], x[:, 1:2] > 0.5, x[:, 2:3] > 0.5
        bounded = known | occluded
        # Scalars, not full_like: an exported graph would fold those into H × W constants.
        empty, zero = value.new_tensor(-_EMPTY), value.new_tensor(0.0)
        high = torch.where(bounded, value, empty)
        low = torch.where(known, -value, empty)  # min = -max(-v)
        hard_unknown = (~bounded).to(value.dtype)
        out = [x]
        for k in self.kernels:
            top = _max_filter(high, k)
            bottom = -_max_filter(low, k)
            out += [
                torch.where(top > -_EMPTY / 2, top, zero),
                torch.where(bottom < _EMPTY / 2, bottom, zero),
                _max_filter(hard_unknown, k),
            ]
        return torch.cat(out, dim=1)
