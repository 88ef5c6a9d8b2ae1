"""Where ACE looks on the map, and what each cell there says about a wheel's height.

The rigid-wheel rest (SPEC §4.1). A wheel is a rigid cylinder of radius R and width w whose
axis lies across the heading. Dropped onto terrain samples h(q) it rests with its centre at

    z = max over q in its footprint of  h(q) + sqrt(R² − s_q²),

the footprint being ``|s_q| ≤ R`` along the heading and ``|t_q| ≤ w/2`` across it, (s, t) the
sample's offset from the wheel centre. The terrain is its cell-centre samples.

What is uncertain is *where* the wheel is and how it is turned, not the plane it stands on:

- ``shift`` (m): how far a wheel centre may be from where ACE puts it — the sweep between
  two checked poses (half the pose spacing, plus the heading change over it; the rover is
  checked at poses and drives through everything between them) plus the execution error
  (slip, localization). ``AceParams.wheel_shift``.
- ``rotation`` (m): how far a footprint point moves when the footprint turns by the heading
  margin about the wheel centre: ``hypot(R, w/2) · heading_margin``.
- the cell: a pose's wheel is placed in the cell that contains its centre, so the centre is
  anywhere in that cell, ``res/2 · (|cos ψ| + |sin ψ|)`` along either axis of the wheel.

Upper bound. With every centre and turn allowed, a sample q can lift the wheel at most to
h(q) + sqrt(R² − max(|s_q| − e, 0)²) if |s_q| ≤ R + e and |t_q| ≤ w/2 + e, e the sum of the
three: one non-flat dilation (:meth:`Footprint.upper_kernel`).

Lower bound. The wheel rests *at least* on any sample of its footprint, so a lower bound
uses known samples only: unknown cells (occluded, or holes) can lift a rigid wheel, never
let it sink below the known terrain it spans. For a centre within ``cover`` of a point c and
any turn within the margin, the samples with |s_q| + e' ≤ R and |t_q| + e' ≤ w/2 (e' =
cover + rotation) are in the footprint, and each holds the wheel at least at
h(q) + sqrt(R² − (|s_q| + e')²) (:meth:`Footprint.lower_kernel`). The centre may be anywhere
within ``shift`` of its nominal place, so the bound is the minimum of that field over a
lattice of points (:attr:`Footprint.lower_samples`, spacing ``lower_sample_cells`` cells,
covering radius ``cover`` = spacing / √2) that covers every place the centre can be. On a
bare plane both bounds collapse onto the true rest up to the margins' effect along the slope.

Every kernel depends on |s| and |t| only, so headings ψ and ψ + 180° share it; for ψ a
multiple of 45° it is a product of a flat part across the heading and a profile along it
(:func:`separable_blocks`), which the whole-map front end exploits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mlnav.ace.rover import Rover
from mlnav.grid import Grid, rotate

# Offsets (m) are rounded to this before the footprint tests, so that one offset reads the
# same whichever way its float was computed (per-pose vectors, whole-map kernels, reference).
_ROUND_M = 1e-9
# A length of exactly h cells needs h, not h + 1, despite float noise in length / resolution.
_CEIL_SLACK = 1e-9


def profile(s: np.ndarray, radius: float) -> np.ndarray:
    """Height of a wheel's centre above a point of its rim at offset ``s`` along the heading:
    sqrt(R² − s²) for |s| ≤ R (m)."""
    s = np.asarray(s, dtype=np.float64)
    return np.sqrt(np.maximum(radius * radius - s * s, 0.0))


def heading_cos_sin(psi: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """cos ψ, sin ψ with multiples of 45° snapped to exact values (|cos| == |sin| on the
    diagonals), so that kernels of the eight map headings are exact products."""
    psi = np.asarray(psi, dtype=np.float64)
    eighth = psi / (math.pi / 4)
    snap = np.abs(eighth - np.rint(eighth)) < 1e-12
    k = np.mod(np.rint(eighth), 8).astype(np.int64)
    table_c = np.array([1.0, math.sqrt(0.5), 0.0, -math.sqrt(0.5), -1.0, -math.sqrt(0.5), 0.0,
                        math.sqrt(0.5)])  # fmt: skip
    table_s = np.roll(table_c, 2)  # sin ψ = cos(ψ − 90°)
    c = np.where(snap, table_c[k], np.cos(psi))
    s = np.where(snap, table_s[k], np.sin(psi))
    return c, s


def window_half_cells(radius: float, resolution: float) -> int:
    """Half-size h (cells) of a square window that holds a disk of ``radius`` metres.

    The window is centred on the cell containing the disk's centre. Per axis the disk spans
    [p - R, p + R], whose cells run from floor((p - R)/res) >= floor(p/res) - ceil(R/res) to
    floor((p + R)/res) <= floor(p/res) + ceil(R/res): so h = ceil(R/res) always suffices.
    """
    return int(math.ceil(radius / resolution - _CEIL_SLACK))


def _disk_offsets(radius_cells: float) -> np.ndarray:
    """(K, 2) integer (dr, dc) with dr² + dc² ≤ radius², centre included."""
    h = int(math.floor(radius_cells + _CEIL_SLACK))
    r = np.arange(-h, h + 1)
    dr, dc = np.meshgrid(r, r, indexing="ij")
    keep = dr**2 + dc**2 <= radius_cells**2 + _CEIL_SLACK
    return np.stack([dr[keep], dc[keep]], axis=1)


def _along_across(offsets: np.ndarray, psi, resolution: float) -> tuple[np.ndarray, np.ndarray]:
    """|s|, |t| (m) of cell offsets (K, 2) = (d_row, d_col) in the frame of heading(s) ``psi``
    (scalar → (K,), (N,) → (N, K)), rounded to ``_ROUND_M``."""
    c, s = heading_cos_sin(psi)
    c, s = np.asarray(c)[..., None], np.asarray(s)[..., None]
    dx, dy = offsets[:, 1] * resolution, offsets[:, 0] * resolution  # rows grow with y
    along = np.round(np.abs(dx * c + dy * s) / _ROUND_M) * _ROUND_M
    across = np.round(np.abs(-dx * s + dy * c) / _ROUND_M) * _ROUND_M
    return along, across


@dataclass(frozen=True)
class Footprint:
    """ACE's wheel and belly geometry on a map of one resolution (metres, cells).

    The belly pan is split into ``belly_nx × belly_ny`` equal rectangles (index
    ``ix * belly_ny + iy``); the square window of half-size ``belly_half`` around the cell of
    rectangle j's centre holds every terrain sample that can lie under it (the rectangle's
    half-diagonal plus the shift). Clearance is bounded per rectangle.
    """

    resolution: float
    wheel_radius: float
    wheel_width: float
    wheel_xy: np.ndarray  # (6, 2) body-frame wheel centres (ground projection)
    shift: float  # m, wheel-centre displacement covered
    rotation: float  # m, footprint-point displacement of the heading margin
    cover: float  # m, covering radius of the lower-bound sample lattice
    lower_samples: np.ndarray  # (S, 2) integer cell offsets of that lattice
    upper_offsets: np.ndarray  # (K, 2) every offset an upper kernel may use
    lower_offsets: np.ndarray  # (K', 2) every offset a lower kernel may use
    # The cells every (lattice point, lower-kernel offset) pair reads: (P, 2) offsets, and
    # (K', S) the index into them of offset k' from lattice point s.
    lower_patch: np.ndarray
    lower_patch_index: np.ndarray
    reach: int  # cells: no window of a wheel reaches farther from the wheel's cell
    belly_xy: np.ndarray  # (M, 2) body-frame centres of the belly rectangles
    belly_edges_x: np.ndarray  # (nx + 1,) body-frame x of the rectangles' edges
    belly_edges_y: np.ndarray  # (ny + 1,)
    belly_half: int  # cells

    @property
    def belly_nx(self) -> int:
        return len(self.belly_edges_x) - 1

    @property
    def belly_ny(self) -> int:
        return len(self.belly_edges_y) - 1

    @staticmethod
    def build(
        rover: Rover,
        resolution: float,
        shift: float,
        heading_margin: float,
        lower_sample_cells: int,
        belly_sample_spacing: float,
    ) -> Footprint:
        """The geometry for ``rover`` on a ``resolution`` m map; ``shift`` and the heading
        margin (rad) from :class:`~mlnav.ace.ace.AceParams`."""
        r, hw = rover.wheel_radius, rover.wheel_width / 2
        rotation = math.hypot(r, hw) * math.sin(min(heading_margin, math.pi / 2))
        step = lower_sample_cells * resolution
        cover = step / math.sqrt(2.0)
        if cover + rotation >= hw:
            raise ValueError(
                f"ace: lower_sample_cells={lower_sample_cells} at {resolution} m/cell with a "
                f"{math.degrees(heading_margin):.1f}° heading margin leaves no sample that is "
                f"surely under a {rover.wheel_width} m wide wheel (covering radius {cover:.3f} "
                f"m + rotation {rotation:.3f} m ≥ {hw:.3f} m); use fewer cells or a finer map"
            )
        # A centre within `shift` of a point of its cell (≤ res/√2 from the cell centre) is
        # within `cover` of a lattice point at most this far from the cell centre.
        lattice_reach = (shift + resolution / math.sqrt(2.0) + cover) / step
        lower_samples = _disk_offsets(lattice_reach) * lower_sample_cells
        e_up = shift + rotation + resolution / math.sqrt(2.0)  # largest cell term (diagonal)
        upper_reach = math.hypot(r + e_up, hw + e_up) / resolution
        lower_reach = math.hypot(r - cover - rotation, hw - cover - rotation) / resolution
        upper_offsets = _disk_offsets(upper_reach)
        lower_offsets = _disk_offsets(lower_reach)
        pairs = lower_samples[:, None, :] + lower_offsets[None, :, :]  # (S, K', 2)
        lower_patch, where = np.unique(pairs.reshape(-1, 2), axis=0, return_inverse=True)
        reach = max(
            int(np.abs(upper_offsets).max()),
            int(np.abs(lower_samples).max()) + int(np.abs(lower_offsets).max()),
        )
        # Belly: nx × ny equal rectangles no longer than the spacing.
        x0, x1 = rover.belly_x_range
        bw = rover.belly_half_width
        nx = max(1, math.ceil((x1 - x0) / belly_sample_spacing - _CEIL_SLACK))
        ny = max(1, math.ceil(2 * bw / belly_sample_spacing - _CEIL_SLACK))
        ex, ey = np.linspace(x0, x1, nx + 1), np.linspace(-bw, bw, ny + 1)
        xs, ys = (ex[:-1] + ex[1:]) / 2, (ey[:-1] + ey[1:]) / 2
        belly_xy = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
        belly_radius = math.hypot((x1 - x0) / nx / 2, bw / ny) + shift
        return Footprint(
            resolution=resolution,
            wheel_radius=r,
            wheel_width=rover.wheel_width,
            wheel_xy=rover.wheel_xy,
            shift=shift,
            rotation=rotation,
            cover=cover,
            lower_samples=lower_samples,
            upper_offsets=upper_offsets,
            lower_offsets=lower_offsets,
            lower_patch=lower_patch,
            lower_patch_index=where.reshape(pairs.shape[:2]).T,
            reach=reach,
            belly_xy=belly_xy,
            belly_edges_x=ex,
            belly_edges_y=ey,
            belly_half=window_half_cells(belly_radius, resolution),
        )

    def cell_term(self, psi) -> np.ndarray:
        """How far (m), along or across heading ``psi``, a wheel centre can be from the centre
        of the cell that contains it: res/2 · (|cos ψ| + |sin ψ|)."""
        c, s = heading_cos_sin(psi)
        return 0.5 * self.resolution * (np.abs(c) + np.abs(s))

    def upper_values(self, psi) -> np.ndarray:
        """Upper-kernel values over :attr:`upper_offsets` at heading(s) ``psi``: the most a
        sample there can hold the wheel centre above itself (m), −inf where it cannot touch
        the wheel. Scalar ψ → (K,), (N,) → (N, K); float32."""
        along, across = _along_across(self.upper_offsets, psi, self.resolution)
        e = self.shift + self.rotation + np.asarray(self.cell_term(psi))[..., None]
        r, hw = self.wheel_radius, self.wheel_width / 2
        inside = (along <= r + e) & (across <= hw + e)
        value = profile(np.maximum(along - e, 0.0), r)
        return np.where(inside, value, -np.inf).astype(np.float32)

    def lower_values(self, psi) -> np.ndarray:
        """Lower-kernel values over :attr:`lower_offsets` at heading(s) ``psi``: the least a
        sample there holds the wheel centre above itself (m) for a centre within ``cover`` of
        the kernel's point, −inf where the sample may lie outside the footprint."""
        along, across = _along_across(self.lower_offsets, psi, self.resolution)
        e = self.cover + self.rotation
        r, hw = self.wheel_radius, self.wheel_width / 2
        inside = (along + e <= r) & (across + e <= hw)
        value = profile(along + e, r)
        return np.where(inside, value, -np.inf).astype(np.float32)

    def cell_offsets(self, points_xy: np.ndarray, psi: float) -> np.ndarray:
        """(K, 2) integer (dr, dc) of body points from a pose at the centre of cell (0, 0).

        Computed exactly as the per-pose front end computes cells, so the map and the
        per-pose front ends look at the same cells.
        """
        grid = Grid(np.zeros((1, 1), np.float32), self.resolution)
        cx, cy = grid.cell_to_world(0, 0)
        w = np.array([cx, cy]) + rotate(points_xy, psi)
        r, c = grid.world_to_cell(w[:, 0], w[:, 1])
        return np.stack([r, c], axis=-1)


