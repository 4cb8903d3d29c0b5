"""The seven intrinsic muscle groups as closed tetrahedral meshes.

Each group is an implicit solid: a smooth union of tapered, flattened capsules laid along the
muscle's origin → insertion lines, defined from the joints and the bones' frames (see
``group_specs``), clipped by half-spaces. The solid is then constrained on a 0.8 mm grid: at
least ``SKIN_CLEARANCE`` inside the skin, ``BONE_CLEARANCE`` away from every bone, and away
from the other groups (a point claimed by two groups goes to the one it is deeper in, with a gap
between them). The zero level set is opened and smoothed, extracted (marching cubes),
isotropically remeshed, nudged clear of the bones and tetrahedralized. Attachment vertices are
the muscle vertices within ``ATTACH_DIST`` of the bones the group spans, or, for an insertion
through a tendon, the belly's vertices nearest that bone (within ``TENDON_MAX``).
"""

import numpy as np

from ...constants import BONE_HEAD_JOINT, BONE_NAMES, BONE_TAIL_JOINT, MUSCLE_GROUP_NAMES
from ...mesh import taubin_smooth, vertex_normals
from . import geom

SKIN_CLEARANCE = 2.8
BONE_CLEARANCE = 0.9
GROUP_GAP = 0.8
ATTACH_DIST = 2.0
#: Longest tendon between a muscle belly and the bone it inserts on (intrinsic muscles insert
#: through short tendons / the extensor hood), mm.
TENDON_MAX = 12.0
VOXEL = 0.8
#: Separate muscles per group (the largest components are kept; stray bits are dropped).
N_MUSCLES = {0: 1, 1: 1, 2: 1, 3: 3, 4: 3, 5: 4, 6: 1}


def _bi(name):
    return BONE_NAMES.index(name)


class _Bones:
    """Points in the frames of the bones: P(bone, t, dorsal, lateral) = J_head + t L a + ..."""

    def __init__(self, joints, frames, dims):
        self.J, self.A, self.D, self.L = joints, *frames
        self.dims = dims

    def p(self, name, t, dd=0.0, ll=0.0):
        b = _bi(name)
        h, tj = BONE_HEAD_JOINT[b], BONE_TAIL_JOINT[b]
        L = np.linalg.norm(self.J[tj] - self.J[h])
        return self.J[h] + t * L * self.A[b] + dd * self.D[b] + ll * self.L[b]

    def hs(self, name):  # half shaft height
        return 0.5 * self.dims[_bi(name)][3]

    def ws(self, name):
        return 0.5 * self.dims[_bi(name)][2]


