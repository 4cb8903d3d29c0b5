"""The 20 bones as closed, outward-oriented triangle meshes, sized from the joint chain.

Long bones (metacarpals, phalanges) are lofted along their head→tail axis: a cross-section that
is a superellipse (flatter on the palmar side of the phalanges) whose width/height follow a base
→ shaft → condylar head profile; the base ends in an articular cup around the parent's head
(an enlarged copy of its ellipsoid), the head in an ellipsoidal cap centred at the distal joint
with a palmar intercondylar groove; distal phalanges end in a tuft at the fingertip joint. Radii
are clamped to keep a realistic soft-tissue layer to the skin. The carpus is one block: the
convex hull of ellipsoids for the proximal row, the distal row under each metacarpal base, the
trapezium under the thumb and the pisiform, remeshed.
"""

import numpy as np

from ...constants import BONE_HEAD_JOINT, BONE_NAMES, BONE_TAIL_JOINT, JOINT_PARENTS, JOINT_BONE
from ...mesh import taubin_smooth
from . import geom

# (base w, base h, shaft w, shaft h, head w, head h, reference length) mm, a 185 mm hand.
# w = mediolateral width, h = dorsopalmar height.
DIMS = {
    "met1": (15.5, 13.0, 9.5, 8.5, 14.0, 11.0, 44.0),
    "pro1": (15.5, 10.5, 10.5, 7.0, 13.0, 8.5, 32.0),
    "dis1": (13.5, 7.5, 7.5, 4.5, 10.0, 3.8, 21.0),
    "met": (14.5, 15.0, 8.5, 9.8, 13.0, 13.5, 63.0),
    "pro": (15.0, 10.5, 9.8, 6.8, 11.5, 8.5, 46.0),
    "int": (12.0, 8.8, 8.3, 5.4, 9.6, 7.0, 27.0),
    "dis": (10.5, 6.8, 5.8, 3.9, 7.2, 3.4, 19.0),
}
DIGIT_SCALE = {2: 1.0, 3: 1.03, 4: 0.96, 5: 0.86}
META_BOW = 1.6  # dorsal bow of the metacarpal shafts, mm
GAP = 1.2  # articular gap (cartilage) between neighbouring bones, mm
#: Minimal soft tissue to the skin, (dorsal, lateral, palmar) mm.
TISSUE = (2.0, 2.4, 3.6)


def bone_kind(b):
    name = BONE_NAMES[b]
    if name == "carpal":
        return "carpal", 0
    digit = int(name[3])
    kind = name[:3]
    if digit == 1:
        return kind + "1", 1
    return kind, digit


def bone_dims(b, joints):
    """(wb, hb, ws, hs, wh, hh) mm of bone b, scaled by sqrt(length / reference length)."""
    kind, digit = bone_kind(b)
    d = np.array(DIMS[kind][:6])
    if digit >= 2:
        d = d * DIGIT_SCALE[digit]
    L = np.linalg.norm(joints[BONE_TAIL_JOINT[b]] - joints[BONE_HEAD_JOINT[b]])
    return d * np.clip(np.sqrt(L / DIMS[kind][6]), 0.85, 1.15)


def head_height_fn():
    """head_height(j, joints) for joints.refine_joints: the head of the bone ending at j (or the
    base of the metacarpal starting at a CMC joint)."""

    def head_height(j, J):
        if JOINT_PARENTS[j] <= 0:  # CMC joints (parent 0): the metacarpal base
            return bone_dims(JOINT_BONE[j], J)[1]
        return bone_dims(JOINT_BONE[JOINT_PARENTS[j]], J)[5]

    return head_height


def _superellipse(phi, half_w, half_h_d, half_h_p, n_d, n_p):
    c, s = np.cos(phi), np.sin(phi)
    hh = np.where(c >= 0, half_h_d, half_h_p)
    n = np.where(c >= 0, n_d, n_p)
    return 1.0 / ((np.abs(c) / hh) ** n + (np.abs(s) / half_w) ** n) ** (1.0 / n)


