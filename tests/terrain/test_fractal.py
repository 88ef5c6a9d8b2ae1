"""Planar slope and fractal relief: the slope/azimuth convention and the spectrum."""

import numpy as np
import pytest

from mlnav.terrain.fractal import fit_plane_slope, fractal_relief, planar_slope


def test_plane_convention_tiny_example():
    """45° rising towards azimuth 90° (+y, north) on a 3 x 3 map of 1 m cells.

    Row grows with y, so heights grow with the row index; drawn north-up (row 2 on top):

        row 2   +1 +1 +1
        row 1    0  0  0      z = 0 at the map centre
        row 0   -1 -1 -1
    """
    z = planar_slope((3, 3), 1.0, 45.0, 90.0)
    np.testing.assert_allclose(z, [[-1, -1, -1], [0, 0, 0], [1, 1, 1]], atol=1e-12)
    # Azimuth 0 rises towards +x (east): heights grow with the column index.
    z_east = planar_slope((3, 3), 1.0, 45.0, 0.0)
    np.testing.assert_allclose(z_east, [[-1, 0, 1]] * 3, atol=1e-12)
    # Azimuth 180 rises towards -x (west).
    np.testing.assert_allclose(planar_slope((3, 3), 1.0, 45.0, 180.0), -z_east, atol=1e-12)


@pytest.mark.parametrize(("slope", "azimuth"), [(0.5, 10.0), (12.0, 135.0), (25.0, 300.0)])
def test_fit_plane_recovers_slope_and_azimuth(slope, azimuth):
    z = planar_slope((40, 60), 0.05, slope, azimuth)
    fitted_slope, fitted_azimuth = fit_plane_slope(z, 0.05)
    assert fitted_slope == pytest.approx(slope, abs=1e-6)
    assert fitted_azimuth == pytest.approx(azimuth, abs=1e-6)


def test_fractal_rms_is_exact_and_trend_free():
    z = fractal_relief((256, 300), 0.05, 0.04, 0.8, np.random.default_rng(0))
    assert np.sqrt(np.mean(z**2)) == pytest.approx(0.04)
    assert abs(z.mean()) < 1e-12
    assert fit_plane_slope(z, 0.05)[0] < 1e-6  # detrended: the map-scale tilt is the plane's


def test_fractal_spectrum_has_the_hurst_power_law():
    # Radially averaged PSD above the roll-off frequency falls as f^-(2H + 2).
    hurst, res, n = 0.7, 0.05, 512
    z = fractal_relief((n, n), res, 0.05, hurst, np.random.default_rng(1), rolloff_wavelength_m=2.0)
    psd = np.abs(np.fft.fft2(z)) ** 2
    f = np.hypot(*np.meshgrid(np.fft.fftfreq(n, res), np.fft.fftfreq(n, res)))
    band = (f > 2.0) & (f < 8.0)  # well above f_c = 0.5 / m, below Nyquist 10 / m
    slope = np.polyfit(np.log(f[band]), np.log(psd[band]), 1)[0]
    assert slope == pytest.approx(-(2 * hurst + 2), abs=0.15)


def test_fractal_is_a_function_of_the_generator_state():
    a = fractal_relief((64, 64), 0.05, 0.05, 0.8, np.random.default_rng(7))
    b = fractal_relief((64, 64), 0.05, 0.05, 0.8, np.random.default_rng(7))
    c = fractal_relief((64, 64), 0.05, 0.05, 0.8, np.random.default_rng(8))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert not np.any(fractal_relief((8, 8), 0.05, 0.0, 0.8, np.random.default_rng(0)))
