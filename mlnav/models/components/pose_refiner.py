"""A second stage for the U-Net's uncertain poses: ACE's own first-stage values, read at the
heading's exact wheel and belly offsets, through a small learned per-pose MLP.

Why. ACE decides a pose from a few order statistics of its wheel and belly windows, combined
at the heading's wheel and belly cell offsets (``mlnav/ace/ace.py``). A per-pose MLP on those
values predicts ACE's label far better than the U-Net does (96.5 % against 91.5 % on the same
poses, ``benchmarks/bench_footprint_features.py``, README), but over the whole map it would
read 33 values × 8 headings × 102,400 cells per 320² crop, 27 M values, far over the 25 ms
budget on a CPU core. The U-Net's errors, though, sit where it is unsure: 75 % of them lie
within 10 % of an ACE limit, and its logit there is near the decision (half of them among
the 10 % of poses nearest it: ``benchmarks/bench_refiner_band.py``).
So the MLP runs only on the poses whose U-Net logit lies within ``tau`` of the decision (a
fifth of the poses at the paper's default), and decides them itself:

1. **Select** (no weights): the interior poses (every window on the map) with
   |z − center| < tau, z the U-Net logit and ``center`` its decision logit (calibrated P(fail)
   = 0.5). Their number depends on the map: the cost grows with the share of hard poses.
2. **Read** (no weights): ACE's ``FilteredMap`` layers computed from the network input with
   max pools (:class:`AceWindowFilters`, exact: tested against ``FilteredMap``), gathered at
   the pose's 6 wheel and M belly offsets: wheel minima, wheel maxima and belly maxima
   relative to the mean wheel minimum (ACE is blind to a vertical shift; summed wheel by
   wheel in a fixed order, so torch and ONNX Runtime round it alike and read the same
   features: the MLP's steep thresholds magnified ReduceMean's rounding to 2e-4), and whether any
   window holds a cell ACE cannot bound. Not the U-Net's logit: the MLP's gain on it would
   multiply the U-Net's float error between torch and ONNX Runtime (~3e-5) past the export's
   parity tolerance (1.5e-3 in a trial), for about 0.1 point of accuracy (session 18).
3. **Decide**: an MLP shared by the 8 headings (the features are in the rover's body frame)
   gives those poses' logits, on the U-Net's scale; every other pose keeps the U-Net's.

The output jumps where a pose crosses the band's edge. A smooth blend would avoid that, but
its slope multiplies the U-Net's own float error (torch against ONNX Runtime: ~3e-5) by
|MLP − U-Net| / (blend width), past the export's 1e-4 parity tolerance; so the export's
parity check skips the poses within 1e-3 of the edge (:meth:`PoseRefiner.near_edge`), where
torch and ONNX Runtime may pick different sides, both of them valid outputs.

The MLP is fitted on the U-Net's selected poses of training crops (``mlnav/models/refine.py``,
``python -m pipelines.refine``); the geometry is the dataset's rover and ACE
(:func:`refiner_geometry`). The stage runs inside the U-Net's forward (``model.kwargs.refine``),
so the checkpoint, the ONNX file, the export's parity check and the planner see one network.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch
import torch.nn as nn
import torch.nn.functional as F

from mlnav.ace.ace import window_margins
from mlnav.models.components.footprint import _heading_offsets
from mlnav.models.components.morph import MorphFeatures, _max_filter

N_HEADINGS = 8
N_WHEELS = 6
FEATURE_SCALE = 10.0  # relative heights enter the MLP in 0.1 m units
# The MLP's calibrated logit is clipped to ±this: P(fail) within 1e-13 of 0 or 1 either way,
# and float32 keeps ~1e-6 of absolute precision there (on random-noise crops, far from its
# training data, an unclipped MLP gave logits near 700, whose float32 rounding alone, 6e-5,
# nearly spends the export's 1e-4 parity tolerance).
LOGIT_BOUND = 30.0


def refiner_geometry(ace: Any) -> dict[str, Any]:
    """The refiner's geometry keys for the ACE of a dataset: wheel and belly cell offsets per
    heading, window sizes (cells), the occluded-cell rules."""
    fp = ace.footprint
    return {
        "wheel_offsets": [w.tolist() for w, _ in ace.heading_offsets],
        "belly_offsets": [b.tolist() for _, b in ace.heading_offsets],
        "wheel_window": 2 * fp.wheel_half + 1,
        "belly_window": 2 * fp.belly_half + 1,
        "bridges": [[int(r), float(s)] for r, s in ace.bridges],
        "hole_depth": float(ace.params.occluded_hole_depth),
    }


def check_max_poses(value: Any) -> int | None:
    """``refine.max_poses``: a whole number ≥ 1 or None, or a ValueError naming the fix."""
    whole = isinstance(value, int) and not isinstance(value, bool)
    if value is not None and not (whole and value >= 1):
        raise ValueError(
            f"refine.max_poses must be a whole number ≥ 1 (poses decided per crop at most) or "
            f"null (no cap), got {value!r}"
        )
    return value


class AceWindowFilters(nn.Module):
    """(B, 3, H, W) network input → (B, 5, H, W): ACE's ``FilteredMap`` layers wheel_min,
    wheel_max, wheel_unknown (0/1), belly_max (metres), belly_unknown (0/1) in this order (the
    wheel taps read the first three, the belly taps the last two), exactly, at every
    cell whose windows lie on the map (tested against ``FilteredMap``).

    The maxima read channel 0 as it is: the height, the ceiling on an occluded cell, 0 on
    any other unknown cell, which is ``FilteredMap``'s ``upper`` (such a window is flagged
    unknown). The wheel min applies ACE's occluded-cell rules (:class:`MorphFeatures` with
    ``occluded_rules``); a wheel window without a measured cell is unknown, as in ACE."""

    def __init__(
        self,
        wheel_window: int,
        belly_window: int,
        bridges: Sequence,
        hole_depth: float,
        height_scale: float = 1.0,
    ) -> None:
        super().__init__()
        self.wheel = MorphFeatures((wheel_window,), (bridges, hole_depth))
        self.belly_window = int(belly_window)
        if self.belly_window < 3 or self.belly_window % 2 == 0:
            raise ValueError(f"belly_window must be odd and ≥ 3 cells, got {belly_window}")
        self.height_scale = float(height_scale)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        k, kb = self.wheel.kernels[0], self.belly_window
        morph = self.wheel(x)  # [x (3), max, min, hard-unknown] of the wheel window
        lo, hard_unknown = morph[:, 4:5], morph[:, 5:6]
        hi = _max_filter(x[:, 0:1], k)
        no_known = 1.0 - _max_filter(x[:, 1:2], k, 0.0)
        if kb == k:
            belly, belly_unknown = hi, hard_unknown
        else:
            belly = _max_filter(x[:, 0:1], kb)
            bounded = (x[:, 1:2] > 0.5) | (x[:, 2:3] > 0.5)
            belly_unknown = _max_filter((~bounded).to(x.dtype), kb)
        s = self.height_scale
        wheel_unknown = torch.maximum(hard_unknown, no_known)
        return torch.cat([lo * s, hi * s, wheel_unknown, belly * s, belly_unknown], dim=1)


class PoseRefiner(nn.Module):
    """(input x (B, 3, H, W), U-Net logits z (B, 8, H, W)) → refined logits (B, 8, H, W).

    ``tau``: half-width of the selected band of logits around ``center`` (> 0); ``hidden`` ×
    ``layers``: the MLP; ``max_poses``: decide at most this many poses per crop, the band's
    nearest the decision (None: the whole band), which bounds the refiner's cost on the
    hardest terrain. The geometry keys are :func:`refiner_geometry`'s.
    ``feature_mean`` / ``feature_std`` (buffers) standardize the features; the fit sets them.
    """

    def __init__(
        self,
        wheel_offsets: Sequence,
        belly_offsets: Sequence,
        wheel_window: int,
        belly_window: int,
        bridges: Sequence,
        hole_depth: float,
        tau: float,
        center: float = 0.0,
        hidden: int = 32,
        layers: int = 2,
        height_scale: float = 1.0,
        max_poses: int | None = None,
    ) -> None:
        super().__init__()
        wheels = _heading_offsets(wheel_offsets, "refine.wheel_offsets")
        bellies = _heading_offsets(belly_offsets, "refine.belly_offsets")
        if len(wheels) != N_HEADINGS or {len(h) for h in wheels} != {N_WHEELS}:
            raise ValueError(
                "refine.wheel_offsets must give 6 (d_row, d_col) wheel offsets for each of 8 "
                "headings; pipelines.refine fills them from the dataset's rover"
            )
        if len(bellies) != N_HEADINGS or len({len(h) for h in bellies}) != 1:
            raise ValueError(
                "refine.belly_offsets must give the same number of (d_row, d_col) belly-window "
                "offsets for each of 8 headings; pipelines.refine fills them from the dataset"
            )
        if not tau > 0:
            raise ValueError(f"refine needs tau > 0 (the band of logits it decides), got {tau}")
        if hidden < 1 or layers < 1:
            raise ValueError(f"refine needs hidden ≥ 1 and layers ≥ 1, got {hidden}, {layers}")
        self.tau, self.center = float(tau), float(center)
        self.max_poses = check_max_poses(max_poses)
        self.filters = AceWindowFilters(
            wheel_window, belly_window, bridges, hole_depth, height_scale
        )
        self.register_buffer("wheel_dr", torch.tensor([[d[0] for d in h] for h in wheels]))
        self.register_buffer("wheel_dc", torch.tensor([[d[1] for d in h] for h in wheels]))
        self.register_buffer("belly_dr", torch.tensor([[d[0] for d in h] for h in bellies]))
        self.register_buffer("belly_dc", torch.tensor([[d[1] for d in h] for h in bellies]))
        # Per heading the interior (Ace.interior): the cells whose windows all lie on the map.
        margins = [
            window_margins(w, b, int(wheel_window) // 2, int(belly_window) // 2)
            for w, b in zip(wheels, bellies, strict=True)
        ]
        # (4, 8) cells: top, bottom, left, right per heading
        self.register_buffer("margins", torch.tensor(margins).T.contiguous())
        self.pad = max(int(self.margins.max()), 1)
        self.n_belly = len(bellies[0])
        self.n_features = 2 * N_WHEELS + self.n_belly + 1  # lo, hi, belly, unknown
        self.register_buffer("feature_mean", torch.zeros(self.n_features))
        self.register_buffer("feature_std", torch.ones(self.n_features))
        mlp: list[nn.Module] = []
        width = self.n_features
        for _ in range(layers):
            mlp += [nn.Linear(width, hidden), nn.ReLU()]
            width = hidden
        mlp.append(nn.Linear(width, 1))
        self.mlp = nn.Sequential(*mlp)

    def _interior_rows_cols(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(1, 8, H, 1) and (1, 8, 1, W) bool: the rows and columns of each heading's
        interior. Applied one after the other to a mask computed from the input, so that an
        export folds no H × W constant out of them."""
        _, k, h, w = z.shape
        rows = torch.arange(h, device=z.device).view(1, 1, h, 1)
        cols = torch.arange(w, device=z.device).view(1, 1, 1, w)
        m = self.margins.view(4, 1, k, 1, 1)
        return (rows >= m[0]) & (rows < h - m[1]), (cols >= m[2]) & (cols < w - m[3])

    def interior(self, z: torch.Tensor) -> torch.Tensor:
        """(1, 8, H, W) bool: the poses whose windows all lie on the map (``Ace.interior``)."""
        rows, cols = self._interior_rows_cols(z)
        return rows & cols

    def in_band(self, z: torch.Tensor) -> torch.Tensor:
        """(B, 8, H, W) bool: the interior poses whose logit lies within ``tau`` of
        ``center``, the ones the MLP decides."""
        rows, cols = self._interior_rows_cols(z)
        return (((z - self.center).abs() < self.tau) & rows) & cols

    def near_edge(self, z: torch.Tensor, eps: float) -> torch.Tensor:
        """(B, 8, H, W) bool: the interior poses whose logit lies within ``eps`` of the band's
        edge, or with ``max_poses`` of the cap's, where a float difference in ``z`` may move
        them across it."""
        rows, cols = self._interior_rows_cols(z)
        d = (z - self.center).abs()
        edge = (((d - self.tau).abs() < eps) & rows) & cols
        if self.max_poses is not None:  # and the cap's edge, crop by crop
            band = self.in_band(z)
            for b in range(z.shape[0]):
                cap = self._capped(z[b : b + 1], band[b : b + 1])[2]
                edge[b] |= band[b] & ((d[b] - cap).abs() < eps)
        return edge

    def pose_features(self, x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        """(N, n_features) of the poses at flat indices ``idx`` into (B, 8, H, W): wheel
        minima (6), wheel maxima (6), belly maxima (M) relative to the mean wheel minimum, in
        1 / FEATURE_SCALE m; the unknown flag."""
        b, _, h, w = x.shape
        p = self.pad
        hp, wp = h + 2 * p, w + 2 * p
        maps = self.filters(x)  # (B, 5, H, W)
        maps = F.pad(maps, (p, p, p, p), value=1.0)  # off-map: unknown (never read: interior)
        # Channels last, one row per cell: a pose's taps are row gathers (ONNX Gather on axis
        # 0; tensor indexing exported as GatherND was several times slower in ORT).
        wheel_rows = maps[:, :3].permute(0, 2, 3, 1).reshape(b * hp * wp, 3)
        belly_rows = maps[:, 3:].permute(0, 2, 3, 1).reshape(b * hp * wp, 2)
        # int64 indices: ONNX Gather's own (int32 arithmetic was cast back, costing a pass)
        k = torch.div(idx, h * w, rounding_mode="floor") % N_HEADINGS
        bi = torch.div(idx, N_HEADINGS * h * w, rounding_mode="floor")
        rc = idx % (h * w)
        r, c = torch.div(rc, w, rounding_mode="floor"), rc % w
        base = ((bi * hp + r + p) * wp + c + p)[:, None]
        # (8, 6) and (8, M) flat offsets per heading
        wheel_steps = self.wheel_dr * wp + self.wheel_dc
        belly_steps = self.belly_dr * wp + self.belly_dc
        wheel_at = (base + wheel_steps.index_select(0, k)).reshape(-1)
        belly_at = (base + belly_steps.index_select(0, k)).reshape(-1)
        wheel = wheel_rows.index_select(0, wheel_at).view(-1, N_WHEELS, 3)
        belly = belly_rows.index_select(0, belly_at).view(-1, self.n_belly, 2)
        lo, hi = wheel[..., 0], wheel[..., 1]
        ref = sum(lo[:, i : i + 1] for i in range(N_WHEELS)) / N_WHEELS  # fixed order
        unk = torch.maximum(wheel[..., 2].amax(dim=1), belly[..., 1].amax(dim=1))
        rel = torch.cat([lo - ref, hi - ref, belly[..., 0] - ref], dim=1) * FEATURE_SCALE
        return torch.cat([rel, unk[:, None]], dim=1)

    def decide(self, features: torch.Tensor) -> torch.Tensor:
        """(N, n_features) → (N,) logits on the U-Net's scale (calibrated P > 0.5 at
        ``center``)."""
        out = self.mlp((features - self.feature_mean) / self.feature_std)
        return out[:, 0].clamp(-LOGIT_BOUND, LOGIT_BOUND) + self.center

    def selected(self, z: torch.Tensor) -> torch.Tensor:
        """(N,) flat indices into (B, 8, H, W) of the poses the MLP decides: the band, or with
        ``max_poses`` at most that many per crop, those nearest the decision."""
        if self.max_poses is None:
            return torch.nonzero(self.in_band(z).reshape(-1)).reshape(-1)
        band = self.in_band(z)
        n = band[0].numel()
        parts = []
        for b in range(z.shape[0]):  # the cap is per crop (one at deployment: one pass)
            idx, dist, cap = self._capped(z[b : b + 1], band[b : b + 1])
            kept = idx.index_select(0, torch.nonzero(dist <= cap).reshape(-1))
            parts.append(kept if b == 0 else kept + b * n)
        return parts[0] if len(parts) == 1 else torch.cat(parts)

    def _capped(
        self, z: torch.Tensor, band: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """For one crop (1, 8, H, W): its band's flat indices, their |z − center|, and the
        distance of the ``max_poses``-th nearest (inf when the band holds fewer; poses tied
        at it are all kept, a float coincidence). TopK of a fixed k over the band's distances
        padded with k infinities: a shape the export can fix whatever the band's size."""
        idx = torch.nonzero(band.reshape(-1)).reshape(-1)
        dist = (z.reshape(-1) - self.center).abs().index_select(0, idx)
        k = int(self.max_poses)
        padded = torch.cat([dist, torch.full((k,), float("inf"), dtype=dist.dtype)])
        cap = torch.topk(padded, k, largest=False, sorted=False).values.amax()
        return idx, dist, cap

    def forward(self, x: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        idx = self.selected(z)
        decided = self.decide(self.pose_features(x, idx))
        return z.reshape(-1).scatter(0, idx, decided).view_as(z)


def build_refiner(refine: Mapping[str, Any] | None) -> PoseRefiner | None:
    """``model.kwargs.refine`` (a mapping of :class:`PoseRefiner`'s arguments) → the module,
    or None when absent."""
    if not refine:
        return None
    try:
        return PoseRefiner(**dict(refine))
    except TypeError as e:
        raise ValueError(
            f"model.kwargs.refine: {e}; pipelines.refine writes this mapping (tau, hidden, "
            "layers, the dataset's geometry)"
        ) from e
