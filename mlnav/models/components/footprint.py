"""Per-heading logit correction from ACE's wheel-pair height differences, read at the
rover's own wheel offsets.

ACE's bogie and rocker checks compare the terrain maxima and minima of two or three wheel
windows 1.1-2.3 m apart (SPEC §4): the bogie angle bound is monotone in
``max(middle) - min(rear)`` and ``max(rear) - min(middle)`` per side, so its pass/fail is a
threshold on those two numbers. A U-Net sees such pairs only through its receptive field and
its coarse levels; this module hands them over at the exact offsets of every heading, and a
small MLP **shared by the eight headings** (the rover is the same at every heading, only its
footprint turns) maps them, together with the U-Net's own feature, to a correction of that
heading's logits. Its output layer starts at zero, so grown over a trained U-Net
(``train.init_from``) it starts from that U-Net's predictions exactly.

Features per heading and side (``WHEEL_NAMES`` order: front, middle, rear), metres of
relative height, from the wheel-window max ``hi`` and min ``lo`` (the 11-cell windows of
:class:`~mlnav.models.components.morph.MorphFeatures`, ACE's own first stage) max- and
min-pooled to the working grid, shifted by the wheel offset rounded to working cells:

- bogie: ``hi(M) - lo(R)``, ``hi(R) - lo(M)``;
- rocker: ``hi(F) - (lo(M) + lo(R))/2``, ``(hi(M) + hi(R))/2 - lo(F)``;

and across sides roll (left mean hi - right mean lo and back) and pitch (front hi - rear lo
and back): 12 per heading.

Measured (README, session 14): grown over the deployed 93.74 % U-Net with
``footprint_hidden=16`` and ``train.lr_scales={footprint: 10}``, two epochs gave 93.91 %
validation accuracy against 93.75 % for the same schedule without it, and ~1.5× the ORT
single-thread latency (+12-13 ms at 320²): over the 25 ms budget, so the deployed U-Net has
none. On 16 validation crops (``bench_heuristic_errors.py``) the cells failing the bogie
limit alone were still missed at 37.4 % (39.4 % without), those failing clearance alone at
10.1 % (13.1 %), and passing cells were called right less often (92.8 against 93.8 %). The
offsets rounded to 0.1 m and the 12-cell pooled windows are coarser than ACE's one-cell
windows: a likely reason (not measured) why the exact bogie threshold was not learnt.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn as nn

from mlnav.models.components.shuffle import conv_depth_to_space

N_FEATURES = 12
N_HEADINGS = 8
N_WHEELS = 6


def _heading_offsets(offsets: Sequence, name: str) -> list[list[tuple[int, int]]]:
    """Nested (heading, n, 2) sequence → per heading, its (d_row, d_col) int pairs; a
    ValueError naming ``name`` if it is not such nesting of ints (the callers check counts)."""
    try:
        out = [[(int(dr), int(dc)) for dr, dc in heading] for heading in offsets]
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name} must be nested lists (8, n, 2) of ints: {e}") from e
    return out


def check_wheel_offsets(wheels: Sequence) -> list[list[tuple[int, int]]]:
    """(8, 6, 2) integer (d_row, d_col) cell offsets of the wheels from the rover's cell, per
    heading channel, ``WHEEL_NAMES`` order (``Footprint.cell_offsets``)."""
    try:
        out = _heading_offsets(wheels, "footprint_wheels")
    except ValueError:
        out = []
    if len(out) != N_HEADINGS or any(len(h) != N_WHEELS for h in out):
        raise ValueError(
            "footprint_wheels must give (d_row, d_col) of 6 wheels for each of 8 headings; "
            "pipelines.train fills it from the dataset's rover when footprint_hidden > 0"
        )
    return out


def check_belly_offsets(belly: Sequence) -> list[list[tuple[int, int]]]:
    """(8, M, 2) integer belly-window cell offsets per heading channel, M ≥ 1 the same for
    every heading, or a ValueError naming the fix."""
    out = _heading_offsets(belly, "footprint_belly_offsets")
    if len(out) != N_HEADINGS or len({len(h) for h in out}) != 1 or not out[0]:
        raise ValueError(
            "footprint_belly_offsets must give the same number (≥ 1) of (d_row, d_col) offsets "
            "for each of 8 headings; pipelines.train fills them from the dataset's rover"
        )
    return out


def _difference_weights(n_belly: int = 0) -> torch.Tensor:
    """(12 + M, 12 + M, 1, 1): the features of one heading as linear combinations of its
    gathered values: input channel ``2·wheel + (0 hi, 1 lo)``, then ``12 + j`` the max of belly
    window j. Belly feature j is that max minus the mean of the six wheel minima."""
    weights = torch.zeros(N_FEATURES + n_belly, 2 * N_WHEELS + n_belly)

    def hi(wheel: int) -> int:
        return 2 * wheel

    def lo(wheel: int) -> int:
        return 2 * wheel + 1

    rows: list[dict[int, float]] = []
    for side in (0, 3):  # left, right: front, middle, rear
        f, m, r = side, side + 1, side + 2
        rows += [
            {hi(m): 1.0, lo(r): -1.0},  # bogie
            {hi(r): 1.0, lo(m): -1.0},
            {hi(f): 1.0, lo(m): -0.5, lo(r): -0.5},  # rocker
            {hi(m): 0.5, hi(r): 0.5, lo(f): -1.0},
        ]
    third = 1.0 / 3.0
    rows += [
        {**{hi(i): third for i in (0, 1, 2)}, **{lo(i): -third for i in (3, 4, 5)}},  # roll
        {**{hi(i): third for i in (3, 4, 5)}, **{lo(i): -third for i in (0, 1, 2)}},
        {hi(0): 0.5, hi(3): 0.5, lo(2): -0.5, lo(5): -0.5},  # pitch
        {hi(2): 0.5, hi(5): 0.5, lo(0): -0.5, lo(3): -0.5},
    ]
    for j in range(n_belly):
        rows.append({2 * N_WHEELS + j: 1.0, **{lo(w): -1.0 / N_WHEELS for w in range(N_WHEELS)}})
    for i, row in enumerate(rows):
        for j, v in row.items():
            weights[i, j] = v
    return weights[:, :, None, None]


class FootprintCorrection(nn.Module):
    """(hi, lo) (B, 1, h, w) wheel-window max / min on the working grid and the U-Net's
    feature (B, C, h, w) on the same grid → (B, 8, s·h, s·w) logit corrections, one per cell
    and heading channel (each working cell predicts its s × s cells, as the shuffled head
    does).

    Training runs the eight headings as a batch of 8·B (one BatchNorm and MLP for all);
    evaluation runs :meth:`_fused`, the same function as one image's grouped convolutions.
    """

    def __init__(
        self,
        wheels: Sequence,
        stride: int,
        feature_channels: int,
        hidden: int,
        belly: Sequence | None = None,
    ) -> None:
        """``belly``: (8, M, 2) belly-window cell offsets per heading (``Ace.heading_offsets``)
        to read the max at too (M more features per heading), or None."""
        super().__init__()
        if hidden < 1:
            raise ValueError(f"footprint_hidden must be ≥ 1 (0 = no correction), got {hidden}")
        fine = check_wheel_offsets(wheels)
        fine_belly = check_belly_offsets(belly) if belly is not None else ((),) * N_HEADINGS

        def working(heading: Sequence) -> tuple:
            return tuple((round(dr / stride), round(dc / stride)) for dr, dc in heading)

        # Offsets on the working grid (python ints: slices, not tensors, in the graph).
        self.offsets = tuple(working(heading) for heading in fine)
        self.belly_offsets = tuple(working(heading) for heading in fine_belly)
        self.n_belly = len(self.belly_offsets[0])
        self.pad = max(
            abs(v)
            for offsets in (self.offsets, self.belly_offsets)
            for heading in offsets
            for w in heading
            for v in w
        )
        self.stride = stride
        n_features = N_FEATURES + self.n_belly
        self.norm = nn.BatchNorm2d(n_features)  # shared by the headings, like the MLP
        self.mix = nn.Conv2d(n_features, hidden, 1, bias=False)
        self.context = nn.Conv2d(feature_channels, hidden, 1)
        self.out = nn.Conv2d(hidden, stride * stride, 1)  # one logit per cell of the s × s
        self.register_buffer("_combine", _difference_weights(self.n_belly), persistent=False)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def gather(self, hi: torch.Tensor, lo: torch.Tensor) -> torch.Tensor:
        """(B, 1, h, w) each → (B, 8·(12 + M), h, w): per heading, per wheel, (hi, lo) at the
        wheel, then hi at each of its M belly windows (0 off the map; the labels there are
        masked or fail anyway).

        One slice per wheel and heading of the stacked maps: ~50 graph nodes where one per
        feature would be ~300 (ONNX Runtime spends tens of µs a node on these small maps)."""
        h, w = hi.shape[-2:]
        p = self.pad
        both = nn.functional.pad(torch.cat([hi, lo], dim=1), (p, p, p, p))
        taps = []
        for wheels, bellies in zip(self.offsets, self.belly_offsets, strict=True):
            taps += [both[:, :, p + dr : p + dr + h, p + dc : p + dc + w] for dr, dc in wheels]
            taps += [both[:, :1, p + dr : p + dr + h, p + dc : p + dc + w] for dr, dc in bellies]
        return torch.cat(taps, dim=1)

    def features(self, hi: torch.Tensor, lo: torch.Tensor) -> torch.Tensor:
        """(B, 1, h, w) each → (B·8, 12 + M, h, w), heading-major: the differences of the module
        docstring, as a fixed 1 × 1 convolution (``_combine``) of the gathered values."""
        g = self.gather(hi, lo)
        b, _, h, w = g.shape
        g = g.view(b * N_HEADINGS, 2 * N_WHEELS + self.n_belly, h, w)
        return nn.functional.conv2d(g, self._combine.to(g.dtype))

    def forward(self, hi: torch.Tensor, lo: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        if self.training:
            return self.batch_form(hi, lo, y)
        return self._fused(hi, lo, y)

    def batch_form(self, hi: torch.Tensor, lo: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """The correction with the headings as a batch (what training runs)."""
        b, _, h, w = y.shape
        z = self.mix(self.norm(self.features(hi, lo)))  # (B·8, hidden, h, w)
        z = z.view(b, N_HEADINGS, -1, h, w) + self.context(y).unsqueeze(1)
        z = torch.relu(z).view(b * N_HEADINGS, -1, h, w)
        out = self.out(z).view(b, N_HEADINGS * self.stride**2, h, w)
        return nn.functional.pixel_shuffle(out, self.stride) if self.stride > 1 else out

    def _fused(self, hi: torch.Tensor, lo: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """:meth:`batch_form` in eval mode, on one image's channels instead of eight
        headings' batch. BatchNorm (running statistics), the fixed differences and ``mix``
        fold into one grouped 1 × 1 conv of the gathered values whose 8 groups share
        weights; ``context`` becomes 8 copies of itself, and ``out`` with depth-to-space one
        grouped transposed conv (kernel and stride s) plus its per-cell bias. Measured at
        320² with ``context_dilations=[8, 11]``, ORT single-thread: the batch form added
        16.7 ms to the U-Net's 21.8, this form 12-13 ms (``bench_heuristic.py --set
        footprint_hidden=16``): the 128-channel hidden map and ORT's grouped convolutions
        cost most of it, the 48 slices and their concatenation ~3 ms.
        """
        bn, k, s = self.norm, N_HEADINGS, self.stride
        scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
        shift = bn.bias - bn.running_mean * scale
        mix = self.mix.weight[:, :, 0, 0]  # (hidden, 12 + M features)
        weight = (mix * scale) @ self._combine[:, :, 0, 0]  # (hidden, 12 + M gathered values)
        bias = mix @ shift + self.context.bias
        g = self.gather(hi, lo)
        z = nn.functional.conv2d(g, weight.repeat(k, 1)[:, :, None, None], bias.repeat(k), groups=k)
        z = torch.relu(z + nn.functional.conv2d(y, self.context.weight.repeat(k, 1, 1, 1)))
        # out: hidden → s² cells per heading, then depth-to-space, as in the U-Net's head
        out = self.out
        return conv_depth_to_space(z, out.weight.repeat(k, 1, 1, 1), out.bias.repeat(k), s, k)
