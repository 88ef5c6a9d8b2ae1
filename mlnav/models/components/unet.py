"""Classic U-Net (Ronneberger et al. 2015), the architecture MLNav deploys.

Encoder: ``depth`` times (2×2 max-pool, double conv), widths ``base_channels · 2**level``;
decoder: upsample ×2, concatenate the encoder feature of the same level (the skip), double conv;
a 1×1 head gives one logit of P(ACE fails) per heading channel at every input cell.

Input (B, in_channels, H, W) float32, with H and W multiples of ``2**depth`` (every pooling
halves exactly, so each skip matches its decoder feature without cropping);
output (B, out_channels, H, W) float32 logits, no activation.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Literal

import torch
import torch.nn as nn

from mlnav.models.components.footprint import FootprintCorrection
from mlnav.models.components.input_size import DivisibleInputMixin
from mlnav.models.components.morph import MorphFeatures
from mlnav.models.components.pose_refiner import build_refiner
from mlnav.models.components.shuffle import conv_depth_to_space, space_to_depth_conv

UpMode = Literal["transpose", "bilinear"]
Resample = Literal["shuffle", "average"]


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
    """Upsample ×2, concatenate the skip, double conv.

    (B, c_in, H/2, W/2) and skip (B, c_out, H, W) → (B, c_out, H, W).
    """

    def __init__(self, c_in: int, c_out: int, up_mode: UpMode = "transpose") -> None:
        super().__init__()
        if up_mode == "transpose":
            self.up: nn.Module = nn.ConvTranspose2d(c_in, c_out, kernel_size=2, stride=2)
        elif up_mode == "bilinear":
            # 1×1 conv then bilinear = bilinear then 1×1 conv (both linear, bilinear weights sum
            # to 1 so the bias commutes too), at a quarter of the cost.
            self.up = nn.Sequential(
                nn.Conv2d(c_in, c_out, kernel_size=1),
                nn.Upsample(scale_factor=2, mode="bilinear", align_corners=False),
            )
        else:
            raise ValueError(f"unknown up_mode {up_mode!r}; valid: 'transpose', 'bilinear'")
        self.conv = DoubleConv(2 * c_out, c_out)

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        return self.conv(torch.cat([self.up(x), skip], dim=1))


class ContextBlock(nn.Module):
    """Residual dilated context on the working grid: y + conv1×1(ReLU(BN(conv3×3_d(y)))).

    A 3 × 3 conv with dilation d reads the cell and its 8 neighbours d cells away: at
    d ≈ 11 on the 0.1 m grid that is the rover's wheel spacing (1.1-1.2 m), whose heights
    ACE's bogie, rocker and belly checks compare at one-cell precision, which the U-Net's
    coarse levels only carry blurred. The 1 × 1 output starts at zero, so a block added to a
    trained U-Net (``train.init_from``) starts from that U-Net's predictions exactly.
    (B, C, H, W) → (B, C, H, W).
    """

    def __init__(self, channels: int, dilation: int) -> None:
        super().__init__()
        if dilation < 1:
            raise ValueError(f"context dilations must be ≥ 1 cell, got {dilation}")
        self.body = nn.Sequential(
            nn.Conv2d(channels, channels, 3, padding=dilation, dilation=dilation, bias=False),
            nn.BatchNorm2d(channels),
            nn.ReLU(inplace=True),
            nn.Conv2d(channels, channels, 1),
        )
        nn.init.zeros_(self.body[-1].weight)
        nn.init.zeros_(self.body[-1].bias)

    def forward(self, y: torch.Tensor) -> torch.Tensor:
        return y + self.body(y)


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


def _is_decoder_input(name: str) -> bool:
    """A decoder's first conv (``ups.<i>.conv.0``): it reads [upsampled, skip]."""
    parts = name.split(".")
    return len(parts) == 4 and parts[0] == "ups" and parts[2:] == ["conv", "0"]


MORPH_OCCLUDED = ("measured", "ace")


def _occluded_rules(mode: str, bridges: Sequence | None, hole_depth: float | None):
    """MorphFeatures' ``occluded_rules`` for the U-Net's ``morph_occluded`` mode."""
    if mode not in MORPH_OCCLUDED:
        raise ValueError(
            f"unknown morph_occluded {mode!r}; valid: {', '.join(map(repr, MORPH_OCCLUDED))}"
        )
    if mode == "measured":
        return None
    if bridges is None or hole_depth is None:
        raise ValueError(
            "morph_occluded='ace' needs morph_bridges and morph_hole_depth (ACE's occluded-cell "
            "rules); pipelines.train fills them from the dataset's ACE"
        )
    return bridges, hole_depth