def group_specs(B):
    """{group index: (capsules, attachment bone names, half-spaces)}.

    A capsule is (p0, p1, r0, r1, n, k): end points, radii, a flattening normal n (or None) and
    its thickness ratio k. A half-space (p, n) keeps the group where (x - p)·n <= 0. Points are
    given relative to joints in the hand's axes (x distal, y dorsal, z ulnar) or in a bone's frame
    (``B.p``), so they follow the joint chain.
    """
    J = B.J
    X, Y, Z = np.eye(3)

    def H(j, dx=0.0, dy=0.0, dz=0.0):
        return J[j] + np.array([dx, dy, dz])

    specs = {}
    # 0 thenar: abductor pollicis brevis + flexor pollicis brevis (superficial), opponens
    # pollicis (deep, along the palmar side of the thumb metacarpal); scaphoid/trapezium and
    # flexor retinaculum -> thumb metacarpal and proximal phalanx base. It fills the thenar
    # eminence under the skin.
    specs[0] = ([
        (H(1, -6, -12, 6), H(2, 0, -6, 5), 9.0, 5.5, None, 1),
        (H(1, -2, -8, 2), H(2, -6, -2, 3), 6.5, 5.0, None, 1),
        (H(0, 18, -16, -10), H(2, -10, -6, 9), 7.0, 5.5, None, 1),
    ], ("carpal", "met1", "pro1"), [(H(5, 0, 0, -4), Z)])
    # 1 adductor pollicis: a fan from the 3rd metacarpal shaft (transverse head) and the
    # capitate (oblique head) to the ulnar side of the thumb's proximal phalanx base, deep in the
    # palm, palmar to the metacarpals.
    ins = H(2, 2, 4, 7)
    o1 = B.p("met3", 0.8, -B.hs("met3") - 3.5, -1.0)
    o2 = B.p("met3", 0.1, -B.hs("met3") - 3.5, -2.0)
    n_fan = np.cross(o1 - ins, o2 - ins)
    n_fan /= np.linalg.norm(n_fan)
    fan = []
    for u in np.linspace(0, 1, 5):
        fan.append((o1 + u * (o2 - o1), ins, 5.5, 4.5, n_fan, 0.85))
    specs[1] = (fan, ("met3", "carpal", "pro1"), [(H(10, 0, 0, 1), Z)])
    # 2 first dorsal interosseous: fills the first web space between the 1st and 2nd
    # metacarpals (both heads), inserting on the radial side of the index proximal phalanx base.
    ins2 = B.p("pro2", 0.2, -1.0, -B.ws("pro2") - 0.8)
    fdi = []
    for u in np.linspace(0.0, 1.0, 4):
        p1 = B.p("met1", 0.2 + 0.6 * u)
        p2 = B.p("met2", 0.1 + 0.6 * u)
        w = (p2 - p1) / np.linalg.norm(p2 - p1)
        fdi.append((p1 + 5.0 * w, ins2, 5.0, 3.5, None, 1))   # head from the 1st metacarpal
        fdi.append((p2 - 5.0 * w, ins2, 4.5, 3.5, None, 1))   # head from the 2nd metacarpal
    specs[2] = (fdi, ("met1", "met2", "pro2"), [])
    # 3 dorsal interossei 2-4 (spaces 2-3, 3-4, 4-5, dorsal half, bipennate) and 4 palmar
    # interossei 1-3 (palmar half of the same spaces, unipennate)
    dors_n = B.D[_bi("met3")]
    d_caps, p_caps = [], []
    for (ma, mb, ins_d, ins_p) in (("met2", "met3", ("pro3", -1), ("pro2", +1)),
                                   ("met3", "met4", ("pro3", +1), ("pro4", -1)),
                                   ("met4", "met5", ("pro4", +1), ("pro5", -1))):
        p0 = 0.5 * (B.p(ma, 0.12) + B.p(mb, 0.12))
        p1 = 0.5 * (B.p(ma, 0.85) + B.p(mb, 0.85))
        gap = 0.5 * np.linalg.norm(B.p(ma, 0.5) - B.p(mb, 0.5))
        r = max(gap, 4.0)
        d_caps.append((p0 + dors_n * 2.0, p1 + dors_n * 1.5, r, r * 0.8, dors_n, 0.6))
        name, side = ins_d
        d_caps.append((0.5 * (B.p(ma, 0.8) + B.p(mb, 0.8)) + dors_n * 1.0,
                       B.p(name, 0.2, 0.0, side * (B.ws(name) + 0.8)), 3.5, 2.5, None, 1))
        name, side = ins_p
        own = (
            ma if side > 0 else mb
        )  # the palmar interosseous arises from the finger's own metacarpal
        pi0 = B.p(own, 0.15, -B.hs(own) - 1.0, side * (0.6 * B.ws(own) + 2.0))
        pi1 = B.p(own, 0.8, -B.hs(own) - 1.0, side * (0.6 * B.ws(own) + 2.0))
        p_caps.append((pi0, pi1, 4.8, 4.2, None, 1))
        p_caps.append((pi1, B.p(name, 0.2, -2.0, side * (B.ws(name) + 0.5)), 3.4, 3.0, None, 1))
    specs[3] = (d_caps, ("met2", "met3", "met4", "met5", "pro3", "pro4"), [])
    specs[4] = (p_caps, ("met2", "met3", "met4", "met5", "pro2", "pro4", "pro5"), [])
    # 5 lumbricals: from the flexor profundus tendons in the mid palm, palmar to the
    # metacarpals, along the radial side of each finger to the radial side of the proximal
    # phalanx base (extensor expansion).
    lum = []
    for m, pro in (("met2", "pro2"), ("met3", "pro3"), ("met4", "pro4"), ("met5", "pro5")):
        lum.append((B.p(m, 0.42, -B.hs(m) - 9.0, -4.0), B.p(m, 0.85, -B.hs(m) - 6.0, -5.5),
                    3.4, 3.4, None, 1))
        lum.append((B.p(m, 0.85, -B.hs(m) - 6.0, -5.5), B.p(pro, 0.22, -3.0, -B.ws(pro) - 0.3),
                    3.4, 3.2, None, 1))
    specs[5] = (lum, ("pro2", "pro3", "pro4", "pro5"), [])
    # 6 hypothenar: abductor, flexor brevis and opponens digiti minimi: pisiform/hamate -> the
    # 5th metacarpal (opponens) and the ulnar base of the little proximal phalanx; fills the
    # hypothenar eminence along the ulnar border.
    specs[6] = ([
        (H(20, -12, -8, 0), H(21, 2, -3, 7), 8.5, 4.5, None, 1),
        (H(20, -4, -6, 2), B.p("met5", 0.85, -5.0, 3.0), 6.5, 4.5, None, 1),
    ], ("carpal", "met5", "pro5"), [(H(20, 0, 0, -4), -Z)])
    return specs


