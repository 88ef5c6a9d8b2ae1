"""ACE, one pose at a time, written plainly: the reference the vectorized code is tested on.

Slow on purpose (pure Python loops over cells). Do not use it outside tests and benchmarks.
Each wheel's bounds follow the rigid-wheel rest of :mod:`mlnav.ace.footprint` written out cell
by cell from the formulas (not from the footprint's kernel tables): the plane kernel's two
one-dimensional maxima by scanning their pieces, the heading margin's plane terms by sampling
the margin finely. Each state bound is the point kinematics evaluated at the corner of the
wheel-height box that the monotonicity argument names, rather than the closed-form interval
formulas of :func:`mlnav.ace.ace.propagate_bounds`. Only the reference plane's gradient
(:func:`mlnav.ace.ace.reference_gradient`) is shared: any gradient gives valid bounds.
"""

from __future__ import annotations

import math

import numpy as np

from mlnav.ace.ace import Ace, link_height_range, reference_gradient
from mlnav.ace.kinematics import bogie_pivot_height, rover_state
from mlnav.grid import CEILING_LAYER, VARIANCE_LAYER, Grid

_ROUND = 1e-9  # the footprint's rounding of offsets (m), so boundary cells read alike


def _heights(ace: Ace, grid: Grid, r: int, c: int) -> tuple[float | None, float | None]:
    """(upper, lower) height of cell (r, c): a known cell ± kσ; an occluded one (ceiling,
    None); anything else, off-map included, (None, None) — unbounded above, no support."""
    rows, cols = grid.shape
    if not (0 <= r < rows and 0 <= c < cols):
        return None, None
    h = float(grid.height[r, c])
    if not math.isnan(h):
        var = grid.layers.get(VARIANCE_LAYER)
        sigma = 0.0
        if var is not None and math.isfinite(float(var[r, c])):
            sigma = math.sqrt(max(float(var[r, c]), 0.0))
        m = float(np.float32(ace.params.noise_sigmas * sigma))
        return float(np.float32(h + m)), float(np.float32(h - m))
    ceiling = grid.layers.get(CEILING_LAYER)
    if ceiling is not None and not math.isnan(float(ceiling[r, c])):
        return float(ceiling[r, c]), None
    return None, None


def _cos_sin(psi: float) -> tuple[float, float]:
    """cos and sin of heading psi, exact at multiples of 45°."""
    eighth = psi / (math.pi / 4)
    if abs(eighth - round(eighth)) < 1e-12:
        k = round(eighth) % 8
        cs = [(1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1)][k]
        norm = math.sqrt(0.5) if k % 2 else 1.0
        return cs[0] * norm, cs[1] * norm
    return math.cos(psi), math.sin(psi)


def _st(dr: int, dc: int, psi: float, res: float) -> tuple[float, float]:
    """Signed s (along the heading), t (to its left) (m) of a cell offset."""
    cos, sin = _cos_sin(psi)
    dx, dy = dc * res, dr * res
    s = dx * cos + dy * sin
    t = -dx * sin + dy * cos
    return round(s / _ROUND) * _ROUND, round(t / _ROUND) * _ROUND


def _profile(s: float, radius: float) -> float:
    return math.sqrt(max(radius * radius - s * s, 0.0))


def _along(u: float, g: float, e_d: float, e_r: float, radius: float) -> float:
    """max over d in [−e_d, e_d], δ in [−e_r, e_r], |u − d − δ| ≤ R of
    sqrt(R² − (u − d − δ)²) − g·d. For v = d + δ the best d is the cheapest one, clip(v ∓ e_r)
    into [−e_d, e_d]; the objective in v is concave on each piece where that d is pinned or
    moves with v, and each piece's maximum is at its stationary point clipped into it."""
    e = e_d + e_r
    lo, hi = max(u - radius, -e), min(u + radius, e)
    if abs(u) > radius + e:
        return -math.inf
    if g >= 0:  # d = max(−e_d, v − e_r): pinned for v ≤ e_r − e_d
        pieces = [(lo, min(hi, e_r - e_d), u), (max(lo, e_r - e_d), hi, None)]
    else:  # d = min(e_d, v + e_r): pinned for v ≥ e_d − e_r
        pieces = [(max(lo, e_d - e_r), hi, u), (lo, min(hi, e_d - e_r), None)]
    best = -math.inf
    for a, b, stationary in pieces:
        if a > b:
            continue
        if stationary is None:  # d moves with v: d/dv sqrt(R² − (u − v)²) = g
            stationary = u - g * radius / math.sqrt(1.0 + g * g)
        v = min(max(stationary, a), b)
        d = max(-e_d, v - e_r) if g >= 0 else min(e_d, v + e_r)
        best = max(best, _profile(u - v, radius) - g * d)
    return best


