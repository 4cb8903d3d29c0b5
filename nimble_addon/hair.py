"""Fine hair on the back of the hand, without Blender: where it grows, how much, and its colour.

The hand's fine (mostly vellus) hair grows on the dorsum of the hand and of the proximal
phalanges, never on the palm, the finger pads or the nails. ``hair_density`` gives each skin
vertex a weight in [0, 1] from the rest pose: the bones the vertex follows (carpal, metacarpals
and proximal phalanges grow hair; the middle and distal phalanges do not) times how much its
normal faces away from the palm (the build's palmar direction: the palm normal, rotated for
the thumb). ``hair_count`` turns a density per cm² into a strand count over those weights.

Its colour follows the skin type: ``skin_type`` classifies an appearance α by the ITA° angle
of its median skin colour (the classes of Chardon et al.: > 55° I, 41-55 II, 28-41 III, 10-28
IV, -30-10 V, < -30 VI), and ``HAIR_MELANIN`` holds a melanin concentration per type for a
melanin-parametrised hair shader (0 white, 1 black): light, sparse body hair on fair skin,
dark brown on dark skin.
"""

import math

import numpy as np

from .armature import merged_weights
from .mesh import vertex_normals

#: ITA° lower bounds of types I..V (below the last: VI).
ITA_CLASSES = ((55.0, 1), (41.0, 2), (28.0, 3), (10.0, 4), (-30.0, 5))
#: Hair melanin (0..1) and its redness per Fitzpatrick type I..VI: fine body hair is lighter
#: than scalp hair of the same person.
HAIR_MELANIN = (0.22, 0.32, 0.45, 0.6, 0.72, 0.82)
HAIR_REDNESS = (0.45, 0.4, 0.35, 0.3, 0.25, 0.2)
#: Bones that grow hair, with their weight: carpal (the back of the wrist), the metacarpals
#: (the dorsum) and the proximal phalanges.
HAIR_BONES = {0: 0.8, 1: 1.0, 4: 1.0, 8: 1.0, 12: 1.0, 16: 1.0,
              2: 0.7, 5: 0.7, 9: 0.7, 13: 0.7, 17: 0.7}
THUMB_BONES = (1, 2, 3)
#: Strand length range (mm) and diameter (mm) of the hand's fine hair.
HAIR_LENGTH_MM = (1.0, 4.0)
HAIR_DIAMETER_MM = 0.03
#: Strands per cm² of fully weighted skin (sparse: the back of the hand has ~10-30).
HAIR_PER_CM2 = 18.0


def _smoothstep(e0, e1, x):
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def palmar_directions(joints):
    """(20, 3) unit palmar direction per bone from the joints (25, 3): the palm normal (out of
    the palm of a right hand), rotated towards the index finger for the thumb's bones."""
    f = _unit(joints[11] - joints[0])  # wrist -> middle MCP
    lat = joints[6] - joints[21]  # little -> index MCP
    lat = _unit(lat - (lat @ f) * f)
    n = np.cross(lat, f)
    out = np.tile(n, (20, 1))
    for b, (head, tail) in zip(THUMB_BONES, ((1, 2), (2, 3), (3, 4))):
        a = _unit(joints[tail] - joints[head])
        pn = _unit(n - (n @ a) * a)
        w = joints[6] - joints[2]
        w = _unit(w - (w @ a) * a)
        out[b] = _unit(pn + w)
    return out


def hair_density(model):
    """(NS,) per skin vertex weight in [0, 1] of hair growth (0 on the palm, the pads, the
    middle and distal phalanges and the nails; inner vertices 0)."""
    out = model.forward()
    verts = out.skin_v[0]
    joints = out.joints[0]
    sl = model.tissue_slices["skin"]
    w = merged_weights(np.asarray(model.all_sw[sl], np.float64))
    region = sum(w[:, b] * s for b, s in HAIR_BONES.items())
    normals = vertex_normals(verts, np.asarray(model.skin_f))
    pdir = palmar_directions(joints)
    cos_p = np.einsum("nb,bk,nk->n", w, pdir, normals)  # bone-weighted palmar cosine
    dorsal = _smoothstep(0.15, 0.55, -cos_p)
    dens = _smoothstep(0.1, 0.6, region) * dorsal  # none where other bones lead
    dens[~np.asarray(model.skin_v_surface_mask, dtype=bool)] = 0.0
    return dens


def hair_count(model, density=None, per_cm2=HAIR_PER_CM2):
    """Number of strands for ``per_cm2`` strands per cm² of fully weighted skin."""
    if density is None:
        density = hair_density(model)
    v = model.forward().skin_v[0]
    f = np.asarray(model.skin_f)
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]),
                                axis=1)
    weighted_mm2 = float((area * density[f].mean(1)).sum())
    return max(1, int(round(per_cm2 * weighted_mm2 / 100.0)))


def _srgb_to_lab(srgb):
    c = np.asarray(srgb, dtype=np.float64)
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    m = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]])
    xyz = lin @ m.T / np.array([0.95047, 1.0, 1.08883])
    f = np.where(xyz > (6 / 29) ** 3, np.cbrt(xyz), xyz / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.stack([116 * f[..., 1] - 16, 500 * (f[..., 0] - f[..., 1]),
                     200 * (f[..., 1] - f[..., 2])], -1)


def skin_ita(model, alpha):
    """ITA° of the median diffuse colour over the skin's UV vertices at appearance ``alpha``
    (10,): the map evaluated at those texels only (mean plus bilinear components)."""
    space = model.textures_space["diffuse"]
    alpha = np.asarray(alpha, dtype=np.float64).reshape(-1)
    u, v = np.asarray(model.skin_uv, dtype=np.float64).T
    H, W = space.size
    rows = np.clip(np.round((1 - v) * (H - 1)).astype(int), 0, H - 1)
    cols = np.clip(np.round(u * (W - 1)).astype(int), 0, W - 1)
    k, h, w, _ = space.basis.shape
    y = np.clip((rows + 0.5) * (h / H) - 0.5, 0, h - 1)
    x = np.clip((cols + 0.5) * (w / W) - 0.5, 0, w - 1)
    y0, x0 = np.floor(y).astype(int), np.floor(x).astype(int)
    y1, x1 = np.minimum(y0 + 1, h - 1), np.minimum(x0 + 1, w - 1)
    fy, fx = (y - y0)[None, :, None], (x - x0)[None, :, None]
    n = min(len(alpha), k)
    b = space.basis[:n]

    def at(r, c):
        return np.asarray(b[:, r, c], dtype=np.float64)

    up = ((1 - fy) * (1 - fx) * at(y0, x0) + (1 - fy) * fx * at(y0, x1)
          + fy * (1 - fx) * at(y1, x0) + fy * fx * at(y1, x1))  # (n, T, 3)
    comp = np.tensordot(alpha[:n] * np.asarray(space.std[:n], dtype=np.float64), up, 1)
    srgb = np.clip(np.asarray(space.mean[rows, cols], dtype=np.float64) + comp, 0, 1)
    lab = _srgb_to_lab(np.median(srgb, axis=0))
    return math.degrees(math.atan2(lab[0] - 50.0, lab[2]))


def skin_type(model, alpha):
    """Fitzpatrick type 1..6 of appearance ``alpha`` from its ITA° class."""
    ita = skin_ita(model, alpha)
    return next((t for bound, t in ITA_CLASSES if ita > bound), 6)


def hair_colour(model, alpha):
    """(melanin, redness) of the hand's fine hair for appearance ``alpha``."""
    t = skin_type(model, alpha)
    return HAIR_MELANIN[t - 1], HAIR_REDNESS[t - 1]
