"""Bilinear upsampling with texel-centre alignment and clamped edges (what Blender's 'Linear'
image interpolation does when a low-resolution image is sampled at full resolution).

Upsampling is linear, so a PCA map ``mean + U(Σ_k c_k basis_k)`` is evaluated by combining the
low-resolution components first and upsampling that one delta image per hand, in bands,
straight into the output (``compose_upsampled``).
"""

import numpy as np

#: Output rows per band in ``compose_upsampled``.
BAND_ROWS = 64


def axis_weights(n_in, n_out, dtype=np.float32):
    """One axis of the resize: (i0, i1, f) with out[x] = (1 - f) in[i0] + f in[i1], each
    (n_out,)."""
    x = (np.arange(n_out) + 0.5) * (n_in / n_out) - 0.5
    x = np.clip(x, 0.0, n_in - 1)
    i0 = np.floor(x).astype(np.int64)
    i1 = np.minimum(i0 + 1, n_in - 1)
    return i0, i1, (x - i0).astype(dtype)


def upsample_bilinear(images, height, width):
    """images: (..., h, w, C) -> (..., height, width, C), same dtype."""
    h, w = images.shape[-3], images.shape[-2]
    if (h, w) == (height, width):
        return images
    y0, y1, fy = axis_weights(h, height, images.dtype)
    x0, x1, fx = axis_weights(w, width, images.dtype)
    rows = (
        images[..., y0, :, :] * (1 - fy)[:, None, None] + images[..., y1, :, :] * fy[:, None, None]
    )
    return rows[..., x0, :] * (1 - fx)[:, None] + rows[..., x1, :] * fx[:, None]


def band_matrix(i0, i1, f, first, stop):
    """The resize weights of a band of outputs as a dense (n, stop - first) float32 matrix
    over the input range [first, stop) the band reads."""
    m = np.zeros((len(i0), stop - first), np.float32)
    rows = np.arange(len(i0))
    np.add.at(m, (rows, i0 - first), 1 - f)
    np.add.at(m, (rows, i1 - first), f)
    return m


def compose_upsampled(low, mean, out=None, band_rows=BAND_ROWS, band_cols=256):
    """out = clip(mean + upsample(low), 0, 1).

    low: (B, h, w, C) delta images; mean: (H, W, C) -> out (B, H, W, C) float32 (written in
    place when given). Both axes are resized as small matrix products over bands (each band
    of outputs reads only the few inputs it blends): the columns first, at the low row count,
    channel-planar; then each band of output rows, which is added to the mean and clipped
    while still in cache. Working memory: B·h·W·C floats plus one band.
    """
    b, h, w, c = low.shape
    height, width = mean.shape[0], mean.shape[1]
    if out is None:
        out = np.empty((b, height, width, c), dtype=np.float32)
    low = low.astype(np.float32, copy=False)
    if (h, w) == (height, width):
        np.add(low, mean, out=out)
        return np.clip(out, 0.0, 1.0, out=out)
    planar = np.ascontiguousarray(low.transpose(0, 1, 3, 2)).reshape(b * h * c, w)
    x0, x1, fx = axis_weights(w, width)
    cols = np.empty((b * h * c, width), np.float32)
    for xs in range(0, width, band_cols):
        xe = min(xs + band_cols, width)
        c0, c1 = int(x0[xs]), int(x1[xe - 1]) + 1
        cols[:, xs:xe] = planar[:, c0:c1] @ band_matrix(x0[xs:xe], x1[xs:xe], fx[xs:xe],
                                                        c0, c1).T
    cols = cols.reshape(b, h, c * width)  # per low row: C planes of W texels
    y0, y1, fy = axis_weights(h, height)
    for ys in range(0, height, band_rows):
        ye = min(ys + band_rows, height)
        r0, r1 = int(y0[ys]), int(y1[ye - 1]) + 1
        weights = band_matrix(y0[ys:ye], y1[ys:ye], fy[ys:ye], r0, r1)
        for i in range(b):
            band = (weights @ cols[i, r0:r1]).reshape(ye - ys, c, width)
            dst = out[i, ys:ye]
            np.add(band.transpose(0, 2, 1), mean[ys:ye], out=dst)
            np.clip(dst, 0.0, 1.0, out=dst)
    return out
