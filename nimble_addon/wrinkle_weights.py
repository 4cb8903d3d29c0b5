"""Where the skin may wrinkle, and how deep a fold is: numpy only, no bpy.

The skin's cloth simulation (``rendering/wrinkles.py``, docs/WRINKLES.md) is pinned to the
skinned surface everywhere except where real skin folds. ``pin_weights`` computes that map from
the skin's rest surface and the 25 rest joints; ``fold_depth`` is the measure the checks use.

All positions are model millimetres (any consistent frame: the functions only use distances
and the joints). ``skin_v`` (N, 3), ``skin_f`` (F, 3) indexing ``skin_v``, ``joints`` (25, 3).

Free regions (pin weight 0 at the core, rising smoothly to 1 = pinned):

- the purlicue and thenar web: skin near the two triangles thumb CMC - thumb MCP - index MCP
  and thumb CMC - index MCP - index metacarpal base (joints 1, 2, 6 and 1, 6, 5);
- knuckles and finger flexion sides: a band across every finger MCP, PIP and DIP and the thumb
  MCP and IP, around the whole finger (the dorsal side is the knuckle, the palmar side the
  flexion crease), limited to skin whose nearest bone meets at that joint;
- palm creases: the palmar side of the palm over the finger metacarpals (partly free).

Everything else is pinned: the wrist, the back of the hand, fingertips and nails, and every
vertex that is not on a skin surface triangle (the tetrahedral interior).
"""

import numpy as np

from .constants import BONE_HEAD_JOINT, BONE_TAIL_JOINT
from .mesh import edges_of, neighbour_mean, taubin_smooth, vertex_normals

#: Triangles of joints spanning the thumb-index web (purlicue, thenar web).
WEB_TRIANGLES = ((1, 2, 6), (1, 6, 5))
#: Joints with a flexion crease / knuckle band: thumb MCP, IP; every finger MCP, PIP, DIP.
CREASE_JOINTS = (2, 3, 6, 7, 8, 11, 12, 13, 16, 17, 18, 21, 22, 23)
#: The finger metacarpal bones (index..little), whose palmar skin carries the palm creases.
PALM_BONES = (4, 8, 12, 16)
#: Muscle groups that lie on the palmar side (by name, see constants.MUSCLE_GROUP_NAMES).
PALMAR_MUSCLES = ("thenar", "adductor_pollicis", "palmar_interossei", "lumbricals", "hypothenar")

#: Default sizes in mm (documented in docs/WRINKLES.md).
WEB_RADIUS = 14.0        # fully free within this distance of the web triangles ...
WEB_FALLOFF = 8.0        # ... then rising to pinned over this distance
CREASE_HALF_WIDTH = 3.0  # fully free within this distance along the bone axis of a joint ...
CREASE_FALLOFF = 3.0     # ... then rising to pinned over this distance
PALM_FREE = 0.6          # free weight (1 - pin) on the palmar side of the metacarpals
PIN_FLOOR = 0.4          # the lowest pin weight: even "free" skin keeps a soft spring to the
                         # skinned surface (the subcutaneous tissue under it)


# --------------------------------------------------------------------------- mesh helpers

def smooth_scalar(values, faces, iterations=3):
    """A few umbrella-averaging passes of a per-vertex scalar over the surface."""
    vals = np.asarray(values, dtype=np.float64)
    edges = edges_of(faces)
    for _ in range(int(iterations)):
        vals = 0.5 * vals + 0.5 * neighbour_mean(vals, edges, len(vals))
    return vals


# --------------------------------------------------------------------------- fold measure

def fold_offsets(v, faces, iterations=30):
    """Signed distance (N,) of each vertex from the Taubin-smoothed surface, along the smoothed
    surface's normal (positive = outside, i.e. a ridge; negative = a furrow). mm."""
    s = taubin_smooth(v, faces, iterations)
    return np.einsum("ij,ij->i", np.asarray(v, dtype=np.float64) - s, vertex_normals(s, faces))


def fold_depth(v, faces, region, iterations=30):
    """The fold measure of the checks: the RMS distance (mm) of the region's vertices from the
    Taubin-smoothed surface (30 λ|μ passes, λ = 0.5, μ = -0.53), measured along the smoothed
    normal. A flat or gently curved patch scores ~0; ridges and furrows raise it.

    v: (N, 3) surface vertices; faces: (F, 3); region: (N,) bool or an index array.
    """
    d = fold_offsets(v, faces, iterations)[region]
    return float(np.sqrt(np.mean(d * d))) if d.size else 0.0


# --------------------------------------------------------------------------- geometry

