"""ACE's decision margin: how far a pose is from flipping its pass/fail label.

ACE's label thresholds continuous bounds (roll, pitch, tilt, rocker, bogie, belly clearance)
at hard limits, so a pose 1 % inside a limit and one 50 % inside it carry the same label. The
margin keeps that distance. Each check's bound is measured against its limit relative to the
limit's scale: the limit itself for the angles, and for clearance the margin between the
flat-ground clearance and its limit (as ACE's cost does). Per pose:

- passing: the least slack over the checks, as a negative number (−0.02: 2 % from failing);
- failing: the largest violation, positive (every violated limit must be cleared to pass);
- NaN where no limit decides the label: an unknown cell in a window, or wheel heights that
  admit no rocker-bogie configuration.

So ``margin > 0`` is exactly ACE's failure wherever the margin is defined. Used as an
auxiliary regression target of the learned heuristic (``train.margin_weight``) and to bin a
heuristic's errors by their distance to the decision boundary
(``benchmarks/bench_heuristic_errors.py``).
"""

from __future__ import annotations

import numpy as np

from mlnav.ace.ace import FAIL_GEOMETRY, FAIL_UNKNOWN, AceResult
from mlnav.ace.rover import Rover


def decision_margin(result: AceResult, rover: Rover) -> np.ndarray:
    """Signed relative distance to ACE's decision boundary, the shape of ``result.passed``
    (float32; > 0 fails, ≤ 0 passes, NaN undecided by a limit). ``result`` needs its bounds
    (``Ace.map(grid)`` or ``Ace.poses``, not ``bounds=False``)."""
    if result.clearance.shape != result.passed.shape:
        raise ValueError(
            "the decision margin needs ACE's bounds: compute the map with Ace.map(grid), "
            "not Ace.map(grid, bounds=False)"
        )
    lim = rover.limits
    usage = [
        (result.roll - lim.roll) / lim.roll,
        (result.pitch - lim.pitch) / lim.pitch,
        (result.tilt - lim.tilt) / lim.tilt,
        (result.rocker - lim.rocker) / lim.rocker,
        (result.bogie - lim.bogie) / lim.bogie,
        (lim.min_clearance - result.clearance) / (rover.belly_height - lim.min_clearance),
    ]
    if lim.max_wheel_drop is not None:
        usage.append((result.wheel_drop - lim.max_wheel_drop) / lim.max_wheel_drop)
    worst = np.max(np.stack(usage), axis=0)  # > 0: the most violated check fails
    # A pass's worst usage is its least slack, negated; a fail's is its largest violation.
    undecided = (result.fail_bits & (FAIL_UNKNOWN | FAIL_GEOMETRY)) != 0
    return np.where(undecided, np.float32(np.nan), worst).astype(np.float32)
