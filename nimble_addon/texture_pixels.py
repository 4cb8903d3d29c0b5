"""Texture maps as Blender image pixels, in numpy: the layout conversion (rows bottom-up,
RGBA) and the α -> delta-pixel product of the PCA texture spaces, with a cached basis in
Blender's layout. The skin material (``rendering/material.py``) writes these arrays into its
images with ``foreach_set``."""

import numpy as np

from .constants import N_APPEARANCE_PCA


def to_blender_pixels(rgb):
    """(h, w, 3) top-row-first -> flat RGBA float32, bottom row first (Blender's order)."""
    h, w, _ = rgb.shape
    out = np.empty((h, w, 4), dtype=np.float32)
    out[..., :3] = rgb[::-1]
    out[..., 3] = 1.0
    return out.ravel()


#: Bases up to this many texels per image are cached as float32 RGBA (K * texels * 16 bytes,
#: 10 MB for 10 components at 256^2); bigger ones (e.g. the authors' 1024^2) are cached at a
#: 2x2-box-filtered half resolution for interactive α updates ("preview"), and evaluated at
#: full resolution (slow, ~0.5 s) only when an exact map is asked for (renders).
RGBA_CACHE_MAX_TEXELS = 512 * 512


def rgba_layout(basis):
    """(K, h, w, 3) top-row-first -> (K, h*w*4) float32, rows bottom-up, A = 0."""
    k, h, w, _ = basis.shape
    b = np.zeros((k, h, w, 4), dtype=np.float32)
    b[..., :3] = basis[:, ::-1]
    return b.reshape(k, -1)


def rgba_basis(space):
    """(resolution (h, w), (K, h*w*4) float32 basis in Blender's pixel layout), cached on the
    space object; α -> delta pixels is then one matrix product."""
    cached = getattr(space, "_nimble_rgba_basis", None)
    if cached is not None:
        return cached
    basis = space.basis[:N_APPEARANCE_PCA]
    k, h, w, _ = basis.shape
    if h * w > RGBA_CACHE_MAX_TEXELS and h % 2 == 0 and w % 2 == 0:
        small = np.zeros((k, h // 2, w // 2, 3), dtype=np.float32)
        for dy in (0, 1):
            for dx in (0, 1):
                small += basis[:, dy::2, dx::2].astype(np.float32)
        basis = small / 4.0
    cached = ((basis.shape[1], basis.shape[2]), rgba_layout(basis))
    try:
        space._nimble_rgba_basis = cached
    except AttributeError:
        pass
    return cached


def delta_pixels(space, coeffs, exact):
    """(resolution (h, w), flat RGBA pixels) of Σ_k basis_k std_k α_k."""
    n = len(coeffs)
    k, h, w, _ = space.basis[:n].shape
    (ch, cw), rgba = rgba_basis(space)
    if (ch, cw) == (h, w) or not exact:
        px = coeffs @ rgba[:n]
        px[3::4] = 1.0
        return (ch, cw), px
    acc = np.zeros(h * w * 3, dtype=np.float32)
    for i in range(n):  # one component at a time: no full float32 copy of the basis
        acc += coeffs[i] * space.basis[i].reshape(-1).astype(np.float32)
    return (h, w), to_blender_pixels(acc.reshape(h, w, 3))
