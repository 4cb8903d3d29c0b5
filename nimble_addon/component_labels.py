"""Slider labels for the PCA components θ, β, α, from each component's measured effect at one
standard deviation (numpy only):

- θ: the semantic pose control it moves most (``pose_controls``), e.g. "Middle Curl +0.31";
- β: the hand measurement it changes most, e.g. "Length +13.1 mm" (hand length = wrist to
  middle fingertip, breadth = index to little MCP, finger = middle finger length);
- α: the skin-colour change it makes most (CIE L*a*b* of the diffuse map's mean over the
  texels that differ from the background), e.g. "Lighter (L* +6.2)", "Redder (a* +2.1)".
"""

import numpy as np

from .constants import JOINT_NAMES, N_APPEARANCE_PCA, N_POSE_PCA, N_SHAPE_PCA
from .pose_controls import CONTROLS, control_matrix

_J = {name: i for i, name in enumerate(JOINT_NAMES)}


def theta_labels(model):
    """[str] * 30: "<n> · <control> ±v" per pose component."""
    joints0 = model.rest_joints(np.zeros(N_SHAPE_PCA))[0]
    m = control_matrix(joints0)  # (C, 20, 3)
    norm = np.einsum("cbk,cbk->c", m, m)
    mean = model.theta_to_pose_aa(np.zeros(N_POSE_PCA))[0]
    out = []
    for i in range(N_POSE_PCA):
        t = np.zeros(N_POSE_PCA)
        t[i] = 1.0
        d = model.theta_to_pose_aa(t)[0] - mean
        proj = np.einsum("cbk,bk->c", m, d) / norm
        c = int(np.argmax(np.abs(proj) * np.sqrt(norm)))  # by radians moved, not by value
        out.append(f"{i + 1} · {CONTROLS[c][1]} {proj[c]:+.2f}")
    return out


def _measurements(joints):
    """(length, breadth, finger) mm from joints (25, 3)."""
    length = np.linalg.norm(joints[_J["dis3_end"]] - joints[_J["carpal"]])
    breadth = np.linalg.norm(joints[_J["pro2"]] - joints[_J["pro5"]])
    finger = sum(np.linalg.norm(joints[_J[b]] - joints[_J[a]])
                 for a, b in (("pro3", "int3"), ("int3", "dis3"), ("dis3", "dis3_end")))
    return np.array([length, breadth, finger])


_BETA_NAMES = ("Length", "Breadth", "Finger")


def beta_labels(model):
    """[str] * 20: "<n> · <measurement> ±x mm" per shape component (the two largest when the
    second is at least half the first)."""
    base = _measurements(model.rest_joints(np.zeros(N_SHAPE_PCA))[0])
    out = []
    for i in range(N_SHAPE_PCA):
        b = np.zeros(N_SHAPE_PCA)
        b[i] = 1.0
        d = _measurements(model.rest_joints(b)[0]) - base
        order = np.argsort(-np.abs(d))
        parts = [f"{_BETA_NAMES[order[0]]} {d[order[0]]:+.1f}"]
        if abs(d[order[1]]) >= 0.5 * abs(d[order[0]]):
            parts.append(f"{_BETA_NAMES[order[1]]} {d[order[1]]:+.1f}")
        out.append(f"{i + 1} · {', '.join(parts)} mm")
    return out


def srgb_to_lab(rgb):
    """(..., 3) sRGB in [0, 1] -> CIE L*a*b* (D65)."""
    c = np.asarray(rgb, dtype=np.float64)
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    m = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722],
                  [0.0193, 0.1192, 0.9505]])
    xyz = lin @ m.T / np.array([0.95047, 1.0, 1.08883])
    f = np.where(xyz > (6 / 29) ** 3, np.cbrt(xyz), xyz / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.stack([116 * f[..., 1] - 16, 500 * (f[..., 0] - f[..., 1]),
                     200 * (f[..., 1] - f[..., 2])], axis=-1)


def _sample(space, step=2):
    """(basis (K, h', w', 3) float32, mean (h', w', 3)) on every ``step``-th texel of the basis
    grid, the mean point-sampled at the same texel centres (the maps are smooth)."""
    basis = np.asarray(space.basis[:N_APPEARANCE_PCA, ::step, ::step], dtype=np.float32)
    k, h, w, _ = space.basis.shape
    mh, mw = space.mean.shape[:2]
    iy = ((np.arange(0, h, step) + 0.5) * mh / h).astype(int)
    ix = ((np.arange(0, w, step) + 0.5) * mw / w).astype(int)
    mean = np.asarray(space.mean[iy][:, ix], dtype=np.float32)
    return basis, mean


def skin_texels(basis):
    """(h, w) bool: texels some component changes (the UV islands; the background is the same
    for the whole population)."""
    b = np.abs(basis).max(axis=(0, 3))
    return b > 1e-3 * b.max()


#: (name, L*a*b* axis, units per "step" so that changes compare across axes)
_ALPHA_AXES = (("Lighter", "Darker", 0, 1.0, "L*"), ("Redder", "Greener", 1, 0.5, "a*"),
               ("Yellower", "Bluer", 2, 0.5, "b*"))


def alpha_labels(model):
    """[str] * 10 per appearance component, e.g. "1 · Darker (L* -9.3)"; [] without textures."""
    if not getattr(model, "has_textures", False):
        return []
    space = model.textures_space["diffuse"]
    basis, mean = _sample(space)
    mask = skin_texels(basis)
    mean = mean[mask]
    lab0 = srgb_to_lab(np.clip(mean, 0, 1)).mean(axis=0)
    out = []
    for i in range(len(basis)):
        delta = basis[i][mask] * float(space.std[i])
        d = srgb_to_lab(np.clip(mean + delta, 0, 1)).mean(axis=0) - lab0
        scores = [abs(d[ax]) / unit for _, _, ax, unit, _ in _ALPHA_AXES]
        j = int(np.argmax(scores))
        up, down, ax, _, sym = _ALPHA_AXES[j]
        out.append(f"{i + 1} · {up if d[ax] > 0 else down} ({sym} {d[ax]:+.1f})")
    return out


def component_labels(model, what):
    """Labels for "theta", "beta" or "alpha" of ``model``."""
    fn = {"theta": theta_labels, "beta": beta_labels, "alpha": alpha_labels}.get(what)
    if fn is None:
        raise ValueError(f"component labels: expected 'theta', 'beta' or 'alpha', got {what!r}")
    return fn(model)
