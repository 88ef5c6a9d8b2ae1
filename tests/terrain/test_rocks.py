"""Golombek rock model: the formula, the sampled CFA, and the rasterisation conventions."""

import dataclasses
import time

import numpy as np
import pytest

from mlnav.terrain.rocks import (
    RockParams,
    Rocks,
    cumulative_fractional_area,
    q_of_k,
    rasterize_rocks,
    rock_height_map,
    sample_rocks,
)


def _rocks(**columns) -> Rocks:
    """A Rocks value from per-rock lists; omitted columns: round, unburied."""
    n = len(columns["x"])
    defaults = {"aspect_ratio": [1.0] * n, "orientation": [0.0] * n, "burial_ratio": [0.0] * n}
    return Rocks(**{k: np.asarray(v, dtype=np.float64) for k, v in {**defaults, **columns}.items()})


def _concat(parts: list[Rocks]) -> Rocks:
    names = [f.name for f in dataclasses.fields(Rocks)]
    return Rocks(**{n: np.concatenate([getattr(p, n) for p in parts]) for n in names})


def test_golombek_formula_by_hand():
    # q(0.05) = 1.79 + 0.152 / 0.05 = 1.79 + 3.04 = 4.83
    assert q_of_k(0.05) == pytest.approx(4.83)
    # F(0) = k; F(1 m) = 0.05 * exp(-4.83) = 0.05 * 0.007987 = 3.994e-4
    assert cumulative_fractional_area(0.0, 0.05) == pytest.approx(0.05)
    assert cumulative_fractional_area(1.0, 0.05) == pytest.approx(3.994e-4, rel=1e-3)


# Sampled over 4e5 m^2 (a 632 m square), rock lists only. The CFA at D is a sum dominated by
# the few largest rocks >= D, so its relative scatter is ~1.5 / sqrt(N(>=D)); we check every D
# on a 5 cm grid where at least 500 rocks are >= D (relative scatter ~7 %): D <= ~0.7 m for
# k = 0.05 and <= ~1.2 m for k = 0.15. Over 30 seeds the worst deviation was 12 %.
@pytest.mark.parametrize("k", [0.05, 0.15])
def test_sampled_cfa_matches_golombek(k):
    side = np.sqrt(4e5)
    rocks = sample_rocks(k, (0.0, side, 0.0, side), np.random.default_rng(12))
    d = np.arange(0.1, 3.0, 0.05)
    meaningful = rocks.count_at_least(d) >= 500
    assert d[meaningful].max() >= (0.6 if k == 0.05 else 1.1)  # the claim above holds
    sampled = rocks.cumulative_fractional_area(d[meaningful], side * side)
    # Rocks above d_max = 3 m are not drawn, so the expectation is F(D) - F(3 m) (< 1e-4).
    expected = cumulative_fractional_area(d[meaningful], k) - cumulative_fractional_area(3.0, k)
    np.testing.assert_allclose(sampled, expected, rtol=0.15)


def test_per_rock_draws_stay_in_their_ranges():
    params = RockParams(height_ratio=(0.25, 0.5), burial_ratio=(0.1, 0.3), aspect_ratio=(1, 2))
    rocks = sample_rocks(0.1, (0.0, 50.0, 0.0, 50.0), np.random.default_rng(0), params)
    ratio = rocks.height / rocks.diameter
    assert ratio.min() >= 0.25 and ratio.max() <= 0.5
    assert rocks.burial_ratio.min() >= 0.1 and rocks.burial_ratio.max() <= 0.3
    assert rocks.aspect_ratio.min() >= 1.0 and rocks.aspect_ratio.max() <= 2.0
    assert rocks.diameter.min() >= params.d_min_m and rocks.diameter.max() <= params.d_max_m
    assert rocks.x.min() >= 0.0 and rocks.x.max() <= 50.0
    # Equivalent diameter: footprint ellipse area pi a b = pi D^2 / 4.
    np.testing.assert_allclose(rocks.semi_major * rocks.semi_minor, rocks.diameter**2 / 4)


