"""A second stage for the U-Net's uncertain poses: window statistics of the height, read at
the heading's exact wheel and belly offsets, through a small learned per-pose MLP.

Why. ACE decides a pose from each wheel's height bounds and the belly pan's terrain maxima,
combined at the heading's wheel and belly cell offsets (``mlnav/ace/ace.py``). A per-pose MLP
on statistics of those windows predicts ACE's label better than the U-Net does, but over the
whole map it would read 33 values × 8 headings × every cell of the crop, far over the latency
budget on a CPU core. The U-Net's errors, though, sit where it is unsure: its logit there is
near the decision. So the MLP runs only on the poses whose U-Net logit lies within ``tau`` of
the decision, and decides them itself:

1. **Select** (no weights): the interior poses (every ACE window on the map,
   ``Ace.interior``) with |z − center| < tau, z the U-Net logit and ``center`` its decision
   logit (calibrated P(fail) = 0.5). Their number depends on the map: the cost grows with the
   share of hard poses.
2. **Read** (no weights): the refiner's window statistics (:class:`WindowFilters`, max pools
   of the network input, tested against a per-pose numpy reference), gathered at the pose's
   6 wheel and M belly offsets: per wheel the min and the max of its square wheel window, per
   belly rectangle the max of ACE's belly window, relative to the mean wheel minimum (ACE is
   blind to a vertical shift; summed wheel by wheel in a fixed order, so torch and ONNX
   Runtime round it alike and read the same features: the MLP's steep thresholds would
   magnify ReduceMean's rounding), and whether any window holds an unknown cell. Not the
   U-Net's logit: the MLP's gain on it would multiply the U-Net's float error between torch
   and ONNX Runtime past the export's parity tolerance. One GatherElements reads the 12 + M
   values of every pose from a flat table in which a flagged window holds ``UNBOUNDED``
   (ONNX Runtime gathers single values far faster than table rows).
3. **Decide**: a pose with a flagged window gets the fail logit (ACE fails a pose as
   ``FAIL_UNKNOWN`` where a bound needs an unknown cell: any in its belly windows, which are
   the refiner's, and nearly any in a wheel window, which differs from ACE's wheel kernels
   only at its rim); for the others an MLP
   shared by the 8 headings (the features are in the rover's body frame) gives their logits,
   on the U-Net's scale, its standardization folded into its first layer. Every other pose
   keeps the U-Net's logit.

The statistics (:func:`refiner_geometry` holds their sizes and rules). The max runs over
measured and occluded cells (height, or ceiling where occluded: the terrain is no higher).
The wheel window is square, centred on the wheel's cell, and holds the footprint of a rigid
wheel at each of the 8 headings plus ``WHEEL_WINDOW_MARGIN``: 13 cells for Perseverance's
0.263 m × 0.33 m wheels at 0.05 m/cell. Its min reads measured cells, and occluded ones by the
refiner's own occluded-cell rules (:mod:`~mlnav.models.components.morph`: bridged within
``BRIDGE_CELLS`` cells of measured terrain, else ``HOLE_DEPTH`` below the window's lowest
measured cell); a window without a measured cell is flagged. These are features, not ACE's
bounds: ACE bounds wheels by the rigid-wheel rest over every place the wheel may be, with
known cells only for the lower bound, and widens heights by the map's noise.

The output jumps where a pose crosses the band's edge. A smooth blend would avoid that, but
its slope multiplies the U-Net's own float error (torch against ONNX Runtime) by
|MLP − U-Net| / (blend width), past the export's 1e-4 parity tolerance; so the export's
parity check skips the poses within 1e-3 of the edge (:meth:`PoseRefiner.near_edge`), where
torch and ONNX Runtime may pick different sides, both of them valid outputs.

The MLP is fitted on the U-Net's selected poses of training crops (``mlnav/models/refine.py``,
``python -m pipelines.refine``); the geometry is the dataset's rover and ACE
(:func:`refiner_geometry`). :class:`~mlnav.models.components.refined_unet.RefinedUNet` runs it
after the U-Net, so the checkpoint, the ONNX file, the export's parity check and the planner
see one network.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
import torch.nn as nn
import torch.nn.functional as F

from mlnav.ace.ace import window_margins
from mlnav.models.components.morph import _EMPTY, MorphFeatures, _max_filter, bridge_sags

N_HEADINGS = 8
N_WHEELS = 6
FEATURE_SCALE = 10.0  # relative heights enter the MLP in 0.1 m units
# The MLP's calibrated logit is clipped to ±this: P(fail) within 1e-13 of 0 or 1 either way,
# and float32 keeps ~1e-6 of absolute precision there (far from its training data, e.g. on
# random-noise crops, an unclipped MLP's logits grow so large that float32 rounding alone
# nearly spends the export's parity tolerance).
LOGIT_BOUND = 30.0
# The wheel window's reach beyond a wheel's footprint (m): the wheel centre's place in its
# cell and a little of the slip and sweep ACE allows for.
WHEEL_WINDOW_MARGIN = 0.02
# Occluded-cell rules of the wheel minimum: bridges of 1 … BRIDGE_CELLS cells (each as far as
# a rigid wheel spans it, morph.bridge_sags), and the depth (m) taken below the window's
# lowest measured cell for an occluded cell no bridge reaches.
BRIDGE_CELLS = 2
HOLE_DEPTH = 0.10
# Stands in the gathered table for a window holding an unknown cell: far above any
# relative height (channel 0 is clipped to ±4 units), so the largest gathered value tells.
UNBOUNDED = 1.0e4


def _heading_offsets(offsets: Sequence, name: str) -> list[list[tuple[int, int]]]:
    """Nested (heading, n, 2) sequence → per heading, its (d_row, d_col) int pairs; a
    ValueError naming ``name`` if it is not such nesting of ints (the callers check counts)."""
    try:
        out = [[(int(dr), int(dc)) for dr, dc in heading] for heading in offsets]
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name} must be nested lists (8, n, 2) of ints: {e}") from e
    return out


def wheel_window_cells(
    wheel_radius: float, wheel_width: float, resolution: float, margin: float = WHEEL_WINDOW_MARGIN
) -> int:
    """Side (cells, odd) of the square window, centred on a wheel's cell, that holds the
    wheel's footprint (2R along the heading, W across) at each heading k·45° plus ``margin``.

    Along a grid axis the footprint at heading ψ reaches e = R·|cos ψ| + W/2·|sin ψ| from the
    wheel centre, at most max(R, W/2, (R + W/2)/√2) over the 8 headings. A window of 2h + 1
    cells reaches (h + ½)·res from its centre cell's centre, so h = ⌈(e + margin)/res − ½⌉.
    """
    reach = max(wheel_radius, wheel_width / 2, (wheel_radius + wheel_width / 2) / math.sqrt(2))
    half = math.ceil((reach + margin) / resolution - 0.5 - 1e-9)
    return 2 * max(half, 1) + 1


def refiner_geometry(
    ace: Any,
    wheel_margin: float = WHEEL_WINDOW_MARGIN,
    bridge_cells: int = BRIDGE_CELLS,
    hole_depth: float = HOLE_DEPTH,
) -> dict[str, Any]:
    """The refiner's geometry keys for the ACE of a dataset (module docstring): wheel and
    belly cell offsets per heading (``Ace.heading_offsets``), the wheel window
    (:func:`wheel_window_cells`) and ACE's belly window (cells), how far ACE's wheel bounds
    reach from a wheel's cell (cells: the interior is ``Ace.interior``), and the refiner's
    occluded-cell rules for the wheel minimum."""
    fp, rover = ace.footprint, ace.rover
    bridges = bridge_sags(bridge_cells, fp.resolution, rover.wheel_radius, rover.wheel_width)
    return {
        "wheel_offsets": [w.tolist() for w, _ in ace.heading_offsets],
        "belly_offsets": [b.tolist() for _, b in ace.heading_offsets],
        "wheel_window": wheel_window_cells(
            rover.wheel_radius, rover.wheel_width, fp.resolution, wheel_margin
        ),
        "belly_window": 2 * fp.belly_half + 1,
        "wheel_reach": int(fp.reach),
        "bridges": [[int(r), float(s)] for r, s in bridges],
        "hole_depth": float(hole_depth),
    }


def check_max_poses(value: Any) -> int | None:
    """``refiner.max_poses``: a whole number ≥ 1 or None, or a ValueError naming the fix."""
    whole = isinstance(value, int) and not isinstance(value, bool)
    if value is not None and not (whole and value >= 1):
        raise ValueError(
            f"refiner.max_poses must be a whole number ≥ 1 (poses decided per crop at most) or "
            f"null (no cap), got {value!r}"
        )
    return value


# The U-Net's morph channels of the wheel window handed to the refiner (``MorphFeatures``' max
# and unknown flag, empty windows zeroed): its min reads measured cells only, not the
# refiner's occluded-cell rules, so the refiner computes its own.
SharedMorph = tuple[torch.Tensor, torch.Tensor]


class WindowFilters(nn.Module):
    """(B, 3, H, W) network input → (B, 5, H, W): the refiner's window statistics wheel_min,
    wheel_max, wheel_unknown (0/1), belly_max (metres), belly_unknown (0/1) in this order (the
    wheel taps read the first three, the belly taps the last two), at every cell; off-map
    cells are left out of every window.

    wheel_max and belly_max: the max of the height, or the ceiling where occluded, over the
    measured and occluded cells of the wheel and belly windows. wheel_min: the min over the
    window's measured cells and its occluded cells by the occluded-cell rules
    (:class:`MorphFeatures` with ``occluded_rules``, whose max and unknown flag it shares).
    The flags: the window holds an unknown, unoccluded cell, or (wheel) no measured cell; a
    flagged window's values mean nothing."""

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

    @property
    def belly_is_wheel(self) -> bool:
        """True where the belly window is the wheel window: its max and flag are the wheel's."""
        return self.belly_window == self.wheel.kernels[0]

    def layers(
        self, x: torch.Tensor, shared: SharedMorph | None = None
    ) -> tuple[torch.Tensor, ...]:
        """The five (B, 1, H, W) layers of :meth:`forward`, not concatenated. Where a flag
        is set the layers it covers hold a stand-in (0 or ±1e3 units), never read as a
        height. ``shared``: the U-Net's own max and unknown flag of the wheel window, not
        computed again."""
        kb = self.belly_window
        if shared is None:
            top, bottom, hard_unknown = self.wheel.raw(x)[0]
        else:
            top, hard_unknown = shared
            bottom = self.wheel.raw(x, top=False, unknown=False)[0][1]
        # no measured cell in the wheel window: the raw min stayed at its stand-in
        no_known = (bottom > _EMPTY / 2).to(x.dtype)
        if self.belly_is_wheel:
            belly, belly_unknown = top, hard_unknown
        else:
            belly = _max_filter(x[:, 0:1], kb)
            bounded = (x[:, 1:2] > 0.5) | (x[:, 2:3] > 0.5)
            belly_unknown = _max_filter((~bounded).to(x.dtype), kb)
        s = self.height_scale
        wheel_unknown = torch.maximum(hard_unknown, no_known)
        return bottom * s, top * s, wheel_unknown, belly * s, belly_unknown

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.cat(self.layers(x), dim=1)


