"""Where ACE looks on the map, and what each cell there says about a wheel's height.

The rigid-wheel rest (docs/concepts.md, ACE). A wheel is a rigid cylinder of radius R and width w
whose axis lies across the heading. Dropped onto terrain samples h(q) it rests with its centre at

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

The rover moves rigidly. Its attitude does not change when every wheel height moves by the
same amount, so ACE bounds the wheel heights *relative to a reference plane* of gradient g
(the map's fitted slope, :func:`mlnav.ace.ace.reference_gradient`) carried with the rover:
the quantity bounded is z_i − g·(o − p), o the rover's true position and p the checked one.
A centre displaced by d from its cell centre then costs − g·d, and a sample u of the
footprint enters the upper bound as h(u) + max over (d, rotation δ) of
[sqrt(R² − s²) − g·d], s = u − d − δ: the *plane kernel* (:meth:`Footprint.upper_parts`),
the sum of a part along the heading and a part across it. On a plane of gradient g the
upper bound is then the true rest whatever the displacement; the lower bound adds
−g·(lattice offset) to each lattice point (:meth:`Footprint.lattice_values`) and loses only
|g|·cover. What is left is per wheel and exact: − g·(cell centre − p) + g·R(ψ')·r_i, the
wheel's body offset r_i turned by a heading ψ' within the margin
(:func:`plane_range`). For g = 0 every formula is the plain rest.

Every kernel depends on the offset's place in the heading's frame only, and turning the
frame by 180° flips offset and gradient together, so headings ψ and ψ + 180° share it; for
ψ a multiple of 45° it is a sum of a part across the heading and a part along it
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
    """Signed s, t (m) of cell offsets (K, 2) = (d_row, d_col) in the frame of heading(s)
    ``psi`` (s along the heading, t to its left; scalar → (K,), (N,) → (N, K)), rounded to
    ``_ROUND_M``."""
    c, s = heading_cos_sin(psi)
    c, s = np.asarray(c)[..., None], np.asarray(s)[..., None]
    dx, dy = offsets[:, 1] * resolution, offsets[:, 0] * resolution  # rows grow with y
    along = np.round((dx * c + dy * s) / _ROUND_M) * _ROUND_M
    across = np.round((-dx * s + dy * c) / _ROUND_M) * _ROUND_M
    return along, across


def gradient_in_heading_frame(gradient, psi) -> tuple[np.ndarray, np.ndarray]:
    """(g_s, g_t): the gradient's components along heading ``psi`` and to its left."""
    c, s = heading_cos_sin(psi)
    gx, gy = gradient
    return gx * c + gy * s, -gx * s + gy * c


def plane_along(u, g, e_d, e_r, radius) -> np.ndarray:
    """Along-heading part of the plane kernel at signed offset ``u`` (m):

        max over d in [−e_d, e_d], δ in [−e_r, e_r], |s| ≤ R of sqrt(R² − s²) − g·d,
        s = u − d − δ

    (d the centre's displacement, paid along the plane; δ the rotation's, free), −inf where
    no (d, δ) reaches. Closed form: with v = d + δ the best d is the one that costs least, so
    the objective is concave and piecewise in v (d pinned at −e_d, then d = v − e_r), and
    each piece peaks at its clipped stationary point. For g = 0 it is sqrt(R² − (|u| − e)²),
    e = e_d + e_r.
    """
    u, g = np.broadcast_arrays(np.asarray(u, np.float64), np.asarray(g, np.float64))
    e_d, e_r = np.asarray(e_d, np.float64), float(e_r)
    flip = g < 0  # A(u; g) = A(−u; −g): solve for g ≥ 0
    u, g = np.where(flip, -u, u), np.abs(g)
    e = e_d + e_r
    v_lo, v_hi = np.maximum(u - radius, -e), np.minimum(u + radius, e)
    b = e_r - e_d  # d = −e_d up to v = b, then d = v − e_r
    hi1 = np.minimum(v_hi, b)
    v1 = np.clip(u, v_lo, np.maximum(hi1, v_lo))
    f1 = np.where(v_lo <= hi1, profile(u - v1, radius) + g * e_d, -np.inf)
    lo2 = np.maximum(v_lo, b)
    w = g * radius / np.sqrt(1.0 + g * g)  # where d/dv sqrt(R² − (u − v)²) = g
    v2 = np.clip(u - w, lo2, np.maximum(v_hi, lo2))
    f2 = np.where(lo2 <= v_hi, profile(u - v2, radius) - g * (v2 - e_r), -np.inf)
    return np.where(np.abs(u) <= radius + e, np.maximum(f1, f2), -np.inf)