def _capsule_field(X, p0, p1, r0, r1, n, k):
    """Approximate signed distance (mm, negative inside) to a tapered capsule, optionally
    flattened along unit n to k times its radius."""
    u = p1 - p0
    L2 = u @ u
    t = np.clip((X - p0) @ u / L2, 0, 1)
    q = X - (p0 + t[:, None] * u)
    r = r0 + (r1 - r0) * t
    if n is not None:
        qn = q @ n
        q = q + ((1.0 / k) - 1.0) * qn[:, None] * n[None]
    return np.linalg.norm(q, axis=1) - r


def _smin(a, b, k=2.0):
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0, 1)
    return b * (1 - h) + a * h - k * h * (1 - h)


def _sample_grid(specs):
    """Grid points (N, 3), grid shape (3,) and lower corner (3,) of a voxel grid over the
    groups' capsules' bounding box."""
    caps_all = [c for g in specs.values() for c in g[0]]
    pts = np.array([c[0] for c in caps_all] + [c[1] for c in caps_all])
    rmax = max(max(c[2], c[3]) for c in caps_all)
    lo, hi = pts.min(0) - rmax - 2, pts.max(0) + rmax + 2
    axes = [np.arange(lo[i], hi[i] + VOXEL, VOXEL) for i in range(3)]
    G = np.stack(np.meshgrid(*axes, indexing="ij"), -1)
    return G.reshape(-1, 3), G.shape[:3], lo


def _capsule_fields(X, specs):
    """(7, N) each group's smooth union of its capsules' fields at X (N, 3)."""
    fields = []
    for g in range(7):
        f = np.full(len(X), np.inf)
        for c in specs[g][0]:
            f = _smin(f, _capsule_field(X, *c)) if np.isfinite(f).any() else _capsule_field(X, *c)
        fields.append(f)
    return np.array(fields)


def _tissue_constraint(X, near, bone_meshes, BV, BF, skin_V, skin_F):
    """(N,) field that is positive closer than the clearances to the skin or the bones (or
    outside the skin, inside a bone); evaluated where ``near``, else 'far inside the skin,
    far from bones'."""
    d_skin = np.full(len(X), -10.0)
    d_skin[near] = -geom.signed_distance(X[near], skin_V, skin_F)  # positive inside
    d_bone = np.full(len(X), 10.0)
    sqd = np.sqrt(geom.closest_points(X[near], BV, BF)[0])
    inb = np.zeros(near.sum(), bool)
    for (V, F) in bone_meshes:
        inb |= geom.inside(X[near], V, F)
    d_bone[near] = np.where(inb, -sqd, sqd)
    return np.maximum(SKIN_CLEARANCE - d_skin, BONE_CLEARANCE - d_bone)


def _group_fields(specs, bone_meshes, BV, BF, skin_V, skin_F):
    """Per group a grid field (grid shape) negative inside the group's volume: its capsules,
    clipped by the tissue clearances and its half-spaces, kept a gap from the other groups.
    Returns (fields, lower grid corner)."""
    X, shape, lo = _sample_grid(specs)
    fields = _capsule_fields(X, specs)
    near = fields.min(0) < 1.5
    cons = _tissue_constraint(X, near, bone_meshes, BV, BF, skin_V, skin_F)
    for g in range(7):
        fields[g] = np.maximum(fields[g], cons)
        for (p, n) in specs[g][2]:
            fields[g] = np.maximum(fields[g], (X - p) @ n)
    out = []
    for g in range(7):
        others = np.delete(fields, g, 0).min(0)
        fg = np.maximum(fields[g], 0.5 * (fields[g] - others) + GROUP_GAP)
        fg[~near] = 1.0
        out.append(fg.reshape(shape))
    return out, lo


