"""Skin relief as height fields (mm) on the UV raster, and their tangent-space normal maps.

Each feature is one fixed height *layer* defined from the 3D geometry and the joints (so it
is continuous across UV seams); a hand's height field is a weighted sum of the layers (the
weights carry age and individual variation), and its normal map follows from the surface
gradient of the height expressed in the mesh's per-vertex tangent frame (tangent along dP/du,
bitangent = sign · N × T), which is what Blender's Normal Map node (tangent space, UV map)
reconstructs: n_world = x T + y B + z N.

Layers (see ``LAYERS``): palm creases (thenar, proximal and distal transverse, the wrist
creases), flexion creases at every finger joint (placed from the joints; MCP/PIP/DIP layers),
dorsal knuckle wrinkles (MCP/PIP/DIP layers), ``fine`` (dorsal cross-hatch micro-wrinkles),
``pores``, ``prints`` (fingerprint ridges on the pads), ``nail`` (nail plate and its folds),
``nail_ridges`` (longitudinal ridges on the nail plate).
"""

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from ...constants import JOINT_BONE
from .anatomy import DISTAL_BONES, FINGER_BONES, FINGER_JOINTS, PALM_BONES, _joint_axial, \
    in_bones, smoothstep

#: Height layers; the crease, flexion and knuckle families are split so that each hand can
#: weight them independently (creases do not all deepen alike).
LAYERS = ("crease_distal_transverse", "crease_proximal_transverse", "crease_thenar", "crease_wrist",
          "flexion_mcp", "flexion_pip", "flexion_dip", "knuckle_mcp", "knuckle_pip", "knuckle_dip",
          "fine", "pores", "prints", "nail", "nail_ridges")
CREASE_LAYERS = LAYERS[:7]