def _across(u: float, g: float, e_d: float, e_r: float, half_w: float) -> float:
    """max over d in [−e_d, e_d] with |u − d − δ| ≤ w/2 for some |δ| ≤ e_r of −g·d."""
    if abs(u) > half_w + e_d + e_r:
        return -math.inf
    lo, hi = max(-e_d, u - e_r - half_w), min(e_d, u + e_r + half_w)
    return max(-g * lo, -g * hi)


def _plane_range(ace: Ace, g: tuple[float, float], bx: float, by: float, psi: float):
    """(min, max) of g·R(ψ')·(bx, by) over ψ' within the heading margin, sampled at 2001
    headings and the margin's ends (the sampling misses at most |g|·|b|·Δ²/8 ≈ 1e-10 m)."""
    m = ace.params.heading_margin
    vals = []
    for a in np.linspace(psi - m, psi + m, 2001):
        c, s = math.cos(a), math.sin(a)
        vals.append(g[0] * (c * bx - s * by) + g[1] * (s * bx + c * by))
    return min(vals), max(vals)


def wheel_bounds(
    ace: Ace, grid: Grid, x: float, y: float, psi: float, g: tuple[float, float] = (0.0, 0.0)
) -> tuple[float, float]:
    """(z⁻, z⁺) of a wheel centre nominally at world (x, y), heading psi, relative to the
    plane of gradient ``g`` through the centre of the wheel's cell: None-free floats, ±inf
    where a needed height is unknown."""
    fp, p = ace.footprint, ace.params
    res, radius, half_w = fp.resolution, fp.wheel_radius, fp.wheel_width / 2
    r0, c0 = (int(v) for v in grid.world_to_cell(np.array(x), np.array(y)))
    rot = math.hypot(radius, half_w) * math.sin(p.heading_margin)
    cos, sin = _cos_sin(psi)
    cell = 0.5 * res * (abs(cos) + abs(sin))  # the centre anywhere in its cell
    shift = p.sweep_margin + p.pose_margin
    g_s, g_t = g[0] * cos + g[1] * sin, -g[0] * sin + g[1] * cos
    reach = int(math.ceil(math.hypot(radius + shift + rot + res, half_w + shift + rot + res) / res))
    # Upper: every sample that a centre displaced by up to `shift` (and the cell) may rest on,
    # turned by up to the heading margin, at the highest its profile allows less what the
    # displacement climbs on the plane.
    e_d = shift + cell
    z_hi = -math.inf
    for dr in range(-reach, reach + 1):
        for dc in range(-reach, reach + 1):
            s, t = _st(dr, dc, psi, res)
            a = _along(s, g_s, e_d, rot, radius)
            b = _across(t, g_t, e_d, rot, half_w)
            if a > -math.inf and b > -math.inf:
                up, _ = _heights(ace, grid, r0 + dr, c0 + dc)
                if up is None:
                    return -math.inf, math.inf
                v = float(np.float32(np.float32(up) + np.float32(b)) + np.float32(a))
                z_hi = max(z_hi, float(np.float32(v)))
    # Lower: the least rest over lattice points covering every place the centre can be.
    step = p.lower_sample_cells * res
    cover = step / math.sqrt(2.0)
    e_lo = cover + rot
    lattice = (shift + res / math.sqrt(2.0) + cover) / step
    n = int(math.floor(lattice + 1e-9))
    z_lo = math.inf
    for i in range(-n, n + 1):
        for j in range(-n, n + 1):
            if i * i + j * j > lattice * lattice + 1e-9:
                continue
            rr, cc = r0 + i * p.lower_sample_cells, c0 + j * p.lower_sample_cells
            # The lattice point's offset, on the plane.
            climb = (g[0] * j + g[1] * i) * p.lower_sample_cells * res
            rest = -math.inf
            for dr in range(-reach, reach + 1):
                for dc in range(-reach, reach + 1):
                    s, t = (abs(v) for v in _st(dr, dc, psi, res))
                    if s + e_lo <= radius and t + e_lo <= half_w:
                        _, lo = _heights(ace, grid, rr + dr, cc + dc)
                        if lo is not None:
                            v = float(np.float32(_profile(s + e_lo, radius)))
                            rest = max(rest, float(np.float32(lo) + np.float32(v)))
            z_lo = min(z_lo, float(np.float32(rest) - np.float32(climb)))
    # A centre within `cover` of the lattice point climbs at most |g|·cover more.
    return z_lo - math.hypot(*g) * cover, z_hi