def _smooth_profile(ts, ctrl_t, ctrl_v):
    from scipy.interpolate import PchipInterpolator

    return PchipInterpolator(ctrl_t, ctrl_v, axis=0)(np.clip(ts, ctrl_t[0], ctrl_t[-1]))


def _grid_mesh(rings, pole0, pole1):
    """rings (R, N, 3) -> closed mesh with two poles. Orientation fixed afterwards."""
    R, N, _ = rings.shape
    V = np.concatenate([pole0[None], rings.reshape(-1, 3), pole1[None]])
    F = []
    def idx(r, k):
        return 1 + r * N + (k % N)

    for k in range(N):
        F.append((0, idx(0, k + 1), idx(0, k)))
    for r in range(R - 1):
        for k in range(N):
            a, b, c, d = idx(r, k), idx(r, k + 1), idx(r + 1, k + 1), idx(r + 1, k)
            F.append((a, b, c))
            F.append((a, c, d))
    last = len(V) - 1
    for k in range(N):
        F.append((last, idx(R - 1, k), idx(R - 1, k + 1)))
    F = np.array(F, np.int64)
    return V, geom.orient_outward(V, F)


def _ellipsoid_Q(center, frame, semi):
    """Quadratic form of an ellipsoid: (x-c)^T Q (x-c) = 1. frame columns a, d, l."""
    R = np.stack(frame, 1)
    return R @ np.diag(1.0 / np.asarray(semi) ** 2) @ R.T


#: Length (mm) of a distal phalanx's tuft cap, before the fingertip joint.
DISTAL_CAP_MM = 2.6


def _fitted_dims(b, joints):
    """bone_dims of bone b, a finger metacarpal's base width fitted between its neighbours
    (their bases sit side by side)."""
    wb, hb, ws, hs, wh, hh = bone_dims(b, joints)
    if bone_kind(b)[0] == "met":
        h = BONE_HEAD_JOINT[b]
        others = [j for j in (5, 10, 15, 20) if j != h]
        spacing = min(np.linalg.norm(joints[j] - joints[h]) for j in others)
        wb = min(wb, spacing - GAP)
    return wb, hb, ws, hs, wh, hh


def _radius_function(dims, L, distal, meta):
    """radius(s, phi) (n,): the bone's section radius at distance s along its axis, towards the
    angles phi (0 = dorsal), from the base/shaft/head widths and heights ``dims``."""
    wb, hb, ws, hs, wh, hh = dims
    # palmar side flatter for phalanges (superellipse exponent), rounder for metacarpals
    n_d, n_p = (2.2, 2.2) if meta else (2.0, 3.2)
    ctrl_t = [0.0, 0.16, 0.40, 0.66, 0.86, 1.0]
    if distal:
        ctrl_v = [(wb, hb), (wb * 0.9, hb * 0.9), (ws, hs), (ws, hs), (wh, hh), (wh * 0.9, hh)]
    else:
        ctrl_v = [
            (wb, hb),
            (wb * 0.92, hb * 0.92),
            (ws, hs),
            (ws * 1.05, hs * 1.05),
            (wh, hh),
            (wh, hh),
        ]
    ctrl_v = np.array(ctrl_v)

    def radius(s, phi_):
        w_, h_ = _smooth_profile(np.atleast_1d(s / L), ctrl_t, ctrl_v)[0]
        r = _superellipse(phi_, 0.5 * w_, 0.5 * h_, 0.5 * h_, n_d, n_p)
        if not distal:  # palmar intercondylar groove on the head
            blend = np.clip((s / L - 0.8) / 0.2, 0, 1)
            r = r * (1 - 0.13 * blend * np.exp(-(((phi_ - np.pi) / 0.45) ** 2)))
        return r

    return radius


