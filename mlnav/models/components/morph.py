"""Fixed window statistics of the height as input features: masked max and min filters.

ACE bounds each wheel's height from the cells around it (``mlnav/ace/footprint.py``): the
highest height under the wheel's profile over every place the wheel may be, the lowest rest on
the known cells, and whether a cell it needs is unknown; every later check (bogie and rocker
angles, belly clearance, roll, pitch) combines those bounds at the heading's wheel and belly
offsets. A convolutional net has to build each max from ReLUs, and belly clearance and the
bogie limit are differences of such maxima.

:class:`MorphFeatures` hands the net flat order statistics of the same kind, for each square
window of ``k`` cells: the max of channel 0 over measured and occluded cells (a ceiling bounds
the terrain from above), the min over measured cells, and whether the window holds an
unknown, unoccluded cell. No weights; separable max pools (1 × k then k × 1), which ONNX
exports as MaxPool.

**Occluded-cell rules for the min** (``occluded_rules``: the pose refiner's features,
:class:`~mlnav.models.components.pose_refiner.WindowFilters`). By default the min reads
measured cells only. With the rules it also bounds the occluded cells of the window: one
within ``rho`` cells of measured terrain is *bridged* (the lowest measured cell within
``rho`` minus the sag of a rigid wheel over that gap, :func:`bridge_sags`), any other is
taken as ``hole_depth`` below the window's lowest measured cell.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn as nn
import torch.nn.functional as F

# Stand-in value for "no cell of this kind" (channel 0 is clipped to ±4 units).
_EMPTY = 1.0e3
# The input it reads: 0 height (or ceiling where occluded), 1 known mask, 2 occluded mask.
INPUT_CHANNELS = 3


def _rect_max(x: torch.Tensor, rows: int, cols: int) -> torch.Tensor:
    """Max over a rows × cols window centred on each cell (both odd): 1 × cols then rows × 1
    max pools. Off-map cells never win (MaxPool's implicit −inf padding: every window holds
    its own on-map centre), so no Pad node is exported."""
    if cols > 1:
        x = F.max_pool2d(x, (1, cols), stride=1, padding=(0, cols // 2))
    if rows > 1:
        x = F.max_pool2d(x, (rows, 1), stride=1, padding=(rows // 2, 0))
    return x


def _max_filter(x: torch.Tensor, k: int) -> torch.Tensor:
    """Max over a k × k window centred on each cell (k odd); off-map cells never win."""
    return _rect_max(x, k, k)


def _disk_max(x: torch.Tensor, rho: int) -> torch.Tensor:
    """Max over the cells (dr, dc) with dr² + dc² ≤ rho² (centre included) around each cell,
    the reach of a bridge; off-map cells never win. The disk is
    the union of the centred rectangles (2d + 1) × (2⌊√(rho² − d²)⌋ + 1), d = 0 … rho, each
    two max pools: 2·(rho + 1) pools, where one shifted slice per disk cell would cost 13
    slices and maxima for rho = 2."""
    out = None
    for d in range(int(rho) + 1):
        part = _rect_max(x, 2 * d + 1, 2 * math.isqrt(int(rho) ** 2 - d * d) + 1)
        out = part if out is None else torch.maximum(out, part)
    return out


def bridge_sags(
    max_cells: int, resolution: float, wheel_radius: float, wheel_width: float
) -> list[tuple[int, float]]:
    """(rho in cells, sag in m) of the bridging rule for occluded cells, rho = 1 … max_cells.

    A wheel is a rigid cylinder (radius R, width W). Where its lowest point lies over an
    occluded cell with a measured cell within rho cells, that measured point lies under the
    cylinder at most d = rho·res + res/√2 from the lowest point (which can be anywhere in its
    cell), so for d ≤ W/2 the cylinder rests no lower than that measured height minus the sag
    R − √(R² − d²): 1.4 cm for a 1-cell gap, 3.8 cm for 2 cells at 0.05 m/cell with
    Perseverance's wheel. Radii whose d exceeds W/2 are left to the hole depth.
    """
    out = []
    for rho in range(1, int(max_cells) + 1):
        d = rho * resolution + resolution / math.sqrt(2.0)
        if d > wheel_width / 2 or d >= wheel_radius:
            break
        out.append((rho, wheel_radius - math.sqrt(wheel_radius**2 - d**2)))
    return out


def check_occluded_rules(bridges: Sequence, hole_depth: float) -> tuple:
    """``((rho, sag), ...), hole_depth`` of the occluded-cell rules (module docstring), or a
    ValueError naming the problem."""
    try:
        pairs = tuple((int(r), float(s)) for r, s in bridges)
        depth = float(hole_depth)
    except (TypeError, ValueError) as e:
        raise ValueError(
            f"the occluded-cell rules need bridges [[rho, sag], ...] and a hole depth (m): "
            f"{e}; refiner_geometry fills them from the dataset's rover"
        ) from e
    if any(r < 1 or s < 0 for r, s in pairs) or depth < 0:
        raise ValueError(
            f"bridges need rho ≥ 1 cell and sag ≥ 0 m, the hole depth ≥ 0 m: got {list(pairs)}, "
            f"{depth}"
        )
    return pairs, depth


class MorphFeatures(nn.Module):
    """(B, 3, H, W) network input → (B, 3 + 3·len(kernels), H, W): the input, then per
    kernel size k the max, the min and the unknown flag of its k × k windows.

    Input channels as ``InputNormalization`` makes them: 0 height (or ceiling where occluded,
    0 elsewhere unknown), 1 known mask, 2 occluded mask. A window without a cell of the kind
    a filter reads gives 0. Off-map cells are ignored (the net sees the crop edge through its
    zero padding; the labels there are masked).
    """

    def __init__(
        self, kernels: Sequence[int], occluded_rules: tuple[Sequence, float] | None = None
    ) -> None:
        """``occluded_rules``: ``(bridges, hole_depth)`` to apply the occluded-cell rules to
        the min (module docstring); None: the min of measured cells."""
        super().__init__()
        kernels = tuple(int(k) for k in kernels)
        bad = [k for k in kernels if k < 3 or k % 2 == 0]
        if bad:
            raise ValueError(
                f"morph kernel sizes must be odd and ≥ 3 cells (centred windows), got {bad}; "
                "e.g. 13 for a 0.65 m wheel window at 0.05 m/cell"
            )
        self.kernels = kernels
        self.occluded_rules = (
            None if occluded_rules is None else check_occluded_rules(*occluded_rules)
        )

    @property
    def extra_channels(self) -> int:
        return 3 * len(self.kernels)

    def first_channel(self, kernel: int) -> int | None:
        """Channel of :meth:`forward`'s output where the max of the ``kernel``-cell windows
        lies (its min and unknown flag follow), or None without such a filter."""
        if int(kernel) not in self.kernels:
            return None
        return INPUT_CHANNELS + 3 * self.kernels.index(int(kernel))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.kernels:
            return x
        out = [x]
        for top, bottom, unknown in self.raw(x):
            # empty windows zeroed by a product: ONNX Runtime's Where is a branchy loop at
            # ~4× the cost of a comparison and a Mul
            out += [
                top * (top > -_EMPTY / 2).to(x.dtype),
                bottom * (bottom < _EMPTY / 2).to(x.dtype),
                unknown,
            ]
        return torch.cat(out, dim=1)

    def raw(
        self, x: torch.Tensor, top: bool = True, unknown: bool = True
    ) -> list[tuple[torch.Tensor | None, torch.Tensor, torch.Tensor | None]]:
        """Per kernel: the (B, 1, H, W) max, min and unknown flag of :meth:`forward` before
        the empty windows are zeroed: the max is below −_EMPTY / 2 where the window holds no
        bounded cell, the min above _EMPTY / 2 where it holds no measured one. ``top`` /
        ``unknown`` False: None in their place (not computed)."""
        value, known, occluded = x[:, 0:1], x[:, 1:2] > 0.5, x[:, 2:3] > 0.5
        bounded = known | occluded
        # −_EMPTY added where a cell is not of the kind (a product, not Where: above): the
        # value itself where it is, below −_EMPTY / 2 where not (|channel 0| ≤ 4 units)
        high = value + (bounded.to(value.dtype) - 1.0) * _EMPTY if top else None
        low = -value + (known.to(value.dtype) - 1.0) * _EMPTY  # min = -max(-v)
        hard_unknown = (~bounded).to(value.dtype) if unknown else None
        if self.occluded_rules is not None:
            low_bridged, far = self._occluded(low, occluded & ~known)
        out = []
        for k in self.kernels:
            bottom = -_max_filter(low, k)
            if self.occluded_rules is not None:
                hole = self.occluded_rules[1] * _max_filter(far, k)
                bridged_min = -_max_filter(low_bridged, k)
                bottom = torch.where(
                    bottom < _EMPTY / 2, torch.minimum(bridged_min, bottom - hole), bottom
                )
            out.append(
                (
                    None if high is None else _max_filter(high, k),
                    bottom,
                    None if hard_unknown is None else _max_filter(hard_unknown, k),
                )
            )
        return out

    def _occluded(
        self, low: torch.Tensor, occluded: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(−lower bound per cell, the occluded cells bridged where a bridge reaches measured
        terrain (the best bridge's), far-occluded flag: an occluded cell no bridge reaches),
        negated for the max filters. ``low`` is −height on measured cells and below
        −_EMPTY / 2 elsewhere."""
        # −(best lower bound) of bridged cells; a scalar start (a full_like fill would be
        # folded into an H × W constant of the exported graph)
        neg_bridged = low.new_tensor(_EMPTY)
        for rho, sag in self.occluded_rules[0]:
            near = _disk_max(low, rho)  # −(lowest measured cell within rho)
            ok = occluded & (near > -_EMPTY / 2)
            neg_bridged = torch.where(ok, torch.minimum(neg_bridged, near + sag), neg_bridged)
        is_bridged = neg_bridged < _EMPTY / 2
        far = (occluded & ~is_bridged).to(low.dtype)
        return torch.where(is_bridged, neg_bridged, low), far