def _extract_surfaces(fields, lo):
    """[(V, F)] per group: the zero level set of its field, its largest components kept."""
    from skimage.measure import marching_cubes

    surf = []
    for g in range(7):
        vol = np.pad(_clean_field(fields[g]), 1, constant_values=1.0)
        if vol.min() >= 0:
            raise RuntimeError(
                f"muscle group {MUSCLE_GROUP_NAMES[g]} is empty (raw min {fields[g].min():.2f})"
            )
        verts, faces, _, _ = marching_cubes(vol, 0.0, spacing=(VOXEL,) * 3)
        verts = verts - VOXEL + lo
        faces = np.asarray(faces, np.int64)
        verts, faces = _keep_big_components(verts, faces, min_volume=30.0, keep=N_MUSCLES[g])
        surf.append((verts, faces))
    return surf


def _target_edge(surf, target_faces):
    """Remeshing edge length (mm) that gives about ``target_faces`` faces over all groups."""
    area = sum(
        float(
            np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1).sum()
            / 2
        )
        for v, f in surf
    )
    return np.sqrt(area / (target_faces * 0.433 * 0.93))


def _tet_component(g, vc, fc, edge, BV, BF, bone_meshes, seed):
    """Smooth, remesh and tetrahedralize one component (vc, fc) of group g, the edge shrunk
    until tetgen succeeds. Returns (surface vertex count, nodes, surface faces, tets)."""
    vc = taubin_smooth(vc, fc, iterations=4)
    fc = geom.orient_outward(vc, fc)
    for scale in (1.0, 0.85, 0.7, 0.55):
        vr, fr = geom.remesh(vc, fc, edge * scale, iters=10)
        fr = geom.orient_outward(vr, fr)
        vr = _repair_against_bones(vr, fr, BV, BF, bone_meshes)
        try:
            nodes, tets = geom.tetrahedralize(vr, fr, 2.0, 10.0)
            fixed = np.arange(len(nodes)) < len(vr)
            # poor tets here span thin parts between opposite surfaces: let the surface
            # nodes slide tangentially (<= 0.3 mm) too
            nodes = geom.improve_tets(nodes, tets, fixed, threshold=12.0, seed=seed,
                                      surface_F=fr, surface_step=0.3)
            return len(vr), nodes, fr, tets
        except RuntimeError as exc:
            print(
                f"muscle group {g}: component of {len(vc)} vertices, "
                f"edge {edge * scale:.2f}: {exc}; retrying"
            )
    raise RuntimeError(f"muscle group {g}: could not tetrahedralize")


def _tet_groups(surf, edge, BV, BF, bone_meshes, seed):
    """[(group, surface vertex count, nodes, surface faces, tets)] per group, per component."""
    out = []
    for g in range(7):
        v, f = surf[g]
        comps = geom.components(f, len(v))
        for c in np.unique(comps[f[:, 0]]):
            fc = f[comps[f[:, 0]] == c]
            used = np.unique(fc)
            remap = -np.ones(len(v), np.int64)
            remap[used] = np.arange(len(used))
            out.append((g, *_tet_component(g, v[used], remap[fc], edge, BV, BF, bone_meshes,
                                           seed)))
    return out


def _attachments(V, group, specs, bone_meshes):
    """(attach_vertex, attach_bone): the muscle vertices at each group's bones."""
    att_v, att_b = [], []
    for g in range(7):
        sel = np.where(group == g)[0]
        for name in specs[g][1]:
            b = _bi(name)
            d = np.sqrt(geom.closest_points(V[sel], *bone_meshes[b])[0])
            hit = sel[d < ATTACH_DIST]
            if len(hit) == 0 and d.min() < TENDON_MAX:
                # the belly ends short of the bone: its tendinous end (the vertices nearest the
                # bone) is the attachment
                hit = sel[d < d.min() + 1.0]
            att_v.append(hit)
            att_b.append(np.full(len(hit), b))
    return np.concatenate(att_v), np.concatenate(att_b)