def _proximal_surface(b, joints, frames, meta):
    """The proximal end of bone b: a cup around the parent's head (phalanges) or a shallow
    concave facet (metacarpals). Returns (depth(off, frac) -> (n,) distances along the axis of
    the cup ring with offsets off (n, 3) at radius fraction frac, the depth on the axis, the
    depth of the base's rim)."""
    A, D, Lf = frames
    h = BONE_HEAD_JOINT[b]
    if meta:
        def cup_depth(rho_frac):
            return 0.5 * GAP + 0.8 * (1 - rho_frac**2)

        return (lambda off, frac: cup_depth(frac) * np.ones(len(off))), cup_depth(0.0), \
            0.5 * GAP + 0.8
    parent = JOINT_BONE[JOINT_PARENTS[h]] if JOINT_PARENTS[h] >= 0 else 0
    pw = bone_dims(parent, joints)
    p_semi = (0.5 * pw[5] + GAP, 0.5 * pw[5] + GAP, 0.5 * pw[4] + GAP)
    Jh, a = joints[h], A[b]
    Q = _ellipsoid_Q(Jh, (A[parent], D[parent], Lf[parent]), p_semi)

    def depth(off, frac):
        return np.maximum(np.array([_ray_ellipsoid(Jh, Q, o, a) for o in off]), GAP * 0.5)

    return depth, _ray_ellipsoid(Jh, Q, np.zeros(3), a), p_semi[0]


def _body_rings(Jh, a, d, dirs, radius, phi, L, s0, n_body, distal, meta):
    """Rings from the base (after the cup) to the head's equator (at the distal joint)."""
    if distal:
        s_body = np.linspace(s0, L - DISTAL_CAP_MM, n_body)
    else:
        s_body = s0 + (L - s0) * (1 - np.cos(np.linspace(0, np.pi, n_body))) / 2
    rings = []
    for s in s_body:
        r = radius(s, phi)
        # metacarpal shafts bow dorsally (their dorsal face is nearly level with the heads)
        bow = META_BOW * np.sin(np.pi * np.clip(s / L, 0, 1)) if meta else 0.0
        rings.append(Jh + s * a + bow * d + r[:, None] * dirs)
    return rings


def _distal_cap(Jh, Jt, a, dirs, radius, phi, L, head_height, n_cap, distal):
    """(cap rings, pole): an ellipsoid around the distal joint, or the tuft ending at the
    fingertip joint."""
    caps = []
    if distal:
        cap_len = DISTAL_CAP_MM
        r_end = radius(L - cap_len, phi)
        for k in range(1, n_cap + 1):
            u = k / (n_cap + 1)
            ang = u * np.pi / 2
            s = L - cap_len + cap_len * np.sin(ang)
            rr = r_end * np.cos(ang)
            caps.append(Jh + s * a + rr[:, None] * dirs)
        return caps, Jt
    r_eq = radius(L, phi)
    r_ax = 0.5 * head_height
    for k in range(1, n_cap + 1):
        ang = k / (n_cap + 1) * np.pi / 2
        s = L + r_ax * np.sin(ang)
        rr = r_eq * np.cos(ang)
        caps.append(Jh + s * a + rr[:, None] * dirs)
    return caps, Jt + r_ax * a


def _proximal_cup(Jh, a, dirs, radius, phi, s0, n_cup, depth, axis_depth):
    """(cup rings from the rim inwards, pole) of the proximal end (``_proximal_surface``)."""
    r_base = radius(s0, phi)
    cup = []
    for k in range(n_cup, 0, -1):
        frac = k / (n_cup + 1)
        off = (r_base * frac)[:, None] * dirs
        cup.append(Jh + depth(off, frac)[:, None] * a + off)
    return cup, Jh + axis_depth * a