def plane_across(u, g, e_d, e_r, half_width) -> np.ndarray:
    """Across-heading part of the plane kernel: max over d in [−e_d, e_d] with
    |u − d − δ| ≤ w/2 for some δ in [−e_r, e_r] of −g·d; −inf where none. 0 inside for g = 0."""
    u, g = np.broadcast_arrays(np.asarray(u, np.float64), np.asarray(g, np.float64))
    e_d = np.asarray(e_d, np.float64)
    lo = np.maximum(-e_d, u - e_r - half_width)
    hi = np.minimum(e_d, u + e_r + half_width)
    value = np.maximum(-g * lo, -g * hi)
    return np.where(np.abs(u) <= half_width + e_d + e_r, value, -np.inf)


def plane_at_offsets(gradient, offsets: np.ndarray, resolution: float) -> np.ndarray:
    """g·(world offset) (m) of (..., 2) (d_row, d_col) cell offsets (rows grow with y)."""
    gx, gy = gradient
    return (gx * offsets[..., 1] + gy * offsets[..., 0]) * resolution


def plane_range(points_xy: np.ndarray, psi, gradient, margin: float):
    """(lo, hi): the range of g·R(ψ')·p over headings ψ' within ``margin`` of ``psi`` for
    body points ``points_xy`` (P, 2); scalar ψ → (P,), (N,) → (N, P). m."""
    gx, gy = gradient
    px, py = points_xy[:, 0], points_xy[:, 1]
    amp = math.hypot(gx, gy) * np.hypot(px, py)
    phase = np.asarray(psi, np.float64)[..., None] + np.arctan2(py, px) - math.atan2(gy, gx)
    phase = np.angle(np.exp(1j * phase))  # wrapped to (−π, π]
    ends = np.stack([np.cos(phase - margin), np.cos(phase + margin)])
    hi = np.where(np.abs(phase) <= margin, 1.0, ends.max(axis=0))
    lo = np.where(math.pi - np.abs(phase) <= margin, -1.0, ends.min(axis=0))
    return amp * lo, amp * hi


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
    heading_margin: float  # rad, how far the true heading may be from the checked one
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
            heading_margin=heading_margin,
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

    def upper_parts(self, psi, gradient=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
        """The plane kernel over :attr:`upper_offsets` at heading(s) ``psi`` as (along, across)
        parts, whose sum is the most a sample there can hold the wheel centre above itself
        relative to the reference plane (m); −inf (in both) where it cannot touch the wheel.
        Scalar ψ → (K,) each, (N,) → (N, K); float32."""
        along, across = _along_across(self.upper_offsets, psi, self.resolution)
        e_d = self.shift + np.asarray(self.cell_term(psi))[..., None]
        e_r = self.rotation
        g_s, g_t = gradient_in_heading_frame(gradient, psi)
        g_s, g_t = np.asarray(g_s)[..., None], np.asarray(g_t)[..., None]
        a = plane_along(along, g_s, e_d, e_r, self.wheel_radius)
        c = plane_across(across, g_t, e_d, e_r, self.wheel_width / 2)
        inside = np.isfinite(a) & np.isfinite(c)
        a, c = np.where(inside, a, -np.inf), np.where(inside, c, -np.inf)
        return a.astype(np.float32), c.astype(np.float32)

    def lower_values(self, psi) -> np.ndarray:
        """Lower-kernel values over :attr:`lower_offsets` at heading(s) ``psi``: the least a
        sample there holds the wheel centre above itself (m) for a centre within ``cover`` of
        the kernel's point, −inf where the sample may lie outside the footprint."""
        along, across = (np.abs(a) for a in _along_across(self.lower_offsets, psi, self.resolution))
        e = self.cover + self.rotation
        r, hw = self.wheel_radius, self.wheel_width / 2
        inside = (along + e <= r) & (across + e <= hw)
        value = profile(along + e, r)
        return np.where(inside, value, -np.inf).astype(np.float32)

    @property
    def side_y(self) -> np.ndarray:
        """(2,) mean body y (m) of the left and right wheels."""
        y = self.wheel_xy[:, 1]
        return np.array([y[:3].mean(), y[3:].mean()])

    def wheel_plane_range(self, psi, gradient) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) of g·R(ψ')·(r_i − (0, ȳ)) over the heading margin: each wheel's body
        offset on the reference plane, less its side's mean lateral offset ȳ (m), which
        :meth:`side_plane_range` carries; scalar ψ → (6,), (N,) → (N, 6)."""
        rel = self.wheel_xy - np.repeat(np.stack([np.zeros(2), self.side_y], axis=1), 3, axis=0)
        return plane_range(rel, psi, gradient, self.heading_margin)

    def side_plane_range(self, psi, gradient) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) of g·R(ψ')·(0, ȳ) over the heading margin for the left and right sides:
        a shift common to a side's three wheels, which turns the rover's roll but none of a
        side's link angles (m); scalar ψ → (2,), (N,) → (N, 2)."""
        points = np.stack([np.zeros(2), self.side_y], axis=1)
        return plane_range(points, psi, gradient, self.heading_margin)

    def plane_tilt(self, psi, gradient) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) of the reference plane's rise per metre along the heading and to its left,
        over the heading margin: the plane that the belly pan's clearance is read against;
        scalar ψ → (2,), (N,) → (N, 2)."""
        return plane_range(np.eye(2), psi, gradient, self.heading_margin)

    def lattice_values(self, gradient) -> np.ndarray:
        """(S,) −g·(lattice offset) (m) of :attr:`lower_samples`: a lower rest at a lattice
        point, moved onto the reference plane of the wheel's cell."""
        return -plane_at_offsets(gradient, self.lower_samples, self.resolution)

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
    """Part of a kernel that is a sum over a product set: offsets ``base + i·cross + j·along``
    for i in ``cross_steps`` and j in ``along_steps``, value ``cross_values[i] +
    along_values[j]``."""

    base: tuple[int, int]
    cross: tuple[int, int]
    along: tuple[int, int]
    cross_steps: np.ndarray
    along_steps: np.ndarray
    cross_values: np.ndarray  # float32
    along_values: np.ndarray  # float32


