"""ACE, one pose at a time, written plainly: the reference the vectorized code is tested on.

Slow on purpose (pure Python loops over window cells). Do not use it outside tests and
benchmarks. Wheel windows are read cell by cell; each state bound is the point kinematics
evaluated at the corner of the wheel-height box that the monotonicity argument names, rather
than the closed-form interval formulas of :func:`mlnav.ace.ace.propagate_bounds`.
"""

from __future__ import annotations

import math

import numpy as np

from mlnav.ace.ace import Ace
from mlnav.ace.kinematics import rover_state
from mlnav.grid import CEILING_LAYER, Grid


def _bridged_lower(grid: Grid, r: int, c: int, bridges) -> float | None:
    """Lower bound on a wheel resting over occluded cell (r, c) from seen cells near it
    (:func:`mlnav.ace.ace.bridge_sags`): the best over the bridge radii, or None."""
    best = None
    rows, cols = grid.shape
    for rho, sag in bridges:
        near = math.inf
        for dr in range(-rho, rho + 1):
            for dc in range(-rho, rho + 1):
                rr, cc = r + dr, c + dc
                if dr * dr + dc * dc > rho * rho or not (0 <= rr < rows and 0 <= cc < cols):
                    continue
                if not math.isnan(grid.height[rr, cc]):
                    near = min(near, float(grid.height[rr, cc]))
        if near < math.inf:
            bound = float(np.float32(near) - np.float32(sag))
            best = bound if best is None else max(best, bound)
    return best


def _window(
    grid: Grid, x: float, y: float, half: int, hole_depth: float, bridges=()
) -> tuple[float, float, bool]:
    """(min, max, unbounded) of the terrain in the (2·half+1)² window around (x, y).

    Occluded cells (finite ``ceiling`` layer) count at their ceiling for the max; for the min
    a bridged one counts at its bridge bound, any other as up to ``hole_depth`` below the
    lowest known cell; other unknown or off-map cells make the window unbounded, as does a
    window without any known cell.
    """
    r0, c0 = grid.world_to_cell(np.array(x), np.array(y))
    ceiling = grid.layers.get(CEILING_LAYER)
    lo, hi, unbounded, occluded = math.inf, -math.inf, False, False
    bridged_lo = math.inf
    rows, cols = grid.shape
    for r in range(int(r0) - half, int(r0) + half + 1):
        for c in range(int(c0) - half, int(c0) + half + 1):
            if not (0 <= r < rows and 0 <= c < cols):
                unbounded = True
            elif not math.isnan(grid.height[r, c]):
                v = float(grid.height[r, c])
                lo, hi = min(lo, v), max(hi, v)
            elif ceiling is not None and not math.isnan(ceiling[r, c]):
                hi = max(hi, float(ceiling[r, c]))
                bound = _bridged_lower(grid, r, c, bridges)
                if bound is None:
                    occluded = True
                else:
                    bridged_lo = min(bridged_lo, bound)
            else:
                unbounded = True
    if lo == math.inf:
        unbounded = True
        return lo, hi, unbounded
    known_lo = lo
    lo = min(lo, bridged_lo)
    if occluded:
        lo = min(lo, known_lo - hole_depth)
    return lo, hi, unbounded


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

    hole = ace.params.occluded_hole_depth
    lo, hi, unknown = [], [], False
    for bx, by in fp.wheel_xy:
        a, b, u = _window(grid, *world(bx, by), fp.wheel_half, hole, ace.bridges)
        lo.append(a + rover.wheel_radius)
        hi.append(b + rover.wheel_radius)
        unknown |= u
    belly_max = []  # per belly rectangle, footprint.belly_xy order
    for bx, by in fp.belly_xy:
        _, b, u = _window(grid, *world(bx, by), fp.belly_half, math.inf)
        belly_max.append(b)
        unknown |= u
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

    # The extreme height differences along each link (R-M, B-F, both signs) sit at these corners.
    geometry = any(bool(state(p, p).link_overstretched) for p in ("--+", "-+-", "-++", "+--"))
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