class UNet(DivisibleInputMixin, nn.Module):
    """U-Net: (B, in_channels, H, W) → (B, out_channels, H, W) logits.

    Args:
        in_channels: input channels (3: relative height or ceiling, known and occluded masks).
        out_channels: output channels (8: one logit of P(ACE fails) per heading channel).
        base_channels: width of the full-resolution level; level ``l`` has
            ``base_channels · 2**l`` channels, the bottleneck ``base_channels · 2**depth``.
            Parameters and compute grow as ``base_channels**2``. Measured single-thread ONNX
            Runtime latency at 320×320: 8 channels at stride 1 take 34 ms; 12 at stride 2
            take 18 ms without ``morph_kernels`` (1.1 M parameters, 4.5 MB), 16 take 24 ms.
        depth: number of poolings; H and W must be multiples of ``2**depth``. At 0.05 m/cell
            depth 4 gives a 16-cell (0.8 m) bottleneck stride and a receptive field wider than
            the rover's wheelbase, which ACE's bogie and belly checks span.
        up_mode: ``"transpose"`` (learned 2×2 transposed conv) or ``"bilinear"`` (1×1 conv +
            bilinear upsample: fewer parameters, no checkerboard artefacts).
        input_stride: run the U-Net on a grid coarser by this factor (1 = the classic
            U-Net). ACE's answer changes over a wheel window (±0.25 m = ±5 cells at 0.05 m),
            so a 0.1 m working grid (stride 2) keeps the label's structure at a quarter of the
            compute: that is what brings a 12-16-channel U-Net under the 25 ms single-thread
            budget at 320² (measured).
        resample: how the input reaches the working grid and the logits come back from it.
            ``"shuffle"`` (default) is lossless both ways: space-to-depth folds each
            ``s × s`` block of cells into ``s²·in_channels`` channels (a rock's one-cell peak,
            which ACE's wheel and belly maxima read, survives), and the head predicts
            ``s²·out_channels`` logits that depth-to-space unfolds into one logit per cell.
            ``"average"``: average-pool the input and upsample the logits bilinearly (the
            earlier design: it blurs peaks and label edges).
        morph_kernels: window sizes (cells, odd) of fixed max / min / unknown filters of the
            height added to the input before the stem (:class:`MorphFeatures`: ACE's own
            first stage, its wheel and belly window statistics); ``()`` = none. 11 cells:
            ACE's wheel and belly windows at 0.05 m/cell.
        morph_occluded: how the min filters treat occluded cells: ``"measured"`` reads
            measured cells only; ``"ace"`` applies ACE's occluded-cell rules (bridging, hole
            depth), so the min is ACE's wheel minimum exactly. No weights depend on it, so a
            warm start may switch it (``train.init_from``).
        morph_bridges, morph_hole_depth: ACE's rules for ``"ace"`` (``Ace.bridges``: (rho
            cells, sag m) pairs; ``AceParams.occluded_hole_depth``); ``pipelines.train`` fills
            them from the dataset's ACE.
        context_dilations: one residual :class:`ContextBlock` per entry, in order, on the
            last decoder feature (working grid): dilations in working cells. ``()`` = none.
        widths: channels of each level, ``depth + 1`` of them, finest first; overrides
            ``base_channels · 2**l`` when given. ONNX Runtime's x86 convolutions run on blocks
            of 16 channels on AVX-512 (its NCHWc layout; 8 on AVX2), so there 12 channels
            cost what 16 do: at 320²
            ``[16, 32, 48, 96, 192]`` times as ``base_channels=12`` ([12, 24, 48, 96, 192])
            single-thread, while 24 at the finest level costs ~1.7× (``benchmarks/
            bench_heuristic.py --set``). A wider U-Net can start from a narrower one's
            function exactly (:meth:`widen_from`, ``train.init_from``).
        head_hidden: hidden units of a per-cell MLP head (1 × 1 conv → ReLU → the 1 × 1
            shuffled head) on the working grid; 0 = the classic linear 1 × 1 head. Under
            ``"shuffle"`` a linear head gives each working cell's ``s²·out_channels`` logits
            (32: 4 cells × 8 headings) as linear functions of ``base_channels`` features, a
            rank-``base_channels`` map; a hidden layer of at least ``2·base_channels`` units
            lifts that bound and can hold the linear head exactly (:meth:`grow_head_from`).
        footprint_hidden: hidden units of a :class:`FootprintCorrection` (0 = none): per
            heading, ACE's bogie, rocker, roll and pitch wheel-pair height differences at the
            rover's own wheel offsets, mapped by a small MLP shared by the 8 headings (with
            the last decoder feature) to a correction of that heading's logits. Needs
            ``resample="shuffle"`` (or stride 1) and the wheel window among
            ``morph_kernels``; starts at zero, so it can grow over a trained U-Net.
        footprint_wheels: (8, 6, 2) wheel cell offsets per heading channel
            (``Footprint.cell_offsets``); ``pipelines.train`` fills it from the dataset's
            rover when ``footprint_hidden`` > 0.
        footprint_window: the wheel window (cells, ACE's ``2·wheel_half + 1``) whose max and
            min the correction reads.
        footprint_belly: the correction also reads the max of each belly window (ACE's
            clearance terrain) at its offset per heading, relative to the mean wheel minimum
            (session 17: per-pose classifiers gained most from these).
        footprint_belly_offsets, footprint_belly_window: (8, M, 2) belly-window cell offsets
            per heading and the window's size (cells; it must be ``footprint_window``, whose
            max is read); ``pipelines.train`` fills them from the dataset's rover.
        refine: the arguments of a :class:`~mlnav.models.components.pose_refiner.PoseRefiner`
            (None = none): a per-pose MLP on ACE's values at exact offsets that decides the
            poses whose logit lies near the decision. ``pipelines.refine`` fits it on a trained
            U-Net and writes this mapping; ``pipelines.train`` does not train it.
    """

    def __init__(
        self,
        in_channels: int = 3,
        out_channels: int = 8,
        base_channels: int = 12,
        depth: int = 4,
        up_mode: UpMode = "transpose",
        input_stride: int = 2,
        resample: Resample = "shuffle",
        morph_kernels: tuple[int, ...] | list[int] = (11,),
        context_dilations: tuple[int, ...] | list[int] = (),
        head_hidden: int = 0,
        widths: Sequence[int] | None = None,
        footprint_hidden: int = 0,
        footprint_wheels: Sequence | None = None,
        footprint_window: int = 11,
        footprint_belly: bool = False,
        footprint_belly_offsets: Sequence | None = None,
        footprint_belly_window: int = 11,
        morph_occluded: str = "measured",
        morph_bridges: Sequence | None = None,
        morph_hole_depth: float | None = None,
        refine: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__()
        if depth < 1:
            raise ValueError(f"depth must be ≥ 1, got {depth}")
        if input_stride < 1:
            raise ValueError(f"input_stride must be ≥ 1, got {input_stride}")
        if resample not in ("shuffle", "average"):
            raise ValueError(f"unknown resample {resample!r}; valid: 'shuffle', 'average'")
        if head_hidden < 0:
            raise ValueError(f"head_hidden must be ≥ 0 (0 = a linear head), got {head_hidden}")
        self.input_stride = input_stride
        self.shuffle = resample == "shuffle" and input_stride > 1
        fold = input_stride**2 if self.shuffle else 1  # cells per working-grid cell
        widths = level_widths(base_channels, depth, widths)
        self.widths = widths
        self.depth = depth
        self.morph = MorphFeatures(
            morph_kernels, _occluded_rules(morph_occluded, morph_bridges, morph_hole_depth)
        )
        self.stem = DoubleConv((in_channels + self.morph.extra_channels) * fold, widths[0])
        self.downs = nn.ModuleList(Down(widths[i], widths[i + 1]) for i in range(depth))
        self.ups = nn.ModuleList(
            Up(widths[i + 1], widths[i], up_mode) for i in reversed(range(depth))
        )
        self.context = nn.Sequential(*(ContextBlock(widths[0], int(d)) for d in context_dilations))
        # hidden layer of the head (bias, no BatchNorm: nothing after it normalizes), or none
        self.head_mlp: nn.Module = (
            nn.Sequential(nn.Conv2d(widths[0], head_hidden, 1), nn.ReLU(inplace=True))
            if head_hidden
            else nn.Identity()
        )
        self.head = nn.Conv2d(head_hidden or widths[0], out_channels * fold, kernel_size=1)
        # fitted by pipelines.refine on a trained U-Net, not by pipelines.train
        self.refiner = build_refiner(refine)
        # The refiner reads the wheel window's max and unknown flag (and, where this U-Net's
        # min applies ACE's occluded-cell rules, its min) from the morph channels computed
        # here: (first channel, min shared) or None.
        self._refiner_morph: tuple[int, bool] | None = None
        if self.refiner is not None and self.refiner.filters.wheel.kernels[0] in self.morph.kernels:
            wheel = self.refiner.filters.wheel
            i = self.morph.kernels.index(wheel.kernels[0])
            self._refiner_morph = (3 + 3 * i, self.morph.occluded_rules == wheel.occluded_rules)
        self.footprint: FootprintCorrection | None = None
        if footprint_hidden:
            belly = None
            if footprint_belly:
                if footprint_belly_offsets is None:
                    raise ValueError(
                        "footprint_belly needs footprint_belly_offsets (the rover's belly-window "
                        "cell offsets per heading); pipelines.train fills them from the dataset"
                    )
                if int(footprint_belly_window) != int(footprint_window):
                    raise ValueError(
                        f"footprint_belly reads the max of the {footprint_window}-cell wheel "
                        f"window, but this rover's belly window is {footprint_belly_window} "
                        "cells; add it to morph_kernels and a correction that reads it"
                    )
                belly = footprint_belly_offsets
            self.footprint = self._footprint(
                footprint_hidden, footprint_wheels, footprint_window, out_channels, resample, belly
            )

    def _footprint(
        self,
        hidden: int,
        wheels: Sequence | None,
        window: int,
        out_channels: int,
        resample: str,
        belly: Sequence | None = None,
    ) -> FootprintCorrection:
        if wheels is None:
            raise ValueError(
                "footprint_hidden > 0 needs footprint_wheels (the rover's wheel cell offsets "
                "per heading); pipelines.train fills them from the dataset's rover"
            )
        if int(window) not in self.morph.kernels:
            raise ValueError(
                f"footprint_window={window} must be one of morph_kernels {list(self.morph.kernels)}"
                f": the correction reads that window's max and min; add it, e.g. "
                f"morph_kernels=[{window}]"
            )
        if out_channels != 8:
            raise ValueError(f"a footprint correction predicts 8 headings, not {out_channels}")
        if self.input_stride > 1 and not self.shuffle:
            raise ValueError(
                f"footprint_hidden needs resample='shuffle' (got {resample!r}): it corrects "
                "each cell's logit through the shuffled head's depth-to-space"
            )
        self.footprint_morph_channel = 3 + 3 * self.morph.kernels.index(int(window))
        return FootprintCorrection(
            wheels, self.input_stride, self.head.in_channels, hidden, belly=belly
        )

    @property
    def required_divisor(self) -> int:
        return 2**self.depth * self.input_stride

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, in_channels, H, W) float32 → (B, out_channels, H, W) logits; with ``refine``,
        the :class:`PoseRefiner`'s logits on the poses it decides."""
        logits, _, morph = self._outputs(x)
        if self.refiner is None:
            return logits
        shared = None
        if self._refiner_morph is not None:
            c, min_shared = self._refiner_morph
            low = morph[:, c + 1 : c + 2] if min_shared else None
            shared = (morph[:, c : c + 1], low, morph[:, c + 2 : c + 3])
        return self.refiner(x, logits, shared)

    def parity_exclusions(self, x: torch.Tensor, eps: float) -> torch.Tensor | None:
        """Poses an export parity check must skip (bool, like the output), or None: with a
        refiner, those within ``eps`` of its band's edge, where torch and ONNX Runtime may
        decide them on different sides (:class:`PoseRefiner`)."""
        if self.refiner is None:
            return None
        return self.refiner.near_edge(self.logits_and_features(x)[0], eps)

    def logits_and_features(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(the logits, :meth:`features`) of one forward pass: a training-only second head
        (``train.margin_weight``) reads the same features through :meth:`cell_outputs`."""
        return self._outputs(x)[:2]

    def _outputs(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(the logits before any refiner, :meth:`features`, the input with its morph
        channels)."""
        y, morph = self._trunk(x)
        logits = self.cell_outputs(y, self.head, x.shape[-2:])
        if self.footprint is None:
            return logits, y, morph
        c, s = self.footprint_morph_channel, self.input_stride
        hi, lo = morph[:, c : c + 1], morph[:, c + 1 : c + 2]
        if s > 1:  # the working cell's s × s windows: the highest max, the lowest min
            hi, lo = nn.functional.max_pool2d(hi, s), -nn.functional.max_pool2d(-lo, s)
        correction = self.footprint(hi, lo, y)
        return logits + correction.to(logits.dtype), y, morph

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """(B, in_channels, H, W) → what the 1 × 1 head reads on the working grid (H/s × W/s,
        s = ``input_stride``): the last decoder feature after the context blocks
        (``base_channels``), or the hidden layer of an MLP head (``head_hidden``)."""
        return self._trunk(x)[0]

    def _trunk(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(:meth:`features`, the input with its morph channels)."""
        self.check_input(x)
        x = self.morph(x)
        if self.shuffle:
            # pixel_unshuffle then the stem's first conv, as one strided conv on the cells: the
            # same arithmetic without the space-to-depth copy (2 ms of ORT's 23 at 320²).
            y = space_to_depth_conv(x, self.stem[0], self.input_stride)
            for layer in list(self.stem)[1:]:
                y = layer(y)
            skips = [y]
        else:
            if self.input_stride > 1:
                x = nn.functional.avg_pool2d(x, self.input_stride)
            skips = [self.stem(x)]
        for down in self.downs:
            skips.append(down(skips[-1]))
        y = skips.pop()
        for up in self.ups:
            y = up(y, skips.pop())
        return self.head_mlp(self.context(y)), x

    def widen_from(self, state: Mapping[str, torch.Tensor]) -> tuple[list[str], list[str]]:
        """Load the ``state_dict`` of a U-Net with the same layout and narrower (or equal)
        levels so that this one computes exactly its function (a function-preserving
        widening; Net2Net copies units instead, here the new ones start with zero influence).

        Every weight goes to the leading channels of its tensor; the input channels the source
        has no counterpart for get zero weights, so the new channels (fresh random weights,
        their own BatchNorm) feed nothing until training moves those zeros, and their gradient
        does. A decoder's first conv reads [upsampled, skip], two blocks of its level's width,
        each widened on its own. Returns (missing, unexpected) keys as ``load_state_dict``
        does; a source wider anywhere, or with another kernel size, is a ValueError.
        """
        mine = self.state_dict()
        missing = [k for k in mine if k not in state]
        unexpected = [k for k in state if k not in mine]
        new = {k: v.clone() for k, v in mine.items()}
        inputs = {}  # module name → (input-channel dim of its weight, input blocks)
        for name, m in self.named_modules():
            if isinstance(m, nn.ConvTranspose2d):
                inputs[name] = (0, 1)
            elif isinstance(m, nn.Conv2d):
                inputs[name] = (1, 2 if _is_decoder_input(name) else 1)
        for key, old in state.items():
            if key not in mine:
                continue
            target = new[key]
            if old.dim() == 0:  # BatchNorm's num_batches_tracked
                target.copy_(old)
                continue
            if old.dim() != target.dim() or any(
                a > b for a, b in zip(old.shape, target.shape, strict=True)
            ):
                raise ValueError(
                    f"cannot widen {key}: the source's {tuple(old.shape)} does not fit into "
                    f"{tuple(target.shape)}; widen from a U-Net no wider at any level"
                )
            if old.dim() != 4:  # biases, BatchNorm vectors: per output channel
                target[: old.shape[0]] = old
                continue
            if old.shape[2:] != target.shape[2:]:
                raise ValueError(f"cannot widen {key}: kernel {tuple(old.shape)} → {target.shape}")
            in_dim, blocks = inputs[key.rsplit(".", 1)[0]]
            out_dim = 1 - in_dim
            n_in, n_old = target.shape[in_dim] // blocks, old.shape[in_dim] // blocks
            # The source's output channels: its weights on its inputs, zero on the new ones.
            # New output channels keep their fresh weights: nothing reads them yet.
            rows = target.narrow(out_dim, 0, old.shape[out_dim])
            rows.zero_()
            for blk in range(blocks):
                part = old.narrow(in_dim, blk * n_old, n_old)
                rows.narrow(in_dim, blk * n_in, n_old).copy_(part)
        self.load_state_dict(new)
        return missing, unexpected

    def narrow_from(self, state: Mapping[str, torch.Tensor]) -> dict[str, list[int]]:
        """Load the ``state_dict`` of a wider U-Net of the same layout (each level as wide or
        wider) by keeping, per group of channels, the source's most important ones: structured
        pruning, not a function-preserving map, so a warm start fine-tunes after it.

        Each level has five groups: the encoder's middle and output channels, the upsampled
        channels, the decoder's middle and output channels. A group with a BatchNorm keeps the
        channels of largest ``|γ|`` (its scale: a channel with γ ≈ 0 carries ≈ the constant
        ReLU(β)), the upsampled one those whose weights in the decoder's first conv have the
        largest norm; kept channels stay in the source's order. Every tensor is indexed by the
        groups of its output and input channels, BatchNorm statistics included, so a source
        whose dropped channels carry nothing (zero γ and β; zero upsampled weights) is computed
        exactly. Only the plain U-Net: context blocks, an MLP head and the footprint correction
        read level 0 in ways this does not map (ValueError). Returns the kept source indices
        per group, e.g. ``{"enc0.out": [...], ...}``.
        """
        if len(self.context) or not isinstance(self.head_mlp, nn.Identity) or self.footprint:
            raise ValueError(
                "narrow_from maps the plain U-Net only: give context_dilations=[], "
                "head_hidden=0, footprint_hidden=0 (grow those after narrowing, in a second "
                "warm start)"
            )
        mine = self.state_dict()
        missing = sorted(set(mine) - set(state))
        unexpected = sorted(set(state) - set(mine))
        if missing or unexpected:
            raise ValueError(
                f"cannot narrow from a U-Net of another layout: missing {missing[:4]}, "
                f"unexpected {unexpected[:4]}"
            )
        enc = ["stem", *(f"downs.{i}.1" for i in range(self.depth))]  # level l's DoubleConv
        dec = {self.depth - 1 - k: f"ups.{k}" for k in range(self.depth)}  # level → module
        src_w = [int(state[f"{p}.3.weight"].shape[0]) for p in enc]
        too_narrow = [
            lvl for lvl, (a, b) in enumerate(zip(src_w, self.widths, strict=True)) if a < b
        ]
        if too_narrow:
            raise ValueError(
                f"cannot narrow levels {src_w} to {self.widths}: level(s) {too_narrow} are "
                "wider here; narrow to widths ≤ the source's at every level (UNet.widen_from "
                "grows them)"
            )

        def top(scores: torch.Tensor, n: int) -> torch.Tensor:
            idx = torch.topk(scores.abs().float(), n).indices
            return torch.sort(idx).values

        transpose = isinstance(self.ups[0].up, nn.ConvTranspose2d)
        up_key = "up" if transpose else "up.0"  # ConvTranspose2d, or the 1 × 1 conv
        keep: dict[str, torch.Tensor] = {}
        for lvl, p in enumerate(enc):
            keep[f"enc{lvl}.mid"] = top(state[f"{p}.1.weight"], self.widths[lvl])
            keep[f"enc{lvl}.out"] = top(state[f"{p}.4.weight"], self.widths[lvl])
        for lvl, q in dec.items():
            first = state[f"{q}.conv.0.weight"][:, : src_w[lvl]]  # its upsampled inputs
            keep[f"up{lvl}"] = top(first.flatten(2).norm(dim=(0, 2)), self.widths[lvl])
            keep[f"dec{lvl}.mid"] = top(state[f"{q}.conv.1.weight"], self.widths[lvl])
            keep[f"dec{lvl}.out"] = top(state[f"{q}.conv.4.weight"], self.widths[lvl])

        every = torch.arange(int(state["stem.0.weight"].shape[1]))  # the stem reads all inputs
        plan: dict[str, tuple[torch.Tensor | None, torch.Tensor | None]] = {}  # key → (out, in)

        def double_conv(prefix: str, inp: torch.Tensor, mid: str, out: str) -> None:
            plan[f"{prefix}.0.weight"] = (keep[mid], inp)
            plan[f"{prefix}.3.weight"] = (keep[out], keep[mid])
            for bn, group in ((f"{prefix}.1", mid), (f"{prefix}.4", out)):
                for field in ("weight", "bias", "running_mean", "running_var"):
                    plan[f"{bn}.{field}"] = (keep[group], None)
                plan[f"{bn}.num_batches_tracked"] = (None, None)

        for lvl, p in enumerate(enc):
            inp = every if lvl == 0 else keep[f"enc{lvl - 1}.out"]
            double_conv(p, inp, f"enc{lvl}.mid", f"enc{lvl}.out")
        for lvl, q in dec.items():
            below = (
                keep[f"enc{self.depth}.out"] if lvl == self.depth - 1 else keep[f"dec{lvl + 1}.out"]
            )
            # [upsampled, skip]: the skip's indices sit after the source's upsampled block
            cat = torch.cat([keep[f"up{lvl}"], src_w[lvl] + keep[f"enc{lvl}.out"]])
            double_conv(f"{q}.conv", cat, f"dec{lvl}.mid", f"dec{lvl}.out")
            plan[f"{q}.{up_key}.bias"] = (keep[f"up{lvl}"], None)
            # ConvTranspose2d weights are (in, out, k, k): listed as (out, in) all the same
            plan[f"{q}.{up_key}.weight"] = (keep[f"up{lvl}"], below)
        plan["head.weight"] = (None, keep["dec0.out"])
        plan["head.bias"] = (None, None)
        unplanned = sorted(set(mine) - set(plan))
        if unplanned:  # a layer this map does not know: refuse rather than guess
            raise ValueError(f"cannot narrow: no channel map for {unplanned[:4]}")
        new = {}
        for key, (out, inp) in plan.items():
            t = state[key]
            out_dim, in_dim = (1, 0) if transpose and key.endswith(".up.weight") else (0, 1)
            if out is not None:
                t = t.index_select(out_dim, out)
            if inp is not None:
                t = t.index_select(in_dim, inp)
            new[key] = t.clone()
        self.load_state_dict(new)
        return {name: idx.tolist() for name, idx in keep.items()}

    def grow_head_from(self, weight: torch.Tensor, bias: torch.Tensor) -> None:
        """Set the MLP head (``head_hidden`` ≥ 2·``base_channels``) to compute exactly the
        linear 1 × 1 head ``weight`` (n, C, 1, 1), ``bias`` (n,) of a U-Net trained without
        one: W·y + b = [W, −W]·[ReLU(y); ReLU(−y)] + b. Hidden units 0..2C−1 carry ReLU(±y);
        the others keep their random input weights and get zero output weights, so a warm
        start (``train.init_from``) begins from the source's predictions and grows from there.
        """
        if not isinstance(self.head_mlp, nn.Sequential):
            raise ValueError("grow_head_from needs an MLP head: set head_hidden > 0")
        c = weight.shape[1]
        hidden = self.head_mlp[0]
        if weight.shape != (self.head.out_channels, c, 1, 1) or hidden.in_channels != c:
            raise ValueError(
                f"a linear head of shape {tuple(weight.shape)} does not fit this U-Net's head "
                f"({hidden.in_channels} features → {self.head.out_channels} outputs)"
            )
        if hidden.out_channels < 2 * c:
            raise ValueError(
                f"head_hidden={hidden.out_channels} cannot hold a linear head on {c} features "
                f"exactly; give head_hidden ≥ {2 * c}"
            )
        eye = torch.eye(c, dtype=weight.dtype)[:, :, None, None]
        with torch.no_grad():
            hidden.weight[:c] = eye
            hidden.weight[c : 2 * c] = -eye
            hidden.bias[: 2 * c] = 0.0
            self.head.weight.zero_()
            self.head.weight[:, :c] = weight
            self.head.weight[:, c : 2 * c] = -weight
            self.head.bias.copy_(bias)

    def cell_outputs(self, y: torch.Tensor, head: nn.Conv2d, size: torch.Size) -> torch.Tensor:
        """A 1 × 1 ``head`` (:meth:`features`' channels → ``n·s²`` under ``"shuffle"``, else
        ``n``) on working-grid features ``y`` → (B, n, *size): one output per cell. The U-Net's
        own head gives the logits; a training-only head (``train.margin_weight``) reads the
        same features the same way."""
        if self.shuffle:
            # the head's 1 × 1 conv then depth-to-space, as one transposed conv: the same
            # arithmetic without the depth-to-space copy
            return conv_depth_to_space(y, head.weight, head.bias, self.input_stride)
        out = head(y)
        if self.input_stride > 1:
            out = nn.functional.interpolate(out, size=size, mode="bilinear", align_corners=False)
        return out
