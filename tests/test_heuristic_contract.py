"""The heuristic's contract: what each of the 3 input channels holds, cell by cell, and the
calibration offset that training and the planner share."""

import numpy as np
import pytest

from mlnav.heuristic_contract import (
    N_INPUT_CHANNELS,
    InputNormalization,
    calibrated_probability,
    decision_logit,
)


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


def test_the_decision_threshold_is_ln_w_and_calibrates_to_one_half():
    """Class-weighted BCE with fail weight w = 4 learns odds × 4: a logit of ln 4 = 1.386 is
    P(fail) = 0.5, a logit of 0 is odds 1/4, P = 0.2."""
    assert decision_logit(4.0) == pytest.approx(1.3862944) and decision_logit(1.0) == 0.0
    p = calibrated_probability(np.array([decision_logit(4.0), 0.0, 60.0, -60.0]), 4.0)
    assert p.dtype == np.float32
    np.testing.assert_allclose(p, [0.5, 0.2, 1.0, 0.0], atol=1e-6)