class PoseRefiner(nn.Module):
    """(input x (B, 3, H, W), U-Net logits z (B, 8, H, W)) → refined logits (B, 8, H, W).

    ``tau``: half-width of the selected band of logits around ``center`` (> 0); ``hidden`` ×
    ``layers``: the MLP; ``max_poses``: decide at most this many poses per crop, the band's
    nearest the decision (None: the whole band), which bounds the refiner's cost on the
    hardest terrain. The geometry keys are :func:`refiner_geometry`'s; ``wheel_reach``
    (cells) None: the wheel window's half.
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
        wheel_reach: int | None = None,
        center: float = 0.0,
        hidden: int = 32,
        layers: int = 2,
        height_scale: float = 1.0,
        max_poses: int | None = None,
    ) -> None:
        super().__init__()
        wheels = _heading_offsets(wheel_offsets, "refiner.wheel_offsets")
        bellies = _heading_offsets(belly_offsets, "refiner.belly_offsets")
        if len(wheels) != N_HEADINGS or {len(h) for h in wheels} != {N_WHEELS}:
            raise ValueError(
                "refiner.wheel_offsets must give 6 (d_row, d_col) wheel offsets for each of 8 "
                "headings; pipelines.refine fills them from the dataset's rover"
            )
        if len(bellies) != N_HEADINGS or len({len(h) for h in bellies}) != 1:
            raise ValueError(
                "refiner.belly_offsets must give the same number of (d_row, d_col) belly-window "
                "offsets for each of 8 headings; pipelines.refine fills them from the dataset"
            )
        if not tau > 0:
            raise ValueError(
                f"the refiner needs tau > 0 (the band of logits it decides), got {tau}"
            )
        if hidden < 1 or layers < 1:
            raise ValueError(f"the refiner needs hidden ≥ 1 and layers ≥ 1, got {hidden}, {layers}")
        self.tau, self.center = float(tau), float(center)
        self.max_poses = check_max_poses(max_poses)
        self.filters = WindowFilters(wheel_window, belly_window, bridges, hole_depth, height_scale)
        self.register_buffer("wheel_dr", torch.tensor([[d[0] for d in h] for h in wheels]))
        self.register_buffer("wheel_dc", torch.tensor([[d[1] for d in h] for h in wheels]))
        self.register_buffer("belly_dr", torch.tensor([[d[0] for d in h] for h in bellies]))
        self.register_buffer("belly_dc", torch.tensor([[d[1] for d in h] for h in bellies]))
        # Per heading the interior (Ace.interior): the cells whose ACE windows, and the
        # refiner's, all lie on the map.
        reach = int(wheel_window) // 2 if wheel_reach is None else int(wheel_reach)
        if reach < 0:
            raise ValueError(f"refiner.wheel_reach must be ≥ 0 cells, got {wheel_reach}")
        reach = max(reach, int(wheel_window) // 2)
        margins = [
            window_margins(w, b, reach, int(belly_window) // 2)
            for w, b in zip(wheels, bellies, strict=True)
        ]
        # (4, 8) cells: top, bottom, left, right per heading
        self.register_buffer("margins", torch.tensor(margins).T.contiguous())
        # the margins of the box holding every heading's interior (the band is searched there)
        self._box = tuple(min(int(m[i]) for m in margins) for i in range(4))
        self.n_belly = len(bellies[0])
        self.n_features = 2 * N_WHEELS + self.n_belly + 1  # lo, hi, belly, unknown
        # The taps in feature order, per heading: wheel minima (channel 0), wheel maxima
        # (1), belly maxima (the table's last channel, :meth:`_table`: 1 where the belly
        # window is the wheel window, else 2). Derived from the offsets, so not saved.
        m = self.n_belly
        for name, wheel, belly in (
            ("tap_dr", self.wheel_dr, self.belly_dr),
            ("tap_dc", self.wheel_dc, self.belly_dc),
        ):
            self.register_buffer(name, torch.cat([wheel, wheel, belly], 1), persistent=False)
        belly_channel = 1 if self.filters.belly_is_wheel else 2
        channel = torch.tensor([0] * N_WHEELS + [1] * N_WHEELS + [belly_channel] * m)
        self.register_buffer("tap_channel", channel, persistent=False)
        self.register_buffer("sixth", torch.full((1, 1), 1.0 / N_WHEELS), persistent=False)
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
        # two comparisons, not |z − center| < tau: ONNX Runtime's Abs costs 4 of them
        lo, hi = self.center - self.tau, self.center + self.tau
        return (((z > lo) & (z < hi)) & rows) & cols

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

    def _table(self, x: torch.Tensor, shared: SharedMorph | None = None) -> torch.Tensor:
        """(B, C, H, W): the layers the taps read, with ``UNBOUNDED`` wherever the window is
        flagged (:class:`WindowFilters`): the wheel minimum (flagged by the wheel window), then
        the max of the belly window (flagged by it), or with a belly window of its own the
        wheel maximum (its flag is the wheel minimum's) and the belly maximum."""
        lo, hi, wheel_unknown, belly, belly_unknown = self.filters.layers(x, shared)
        # + UNBOUNDED where flagged (a product, not Where: MorphFeatures.forward); a
        # flagged window's stand-in (±1e3) keeps the sum above UNBOUNDED / 2
        lo = lo + wheel_unknown * UNBOUNDED
        belly = belly + belly_unknown * UNBOUNDED
        return torch.cat([lo, belly] if self.filters.belly_is_wheel else [lo, hi, belly], dim=1)

    def _taps(
        self, x: torch.Tensor, idx: torch.Tensor, shared: SharedMorph | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """For the poses at flat indices ``idx`` into (B, 8, H, W): (N, 12 + M) wheel minima,
        wheel maxima and belly maxima relative to the mean wheel minimum (input units), and
        (N,) bool, whether any window is flagged (the values are then meaningless). The taps
        of an interior pose all lie on the map, so they are read unpadded, with one
        GatherElements on the flat table: per pose 12 + M elements, where ONNX Runtime's
        Gather of whole table rows (26 per pose) costs far more."""
        b, _, h, w = x.shape
        table = self._table(x, shared)
        hw = h * w
        q = torch.div(idx, hw, rounding_mode="floor")  # batch · 8 + heading
        k = q % N_HEADINGS
        base = torch.div(q, N_HEADINGS, rounding_mode="floor") * (table.shape[1] * hw)
        base = base + (idx - q * hw)  # + row · W + column
        # (8, 12 + M) flat steps per heading: channel, row and column of each tap
        steps = self.tap_channel * hw + self.tap_dr * w + self.tap_dc
        at = base[:, None] + steps.index_select(0, k)
        v = torch.gather(table.reshape(-1), 0, at.reshape(-1)).view(-1, steps.shape[1])
        unknown = v.amax(dim=1) > 0.5 * UNBOUNDED
        # the mean wheel minimum in a fixed order: one Split, not six Slices
        lows = torch.split(v, [1] * N_WHEELS + [v.shape[1] - N_WHEELS], dim=1)[:N_WHEELS]
        # by a (1, 1) constant: ONNX Runtime broadcasts a rank-0 one over (N, 1) 20× slower
        ref = sum(lows[1:], lows[0]) * self.sixth
        return v - ref, unknown

    def pose_features(self, x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        """(N, n_features) of the poses at flat indices ``idx`` into (B, 8, H, W): wheel
        minima (6), wheel maxima (6), belly maxima (M) relative to the mean wheel minimum, in
        1 / FEATURE_SCALE m; the unknown flag. An unknown pose's heights are NaN:
        :meth:`decide` fails it whatever they are."""
        rel, unknown = self._taps(x, idx)
        rel = torch.where(unknown[:, None], float("nan"), rel * FEATURE_SCALE)
        return torch.cat([rel, unknown[:, None].to(rel.dtype)], dim=1)

    def _logits(self, rel: torch.Tensor) -> torch.Tensor:
        """(N, 12 + M) relative heights (input units, :meth:`_taps`) → (N,) MLP logits on the
        U-Net's scale. The standardization and FEATURE_SCALE are folded into the first
        layer (a constant the export folds): one Gemm reads the gathered values. The unknown
        flag's column meets a 0 there (unknown poses get the fail logit, :meth:`decide`)."""
        first = self.mlp[0]
        inv = 1.0 / self.feature_std
        weight = first.weight[:, :-1] * (inv[:-1] * FEATURE_SCALE)
        bias = first.bias - first.weight @ (self.feature_mean * inv)
        out = F.linear(rel, weight, bias)
        for layer in self.mlp[1:]:
            out = layer(out)
        return out.reshape(-1).clamp(-LOGIT_BOUND, LOGIT_BOUND) + self.center

    def _rule_or_mlp(self, rel: torch.Tensor, unknown: torch.Tensor) -> torch.Tensor:
        """An unknown pose gets the fail logit (ACE fails a pose with an unknown cell in a
        window as ``FAIL_UNKNOWN``, module docstring); any other pose the MLP's."""
        return torch.where(unknown, LOGIT_BOUND + self.center, self._logits(rel))

    def decide(self, features: torch.Tensor) -> torch.Tensor:
        """(N, n_features) rows of :meth:`pose_features` → (N,) logits on the U-Net's scale
        (calibrated P > 0.5 at ``center``): the MLP's, or the fail logit for an unknown pose."""
        unknown = features[:, -1] > 0.5
        rel = torch.where(unknown[:, None], 0.0, features[:, :-1]) / FEATURE_SCALE
        return self._rule_or_mlp(rel, unknown)

    def selected(self, z: torch.Tensor) -> torch.Tensor:
        """(N,) flat indices into (B, 8, H, W) of the poses the MLP decides: the band, or with
        ``max_poses`` at most that many per crop, those nearest the decision."""
        if self.max_poses is None:
            return self._band_in_box(z)
        band = self.in_band(z)
        n = band[0].numel()
        parts = []
        for b in range(z.shape[0]):  # the cap is per crop (one at deployment: one pass)
            idx, dist, cap = self._capped(z[b : b + 1], band[b : b + 1])
            kept = idx.index_select(0, torch.nonzero(dist <= cap).reshape(-1))
            parts.append(kept if b == 0 else kept + b * n)
        return parts[0] if len(parts) == 1 else torch.cat(parts)

    def _band_in_box(self, z: torch.Tensor) -> torch.Tensor:
        """``nonzero(in_band(z))`` searched in the box of the interiors only (NonZero's cost
        is per cell searched: 70 % of them at 320² for the paper's rover), in the same order."""
        top, bottom, left, right = self._box
        _, _, h, w = z.shape
        hc, wc = h - top - bottom, w - left - right
        # the bool mask is cut to the box, not z: a quarter of the bytes to copy
        band = self.in_band(z)[:, :, top : h - bottom, left : w - right]
        i = torch.nonzero(band.reshape(-1)).reshape(-1)
        q = torch.div(i, hc * wc, rounding_mode="floor")  # batch · 8 + heading
        rc = i - q * (hc * wc)
        r = torch.div(rc, wc, rounding_mode="floor")
        return (q * h + r + top) * w + (rc - r * wc) + left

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

    def forward(
        self, x: torch.Tensor, z: torch.Tensor, shared: SharedMorph | None = None
    ) -> torch.Tensor:
        """Refined logits; ``shared``: the U-Net's morph channels of the wheel window
        (:meth:`WindowFilters.layers`), the same values computed once."""
        idx = self.selected(z)
        decided = self._rule_or_mlp(*self._taps(x, idx, shared))
        return z.reshape(-1).scatter(0, idx, decided).view_as(z)
