"""ACE, one pose at a time, written plainly: the reference the vectorized code is tested on.

Slow on purpose (pure Python loops over cells). Do not use it outside tests and benchmarks.
Each wheel's bounds follow the rigid-wheel rest of :mod:`mlnav.ace.footprint` written out cell
by cell from the formulas (not from the footprint's kernel tables); each state bound is the
point kinematics evaluated at the corner of the wheel-height box that the monotonicity
argument names, rather than the closed-form interval formulas of
:func:`mlnav.ace.ace.propagate_bounds`.
"""

from __future__ import annotations

import math

import numpy as np

from mlnav.ace.ace import Ace, link_height_range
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
    """|s|, |t| (m) of a cell offset in the frame of heading psi."""
    cos, sin = _cos_sin(psi)
    dx, dy = dc * res, dr * res
    s = abs(dx * cos + dy * sin)
    t = abs(-dx * sin + dy * cos)
    return round(s / _ROUND) * _ROUND, round(t / _ROUND) * _ROUND


def _profile(s: float, radius: float) -> float:
    return math.sqrt(max(radius * radius - s * s, 0.0))


def wheel_bounds(ace: Ace, grid: Grid, x: float, y: float, psi: float) -> tuple[float, float]:
    """(z⁻, z⁺) of a wheel centre nominally at world (x, y), heading psi: None-free floats,
    ±inf where a needed height is unknown."""
    fp, p = ace.footprint, ace.params
    res, radius, half_w = fp.resolution, fp.wheel_radius, fp.wheel_width / 2
    r0, c0 = (int(v) for v in grid.world_to_cell(np.array(x), np.array(y)))
    rot = math.hypot(radius, half_w) * math.sin(p.heading_margin)
    cos, sin = _cos_sin(psi)
    cell = 0.5 * res * (abs(cos) + abs(sin))  # the centre anywhere in its cell
    shift = p.sweep_margin + p.pose_margin
    reach = int(math.ceil(math.hypot(radius + shift + rot + res, half_w + shift + rot + res) / res))
    # Upper: every sample that a centre within `shift` (and the cell) may rest on, turned by
    # up to the heading margin, at the highest its profile allows.
    e_up = shift + rot + cell
    z_hi = -math.inf
    for dr in range(-reach, reach + 1):
        for dc in range(-reach, reach + 1):
            s, t = _st(dr, dc, psi, res)
            if s <= radius + e_up and t <= half_w + e_up:
                up, _ = _heights(ace, grid, r0 + dr, c0 + dc)
                if up is None:
                    return -math.inf, math.inf
                v = float(np.float32(_profile(max(s - e_up, 0.0), radius)))
                z_hi = max(z_hi, float(np.float32(up) + np.float32(v)))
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
            rest = -math.inf
            for dr in range(-reach, reach + 1):
                for dc in range(-reach, reach + 1):
                    s, t = _st(dr, dc, psi, res)
                    if s + e_lo <= radius and t + e_lo <= half_w:
                        _, lo = _heights(ace, grid, rr + dr, cc + dc)
                        if lo is not None:
                            v = float(np.float32(_profile(s + e_lo, radius)))
                            rest = max(rest, float(np.float32(lo) + np.float32(v)))
            z_lo = min(z_lo, rest)
    return z_lo, z_hi


def _belly_max(grid: Grid, x: float, y: float, half: int) -> float | None:
    """Highest upper height in the (2·half+1)² window around (x, y), None if unbounded."""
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
            best = max(best, h)
    return best


def _clearance(
    ace: Ace,
    belly_max: list[float],
    mean_zd_lo: float,
    pitch: tuple[float, float],
    roll: tuple[float, float],
) -> float:
    """Belly clearance bound: per rectangle, the lowest pan corner over the (pitch, roll) box
    (each term at its own worst case) minus the highest terrain in that rectangle's window."""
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
    unknown = False
    lo, hi = [], []
    for bx, by in fp.wheel_xy:
        wx, wy = world(bx, by)
        r, cc = (int(v) for v in grid.world_to_cell(np.array(wx), np.array(wy)))
        if not (fp.reach <= r < rows - fp.reach and fp.reach <= cc < cols - fp.reach):
            unknown = True
            continue
        a, b = wheel_bounds(ace, grid, wx, wy, psi)
        unknown |= not (math.isfinite(a) and math.isfinite(b))
        lo.append(a)
        hi.append(b)
    belly_max = []  # per belly rectangle, footprint.belly_xy order
    for bx, by in fp.belly_xy:
        wx, wy = world(bx, by)
        r, cc = (int(v) for v in grid.world_to_cell(np.array(wx), np.array(wy)))
        h = fp.belly_half
        if not (h <= r < rows - h and h <= cc < cols - h):
            unknown = True
            continue
        m = _belly_max(grid, wx, wy, fp.belly_half)
        unknown |= m is None
        belly_max.append(m)
    if unknown:
        return {"passed": False, "unknown": True}

    def state(left: str, right: str):
        """Point kinematics with each side's (front, middle, rear) taken '+' (hi) or '-' (lo)."""
        z = [(hi if sign == "+" else lo)[i] for i, sign in enumerate(left + right)]
        return rover_state(rover, np.array(z))

    pitch_max = float(state("+--", "+--").pitch)  # front up, middle/rear down: nose up
    pitch_min = float(state("-++", "-++").pitch)
    roll_hi = float(state("+++", "---").roll)  # left high, right low
    roll_lo = float(state("---", "+++").roll)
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

    zd_lo = state("---", "---").z_diff
    mean_zd_lo = 0.5 * (float(zd_lo[0]) + float(zd_lo[1]))
    clearance = _clearance(ace, belly_max, mean_zd_lo, (pitch_min, pitch_max), (roll_lo, roll_hi))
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