def point_segment_distance(p, a, b):
    """Distances (N,) from points p (N, 3) to the segment a-b, and the parameter t (N,)."""
    ab = b - a
    t = np.clip((p - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1), t


def point_triangle_distance(p, a, b, c):
    """Distances (N,) from points p (N, 3) to the (filled) triangle a, b, c."""
    n = np.cross(b - a, c - a)
    nn = float(n @ n)
    if nn < 1e-12:
        return np.minimum.reduce([point_segment_distance(p, x, y)[0]
                                  for x, y in ((a, b), (b, c), (c, a))])
    # barycentric coordinates of the projection
    w = p - a
    e1, e2 = b - a, c - a
    d11, d12, d22 = e1 @ e1, e1 @ e2, e2 @ e2
    d1, d2 = w @ e1, w @ e2
    den = d11 * d22 - d12 * d12
    s = (d22 * d1 - d12 * d2) / den
    t = (d11 * d2 - d12 * d1) / den
    inside = (s >= 0) & (t >= 0) & (s + t <= 1)
    plane = np.abs(w @ n) / np.sqrt(nn)
    edge = np.minimum.reduce([point_segment_distance(p, x, y)[0]
                              for x, y in ((a, b), (b, c), (c, a))])
    return np.where(inside, plane, edge)


def _ramp(d, core, falloff):
    """1 within ``core``, falling smoothly (smoothstep) to 0 at ``core + falloff``."""
    x = np.clip((np.asarray(d, dtype=np.float64) - core) / max(falloff, 1e-9), 0.0, 1.0)
    return 1.0 - x * x * (3.0 - 2.0 * x)


def bone_segments(joints):
    """(20, 2, 3) head/tail points of the 20 bones."""
    j = np.asarray(joints, dtype=np.float64)
    return np.stack([j[list(BONE_HEAD_JOINT)], j[list(BONE_TAIL_JOINT)]], axis=1)


def nearest_bone(points, joints):
    """Index (N,) of the nearest bone segment, and the distances (N, 20) to all of them."""
    seg = bone_segments(joints)
    d = np.stack([point_segment_distance(points, s[0], s[1])[0] for s in seg], axis=1)
    return np.argmin(d, axis=1), d


def palm_normal(joints, palmar_points=None):
    """Unit normal (3,) of the palm plane (wrist + the four finger MCPs), pointing palmar.

    palmar_points: (M, 3) points known to lie on the palmar side (e.g. the thenar, hypothenar
    and lumbrical muscle vertices) fix the sign; without them the thumb's MCP and IP joints,
    which sit in front of the metacarpal plane in a resting hand, are used.
    """
    j = np.asarray(joints, dtype=np.float64)
    pts = j[[0, 6, 11, 16, 21]]
    centre = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - centre)
    n = vt[2]
    ref = j[[2, 3]] if palmar_points is None or len(palmar_points) == 0 else palmar_points
    if float(np.mean((np.asarray(ref, dtype=np.float64) - centre) @ n)) < 0:
        n = -n
    return n


# --------------------------------------------------------------------------- the pin map

def free_weights(skin_v, joints, palmar_points=None, *, web_radius=WEB_RADIUS,
                 web_falloff=WEB_FALLOFF, crease_half_width=CREASE_HALF_WIDTH,
                 crease_falloff=CREASE_FALLOFF, palm_free=PALM_FREE):
    """Per-vertex freedom (N,) in [0, 1] (1 = free to fold), before surface smoothing, and the
    per-region parts as a dict {"web", "crease", "palm"} of (N,) arrays."""
    p = np.asarray(skin_v, dtype=np.float64)
    j = np.asarray(joints, dtype=np.float64)
    seg = bone_segments(j)

    web = np.zeros(len(p))
    for a, b, c in WEB_TRIANGLES:
        web = np.maximum(web, _ramp(point_triangle_distance(p, j[a], j[b], j[c]),
                                    web_radius, web_falloff))

    nearest, _ = nearest_bone(p, j)
    crease = np.zeros(len(p))
    for jt in CREASE_JOINTS:
        bones = [b for b in range(20) if BONE_HEAD_JOINT[b] == jt or BONE_TAIL_JOINT[b] == jt]
        near = np.isin(nearest, bones)
        if not near.any():
            continue
        # the axis of the joint: mean direction of the bones meeting there
        axes = [seg[b, 1] - seg[b, 0] for b in bones]
        axis = np.sum([a / np.linalg.norm(a) for a in axes], axis=0)
        axis /= max(np.linalg.norm(axis), 1e-12)
        along = np.abs((p[near] - j[jt]) @ axis)
        crease[near] = np.maximum(crease[near], _ramp(along, crease_half_width, crease_falloff))

    palm = np.zeros(len(p))
    n = palm_normal(j, palmar_points)
    on_palm_bone = np.isin(nearest, PALM_BONES)
    front = (p - j[[0, 6, 11, 16, 21]].mean(axis=0)) @ n > 0
    sel = on_palm_bone & front
    if sel.any():
        # along each metacarpal: free in the middle and distal parts, pinned near the wrist
        t = np.zeros(len(p))
        for b in PALM_BONES:
            m = sel & (nearest == b)
            if m.any():
                t[m] = point_segment_distance(p[m], seg[b, 0], seg[b, 1])[1]
        palm[sel] = palm_free * np.clip((t[sel] - 0.15) / 0.25, 0.0, 1.0)

    free = np.maximum.reduce([web, crease, palm])
    return free, {"web": web, "crease": crease, "palm": palm}