def test_rasterized_rock_area_matches_sampled_cfa():
    """Cells raised above the base cover 1 - exp(-CFA(d_min)) of the map.

    Rock centres are uniform (a Boolean model), so the covered fraction of overlapping
    footprints is 1 - exp(-summed footprint fraction); pixelisation by cell centres is
    unbiased. 70 m map at 0.05 m (1400 x 1400 cells), k = 0.15: ~16k rocks.
    """
    side, res = 70.0, 0.05
    k = 0.15
    rocks = sample_rocks(k, (0.0, side, 0.0, side), np.random.default_rng(3))
    raised = rock_height_map((1400, 1400), res, (0.0, 0.0), rocks) > 0
    cfa = rocks.cumulative_fractional_area(np.array([0.1]), side * side)[0]
    # Edge clipping loses ~ perimeter * mean radius / area ~ 4 * 70 * 0.1 / 4900 ~ 0.6 %.
    assert raised.mean() == pytest.approx(1.0 - np.exp(-cfa), rel=0.05)
    # And the sampled CFA itself is the model's F(d_min) over this much smaller area.
    assert cfa == pytest.approx(cumulative_fractional_area(0.1, k), rel=0.1)


def test_round_rock_stamp_convention():
    """A round rock D = 0.25 m centred on cell (r=3, c=1) of a 0.1 m grid.

    Cell centres within 0.125 m of the rock centre: the centre cell and its 4 neighbours
    (0.1 m away); diagonals are 0.141 m away. Row grows with y (drawn north-up):

        row 4   . # . . .
        row 3   # # # . .
        row 2   . # . . .
        row 1   . . . . .
        row 0   . . . . .
               c0 c1 c2 c3 c4
    """
    # Centre of cell (3, 1): x = (1 + 0.5) * 0.1 = 0.15, y = (3 + 0.5) * 0.1 = 0.35.
    rock = _rocks(x=[0.15], y=[0.35], diameter=[0.25], height=[0.1])
    domes = rock_height_map((5, 5), 0.1, (0.0, 0.0), rock)
    expected_mask = np.zeros((5, 5), dtype=bool)
    expected_mask[[3, 2, 4, 3, 3], [1, 1, 1, 0, 2]] = True
    np.testing.assert_array_equal(domes > 0, expected_mask)
    # Unburied dome h sqrt(1 - u^2): centre 0.1 m; neighbours at u = 0.1 / 0.125 = 0.8:
    # 0.1 * sqrt(1 - 0.64) = 0.06 m.
    assert domes[3, 1] == pytest.approx(0.1)
    assert domes[2, 1] == pytest.approx(0.06)
    # Draped on a base: adds to whatever is there, NaN stays unknown.
    base = np.full((5, 5), 2.0, dtype=np.float32)
    base[0, 0] = np.nan
    out = rasterize_rocks(base, 0.1, (0.0, 0.0), rock)
    assert out[3, 1] == pytest.approx(2.1) and out[1, 1] == 2.0 and np.isnan(out[0, 0])


def test_elongated_rock_follows_its_orientation():
    """Aspect 4, D = 0.25 m: semi-axes a = 0.25, b = 0.0625 m, on a 0.1 m grid.

    Orientation 0 (major axis along +x) covers 5 cells of one row (|dx| = 0.2 < a);
    orientation 90° covers 5 cells of one column.
    """
    kw = {"x": [0.45], "y": [0.45], "diameter": [0.25], "height": [0.1], "aspect_ratio": [4.0]}
    along_x = rock_height_map((9, 9), 0.1, (0.0, 0.0), _rocks(**kw, orientation=[0.0])) > 0
    along_y = rock_height_map((9, 9), 0.1, (0.0, 0.0), _rocks(**kw, orientation=[np.pi / 2]))
    assert np.array_equal(np.flatnonzero(along_x.any(axis=0)), [2, 3, 4, 5, 6])  # columns
    assert np.array_equal(np.flatnonzero(along_x.any(axis=1)), [4])  # one row
    assert np.array_equal(np.flatnonzero((along_y > 0).any(axis=1)), [2, 3, 4, 5, 6])  # rows