def _belly_max(
    grid: Grid, x: float, y: float, half: int, g: tuple[float, float] = (0.0, 0.0)
) -> float | None:
    """Highest upper height in the (2·half+1)² window around (x, y) relative to the plane of
    gradient ``g`` through the window's centre cell, None if unbounded."""
    r0, c0 = (int(v) for v in grid.world_to_cell(np.array(x), np.array(y)))
    best = -math.inf
    ceiling = grid.layers.get(CEILING_LAYER)
    rows, cols = grid.shape
    for r in range(r0 - half, r0 + half + 1):
        for c in range(c0 - half, c0 + half + 1):
            if not (0 <= r < rows and 0 <= c < cols):
                return None
            h = float(grid.height[r, c])
            if math.isnan(h):
                if ceiling is None or math.isnan(float(ceiling[r, c])):
                    return None
                h = float(ceiling[r, c])
            best = max(best, h - (g[0] * (c - c0) + g[1] * (r - r0)) * grid.resolution)
    return best


def _clearance(
    ace: Ace,
    belly_max: list[float],
    mean_zd_lo: float,
    pitch: tuple[float, float],
    roll: tuple[float, float],
    tilt: tuple[tuple[float, float], tuple[float, float]] = ((0.0, 0.0), (0.0, 0.0)),
) -> float:
    """Belly clearance bound: per rectangle, the lowest pan corner above the reference plane
    over the (pitch, roll, plane tilt) box (each term at its own worst case) minus the
    highest terrain above that plane in the rectangle's window."""
    rover, fp = ace.rover, ace.footprint
    (pitch_min, pitch_max), (roll_lo, roll_hi) = pitch, roll
    dx, _, dz = rover.diff_pivot
    c0 = rover.belly_height
    nearest_pitch = min(abs(pitch_min), abs(pitch_max))
    cos_pitch = 1.0 if pitch_min <= 0 <= pitch_max else math.cos(nearest_pitch)
    cos_roll = 1.0 if roll_lo <= 0 <= roll_hi else math.cos(min(abs(roll_lo), abs(roll_hi)))
    ex, ey = fp.belly_edges_x, fp.belly_edges_y
    clearance = math.inf
    for ix in range(fp.belly_nx):
        for iy in range(fp.belly_ny):
            pan_low = math.inf
            for xb in (ex[ix], ex[ix + 1]):
                for yb in (ey[iy], ey[iy + 1]):
                    for th in (pitch_min, pitch_max):
                        for ph in (roll_lo, roll_hi):
                            z = mean_zd_lo + (xb - dx) * math.sin(th) + yb * math.sin(ph)
                            z += (c0 - dz) * cos_pitch * cos_roll
                            # The plane under the pan point, its slopes at their worst.
                            z -= max(xb * a for a in tilt[0]) + max(yb * b for b in tilt[1])
                            pan_low = min(pan_low, z)
            clearance = min(clearance, pan_low - belly_max[ix * fp.belly_ny + iy])
    return clearance