def pin_weights(skin_v, skin_f, joints, surface_mask=None, palmar_points=None,
                smoothing=3, floor=PIN_FLOOR, **sizes):
    """The cloth pin weight map (N,) in [floor, 1]: 1 = pinned to the skinned surface, lower =
    free to fold, held only by a soft spring (Blender's pin stiffness times the weight) to the
    skinned surface; ``floor`` where the skin folds most freely. Vertices in no face, and those
    outside ``surface_mask`` (the tetrahedral interior), are always 1. ``sizes`` override the
    region sizes (see ``free_weights``).

    skin_v: (N, 3) rest skin in mm; skin_f: (F, 3); joints: (25, 3) rest joints in mm;
    surface_mask: (N,) bool or None; palmar_points: (M, 3) or None (see ``palm_normal``).
    """
    v = np.asarray(skin_v, dtype=np.float64)
    free, _ = free_weights(v, joints, palmar_points, **sizes)
    if smoothing and len(skin_f):
        free = smooth_scalar(free, skin_f, smoothing)
    pin = floor + (1.0 - floor) * np.clip(1.0 - free, 0.0, 1.0)
    on_face = np.zeros(len(v), dtype=bool)
    if len(skin_f):
        on_face[np.asarray(skin_f, dtype=np.int64).ravel()] = True
    if surface_mask is not None:
        on_face &= np.asarray(surface_mask, dtype=bool)
    pin[~on_face] = 1.0
    return pin


def self_collision_mask(skin_v, joints, radius=WEB_RADIUS + WEB_FALLOFF):
    """(N,) bool: where the skin may fold onto itself and so needs self-collision: the
    purlicue and thenar web (the deepest folds). Elsewhere folds are shallow and self-collision
    is left off, which keeps the simulation fast."""
    return purlicue_region(skin_v, joints, radius)


def purlicue_region(skin_v, joints, radius=WEB_RADIUS):
    """(N,) bool: the skin within ``radius`` mm of the web triangles (the fold checks' region)."""
    p = np.asarray(skin_v, dtype=np.float64)
    j = np.asarray(joints, dtype=np.float64)
    d = np.minimum.reduce([point_triangle_distance(p, j[a], j[b], j[c])
                           for a, b, c in WEB_TRIANGLES])
    return d <= radius


# --------------------------------------------------------------------------- inside test

def winding_numbers(points, verts, faces, chunk=32):
    """Generalized winding numbers (M,) of points with respect to a triangle mesh (van Oosterom
    and Strackee's solid angle; ~1 inside a closed outward-oriented surface, ~0 outside,
    ~-1 inside an inward-oriented one). points (M, 3), verts (V, 3), faces (F, 3)."""
    p = np.asarray(points, dtype=np.float64)
    tri = np.asarray(verts, dtype=np.float64)[np.asarray(faces, dtype=np.int64)]  # (F, 3, 3)
    out = np.zeros(len(p))
    for s in range(0, len(p), chunk):
        r = tri[None] - p[s:s + chunk, None, None, :]  # (m, F, 3, 3)
        a, b, c = r[:, :, 0], r[:, :, 1], r[:, :, 2]
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        det = np.einsum("mfi,mfi->mf", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("mfi,mfi->mf", a, b) * lc
               + np.einsum("mfi,mfi->mf", b, c) * la + np.einsum("mfi,mfi->mf", c, a) * lb)
        out[s:s + chunk] = np.arctan2(det, den).sum(axis=1) / (2.0 * np.pi)
    return out


def points_inside(points, verts, faces, margin=0.0):
    """(M,) bool: points inside the closed mesh (|winding number| > 0.5). Points farther than
    ``margin`` outside the mesh's bounding box are skipped as outside (fast path)."""
    p = np.asarray(points, dtype=np.float64)
    verts = np.asarray(verts, dtype=np.float64)
    lo, hi = verts.min(axis=0) - margin, verts.max(axis=0) + margin
    cand = np.all((p >= lo) & (p <= hi), axis=1)
    inside = np.zeros(len(p), dtype=bool)
    if cand.any():
        inside[cand] = np.abs(winding_numbers(p[cand], verts, faces)) > 0.5
    return inside