def test_burial_keeps_visible_height_and_footprint():
    # Centre depth e * c with c = h / (1 - e): top is still h above the base; at the footprint
    # edge the dome is 0. With e = 0.5 and u = 0.8: c = 0.2, 0.2 * (sqrt(1 - 0.75 * 0.64) - 0.5)
    # = 0.2 * (0.7211 - 0.5) = 0.0442 m.
    rock = _rocks(x=[0.15], y=[0.35], diameter=[0.25], height=[0.1], burial_ratio=[0.5])
    domes = rock_height_map((5, 5), 0.1, (0.0, 0.0), rock)
    assert domes[3, 1] == pytest.approx(0.1)
    assert domes[2, 1] == pytest.approx(0.0442, abs=1e-4)
    assert np.count_nonzero(domes) == 5


def _reference_rock_height_map(shape, res, origin, rocks):
    """Plainly written: for every rock, every cell of the map, float64; keep the maximum."""
    out = np.zeros(shape)
    rows, cols = np.indices(shape)
    cx = origin[0] + (cols + 0.5) * res
    cy = origin[1] + (rows + 0.5) * res
    for i in range(len(rocks)):
        dx, dy = cx - rocks.x[i], cy - rocks.y[i]
        t = rocks.orientation[i]
        along = (dx * np.cos(t) + dy * np.sin(t)) / rocks.semi_major[i]
        across = (-dx * np.sin(t) + dy * np.cos(t)) / rocks.semi_minor[i]
        u2 = along**2 + across**2
        e = rocks.burial_ratio[i]
        c = rocks.height[i] / (1 - e)
        dome = np.where(u2 < 1, c * (np.sqrt(np.clip(1 - (1 - e**2) * u2, 0, None)) - e), 0.0)
        out = np.maximum(out, dome)
    return out


def test_vectorised_stamping_equals_reference():
    params = RockParams(d_max_m=1.0, burial_ratio=(0.0, 0.6), aspect_ratio=(1.0, 2.0))
    # Rocks overhang all four edges of the 6 m x 4 m map (origin shifted off zero).
    origin = (10.0, -3.0)
    extent = (origin[0] - 0.5, origin[0] + 6.5, origin[1] - 0.5, origin[1] + 4.5)
    rocks = sample_rocks(0.2, extent, np.random.default_rng(5), params)
    assert len(rocks) > 50
    fast = rock_height_map((80, 120), 0.05, origin, rocks)
    slow = _reference_rock_height_map((80, 120), 0.05, origin, rocks)
    # float32 vs float64: only cells within ~1e-6 of a footprint edge can differ, where an
    # unburied dome is h * sqrt(1 - u^2) < 0.5 m * 1e-3.
    np.testing.assert_allclose(fast, slow, atol=1e-3)
    assert np.mean(np.abs(fast - slow) > 1e-5) < 1e-3


def test_stamps_30k_rocks_on_1400_square_map_fast():
    # Two k = 0.2 populations over 70 m x 70 m: ~32k rocks (the densest complex terrains).
    parts = [sample_rocks(0.2, (0, 70, 0, 70), np.random.default_rng(s)) for s in (0, 1)]
    rocks = _concat(parts)
    assert len(rocks) > 30_000
    start = time.perf_counter()
    rock_height_map((1400, 1400), 0.05, (0.0, 0.0), rocks)
    elapsed = time.perf_counter() - start
    assert elapsed < 2.0, f"stamping {len(rocks)} rocks took {elapsed:.2f} s (target ~1 s)"