def ace_pose_reference(ace: Ace, grid: Grid, x: float, y: float, psi: float) -> dict:
    """ACE of one pose; returns a dict with the fields of :class:`~mlnav.ace.ace.AceResult`."""
    rover, fp, lim = ace.rover, ace.footprint, ace.rover.limits
    c, s = math.cos(psi), math.sin(psi)

    def world(bx: float, by: float) -> tuple[float, float]:
        return x + c * bx - s * by, y + s * bx + c * by

    rows, cols = grid.shape
    g = reference_gradient(grid)

    def plane_from_pose(r: int, cc: int) -> float:
        """g·(centre of cell (r, cc) − the pose's position)."""
        cx, cy = (float(v) for v in grid.cell_to_world(np.array(r), np.array(cc)))
        return g[0] * (cx - x) + g[1] * (cy - y)

    unknown = False
    lo, hi = [], []
    # A side's mean lateral offset carries the heading margin's shift common to its wheels.
    side_y = [float(np.mean(fp.wheel_xy[:3, 1])), float(np.mean(fp.wheel_xy[3:, 1]))]
    side_shift = [_plane_range(ace, g, 0.0, yy, psi) for yy in side_y]  # (lo, hi) per side
    for i, (bx, by) in enumerate(fp.wheel_xy):
        wx, wy = world(bx, by)
        r, cc = (int(v) for v in grid.world_to_cell(np.array(wx), np.array(wy)))
        if not (fp.reach <= r < rows - fp.reach and fp.reach <= cc < cols - fp.reach):
            unknown = True
            continue
        a, b = wheel_bounds(ace, grid, wx, wy, psi, g)
        unknown |= not (math.isfinite(a) and math.isfinite(b))
        # Relative to the plane through the pose: the cell's place and the wheel's offset.
        body_lo, body_hi = _plane_range(ace, g, bx, by - side_y[i // 3], psi)
        lo.append(a - plane_from_pose(r, cc) + body_lo)
        hi.append(b - plane_from_pose(r, cc) + body_hi)
    belly_max = []  # per belly rectangle, footprint.belly_xy order
    for bx, by in fp.belly_xy:
        wx, wy = world(bx, by)
        r, cc = (int(v) for v in grid.world_to_cell(np.array(wx), np.array(wy)))
        h = fp.belly_half
        if not (h <= r < rows - h and h <= cc < cols - h):
            unknown = True
            continue
        m = _belly_max(grid, wx, wy, fp.belly_half, g)
        unknown |= m is None
        if m is not None:  # relative to the plane through the pose
            m -= plane_from_pose(r, cc)
        belly_max.append(m)
    if unknown:
        return {"passed": False, "unknown": True}

    def state(left: str, right: str, shift: str = ""):
        """Point kinematics with each side's (front, middle, rear) taken '+' (hi) or '-' (lo),
        and with ``shift`` ('+'/'-' for left, right) each side's shift added at that end."""
        z = [(hi if sign == "+" else lo)[i] for i, sign in enumerate(left + right)]
        for side, sign in enumerate(shift):
            for i in range(3 * side, 3 * side + 3):
                z[i] += side_shift[side][1 if sign == "+" else 0]
        return rover_state(rover, np.array(z))

    pitch_max = float(state("+--", "+--").pitch)  # front up, middle/rear down: nose up
    pitch_min = float(state("-++", "-++").pitch)
    roll_hi = float(state("+++", "---", "+-").roll)  # left high, right low
    roll_lo = float(state("---", "+++", "-+").roll)
    rocker = max(abs(float(state("+--", "-++").rocker)), abs(float(state("-++", "+--").rocker)))
    bogie = max(
        abs(float(state("-+-", "---").bogie_left)),
        abs(float(state("+-+", "---").bogie_left)),
        abs(float(state("---", "-+-").bogie_right)),
        abs(float(state("---", "+-+").bogie_right)),
    )
    roll = max(roll_hi, -roll_lo)
    pitch = max(pitch_max, -pitch_min)
    tilt = math.acos(math.cos(pitch) * math.cos(roll))

    zd_lo = state("---", "---", "--").z_diff
    mean_zd_lo = 0.5 * (float(zd_lo[0]) + float(zd_lo[1]))
    # The plane's rise per metre along the heading and to its left, over the heading margin.
    plane_tilt = (_plane_range(ace, g, 1.0, 0.0, psi), _plane_range(ace, g, 0.0, 1.0, psi))
    clearance = _clearance(
        ace, belly_max, mean_zd_lo, (pitch_min, pitch_max), (roll_lo, roll_hi), plane_tilt
    )
    wheel_drop = max(h - l for h, l in zip(hi, lo, strict=True))

    # The mechanical range: each link within MECHANICAL_RANGE of its flat-ground angle at
    # every corner of the box (the extreme differences along R-M and B-F sit at these corners).
    (b_lo, b_hi), (d_lo, d_hi) = link_height_range(rover)
    geometry = False
    for p in ("--+", "-+-", "-++", "+--", "+++", "---"):
        z = [(hi if sign == "+" else lo)[i] for i, sign in enumerate(p + p)]
        for side in (0, 3):
            zf, zm, zr = z[side], z[side + 1], z[side + 2]
            zb = float(bogie_pivot_height(rover, np.array(zm), np.array(zr)))
            geometry |= not b_lo <= zr - zm <= b_hi
            geometry |= not d_lo <= zb - zf <= d_hi

    passed = (
        not geometry
        and roll <= lim.roll
        and pitch <= lim.pitch
        and tilt <= lim.tilt
        and rocker <= lim.rocker
        and bogie <= lim.bogie
        and clearance >= lim.min_clearance
        and (lim.max_wheel_drop is None or wheel_drop <= lim.max_wheel_drop)
    )
    return {
        "passed": passed,
        "unknown": False,
        "roll_min": roll_lo,
        "roll_max": roll_hi,
        "pitch_min": pitch_min,
        "pitch_max": pitch_max,
        "tilt": tilt,
        "rocker": rocker,
        "bogie": bogie,
        "clearance": clearance,
        "wheel_drop": wheel_drop,
    }
