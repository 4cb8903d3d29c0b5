"""A forearm for the NIMBLE hand: skin only, grown from a ring of the hand's skin past the wrist.

NIMBLE's skin ends in a closed stump a couple of centimetres past the wrist. For renders the
stump is hidden (every skin vertex more than ``CUT_MM`` proximal of the wrist joint, along the
forearm axis) and a tube continues the skin from the boundary loop that this leaves:

- ring 0 is that loop of skin vertices itself, so the seam is watertight;
- the other rings are the loop's shape, projected onto planes further up the arm, widened with
  a forearm girth profile (flat wrist -> rounder, wider muscle bellies), then rounded off at the
  far end. Every ring point is a fixed linear combination of the shaped skin and bone vertices
  (the axis and the cross-section frame are fixed from the template), so the forearm follows β
  (girth from the wrist loop, length from the hand's length) and shape keys of it are exact;
- posed, ring 0 is the posed skin loop itself; further up the arm the forearm becomes rigid
  with the root (the carpal bone). In between, over the first ``SEAM_BLEND_MM`` past the
  seam, each ring keeps a share ``seam_blend`` (1 at the seam, smoothly down to 0) of its loop
  vertex's own deformation: its skinning weights (blended with the root's) and its pose
  correctives (scaled). So a corrective that moves the wrist loop by several millimetres
  bends the first rings with it instead of shearing the seam. That is linear blend skinning
  with fixed per-vertex weights and corrective columns (``forearm_weights``,
  ``forearm_correctives``), so the rig reproduces it with vertex groups and shape keys.

``forward`` is untouched and still returns the NIMBLE hand; the forearm comes from a separate
call, ``forearm_from_forward(model, layout, out, beta)`` on a forward output (or
``forearm_rest`` for shaped rest vertices). Lengths are mm in the model frame.
"""

from dataclasses import dataclass

import numpy as np

from . import forward as fw
from .constants import N_SHAPE_PCA
from .forward import kinematic_chain, linear_blend_skinning, pose_features, regress_joints
from .rotations import aa_to_matrix

#: Skin vertices further than this past the wrist joint (along the forearm axis) are hidden.
CUT_MM = 5.0
#: Ring spacing along the tube (mm) and the rings of the rounded end.
RING_STEP_MM = 6.0
END_RINGS = ((4.0, 0.85), (8.0, 0.6), (11.0, 0.3))  # (mm past the last ring, radius factor)
#: Over this length (mm) past the seam the material fades the hand's texture into the forearm's.
FADE_MM = 25.0
#: Over this length (mm) past the seam the rings give up the wrist loop's own deformation
#: (skinning weights and pose correctives) for the root's rigid motion.
SEAM_BLEND_MM = 40.0
#: Over this length (mm) on each side of the seam the renders' subsurface scattering fades
#: out: Cycles' random walk stays inside one object, and walks that leave the skin (or the
#: forearm) through the open seam are lost, which drew a thin dark line along it.
SEAM_SUBSURFACE_MM = 8.0
MCP_JOINTS = (6, 11, 16, 21)
MIDDLE_TIP = 14


def _unit(v):
    return v / np.linalg.norm(v)


def girth_profile(t_mm):
    """(major, minor) radius factors of the cross-section t mm past the seam: the wrist is flat
    (about 2 : 1.4), the forearm's muscle bellies 80-160 mm up are wider and rounder."""
    s = np.clip((np.asarray(t_mm, dtype=np.float64) - 5.0) / 140.0, 0.0, 1.0)
    s = s * s * (3 - 2 * s)
    return 1.0 + 0.18 * s, 1.0 + 0.42 * s


