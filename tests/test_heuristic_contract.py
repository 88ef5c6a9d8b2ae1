"""The networks' input encoding: what each of the 3 channels holds, cell by cell."""

import numpy as np
import pytest

from mlnav.heuristic_contract import N_INPUT_CHANNELS, InputNormalization


def test_channels_hold_height_or_ceiling_and_the_two_masks():
    nan = np.nan
    height = np.array([[0.5, nan, nan], [9.0, -9.0, nan]], np.float32)
    ceiling = np.array([[7.0, 0.8, nan], [nan, nan, 1.2]], np.float32)
    x = InputNormalization(height_scale=0.5, clip=4.0).apply(height, ceiling)
    assert x.shape == (N_INPUT_CHANNELS, 2, 3) == (3, 2, 3) and x.dtype == np.float32
    # known cells: their height (a ceiling there is ignored); occluded: the ceiling; else 0
    np.testing.assert_allclose(x[0], [[1.0, 1.6, 0.0], [4.0, -4.0, 2.4]])  # clipped to ±4
    np.testing.assert_array_equal(x[1], [[1, 0, 0], [1, 1, 0]])
    np.testing.assert_array_equal(x[2], [[0, 1, 0], [0, 0, 1]])


def test_without_ceilings_nothing_is_occluded_and_batches_keep_their_axis():
    h = np.random.default_rng(0).normal(0, 0.3, (4, 8, 8)).astype(np.float32)
    h[:, :2] = np.nan
    x = InputNormalization().apply(h)
    assert x.shape == (4, 3, 8, 8)
    assert not x[:, 2].any() and (x[:, 0][np.isnan(h)] == 0).all()
    assert np.array_equal(InputNormalization().apply(h, np.full_like(h, np.nan)), x)


def test_mismatched_ceiling_is_named():
    with pytest.raises(ValueError, match="ceiling shape"):
        InputNormalization().apply(np.zeros((4, 4)), np.zeros((4, 5)))