@dataclass(frozen=True)
class SeparableBlock:
    """Part of a kernel that is a product: offsets ``base + i·cross + j·along`` for i in
    ``cross_steps`` and j in ``along_steps``, value ``along_values[j]`` (independent of i)."""

    base: tuple[int, int]
    cross: tuple[int, int]
    along: tuple[int, int]
    cross_steps: np.ndarray
    along_steps: np.ndarray
    along_values: np.ndarray  # float32


def separable_blocks(offsets: np.ndarray, values: np.ndarray, k: int) -> list[SeparableBlock]:
    """The kernel (``offsets`` (K, 2), ``values`` (K,), −inf = not in it) of map heading
    channel ``k`` (ψ = k·45°) as separable blocks.

    Axis headings: one block, cross along the other grid axis. Diagonals: the cells with
    d_row + d_col even and odd form two blocks, steps (1, ∓1) across and (1, ±1) along.
    Raises if the kernel is not such a product (a bug: its tests depend only on |s| and |t|).
    """
    keep = np.isfinite(values)
    offsets, values = offsets[keep], values[keep]
    k = k % 4
    if k == 0:
        layouts = [((0, 0), (1, 0), (0, 1))]
    elif k == 2:
        layouts = [((0, 0), (0, 1), (1, 0))]
    elif k == 1:  # heading 45°: along (1, 1), across (1, -1)
        layouts = [((0, 0), (1, -1), (1, 1)), ((1, 0), (1, -1), (1, 1))]
    else:  # heading 135°: along (1, -1), across (1, 1)
        layouts = [((0, 0), (1, 1), (1, -1)), ((1, 0), (1, 1), (1, -1))]
    blocks, used = [], 0
    for base, cross, along in layouts:
        rel = offsets - np.array(base)
        # Solve rel = i·cross + j·along (cross ⊥ along, both with |components| ≤ 1).
        cross_v, along_v = np.array(cross), np.array(along)
        i2 = rel @ cross_v
        j2 = rel @ along_v
        n_c, n_a = cross_v @ cross_v, along_v @ along_v
        mine = (i2 % n_c == 0) & (j2 % n_a == 0)
        if len(layouts) == 2:  # diagonal: the block of the parity of d_row + d_col - base
            mine &= rel.sum(axis=1) % 2 == 0
        i, j = i2[mine] // n_c, j2[mine] // n_a
        v = values[mine]
        used += int(mine.sum())
        if not mine.any():
            continue
        cross_steps = np.unique(i)
        along_steps = np.unique(j)
        table = {(int(a), int(b)): float(c) for a, b, c in zip(i, j, v, strict=True)}
        along_values = []
        for jj in along_steps:
            vals = [table.get((int(ii), int(jj))) for ii in cross_steps]
            if any(x is None for x in vals) or len(set(vals)) != 1:
                raise AssertionError(f"ACE kernel of heading channel {k} is not separable")
            along_values.append(vals[0])
        blocks.append(
            SeparableBlock(
                base, cross, along, cross_steps, along_steps, np.array(along_values, np.float32)
            )
        )
    if used != len(offsets):
        raise AssertionError(f"ACE kernel of heading channel {k}: offsets left unassigned")
    return blocks