def long_bone(b, joints, frames, skin_V, skin_F, n_around=14, n_body=7, n_cap=3, n_cup=2):
    """Closed mesh (V, F) of bone b (not the carpal). Also returns masks of the proximal
    articular (cup) vertices and the distal head-cap vertices."""
    A, D, Lf = frames
    a, d, lat = A[b], D[b], Lf[b]
    Jh, Jt = joints[BONE_HEAD_JOINT[b]], joints[BONE_TAIL_JOINT[b]]
    L = np.linalg.norm(Jt - Jh)
    kind, _ = bone_kind(b)
    distal, meta = kind.startswith("dis"), kind.startswith("met")
    dims = _fitted_dims(b, joints)
    radius = _radius_function(dims, L, distal, meta)
    phi = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    dirs = np.cos(phi)[:, None] * d + np.sin(phi)[:, None] * lat  # (n_around, 3) ring spokes
    depth, axis_depth, s_base_end = _proximal_surface(b, joints, frames, meta)
    s0 = max(s_base_end * 0.35, GAP)
    rings = _body_rings(Jh, a, d, dirs, radius, phi, L, s0, n_body, distal, meta)
    caps, pole1 = _distal_cap(Jh, Jt, a, dirs, radius, phi, L, dims[5], n_cap, distal)
    cup, pole0 = _proximal_cup(Jh, a, dirs, radius, phi, s0, n_cup, depth, axis_depth)
    all_rings = np.array(cup + rings + caps)
    all_rings = _clamp_to_skin(all_rings, Jh, a, d, lat, skin_V, skin_F, n_skip=len(cup))
    V, F = _grid_mesh(all_rings, pole0, pole1)
    ring_id = np.concatenate([[-1], np.repeat(np.arange(len(all_rings)), n_around),
                              [len(all_rings)]])
    cup_mask = ring_id < len(cup)
    cap_mask = ring_id >= len(cup) + len(rings) - 1  # equator ring + cap + pole
    return V, F, cup_mask, cap_mask


def _ray_ellipsoid(c, Q, off, a):
    """Largest s with (off + s a)^T Q (off + s a) = 1 (the far side of the ellipsoid along a)."""
    qa = a @ Q @ a
    qb = 2 * a @ Q @ off
    qc = off @ Q @ off - 1
    disc = qb * qb - 4 * qa * qc
    if disc <= 0:
        return 0.0
    return (-qb + np.sqrt(disc)) / (2 * qa)


def _clamp_to_skin(rings, Jh, a, d, lat, V, F, n_skip):
    """Shrink ring radii so every ring point keeps the minimal tissue layer to the skin."""
    R, N, _ = rings.shape
    out = rings.copy()
    for r in range(n_skip, R):
        s = (rings[r] - Jh) @ a
        off = rings[r] - (Jh + s[:, None] * a)
        rad = np.linalg.norm(off, axis=1)
        u = off / rad[:, None]
        t = geom.ray_hits(Jh + s[:, None] * a, u, V, F)
        cosd = u @ d
        tissue = np.where(cosd >= 0, TISSUE[0] * cosd + TISSUE[1] * (1 - cosd),
                          TISSUE[2] * (-cosd) + TISSUE[1] * (1 + cosd))
        lim = np.maximum(t - tissue, 0.35 * rad)
        new = np.minimum(rad, lim)
        # smooth the clamp around the ring
        if np.any(new < rad):
            k = np.minimum(new / rad, 1)
            k = np.minimum(k, (np.roll(k, 1) + k + np.roll(k, -1)) / 3 + 0.02)
            new = rad * np.minimum(k, 1)
        out[r] = Jh + s[:, None] * a + u * new[:, None]
    return out


