"""PCA of a texture population whose components are stored at a lower resolution than the mean.

The model evaluates ``mean + U(Σ_k basis_k · std_k · α_k)`` where U is ``model.upsample_bilinear``
(separable: U = U_y ⊗ U_x, texel-centre aligned, clamped edges). We make the PCA optimal for
exactly that: a full-resolution residual r = x - mean is projected onto the range of U,
U b with b = (UᵀU)⁻¹Uᵀr, and PCA is done in the coordinates z = (UᵀU)^{-1/2} Uᵀ r, in which
‖U b‖ = ‖z‖. A component v (unit in z) is stored as basis = (UᵀU)^{-1/2} v, so that
U(basis) has unit norm at full resolution; std_k = sqrt(λ_k) of the population's covariance,
so α ~ N(0, 1) reproduces the population's (projected) distribution.
"""

import numpy as np


def upsample_matrix(n_in, n_out):
    """(n_out, n_in) matrix of one axis of ``model.upsample_bilinear``."""
    u = np.zeros((n_out, n_in))
    if n_in == n_out:
        return np.eye(n_in)
    x = (np.arange(n_out) + 0.5) * (n_in / n_out) - 0.5
    x = np.clip(x, 0.0, n_in - 1)
    i0 = np.floor(x).astype(np.int64)
    i1 = np.minimum(i0 + 1, n_in - 1)
    f = x - i0
    np.add.at(u, (np.arange(n_out), i0), 1 - f)
    np.add.at(u, (np.arange(n_out), i1), f)
    return u


def _inv_sqrt(m):
    w, v = np.linalg.eigh(m)
    return (v / np.sqrt(w)) @ v.T


class Projector:
    """Full (H, W) <-> low (h, w) for bilinear upsampling. ``z(img)``: (H, W, C) -> (h, w, C);
    ``basis_from_z(z)``: (..., h, w, C) -> stored low-resolution basis images."""

    def __init__(self, full_hw, low_hw):
        (self.H, self.W), (self.h, self.w) = full_hw, low_hw
        self.uy = upsample_matrix(self.h, self.H)
        self.ux = upsample_matrix(self.w, self.W)
        self.sy = _inv_sqrt(self.uy.T @ self.uy)
        self.sx = _inv_sqrt(self.ux.T @ self.ux)
        self.ay = (self.sy @ self.uy.T).astype(np.float32)  # (h, H)
        self.ax = (self.ux @ self.sx).astype(np.float32)  # (W, w)

    def z(self, img):
        img = np.asarray(img, dtype=np.float32)
        return np.einsum("hH,HWc,Ww->hwc", self.ay, img, self.ax, optimize=True)

    def basis_from_z(self, z):
        return np.einsum("hk,...klc,lw->...hwc", self.sy, z, self.sx, optimize=True)


def pca_from_gram(zc, k):
    """zc (N, D) centred -> (components (k, D) orthonormal, eigenvalues (k,), all eigenvalues)."""
    n = zc.shape[0]
    g = zc @ zc.T
    w, v = np.linalg.eigh(g)
    order = np.argsort(w)[::-1]
    w, v = np.maximum(w[order], 0), v[:, order]
    kk = min(k, n - 1)
    comps = (v[:, :kk].T @ zc) / np.sqrt(np.maximum(w[:kk], 1e-30))[:, None]
    # a fixed sign convention (an eigenvector's sign is arbitrary): each component's entries
    # sum to <= 0, so a positive α lowers its map on average (diffuse α[0] > 0: darker skin,
    # more melanin, like the Fitzpatrick scale)
    comps *= np.where(comps.sum(1) > 0, -1.0, 1.0)[:, None]
    lam = w / (n - 1)
    if kk < k:
        comps = np.vstack([comps, np.zeros((k - kk, zc.shape[1]))])
    return comps, lam[:k], lam


def fit(zs, k=10):
    """zs (N, h, w, C) projected population (z of each full-resolution map) ->
    (z_mean (h, w, C), comps (k, h, w, C), eigenvalues (k,), all eigenvalues (N,))."""
    n = zs.shape[0]
    flat = zs.reshape(n, -1).astype(np.float64)
    zm = flat.mean(0)
    comps, lam, lam_all = pca_from_gram(flat - zm, k)
    return zm.reshape(zs.shape[1:]), comps.reshape((k,) + zs.shape[1:]), lam, lam_all


def loo_rmse(zs, full_sq_dev, n_texels, kmax=10):
    """Leave-one-out reconstruction RMSE at full resolution against the number of components.

    zs (N, ...) projected maps; full_sq_dev (N,) = ‖x_i − mean‖² at full resolution (all
    texels, all channels); n_texels = H·W·C. For each held-out i, the mean and PCA come from the
    others; the error ‖x_i − mean₋ᵢ − U B a‖² splits exactly into the part outside range(U)
    (fixed) plus the z-space PCA error, all of which follows from the Gram matrix of the zs.
    Returns (N, kmax + 1) RMSE (column k: k components).
    """
    n = zs.shape[0]
    flat = zs.reshape(n, -1).astype(np.float64)
    g = flat @ flat.T
    scale = n / (n - 1)
    out = np.zeros((n, kmax + 1))
    for i in range(n):
        o = np.array([j for j in range(n) if j != i])
        mx = g[o][:, o].mean(0)  # m·x_j, j in o
        mxi = g[i, o].mean()  # m·x_i
        mm = mx.mean()
        gc = g[np.ix_(o, o)] - mx[:, None] - mx[None, :] + mm
        w, v = np.linalg.eigh(gc)
        order = np.argsort(w)[::-1][:kmax]
        w, v = np.maximum(w[order], 1e-30), v[:, order]
        yz = g[o, i] - mxi - mx + mm  # y_j · z_r
        zr2 = g[i, i] - 2 * mxi + mm
        a = (v.T @ yz) / np.sqrt(w)
        resid = zr2 - np.concatenate([[0.0], np.cumsum(a * a)])
        r2 = scale ** 2 * full_sq_dev[i]
        out[i] = np.sqrt(np.maximum(r2 - zr2 + resid, 0) / n_texels)
    return out