@dataclass
class ForearmLayout:
    """Everything of the forearm that does not depend on β or the pose.

    axis (3,): unit, wrist -> elbow (template rest frame); e1, e2 (3,): major / minor axes of
    the wrist loop's cross-section; loop (n,) skin vertex indices of ring 0, ordered so that
    the faces below continue the skin's winding; hidden (N_skin,) bool: the skin vertices the
    render hides; ring_t (R,) mm past the seam for rings 1.. (end rings included);
    ring_scale (R, 2) (major, minor) radius factors; faces (F, 3) into the forearm vertices
    (ring r, loop position i -> r * n + i; the last vertex is the end's pole);
    fade (V,) 1 at the seam -> 0 at FADE_MM; loop_pos (V,) loop position of each vertex;
    t_mm (V,) distance past the seam at the template's size; length_ref_mm: the template's
    hand length (wrist joint -> middle fingertip, along the axis); length_mm: the requested
    reach past the wrist joint at that size; seam_blend (V,): the share of its loop vertex's
    deformation a vertex keeps (1 on ring 0, 0 from ``SEAM_BLEND_MM`` on); loop_weights
    (n, 25): the loop vertices' skinning weights; loop_correctives (n, 3, 171): their pose
    corrective columns (mm); skin_t_mm (N_skin,): each template skin vertex's distance past
    the wrist joint along the axis.
    """

    axis: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    loop: np.ndarray
    hidden: np.ndarray
    ring_t: np.ndarray
    ring_scale: np.ndarray
    faces: np.ndarray
    fade: np.ndarray
    loop_pos: np.ndarray
    t_mm: np.ndarray
    length_ref_mm: float
    length_mm: float
    seam_blend: np.ndarray
    loop_weights: np.ndarray
    loop_correctives: np.ndarray
    skin_t_mm: np.ndarray
    cut_mm: float = CUT_MM

    @property
    def n_vertices(self):
        return len(self.fade)