def carpal_block(joints, frames, skin_V, skin_F, long_bones):
    """The carpus: convex hull of ellipsoids, resampled; clear of the skin layer and the
    metacarpal bases."""
    A, D, Lf = frames
    sph = _unit_sphere(200)
    pts = []

    def add(center, frame, semi):
        R = np.stack(frame, 1)
        pts.append(center + (sph * semi) @ R.T)

    a0, d0, l0 = A[0], D[0], Lf[0]
    J0 = joints[0]
    # radial/ulnar extents at the wrist from the metacarpal bases
    bases = joints[[5, 10, 15, 20]]
    lat = (bases - J0) @ l0
    half_w = 0.5 * (lat.max() - lat.min()) + 4.0
    mid_l = 0.5 * (lat.max() + lat.min())
    # proximal row (scaphoid, lunate, triquetrum)
    add(J0 + 4.0 * a0 + mid_l * l0, (a0, d0, l0), (6.0, 7.5, half_w * 0.85))
    # distal row under each metacarpal base
    for j in (5, 10, 15, 20):
        b = JOINT_BONE[j]
        wb, hb = bone_dims(b, joints)[:2]
        add(joints[j] - (0.5 * GAP + 4.5) * A[b], (A[b], D[b], Lf[b]), (4.5, 0.45 * hb, 0.45 * wb))
    # trapezium under the thumb metacarpal
    b1 = JOINT_BONE[1]
    wb, hb = bone_dims(b1, joints)[:2]
    add(joints[1] - (0.5 * GAP + 4.5) * A[b1], (A[b1], D[b1], Lf[b1]), (4.5, 0.45 * hb, 0.45 * wb))
    # pisiform (palmar, ulnar side) and scaphoid tubercle (palmar, radial)
    uln = np.sign(lat[3] - lat[0]) * l0
    add(J0 + 8.0 * a0 + (mid_l * l0) + uln * (half_w - 4) - d0 * 6.0, (a0, d0, l0), (4.5, 4.5, 4.5))
    add(
        J0 + 10.0 * a0 + (mid_l * l0) - uln * (half_w - 6) - d0 * 5.0, (a0, d0, l0), (4.5, 4.5, 4.5)
    )
    P = np.concatenate(pts)
    # the palmar face of the carpus is concave (the carpal tunnel between the scaphoid
    # tubercle/trapezium and the pisiform/hook of the hamate)
    V, F = _star_hull(P, groove=(a0, -d0, l0, 3.0))
    # keep the tissue layer to the skin and clear the metacarpal bases: pull vertices inward
    for _ in range(3):
        sd = geom.signed_distance(V, skin_V, skin_F)  # negative inside the skin
        need = sd + 3.0
        cen = V.mean(0)
        bad = need > 0
        if bad.any():
            u = (cen - V[bad])
            u /= np.linalg.norm(u, axis=1, keepdims=True)
            V[bad] += u * (need[bad, None] + 0.2)
        moved = False
        for (BV, BF) in long_bones:
            sdb = geom.signed_distance(V, BV, BF)
            bad = sdb < 0.6
            if bad.any():
                moved = True
                u = (cen - V[bad])
                u /= np.linalg.norm(u, axis=1, keepdims=True)
                V[bad] += u * (0.8 - sdb[bad, None])
        V = taubin_smooth(V, F, iterations=1)
        if not bad.any() and not moved:
            break
    return V, F


def _star_hull(P, n_points=420, groove=None):
    """The convex hull of P resampled as a sphere-topology mesh of n_points vertices (rays from
    the centroid through a Fibonacci sphere; the hull is star-shaped about its centroid)."""
    from scipy.spatial import ConvexHull

    hull = ConvexHull(P)
    HV = P[hull.vertices]
    remap = -np.ones(len(P), np.int64)
    remap[hull.vertices] = np.arange(len(hull.vertices))
    HF = geom.orient_outward(HV, remap[hull.simplices])
    S = _unit_sphere(n_points)
    SF = ConvexHull(S).simplices.astype(np.int64)
    n = np.cross(S[SF[:, 1]] - S[SF[:, 0]], S[SF[:, 2]] - S[SF[:, 0]])
    flip = np.einsum("ij,ij->i", n, S[SF].mean(1)) < 0  # qhull's simplices are unoriented
    SF[flip] = SF[flip][:, ::-1]
    c = HV.mean(0)
    t = geom.ray_hits(
        np.repeat(c[None], len(S), 0), S / np.linalg.norm(S, axis=1, keepdims=True), HV, HF
    )
    S = S / np.linalg.norm(S, axis=1, keepdims=True)
    if groove is not None:  # (axis, palmar unit, lateral unit, depth mm): the carpal tunnel
        axis, palm, lat, depth = groove
        perp = S - np.outer(S @ axis, axis)
        rho = np.linalg.norm(perp, axis=1)
        p = perp @ palm / np.maximum(rho, 1e-9)
        q = perp @ lat / np.maximum(rho, 1e-9)
        w = np.clip((p - 0.3) / 0.5, 0, 1) ** 2 * np.exp(-((q / 0.5) ** 2)) * rho**2
        t = t - depth * w
    V = c + S * t[:, None]
    F = geom.orient_outward(V, np.asarray(SF, np.int64))
    V = taubin_smooth(V, F, iterations=2)
    return V, F


