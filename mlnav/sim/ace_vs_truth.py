"""ACE measured against the truth: poses it passes that are truly unsafe, and true states
outside its bounds (the conservativeness property of docs/concepts.md, ACE)."""

from __future__ import annotations

import numpy as np

from mlnav.ace.ace import FAIL_UNKNOWN, AceResult
from mlnav.sim.truth import TruthState

# Quantities whose true value must lie inside ACE's bounds, in report order.
BOUND_NAMES = ("roll", "pitch", "tilt", "rocker", "bogie", "clearance")


def escapes(ace: AceResult, truth: TruthState, slack: float = 1e-6) -> dict[str, np.ndarray]:
    """Boolean masks (K,) of ACE's failures against the truth at the same K poses.

    ``violation``: ACE passes, the truth is unsafe. Per quantity of :data:`BOUND_NAMES`: the
    true value lies outside ACE's bound by more than ``slack`` (rad or m), counted only where
    ACE's result is known (no ``FAIL_UNKNOWN``) and the truth's footprints are on the map.
    """
    known = ((np.asarray(ace.fail_bits) & FAIL_UNKNOWN) == 0) & ~truth.off_map
    out = {
        "violation": np.asarray(ace.passed) & ~truth.safe,
        "roll": (truth.roll < ace.roll_min - slack) | (truth.roll > ace.roll_max + slack),
        "pitch": (truth.pitch < ace.pitch_min - slack) | (truth.pitch > ace.pitch_max + slack),
        "tilt": truth.tilt > ace.tilt + slack,
        "rocker": truth.rocker > ace.rocker + slack,
        "bogie": truth.bogie > ace.bogie + slack,
        "clearance": truth.clearance < ace.clearance - slack,
    }
    for name in BOUND_NAMES:
        out[name] &= known
    return out
