"""Colour temperature and chromaticity (``nimble_addon.colour``): the one model of light colour
used by the scene lamps and the synthetic HDRIs, checked against colour-science."""

import warnings

import numpy as np
import pytest

from nimble_addon import colour as C


@pytest.fixture(scope="module")
def colour_science():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return pytest.importorskip("colour")


@pytest.mark.parametrize("kelvin", [1700, 2000, 2700, 3000, 3999, 4000, 5600, 6500, 7000, 12000])
def test_cct_chromaticity_matches_colour_science(colour_science, kelvin):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        method = "CIE Illuminant D Series" if kelvin >= 4000 else "Kang 2002"
        ref = colour_science.temperature.CCT_to_xy(kelvin, method=method)
    np.testing.assert_allclose(C.cct_xy(kelvin), ref, rtol=0, atol=1e-12)


def test_xy_to_linear_rgb_matches_colour_science(colour_science):
    xy = np.random.default_rng(3).uniform(0.2, 0.45, (50, 2))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = colour_science.XYZ_to_RGB(colour_science.xy_to_XYZ(xy), "sRGB",
                                        apply_cctf_encoding=False)
    rgb = C.xy_to_linear_rgb(xy)
    assert rgb.shape == (50, 3)
    np.testing.assert_allclose(rgb, ref, rtol=0, atol=1e-12)
    # luminance Y = 1: the second row of the inverse matrix is the luminance of each channel
    y = rgb @ np.linalg.inv(C.XYZ_TO_LINEAR_SRGB)[1]
    np.testing.assert_allclose(y, 1.0, atol=1e-12)


def test_lamp_colour_is_warm_to_cool_and_normalised():
    colours = np.array([C.kelvin_rgb(k) for k in (2700, 4000, 5600, 6500, 9000)])
    np.testing.assert_allclose(colours.max(axis=1), 1.0)
    blue_over_red = colours[:, 2] / colours[:, 0]
    assert np.all(np.diff(blue_over_red) > 0)
    assert colours[0, 2] < 0.2 and abs(colours[3, 0] - colours[3, 2]) < 0.01  # 6500 K ~ white


def test_temperature_outside_the_fits_is_refused():
    for kelvin in (1000, 30000):
        with pytest.raises(ValueError, match="kelvin"):
            C.cct_xy(kelvin)
