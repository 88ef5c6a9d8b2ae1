"""Conservativeness of ACE against the simulator's independent truth (docs/concepts.md: ACE;
The closed loop).

Each example is one fully known terrain (a plane of 0-25° at a random azimuth, ellipsoid
rocks of 0.05-0.4 m, steps and holes) and 2,000 random poses; 50 examples make 10⁵ poses per
variant. On every pose: ACE passing implies truly safe, and wherever ACE's result is known
the true roll, pitch, tilt, rocker, bogie and clearance lie inside ACE's bounds (1e-6 slack).

Variants: the map is the truth itself; or the truth plus noise uniform in ±σ (σ = 5 mm)
with a ``variance`` layer of σ², which ACE may use for a margin.

Shrinking is off: a failing example reports its escape counts per quantity, which say more
than a minimal example would, and the run stays short.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from mlnav.grid import Grid
from mlnav.sim.ace_vs_truth import escapes
from mlnav.sim.truth import TruthChecker

RES = 0.05
N_CELLS = 160  # 8 m map
MARGIN_M = 2.0  # poses this far inside: every ACE window and truth footprint on the map
POSES_PER_TERRAIN = 2000
SIGMA = 0.005

SETTINGS = settings(
    max_examples=50,
    deadline=None,
    derandomize=True,
    phases=(Phase.explicit, Phase.generate),
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


def truth_terrain(
    rng: np.random.Generator, slope_deg: float, n_rocks: int, n_steps: int, n_holes: int
) -> np.ndarray:
    """Plane + ellipsoid rocks (0.05-0.4 m high) + steps (half-planes raised 0.05-0.3 m) +
    holes (rectangles sunk 0.05-0.3 m), float32 heights on an N_CELLS² grid at RES."""
    yy, xx = (np.mgrid[0:N_CELLS, 0:N_CELLS] + 0.5) * RES
    az = rng.uniform(0, 2 * np.pi)
    h = np.tan(np.radians(slope_deg)) * (np.cos(az) * xx + np.sin(az) * yy)
    for _ in range(n_steps):
        a = rng.uniform(0, 2 * np.pi)
        d = (xx - rng.uniform(2, 6)) * np.cos(a) + (yy - rng.uniform(2, 6)) * np.sin(a)
        h = h + np.where(d > 0, rng.uniform(0.05, 0.3), 0.0)
    for _ in range(n_holes):
        cx, cy, a = rng.uniform(1.5, 6.5), rng.uniform(1.5, 6.5), rng.uniform(0, np.pi)
        u = (xx - cx) * np.cos(a) + (yy - cy) * np.sin(a)
        v = -(xx - cx) * np.sin(a) + (yy - cy) * np.cos(a)
        inside = (np.abs(u) < rng.uniform(0.05, 0.3)) & (np.abs(v) < rng.uniform(0.05, 0.3))
        h = h - np.where(inside, rng.uniform(0.05, 0.3), 0.0)
    for _ in range(n_rocks):
        cx, cy = rng.uniform(1.0, 7.0, 2)
        a, b = rng.uniform(0.05, 0.4, 2)  # semi-axes in x, y
        height = rng.uniform(0.05, 0.4)
        d2 = ((xx - cx) / a) ** 2 + ((yy - cy) / b) ** 2
        h = h + height * np.sqrt(np.clip(1 - d2, 0, None))
    return h.astype(np.float32)


def random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    lo, hi = MARGIN_M, N_CELLS * RES - MARGIN_M
    return np.stack(
        [rng.uniform(lo, hi, n), rng.uniform(lo, hi, n), rng.uniform(-np.pi, np.pi, n)], axis=1
    )


terrains = st.fixed_dictionaries(
    {
        "seed": st.integers(0, 2**32 - 1),
        "slope_deg": st.floats(0.0, 25.0),
        "n_rocks": st.integers(0, 40),
        "n_steps": st.integers(0, 2),
        "n_holes": st.integers(0, 10),
    }
)


def check(ace, terrain: dict, noisy: bool) -> None:
    rng = np.random.default_rng(terrain["seed"])
    truth = Grid(
        truth_terrain(
            rng, terrain["slope_deg"], terrain["n_rocks"], terrain["n_steps"], terrain["n_holes"]
        ),
        RES,
    )
    grid = truth
    if noisy:
        noise = rng.uniform(-SIGMA, SIGMA, truth.shape).astype(np.float32)
        var = np.full(truth.shape, SIGMA**2, np.float32)
        grid = Grid(truth.height + noise, RES, layers={"variance": var})
    poses = random_poses(rng, POSES_PER_TERRAIN)
    result = ace.poses(grid, poses)
    state = TruthChecker(truth, ace.rover).state(poses)
    bad = escapes(result, state)
    counts = {name: int(mask.sum()) for name, mask in bad.items()}
    assert not any(counts.values()), (
        f"ACE vs truth on {terrain}: {counts} of {len(poses)} poses "
        f"({int(result.passed.sum())} pass ACE, {int(state.safe.sum())} truly safe)"
    )


@SETTINGS
@given(terrain=terrains)
def test_ace_is_conservative_on_the_true_map(ace, terrain):
    check(ace, terrain, noisy=False)


@SETTINGS
@given(terrain=terrains)
def test_ace_is_conservative_on_a_noisy_map_with_its_variance(ace, terrain):
    check(ace, terrain, noisy=True)


def test_terrains_exercise_both_outcomes(ace):
    """The property is not vacuous: the terrains have passing and failing, safe and unsafe
    poses."""
    check_rng = np.random.default_rng(7)
    truth = Grid(truth_terrain(check_rng, 8.0, 20, 1, 5), RES)
    poses = random_poses(check_rng, 2000)
    passed = ace.poses(truth, poses).passed
    safe = TruthChecker(truth, ace.rover).state(poses).safe
    assert 0.1 < passed.mean() < 0.95 and 0.5 < safe.mean() < 0.99  # 22 %, 93 % (seed 7)