def separable_blocks(
    offsets: np.ndarray, along_part: np.ndarray, cross_part: np.ndarray, k: int
) -> list[SeparableBlock]:
    """The kernel (``offsets`` (K, 2), value ``along_part + cross_part``, −inf = not in it) of
    map heading channel ``k`` (ψ = k·45°) as separable blocks.

    Axis headings: one block, cross along the other grid axis. Diagonals: the cells with
    d_row + d_col even and odd form two blocks, steps (1, ∓1) across and (1, ±1) along.
    Raises if the kernel is not such a sum (a bug: each part depends on one coordinate of the
    heading's frame).
    """
    keep = np.isfinite(along_part) & np.isfinite(cross_part)
    offsets, along_part, cross_part = offsets[keep], along_part[keep], cross_part[keep]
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
        used += int(mine.sum())
        if not mine.any():
            continue
        cross_steps, i_idx = np.unique(i, return_inverse=True)
        along_steps, j_idx = np.unique(j, return_inverse=True)
        cross_values = np.full(len(cross_steps), np.nan, np.float32)
        along_values = np.full(len(along_steps), np.nan, np.float32)
        cross_values[i_idx] = cross_part[mine]
        along_values[j_idx] = along_part[mine]
        if (
            len(i) != len(cross_steps) * len(along_steps)
            or not np.array_equal(cross_values[i_idx], cross_part[mine])
            or not np.array_equal(along_values[j_idx], along_part[mine])
        ):
            raise AssertionError(f"ACE kernel of heading channel {k} is not separable")
        blocks.append(
            SeparableBlock(base, cross, along, cross_steps, along_steps, cross_values, along_values)
        )
    if used != len(offsets):
        raise AssertionError(f"ACE kernel of heading channel {k}: offsets left unassigned")
    return blocks