def _boundary_loop(faces, kept):
    """The single boundary loop of the faces whose vertices are all kept: (n,) vertex indices,
    ordered like the boundary edges run in their faces."""
    kf = faces[kept[faces].all(1)]
    edges = np.concatenate([kf[:, [0, 1]], kf[:, [1, 2]], kf[:, [2, 0]]])
    key = np.sort(edges, 1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    bnd = edges[cnt[inv.reshape(-1)] == 1]
    if len(bnd) == 0:
        raise ValueError("the wrist cut leaves no boundary loop (is the skin a closed hand?)")
    nxt = {int(a): int(b) for a, b in bnd}
    if len(nxt) != len(bnd):
        raise ValueError("the wrist cut does not leave a simple boundary loop")
    start = int(bnd[0, 0])
    loop, v = [start], nxt[start]
    while v != start:
        loop.append(v)
        v = nxt[v]
        if len(loop) > len(bnd):
            raise ValueError("the wrist cut leaves more than one boundary loop")
    if len(loop) != len(bnd):
        raise ValueError("the wrist cut leaves more than one boundary loop")
    return np.array(loop, dtype=np.int64)


def build_layout(model, length_mm=240.0, cut_mm=CUT_MM):
    """ForearmLayout of ``model`` (rest template) reaching ``length_mm`` past the wrist joint."""
    length_mm = float(length_mm)
    if not np.isfinite(length_mm) or length_mm <= cut_mm + RING_STEP_MM:
        raise ValueError(f"forearm length: expected > {cut_mm + RING_STEP_MM} mm, got {length_mm}")
    sl = model.tissue_slices
    skin = np.asarray(model.vert[sl["skin"]], dtype=np.float64)
    joints = regress_joints(model.jreg_bone, np.asarray(model.vert[None, sl["bone"]]))[0]
    axis = _unit(joints[0] - joints[list(MCP_JOINTS)].mean(0))
    t = (skin - joints[0]) @ axis
    hidden = t > cut_mm
    loop = _boundary_loop(np.asarray(model.skin_f), ~hidden)
    p = skin[loop] - joints[0]
    p = p - np.outer(p @ axis, axis)
    c = p.mean(0)
    _, vec = np.linalg.eigh(np.cov((p - c).T))
    e1 = _unit(vec[:, 2] - (vec[:, 2] @ axis) * axis)
    e2 = np.cross(axis, e1)
    length_ref = float((joints[0] - joints[MIDDLE_TIP]) @ axis)
    tube = length_mm - cut_mm - END_RINGS[-1][0]
    n_rings = max(2, int(np.ceil(tube / RING_STEP_MM)))
    ring_t = list(np.linspace(tube / n_rings, tube, n_rings))
    scale = [np.array(girth_profile(x)) for x in ring_t]
    last = scale[-1]
    for dt, f in END_RINGS:
        ring_t.append(tube + dt)
        scale.append(last * f)
    ring_t, scale = np.array(ring_t), np.array(scale)
    n = len(loop)
    n_r = len(ring_t) + 1
    faces = []
    for r in range(n_r - 1):
        for i in range(n):
            a, b = r * n + i, r * n + (i + 1) % n
            a2, b2 = a + n, b + n
            # the loop runs as in the skin's faces; the tube continues the other way round
            faces += [(b, a, a2), (b, a2, b2)]
    pole = n_r * n
    for i in range(n):
        faces.append(((n_r - 1) * n + (i + 1) % n, (n_r - 1) * n + i, pole))
    t_all = np.concatenate([np.zeros(n), np.repeat(ring_t, n), [ring_t[-1] + 1.0]])
    fade = 1.0 - np.clip(t_all / FADE_MM, 0, 1)
    fade = fade * fade * (3 - 2 * fade)
    loop_pos = np.concatenate([np.tile(np.arange(n), n_r), [0]])
    blend = 1.0 - np.clip(t_all / SEAM_BLEND_MM, 0, 1)
    blend = blend * blend * (3 - 2 * blend)
    skin_idx = np.arange(sl["skin"].start, sl["skin"].stop)[loop]
    return ForearmLayout(axis=axis, e1=e1, e2=e2, loop=loop, hidden=hidden, ring_t=ring_t,
                         ring_scale=scale, faces=np.array(faces, dtype=np.int64), fade=fade,
                         loop_pos=loop_pos, t_mm=t_all, length_ref_mm=length_ref,
                         length_mm=length_mm, seam_blend=blend,
                         loop_weights=np.asarray(model.all_sw[skin_idx], dtype=np.float64),
                         loop_correctives=np.asarray(model.all_pbs[skin_idx], dtype=np.float64),
                         skin_t_mm=t, cut_mm=float(cut_mm))


def forearm_length(value):
    """The length (mm) a forearm setting builds: 0 (none) or at least ``MIN_FOREARM_MM``
    (shorter positive values give the shortest forearm). Raises ValueError for a negative or
    non-finite value."""
    from .dataset.jobs import MIN_FOREARM_MM

    value = float(value)
    if not np.isfinite(value) or value < 0:
        raise ValueError(f"forearm_mm: expected 0 (none) or a length in mm, got {value}")
    return 0.0 if value == 0 else max(value, MIN_FOREARM_MM)


_LAYOUTS = {}


def cached_layout(model, length_mm):
    """(ForearmLayout, corner UVs (F, 3, 2) float32 or None) of ``model`` for a length, cached
    per model and length (a few entries)."""
    key = (id(model), round(float(length_mm), 6))
    hit = _LAYOUTS.get(key)
    if hit is None or hit[0] is not model:
        layout = build_layout(model, length_mm)
        uv = corner_uvs(model, layout).astype(np.float32) if model.skin_uv is not None \
            and model.skin_uv_f is not None else None
        hit = _LAYOUTS[key] = (model, layout, uv)
        while len(_LAYOUTS) > 8:
            _LAYOUTS.pop(next(iter(_LAYOUTS)))
    return hit[1], hit[2]


def forearm_supported(model):
    """Whether ``model``'s skin can grow a forearm (a closed hand cut by the wrist plane into
    one boundary loop, with UVs)."""
    if model.skin_uv is None or model.skin_uv_f is None:
        return False
    try:
        build_layout(model)
    except ValueError:
        return False
    return True


def forearm_rest(layout, skin_v, joints):
    """Forearm vertices (B, V, 3) from shaped rest skin vertices (B, N_skin, 3) and joints
    (B, 25, 3). Linear in both (the frame is the template's)."""
    skin_v = np.asarray(skin_v, dtype=np.float64)
    joints = np.asarray(joints, dtype=np.float64)
    a, e1, e2 = layout.axis, layout.e1, layout.e2
    ring0 = skin_v[:, layout.loop]  # (B, n, 3)
    j0 = joints[:, None, 0]
    rel = ring0 - j0
    centre = rel.mean(1, keepdims=True)
    centre = centre - (centre @ a)[..., None] * a  # on the wrist joint's plane
    d = rel - centre
    x1, x2 = d @ e1, d @ e2  # (B, n)
    # the hand's length along the template axis (linear in the joints) scales the tube
    ratio = ((joints[:, 0] - joints[:, MIDDLE_TIP]) @ a / layout.length_ref_mm)[:, None, None]
    rings = [ring0]
    t0 = layout.cut_mm
    for t, (s1, s2) in zip(layout.ring_t, layout.ring_scale):
        pts = (j0 + centre + a * (t0 + t) * ratio + (s1 * x1)[..., None] * e1
               + (s2 * x2)[..., None] * e2)
        rings.append(pts)
    pole = j0 + centre + a * (t0 + layout.ring_t[-1] + 1.0) * ratio
    return np.concatenate(rings + [pole], axis=1)


def shaped_rest_skin(model, beta=None):
    """Shaped, unposed skin vertices (B, N_skin, 3) for normalized β (20,) | (B, 20)."""
    beta = np.zeros((1, N_SHAPE_PCA)) if beta is None else np.atleast_2d(beta)
    v = fw.shape_blend(model.vert, model.shape_basis[:N_SHAPE_PCA], model.beta_real(beta))
    return v[:, model.tissue_slices["skin"]]


def forearm_from_forward(model, layout, out, beta=None):
    """Posed forearm vertices (B, V, 3) for ``out = model.forward(..., beta=beta)`` (of either
    side: a left hand's forearm is the mirror image of the right hand's, see
    ``nimble_addon.handedness``; its faces are ``side_faces(layout, "left")``)."""
    if getattr(out, "side", "right") == "left":
        from dataclasses import replace

        from .handedness import mirror_points

        right = replace(out, skin_v=mirror_points(out.skin_v), joints=mirror_points(out.joints),
                        rest_joints=mirror_points(out.rest_joints), side="right")
        return mirror_points(forearm_vertices(layout, right, shaped_rest_skin(model, beta)))
    return forearm_vertices(layout, out, shaped_rest_skin(model, beta))


def side_faces(layout, side="right"):
    """The forearm's faces (F, 3) for a side (re-wound for a left hand, like the skin's)."""
    from .handedness import check_side, rewind_faces

    return rewind_faces(layout.faces) if check_side(side) == "left" else layout.faces


def seam_subsurface_damping(layout):
    """(skin (N_skin,), forearm (V,)) in [0, 1]: how much of the subsurface scattering the
    renders take away near the seam (1 on the loop, smoothly 0 at ``SEAM_SUBSURFACE_MM``
    from it on either side)."""

    def falloff(d_mm):
        x = 1.0 - np.clip(np.asarray(d_mm, dtype=np.float64) / SEAM_SUBSURFACE_MM, 0.0, 1.0)
        return x * x * (3 - 2 * x)

    loop_t = layout.skin_t_mm[layout.loop]
    skin = falloff(np.maximum(loop_t.min() - layout.skin_t_mm, 0.0))
    skin[layout.loop] = 1.0
    return skin, falloff(layout.t_mm)


def forearm_weights(layout):
    """(V, 25) skinning weights of the forearm's vertices: each vertex blends its loop
    vertex's weights (share ``seam_blend``) with the root's (joint 0); rows sum to 1."""
    w = layout.seam_blend[:, None] * layout.loop_weights[layout.loop_pos]
    w[:, 0] += 1.0 - layout.seam_blend
    return w


def forearm_correctives(layout):
    """(V, 3, 171) pose corrective columns (mm) of the forearm's vertices: the loop vertex's,
    scaled by ``seam_blend`` (zero from ``SEAM_BLEND_MM`` past the seam on)."""
    return layout.seam_blend[:, None, None] * layout.loop_correctives[layout.loop_pos]


def forearm_vertices(layout, out, rest_skin_v):
    """Posed forearm vertices (B, V, 3) for a forward output ``out`` (right hand) and the same
    call's shaped rest skin vertices (B, N_skin, 3) (``shaped_rest_skin``): ring 0 is the posed
    skin loop itself (whatever moved it, collision included); the other rings are skinned with
    ``forearm_weights`` and ``forearm_correctives`` by the same bones as the hand."""
    rest_skin_v = np.asarray(rest_skin_v, dtype=np.float64)
    b = out.skin_v.shape[0]
    if rest_skin_v.shape[0] != b:
        rest_skin_v = np.broadcast_to(rest_skin_v, (b,) + rest_skin_v.shape[1:])
    rest_joints = np.broadcast_to(np.asarray(out.rest_joints, dtype=np.float64),
                                  (b,) + out.rest_joints.shape[1:])
    rest = forearm_rest(layout, rest_skin_v, rest_joints)
    rot = aa_to_matrix(np.asarray(out.pose_aa, dtype=np.float64).reshape(-1, 3)).reshape(
        b, -1, 3, 3)
    world, skin_tf = kinematic_chain(rot, rest_joints)
    corr = np.einsum("vck,bk->bvc", forearm_correctives(layout), pose_features(rot))
    posed = linear_blend_skinning(forearm_weights(layout), skin_tf, rest + corr)
    # a translation of the forward call moved the joints (and the skin) after skinning
    posed += (np.asarray(out.joints[:, 0], dtype=np.float64) - world[:, 0, :3, 3])[:, None]
    n = len(layout.loop)
    posed[:, :n] = out.skin_v[:, layout.loop]
    return posed


def corner_uvs(model, layout, max_spread=0.03):
    """(F, 3, 2) UVs of the forearm's face corners: every vertex takes a UV of its loop vertex
    (the texture is faded out along the tube by the material); where a loop vertex lies on a
    UV seam, each face picks the copies that are closest to each other."""
    skin_f = np.asarray(model.skin_f)
    uv_f = np.asarray(model.skin_uv_f)
    uv = np.asarray(model.skin_uv, dtype=np.float64)
    cands = {}
    for v, u in zip(skin_f.ravel(), uv_f.ravel()):
        cands.setdefault(int(v), set()).add(int(u))
    cand = [np.array(sorted(cands[int(v)])) for v in layout.loop]
    out = np.zeros(layout.faces.shape + (2,))
    chosen = {}  # faces of every ring join the same loop positions: choose once per set
    for fi, face in enumerate(layout.faces):
        pos = tuple(sorted({int(layout.loop_pos[k]) for k in face}))
        if pos not in chosen:
            best, best_d = None, np.inf
            grids = np.meshgrid(*[cand[p] for p in pos], indexing="ij")
            for combo in zip(*[g.ravel() for g in grids]):
                d = np.ptp(uv[list(combo)], axis=0).sum()
                if d < best_d:
                    best, best_d = dict(zip(pos, combo)), d
            chosen[pos] = best, best_d
        best, best_d = chosen[pos]
        pts = uv[[best[int(layout.loop_pos[k])] for k in face]]
        if best_d > max_spread:  # the loop crosses a seam here: one texel for the whole face
            pts[:] = pts[0]
        out[fi] = pts
    return out


def loop_colour(space, layout, model, alpha, blur_texels=6, smooth=2):
    """Low-frequency sRGB colour (n, 3) of the diffuse map around each loop vertex, for
    normalized appearance α (10,): the mean over a (2 blur + 1)² texel window at the vertex's
    UVs, then a circular moving average over ±``smooth`` loop neighbours. Evaluates only those
    texels (``space``: the diffuse TextureSpace)."""
    alpha = np.asarray(alpha, dtype=np.float64).reshape(-1)
    H, W = space.size
    uv = np.asarray(model.skin_uv, dtype=np.float64)
    skin_f = np.asarray(model.skin_f)
    uv_f = np.asarray(model.skin_uv_f)
    first = {}
    for v, u in zip(skin_f.ravel(), uv_f.ravel()):
        first.setdefault(int(v), int(u))
    uvl = uv[[first[int(v)] for v in layout.loop]]
    off = np.arange(-blur_texels, blur_texels + 1, 3)
    dr, dc = np.meshgrid(off, off, indexing="ij")
    rows = np.clip(((1 - uvl[:, 1]) * H).astype(int)[:, None] + dr.ravel(), 0, H - 1)
    cols = np.clip((uvl[:, 0] * W).astype(int)[:, None] + dc.ravel(), 0, W - 1)
    vals = texel_values(space, rows.ravel(), cols.ravel(), alpha).reshape(len(uvl), -1, 3)
    c = vals.mean(1)
    if smooth < 1:
        return c
    return np.mean([np.roll(c, s, axis=0) for s in range(-smooth, smooth + 1)], axis=0)


def texel_values(space, rows, cols, alpha):
    """A TextureSpace's map at full-resolution texels (rows, cols (T,)) for α (n,): (T, 3),
    the same maths as ``TextureSpace.evaluate`` (bilinear components, clipped to [0, 1])."""
    H, W = space.size
    basis = space.basis
    k, h, w, _ = basis.shape

    def axis(idx, n_in, n_out):
        x = np.clip((idx + 0.5) * (n_in / n_out) - 0.5, 0.0, n_in - 1)
        i0 = np.floor(x).astype(np.int64)
        return i0, np.minimum(i0 + 1, n_in - 1), x - i0

    y0, y1, fy = axis(np.asarray(rows), h, H)
    x0, x1, fx = axis(np.asarray(cols), w, W)
    n = min(len(alpha), k)
    coeff = np.asarray(alpha[:n]) * np.asarray(space.std[:n])
    b = basis[:n]
    up = (
        b[:, y0, x0] * ((1 - fy) * (1 - fx))[:, None]
        + b[:, y0, x1] * ((1 - fy) * fx)[:, None]
        + b[:, y1, x0] * (fy * (1 - fx))[:, None]
        + b[:, y1, x1] * (fy * fx)[:, None]
    )
    up = np.einsum("k,ktc->tc", coeff, up)
    return np.clip(space.mean[rows, cols] + up, 0.0, 1.0)