def separate_bones(meshes, frames, step=0.25, clearance=0.3, iters=30):
    """Remove the small overlaps left between neighbouring bones (articular rims of tilted
    joints, adjacent metacarpal bases, the carpus) by moving the offending vertices (inside the
    neighbour or closer than ``clearance`` to it) apart: along the child's axis (distally) or the
    parent's (proximally), sideways between metacarpals, and towards its centre for the carpus.
    In place."""
    A, _, Lf = frames
    pairs = [(JOINT_BONE[JOINT_PARENTS[BONE_HEAD_JOINT[b]]], b) for b in range(1, 20)]
    mets = [JOINT_BONE[j] for j in (5, 10, 15, 20)]
    side = [(mets[i], mets[i + 1]) for i in range(3)] + [(JOINT_BONE[1], JOINT_BONE[5])]
    for _ in range(iters):
        moved = False
        for p, c in pairs + side:
            Vp, Fp = meshes[p]
            Vc, Fc = meshes[c]
            in_c = geom.signed_distance(Vc, Vp, Fp) < clearance  # child vertices at the parent
            in_p = geom.signed_distance(Vp, Vc, Fc) < clearance
            if not (in_c.any() or in_p.any()):
                continue
            moved = True
            if (p, c) in side:
                u = Vc.mean(0) - Vp.mean(0)
                u -= (u @ A[c]) * A[c]
                u /= np.linalg.norm(u)
                Vc[in_c] += step * u
                Vp[in_p] -= step * u
            else:
                Vc[in_c] += step * A[c]
                if p == 0:
                    cen = Vp.mean(0)
                    u = cen - Vp[in_p]
                    Vp[in_p] += step * u / np.linalg.norm(u, axis=1, keepdims=True)
                else:
                    Vp[in_p] -= step * A[p]
        if not moved:
            break


def _unit_sphere(n):
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    th = np.pi * (1 + 5**0.5) * i
    return np.stack([np.cos(phi), np.sin(phi) * np.cos(th), np.sin(phi) * np.sin(th)], 1)


def build_bones(joints, dorsal_hint, skin_V, skin_F):
    """Returns list of 20 (V, F) meshes and per-bone masks {cup, cap} for the regressor."""
    from .joints import bone_frames

    frames = bone_frames(joints, dorsal_hint)
    meshes, masks = [None] * 20, [None] * 20
    for b in range(1, 20):
        kind, _ = bone_kind(b)
        n_around = 15 if kind.startswith("met") else (12 if kind.startswith("dis") else 14)
        n_body = 9 if kind.startswith("met") else 7
        V, F, cup, cap = long_bone(
            b, joints, frames, skin_V, skin_F, n_around=n_around, n_body=n_body
        )
        meshes[b] = (V, F)
        masks[b] = dict(cup=cup, cap=cap)
    V, F = carpal_block(joints, frames, skin_V, skin_F,
                        [meshes[b] for b in range(1, 20) if bone_kind(b)[0].startswith("met")])
    meshes[0] = (V, F)
    separate_bones(meshes, frames)
    masks[0] = dict(cup=np.zeros(len(V), bool), cap=np.zeros(len(V), bool))
    return meshes, masks, frames

