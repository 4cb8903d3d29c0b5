"""Colour and skin-optics numbers shared by the Blender materials and lights (numpy only)."""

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


#: CIE XYZ -> linear Rec.709 / sRGB (IEC 61966-2-1, the standard's four-digit matrix; D65 white).
XYZ_TO_LINEAR_SRGB = np.array([[3.2406, -1.5372, -0.4986],
                               [-0.9689, 1.8758, 0.0415],
                               [0.0557, -0.2040, 1.0570]])


def xy_to_linear_rgb(xy):
    """CIE 1931 xy chromaticity (..., 2) -> linear Rec.709 RGB (..., 3) with luminance Y = 1
    (the working space of Blender's default colour management; no clipping)."""
    xy = np.asarray(xy, dtype=np.float64)
    x, y = xy[..., 0], xy[..., 1]
    xyz = np.stack([x / y, np.ones_like(x), (1 - x - y) / y], axis=-1)
    return np.matmul(XYZ_TO_LINEAR_SRGB, xyz[..., None])[..., 0]


def cct_xy(kelvin):
    """CIE xy chromaticity (2,) of a light of correlated colour temperature ``kelvin``: the CIE
    daylight locus from 4000 K up (CIE 15, D illuminants), Kang et al. 2002's fit of the
    Planckian locus below (valid from 1667 K)."""
    t = float(kelvin)
    if not 1667.0 <= t <= 25000.0:
        raise ValueError(f"kelvin must be within [1667, 25000], got {kelvin}")
    t2, t3 = t**2, t**3
    if t >= 4000:
        if t <= 7000:
            x = -4.607 * 10**9 / t3 + 2.9678 * 10**6 / t2 + 0.09911 * 10**3 / t + 0.244063
        else:
            x = -2.0064 * 10**9 / t3 + 1.9018 * 10**6 / t2 + 0.24748 * 10**3 / t + 0.23704
        y = -3.000 * x**2 + 2.870 * x - 0.275
        return np.array([x, y])
    x = -0.2661239 * 10**9 / t3 - 0.2343589 * 10**6 / t2 + 0.8776956 * 10**3 / t + 0.179910
    x2, x3 = x**2, x**3
    if t <= 2222:
        y = -1.1063814 * x3 - 1.34811020 * x2 + 2.18555832 * x - 0.20219683
    else:
        y = -0.9549476 * x3 - 1.37418593 * x2 + 2.09137015 * x - 0.16748867
    return np.array([x, y])


def cct_rgb(kelvin):
    """Linear Rec.709 colour (3,) with luminance Y = 1 of a light of correlated colour
    temperature ``kelvin`` (``cct_xy``), negative channels clipped to 0."""
    return np.clip(xy_to_linear_rgb(cct_xy(kelvin)), 0, None)


def kelvin_rgb(kelvin):
    """Linear Rec.709 colour of a light of colour temperature ``kelvin``, scaled so that its
    largest channel is 1 (a lamp colour; its strength is set apart): ``cct_rgb`` normalised."""
    rgb = cct_rgb(kelvin)
    return tuple((rgb / rgb.max()).tolist())
