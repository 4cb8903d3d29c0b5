"""Environment-map statistics, numpy only: pixel directions and solid angles of an
equirectangular map, the calibrated strength that exposes maps alike, and the white-balance
gains a camera's auto white balance would apply under a map.

Maps are (H, W, 3) linear Rec.709 radiance in Blender's equirectangular convention (the image
centre looks along +x, ``u = 0.5 - atan2(y, x) / 2π``, row ``v = acos(z) / π`` from the top).
"""

import math

import numpy as np

LUMINANCE = np.array([0.2126, 0.7152, 0.0722])


def directions(width, height):
    """Unit world directions (H, W, 3) of the pixel centres, and their solid angles (H, W)."""
    u = (np.arange(width) + 0.5) / width
    v = (np.arange(height) + 0.5) / height
    phi = (0.5 - u) * 2 * np.pi
    theta = v * np.pi
    st = np.sin(theta)
    d = np.stack(np.broadcast_arrays(st[:, None] * np.cos(phi)[None],
                                     st[:, None] * np.sin(phi)[None],
                                     np.cos(theta)[:, None]), axis=-1)
    omega = (2 * np.pi / width) * (np.pi / height) * st[:, None] * np.ones((1, width))
    return d, omega


def fibonacci_sphere(n):
    """(n, 3) nearly uniform unit directions."""
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    r = np.sqrt(1 - z * z)
    phi = i * math.pi * (3 - math.sqrt(5))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


def planar_irradiance(img, normals):
    """Luminance-weighted irradiance (pixel units × sr) on planes facing each normal (N, 3)."""
    img = np.asarray(img, dtype=np.float64)
    h, w, _ = img.shape
    d, omega = directions(w, h)
    lum = (np.maximum(img, 0) @ LUMINANCE) * omega
    d, lum = d.reshape(-1, 3), lum.reshape(-1)
    keep = lum > 0
    return np.clip(np.asarray(normals) @ d[keep].T, 0, None) @ lum[keep]


def calibrated_strength(img):
    """Background strength at which a white Lambertian plane facing the map's brightest
    direction has radiance 0.8 (so maps expose alike). -> (strength, max irradiance,
    mean irradiance) (pixel units × sr)."""
    e = planar_irradiance(img, fibonacci_sphere(128))
    e_max = float(e.max())
    if not e_max > 0:
        raise ValueError("the environment map is black")
    return 0.8 * math.pi / e_max, e_max, float(e.mean())


def white_balance_gains(img):
    """Per-channel gains (3,) that make the map's mean light (solid-angle weighted, the
    illuminant a grey-world auto white balance estimates) neutral at unchanged luminance."""
    img = np.maximum(np.asarray(img, dtype=np.float64), 0)
    h, w, _ = img.shape
    _, omega = directions(w, h)
    mean = np.einsum("hwc,hw->c", img, omega) / omega.sum()
    if not (mean > 0).all():
        return np.ones(3)
    return (mean @ LUMINANCE) / mean


def map_stats(img):
    """{"strength", "irradiance_max", "irradiance_mean", "white_balance"} of a map (H, W, 3)."""
    s, e_max, e_mean = calibrated_strength(img)
    return {"strength": s, "irradiance_max": e_max, "irradiance_mean": e_mean,
            "white_balance": white_balance_gains(img).tolist()}
