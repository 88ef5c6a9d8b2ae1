"""Augmentation moves heading channels with the map: checked against ACE recomputed on the
transformed terrain."""

import numpy as np
import pytest

from mlnav.data.augment import (
    flip_ew_map,
    flip_ns_map,
    heading_permutation,
    rot90_map,
    transform_pair,
)
from mlnav.grid import Grid
from tests.conftest import rough_terrain


def test_rot90_turns_the_world_counter_clockwise():
    """A cell east of the centre moves north under a CCW quarter turn (rows grow north).

    before (north up)      after
    . . .                  . E .
    . o E        →         . o .
    . . .                  . . .
    """
    a = np.zeros((3, 3))
    a[1, 2] = 1  # east of centre
    b = rot90_map(a)
    assert b[2, 1] == 1  # north of centre
    assert heading_permutation(rot90=1)[0] == 2  # channel 0 (east) becomes channel 2 (north)


def test_flips():
    a = np.zeros((3, 3))
    a[2, 2] = 1  # north-east
    assert flip_ns_map(a)[0, 2] == 1  # → south-east
    assert flip_ew_map(a)[2, 0] == 1  # → north-west
    # north-south mirror: heading 45° (NE) becomes 315° (SE)
    assert heading_permutation(flip_ns=True)[1] == 7


@pytest.mark.parametrize("rot, flip", [(1, False), (2, False), (3, False), (0, True), (1, True)])
def test_augmented_labels_equal_ace_of_the_augmented_map(ace, rot, flip):
    h = rough_terrain(np.random.default_rng(21), (96, 96), n_rocks=12, slope_deg=5.0)
    labels = ace.map(Grid(h, 0.05), bounds=False).fail
    x_t, labels_t = transform_pair(h[None], labels, rot90=rot, flip_ns=flip)
    expected = ace.map(Grid(x_t[0].copy(), 0.05), bounds=False).fail
    agree = (labels_t == expected).mean(axis=(1, 2))
    # Exact but for window offsets that are exact half cells (the rear axle at -1.075 m is
    # -21.5 cells): the half-open cell convention breaks such ties one way, whatever the turn.
    assert agree.min() > 0.995, agree
    assert agree.mean() > 0.998
