"""Colour and skin-optics numbers shared by the Blender materials and lights (numpy only)."""

import math

import numpy as np

# Jensen et al. 2001, Figure 5 (measured skin1), per R, G, B in 1/mm.
SKIN1_SIGMA_S_PRIME = (0.74, 0.88, 1.01)
SKIN1_SIGMA_A = (0.032, 0.17, 0.48)


def skin_mean_free_path_mm(sigma_s_prime=SKIN1_SIGMA_S_PRIME, sigma_a=SKIN1_SIGMA_A):
    """Per-channel reduced mean free path 1 / (σs' + σa) in mm."""
    return tuple(1.0 / (s + a) for s, a in zip(sigma_s_prime, sigma_a))


def srgb_to_linear(c):
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def kelvin_rgb(kelvin):
    """Approximate linear-RGB colour (max channel 1) of a black body (Tanner Helland's fit of
    the CIE 1964 data, good to a few percent for 1000-12000 K)."""
    t = kelvin / 100.0
    if t <= 66:
        r = 255.0
        g = 99.4708025861 * math.log(t) - 161.1195681661
        b = 0.0 if t <= 19 else 138.5177312231 * math.log(t - 10) - 305.0447927307
    else:
        r = 329.698727446 * (t - 60) ** -0.1332047592
        g = 288.1221695283 * (t - 60) ** -0.0755148492
        b = 255.0
    srgb = np.clip(np.array([r, g, b]) / 255.0, 0, 1)
    lin = srgb_to_linear(srgb)
    return tuple((lin / lin.max()).tolist())