def build_muscles(joints, frames, bone_meshes, skin_V, skin_F, target_faces=11000, seed=0):
    """Returns dict: V (n, 3) tet nodes (surface vertices of each group first within the group),
    F (m, 3) outward surface, T (t, 4), group (n,), attach_vertex, attach_bone."""
    from .bones import bone_dims

    dims = [None] + [bone_dims(b, joints) for b in range(1, 20)]
    specs = group_specs(_Bones(joints, frames, dims))
    BV = np.concatenate([m[0] for m in bone_meshes])
    offs = np.cumsum([0] + [len(m[0]) for m in bone_meshes])
    BF = np.concatenate([m[1] + o for m, o in zip(bone_meshes, offs[:-1])])
    fields, lo = _group_fields(specs, bone_meshes, BV, BF, skin_V, skin_F)
    surf = _extract_surfaces(fields, lo)
    edge = _target_edge(surf, target_faces)
    # order: per group, per component; surface vertices first within each component
    Vs, Fs, Ts, grp = [], [], [], []
    n0 = 0
    for g, _nsv, nodes, fc, tets in _tet_groups(surf, edge, BV, BF, bone_meshes, seed):
        Vs.append(nodes)
        Fs.append(fc + n0)
        Ts.append(tets + n0)
        grp.append(np.full(len(nodes), g))
        n0 += len(nodes)
    V = np.concatenate(Vs)
    group = np.concatenate(grp)
    att_v, att_b = _attachments(V, group, specs, bone_meshes)
    return dict(V=V, F=np.concatenate(Fs), T=np.concatenate(Ts), group=group,
                attach_vertex=att_v, attach_bone=att_b, edge=edge, names=MUSCLE_GROUP_NAMES)


def _repair_against_bones(V, F, BV, BF, bone_meshes, clearance=0.35, iters=6):
    """Small moves of muscle surface vertices so that the remeshed surface keeps clear of the
    bones: vertices closer than ``clearance`` to a bone are pushed out, and the muscle surface
    around any bone vertex that ends up inside it is pulled in."""
    V = V.copy()
    for _ in range(iters):
        changed = False
        sqd, fi, lmb = geom.closest_points(V, BV, BF)
        cp = np.einsum("nk,nkd->nd", lmb, BV[BF[fi]])
        d = np.sqrt(sqd)
        inb = np.zeros(len(V), bool)
        for (bv, bf) in bone_meshes:
            inb |= geom.inside(V, bv, bf)
        bad = inb | (d < clearance)
        if bad.any():
            u = V[bad] - cp[bad]
            u /= np.linalg.norm(u, axis=1, keepdims=True) + 1e-12
            u[inb[bad]] *= -1
            V[bad] = cp[bad] + u * clearance * 1.5
            changed = True
        lo, hi = V.min(0) - 1, V.max(0) + 1
        cand = np.all((BV > lo) & (BV < hi), 1)
        if cand.any():
            hit = BV[cand][geom.inside(BV[cand], V, F)]
            if len(hit):
                from scipy.spatial import cKDTree

                N = vertex_normals(V, F)
                near = np.unique(
                    np.concatenate(cKDTree(V).query_ball_point(hit, 3.0)).astype(np.int64)
                )
                V[near] -= 0.6 * N[near]
                changed = True
        if not changed:
            break
    return V


def _clean_field(f):
    """Open the solid {f < 0} (drop sheets thinner than ~2 voxels), then return a smoothed
    signed distance (mm) of it, for a marching-cubes surface without slivers."""
    from scipy import ndimage

    mask = f < 0
    ball = ndimage.generate_binary_structure(3, 1)
    mask = ndimage.binary_opening(mask, ball, iterations=1)
    sdf = (ndimage.distance_transform_edt(~mask) - ndimage.distance_transform_edt(mask)) * VOXEL
    sdf = sdf + np.where(mask, 0.5 * VOXEL, -0.5 * VOXEL)
    return ndimage.gaussian_filter(sdf, 0.8) + 0.15


def _keep_big_components(V, F, min_volume, keep=None):
    comps = geom.components(F, len(V))
    parts = []
    for c in np.unique(comps[F[:, 0]]):
        fc = F[comps[F[:, 0]] == c]
        vol = abs(geom.signed_volume(V, fc))
        if vol >= min_volume:
            parts.append((vol, fc))
    parts.sort(key=lambda p: -p[0])
    F = np.concatenate([p[1] for p in parts[:keep]])
    used = np.unique(F)
    remap = -np.ones(len(V), np.int64)
    remap[used] = np.arange(len(used))
    return V[used], remap[F]