def _catmull_rom(points, n=400):
    p = np.asarray(points, dtype=np.float64)
    p = np.vstack([2 * p[0] - p[1], p, 2 * p[-1] - p[-2]])
    out = []
    for i in range(1, len(p) - 2):
        t = np.linspace(0, 1, n // (len(p) - 3), endpoint=False)[:, None]
        p0, p1, p2, p3 = p[i - 1], p[i], p[i + 1], p[i + 2]
        out.append(0.5 * ((2 * p1) + (-p0 + p2) * t + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t ** 2
                          + (-p0 + 3 * p1 - 3 * p2 + p3) * t ** 3))
    out.append(p[-2][None])
    return np.vstack(out)


def palm_crease_curves(an):
    """The palm's major creases as 2D polylines in palm-frame coordinates (palm lengths),
    placed relative to the MCP joints (see anatomy.HandFrame): {name: (n, 2)}."""
    q = an.frame.coords(an.joints)[:, :2]
    j2, j6, j11, j16, j21 = q[2], q[6], q[11], q[16], q[21]
    r0 = np.array([j6[0] + 0.07, j6[1] - 0.17])  # radial edge between thumb and index
    curves = {
        "distal_transverse": [(j21[0] - 0.08, j21[1] - 0.08), (j16[0], j16[1] - 0.12),
                              (j11[0] + 0.02, j11[1] - 0.10),
                              (0.5 * (j6[0] + j11[0]), 0.5 * (j6[1] + j11[1]) - 0.03)],
        "proximal_transverse": [tuple(r0), (j11[0], r0[1] - 0.12), (j16[0], r0[1] - 0.20),
                                (j21[0] + 0.02, r0[1] - 0.25)],
        "thenar": [(r0[0], r0[1] - 0.02), (r0[0] - 0.13, 0.62), (r0[0] - 0.19, 0.40),
                   (r0[0] - 0.20, 0.18), (r0[0] - 0.18, 0.04)],
        "wrist_distal": [(j21[0] - 0.1, -0.03), (0.0, -0.04), (j2[0] - 0.05, -0.03)],
        "wrist_proximal": [(j21[0] - 0.1, -0.10), (0.0, -0.11), (j2[0] - 0.05, -0.10)],
    }
    del j2
    return {k: _catmull_rom(v) for k, v in curves.items()}


_CREASE = {  # depth mm, half-width (sigma) mm: major palmar creases are ~0.3-0.5 mm deep
    # folds about 1.5-2 mm wide (a shadowed fold of the skin, not a drawn line)
    "distal_transverse": (0.34, 0.8), "proximal_transverse": (0.34, 0.8),
    "thenar": (0.38, 0.85), "wrist_distal": (0.18, 0.55), "wrist_proximal": (0.12, 0.45),
}


def layer_palm_creases(an, sel):
    """{curve name: height (H, W)} for the palm's creases."""
    out = {}
    palm_w = an.palmar * (in_bones(an, PALM_BONES) | (an.q[..., 1] < 0.05))
    idx = np.nonzero(sel & (palm_w > 0.02))
    pts = an.q[..., :2][idx] * an.frame.length  # mm
    for name, curve in palm_crease_curves(an).items():
        h = np.zeros(an.bone.shape)
        depth, sigma = _CREASE[name]
        c = curve * an.frame.length
        dist, k = cKDTree(c).query(pts, distance_upper_bound=6 * sigma)
        k = np.minimum(k, len(c) - 1)
        tpar = k / (len(c) - 1)
        taper = smoothstep(0.0, 0.15, tpar) * smoothstep(0.0, 0.15, 1 - tpar)
        g = np.where(np.isfinite(dist), np.exp(-0.5 * (dist / sigma) ** 2), 0.0)
        h[idx] -= depth * taper * g * palm_w[idx]
        out[name] = h
    return out


def layer_flexion(an, sel):
    """Flexion creases per joint kind: (3, H, W) for MCP, PIP, DIP."""
    h = np.zeros((3,) + an.bone.shape)
    palmar_side = smoothstep(0.15, 0.55, -an.side_cos)
    for j, kind in FINGER_JOINTS:
        s, near = _joint_axial(an, j)
        thumb = j in (2, 3)
        if kind == 0 and not thumb:
            off = 0.30 * an.seg_len[JOINT_BONE[j]]
            lines = [(off - 0.7, 0.22), (off + 0.7, 0.18)]
            w = near * an.palmar
        elif kind == 0:
            lines = [(-0.9, 0.22), (0.9, 0.2)]
            w = near * palmar_side
        elif kind == 1:
            lines = [(-0.9, 0.24), (0.7, 0.2)] if not thumb else [(0.0, 0.25)]
            w = near * palmar_side
        else:
            lines = [(-0.3, 0.2)]
            w = near * palmar_side
        for off, depth in lines:
            h[kind] -= depth * w * np.exp(-0.5 * ((s - off) / 0.45) ** 2)
    return h * sel


def layer_knuckle(an, sel, noise):
    """Dorsal knuckle wrinkles per joint kind: (3, H, W) for MCP, PIP, DIP."""
    h = np.zeros((3,) + an.bone.shape)
    dorsal_side = smoothstep(0.1, 0.5, an.side_cos)
    for j, kind in FINGER_JOINTS:
        s, near = _joint_axial(an, j)
        sigma, period, amp = ((5.0, 2.4, 0.05), (3.4, 1.35, 0.09), (2.2, 1.1, 0.06))[kind]
        s2 = s - 1.5 * (1 - an.side_cos) + 0.25 * noise  # arcs bend proximally at the sides
        env = np.exp(-0.5 * (s / sigma) ** 2)
        h[kind] -= (
            amp * near * dorsal_side * env * (0.5 - 0.5 * np.cos(2 * np.pi * s2 / period)) ** 2
        )
    return h * sel


def sine_noise(pos, wavelength, n_terms=12, seed=0):
    """Smooth 3D noise in [-1, 1] (a sum of random plane waves): pos (..., 3) mm."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n_terms, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    k = d * (2 * np.pi / wavelength) * rng.uniform(0.7, 1.4, (n_terms, 1))
    ph = rng.uniform(0, 2 * np.pi, n_terms)
    out = np.zeros(pos.shape[:-1])
    for i in range(n_terms):
        out += np.sin(pos @ k[i] + ph[i])
    return out / np.sqrt(n_terms / 2)


def _aa(an, period_mm):
    """Amplitude factor that fades out detail finer than ~2.5 texels (no aliasing)."""
    return smoothstep(2.2, 3.5, period_mm / an.texel_mm)


def layer_fine(an, pos, sel):
    n1 = sine_noise(pos, 6.0, seed=11)
    n2 = sine_noise(pos, 6.0, seed=12)
    a = np.sin(2 * np.pi * (pos @ an.frame.f) / 0.75 + 2.5 * n1)
    b = np.sin(2 * np.pi * (pos @ (0.6 * an.frame.lateral + 0.8 * an.frame.n)) / 0.9 + 2.5 * n2)
    h = -0.012 * (np.maximum(a, 0) ** 3 + 0.7 * np.maximum(b, 0) ** 3)
    return h * (1 - 0.7 * an.palmar) * _aa(an, 0.75) * sel


def layer_pores(an, sel, seed=5):
    rng = np.random.default_rng(seed)
    density = an.texel_mm ** 2 / 0.45  # ~ one pore per 0.45 mm²
    imp = (rng.random(an.bone.shape) < density).astype(np.float64)
    h = -ndimage.gaussian_filter(imp, 0.75) * 2 * np.pi * 0.75 ** 2 * 0.028
    return h * (1 - 0.6 * an.palmar) * sel


def layer_prints(an, pos, sel):
    h = np.zeros(an.bone.shape)
    warp = sine_noise(pos, 4.0, seed=21)
    for fi, bones in enumerate(FINGER_BONES):
        b = bones[-1]
        m = (an.bone == b) & sel
        if not m.any():
            continue
        ax = an.seg_axis[b]
        pdir = an.palmar_dir[b] - (an.palmar_dir[b] @ ax) * ax
        pdir /= np.linalg.norm(pdir)
        lat = np.cross(ax, pdir)
        c = an.seg_head[b] + ax * 0.6 * an.seg_len[b]
        d = pos[m] - c
        a_, l_ = d @ ax, d @ lat
        # a loop / whorl: ellipses elongated along the finger, bent into a loop on one side
        r = np.sqrt((a_ / 1.5) ** 2 + l_**2) + 0.35 * np.maximum(a_, 0) * np.sign(l_ + 0.5) * (
            fi % 2
        )
        phase = 2 * np.pi * r / 0.48 + 1.2 * warp[m]
        h[m] = 0.018 * np.cos(phase)
    w = an.palmar * smoothstep(0.1, 0.35, an.u) * in_bones(an, DISTAL_BONES)
    return h * w * _aa(an, 0.48)


def layer_nail(an, regions):
    """The nail plate raised 0.25 mm with a rounded rim, the groove where it meets its folds,
    and the slightly puffed proximal and lateral folds."""
    tm = float(np.median(an.texel_mm))
    nail = regions["nail"]
    edge = ndimage.gaussian_filter(nail, 0.12 / tm)
    plate = 0.25 * smoothstep(0.2, 0.8, edge)
    e = ndimage.gaussian_filter(nail, 0.25 / tm)
    groove = 4 * e * (1 - e) * (1 - regions["free_edge"])
    return plate - 0.09 * groove + 0.06 * regions["nail_fold"]


def layer_nail_ridges(an, pos, nail_mask):
    h = np.zeros(an.bone.shape)
    for b in DISTAL_BONES:
        ax = an.seg_axis[b]
        pdir = an.palmar_dir[b] - (an.palmar_dir[b] @ ax) * ax
        lat = np.cross(ax, pdir / np.linalg.norm(pdir))
        m = an.bone == b
        h[m] = 0.008 * np.sin(2 * np.pi * (pos[m] @ lat) / 0.4)
    return h * nail_mask * _aa(an, 0.4)


def build_layers(raster, an, regions):
    """All height layers (mm), each (H, W), dilated past the charts."""
    pos = raster.pos
    sel = np.ones(raster.mask.shape, bool)  # defined everywhere (then dilated)
    noise = sine_noise(pos, 3.0, seed=3)
    creases = layer_palm_creases(an, raster.mask)
    flex = layer_flexion(an, sel)
    knuckle = layer_knuckle(an, sel, noise)
    # the nail plate is smooth keratin: no pores, skin micro-wrinkles or knuckle folds on it
    # (only its own faint longitudinal ridges)
    skin = 1.0 - regions["nail"]
    knuckle = knuckle * skin
    layers = {
        "crease_distal_transverse": creases["distal_transverse"],
        "crease_proximal_transverse": creases["proximal_transverse"],
        "crease_thenar": creases["thenar"],
        "crease_wrist": creases["wrist_distal"] + creases["wrist_proximal"],
        "flexion_mcp": flex[0], "flexion_pip": flex[1], "flexion_dip": flex[2],
        "knuckle_mcp": knuckle[0], "knuckle_pip": knuckle[1], "knuckle_dip": knuckle[2],
        "fine": layer_fine(an, pos, sel) * skin,
        "pores": layer_pores(an, sel) * skin,
        "prints": layer_prints(an, pos, sel),
        "nail": layer_nail(an, regions),
        "nail_ridges": layer_nail_ridges(an, pos, regions["nail"]),
    }
    return {k: raster.dilate(v).astype(np.float32) for k, v in layers.items()}


def tangent_gradients(raster, h):
    """Surface gradient of a height field h (H, W) (mm) in the texel tangent frame:
    (H, W, 2) = (∇h·T, ∇h·B), dimensionless (mm per mm)."""
    H, W = h.shape
    dh_dc = np.gradient(h, axis=1)
    dh_dr = np.gradient(h, axis=0)
    hu, hv = dh_dc * W, -dh_dr * H  # per UV unit (v grows upwards, rows downwards)
    pu, pv = raster.pu, raster.pv
    g11 = (pu * pu).sum(-1)
    g12 = (pu * pv).sum(-1)
    g22 = (pv * pv).sum(-1)
    det = np.maximum(g11 * g22 - g12 * g12, 1e-12)
    cu = (g22 * hu - g12 * hv) / det
    cv = (-g12 * hu + g11 * hv) / det
    grad = cu[..., None] * pu + cv[..., None] * pv  # (H, W, 3) world
    gt = (grad * raster.tangent).sum(-1)
    gb = (grad * raster.bitangent).sum(-1)
    return np.stack([gt, gb], -1).astype(np.float32)


def normal_map(grad):
    """Tangent-frame gradient (H, W, 2) -> encoded normal map 0.5 + 0.5 n (H, W, 3)."""
    n = np.concatenate([-grad, np.ones(grad.shape[:-1] + (1,), grad.dtype)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return 0.5 + 0.5 * n
