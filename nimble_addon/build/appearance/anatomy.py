"""Anatomical regions of the skin in UV space, classified from the rasterized 3D geometry and
the 25 joints (NIMBLE order, see ``docs/NIMBLE.md``).

Every texel gets: its nearest bone segment (20 bones; distal segments run to the skin tip), the
position along it, a *palmar* weight (1 on the palm side, 0 on the dorsum) from the texel normal
against the palm normal (the thumb has its own, rotated, palmar direction), palm-plane
coordinates (units of palm length: x towards the index side, y from the wrist towards the
middle MCP), and from those soft region masks (pads, nail beds, knuckles, dorsum, veins).

The hand is a right hand: with the fingers along +f and the index side along +l, the palm faces
n = l × f.
"""

from dataclasses import dataclass

import numpy as np

from ...constants import BONE_HEAD_JOINT, BONE_TAIL_JOINT

FINGER_BONES = ((1, 2, 3), (4, 5, 6, 7), (8, 9, 10, 11), (12, 13, 14, 15), (16, 17, 18, 19))
DISTAL_BONES = (3, 7, 11, 15, 19)
PALM_BONES = (0, 1, 4, 8, 12, 16)  # carpal and metacarpals (the thumb's one is the thenar)
# (joint, kind) of the finger joints: kind 0 MCP, 1 PIP (thumb IP counts as PIP-like), 2 DIP
FINGER_JOINTS = ((2, 0), (3, 1),
                 (6, 0), (7, 1), (8, 2), (11, 0), (12, 1), (13, 2),
                 (16, 0), (17, 1), (18, 2), (21, 0), (22, 1), (23, 2))


def smoothstep(e0, e1, x):
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def _unit(v):
    return v / np.linalg.norm(v)


@dataclass
class HandFrame:
    """origin (3,) wrist joint; l, f, n (3,) unit axes (index side, finger, palm normal);
    length: wrist-to-middle-MCP distance (mm)."""

    origin: np.ndarray
    lateral: np.ndarray
    f: np.ndarray
    n: np.ndarray
    length: float

    @classmethod
    def from_joints(cls, joints):
        f = joints[11] - joints[0]
        length = float(np.linalg.norm(f))
        f = f / length
        l_ = joints[6] - joints[21]
        l_ = _unit(l_ - (l_ @ f) * f)
        return cls(joints[0].copy(), l_, f, np.cross(l_, f), length)

    def coords(self, p):
        """p (..., 3) mm -> (..., 3) (x, y, z) along (l, f, n), in palm lengths."""
        return (p - self.origin) @ np.stack([self.lateral, self.f, self.n], 1) / self.length


@dataclass
class Anatomy:
    """Per-texel anatomy at the raster resolution (H, W); see the module docstring.

    bone (H, W) int; t (H, W) mm along the bone from its head; u (H, W) t / segment length;
    axis (H, W, 3) the bone's unit axis; palmar (H, W) in [0, 1]; side_cos (H, W) cosine between
    the radial direction and the bone's dorsal direction; q (H, W, 3) palm-frame coordinates;
    texel_mm (H, W) texel size in mm; frame: HandFrame; seg_head, seg_axis, seg_len (20, ...)
    the segments; palmar_dir (20, 3).
    """

    bone: np.ndarray
    t: np.ndarray
    u: np.ndarray
    axis: np.ndarray
    palmar: np.ndarray
    side_cos: np.ndarray
    lateral: np.ndarray
    q: np.ndarray
    texel_mm: np.ndarray
    frame: HandFrame
    seg_head: np.ndarray
    seg_axis: np.ndarray
    seg_len: np.ndarray
    palmar_dir: np.ndarray
    joints: np.ndarray


def segments(joints, skin_verts):
    """Bone segments: head (20, 3), unit axis (20, 3), length (20,) mm. Distal segments are
    extended to the skin's tip along their axis."""
    head = joints[list(BONE_HEAD_JOINT)].astype(np.float64)
    tail = joints[list(BONE_TAIL_JOINT)].astype(np.float64)
    axis = tail - head
    length = np.linalg.norm(axis, axis=1)
    axis = axis / length[:, None]
    for b in DISTAL_BONES:
        d = skin_verts - head[b]
        t = d @ axis[b]
        r = np.linalg.norm(d - t[:, None] * axis[b], axis=1)
        # within a fingertip's radius of the axis: wider would reach the neighbouring finger
        # (the little finger's tip would land on the ring finger's, 34 mm out)
        near = (r < 9.0) & (t > 0)
        if near.any():
            length[b] = max(length[b], float(t[near].max()))
    return head, axis, length


def classify(raster, mesh, chunk=1 << 18):
    """UVRaster + SkinMesh -> Anatomy."""
    joints = mesh.joints
    frame = HandFrame.from_joints(joints)
    head, axis, length = segments(joints, mesh.verts)
    # palmar directions: palm normal for the fingers and palm, rotated for the thumb
    pdir = np.tile(frame.n, (20, 1))
    for b in FINGER_BONES[0]:
        a = axis[b]
        pn = _unit(frame.n - (frame.n @ a) * a)
        w = joints[6] - joints[2]
        w = _unit(w - (w @ a) * a)
        pdir[b] = _unit(pn + w)
    h, w_ = raster.shape
    pos = raster.pos.reshape(-1, 3)
    nrm = raster.normal.reshape(-1, 3)
    n_tex = pos.shape[0]
    bone = np.empty(n_tex, np.int64)
    tt = np.empty(n_tex)
    for s in range(0, n_tex, chunk):
        p = pos[s: s + chunk]
        d = p[:, None, :] - head[None]  # (n, 20, 3)
        t = np.einsum("nbk,bk->nb", d, axis)
        tc = np.clip(t, 0, length[None])
        dist = np.linalg.norm(d - tc[..., None] * axis[None], axis=2)
        bb = dist.argmin(1)
        bone[s: s + chunk] = bb
        tt[s: s + chunk] = t[np.arange(len(bb)), bb]
    ax = axis[bone]
    radial = pos - head[bone] - tt[:, None] * ax
    radial /= np.maximum(np.linalg.norm(radial, axis=1, keepdims=True), 1e-9)
    pd = pdir[bone]
    cos_n = (nrm * pd).sum(1)
    palmar = smoothstep(-0.35, 0.35, cos_n)
    dorsal_dir = -(pd - (pd * ax).sum(1, keepdims=True) * ax)
    dorsal_dir /= np.linalg.norm(dorsal_dir, axis=1, keepdims=True)
    side_cos = (radial * dorsal_dir).sum(1)
    lateral = (radial * np.cross(ax, dorsal_dir)).sum(1)
    texel_mm = np.sqrt(
        np.linalg.norm(raster.pu, axis=-1) / w_ * np.linalg.norm(raster.pv, axis=-1) / h
    )
    return Anatomy(
        bone=bone.reshape(h, w_), t=tt.reshape(h, w_), u=(tt / length[bone]).reshape(h, w_),
        axis=ax.reshape(h, w_, 3), palmar=palmar.reshape(h, w_), side_cos=side_cos.reshape(h, w_),
        lateral=lateral.reshape(h, w_), q=frame.coords(raster.pos), texel_mm=texel_mm,
        frame=frame, seg_head=head, seg_axis=axis, seg_len=length, palmar_dir=pdir, joints=joints,
    )


def in_bones(an, bones):
    return np.isin(an.bone, bones)


def region_masks(an):
    """Soft region weights (H, W) in [0, 1]: palm, dorsum, pad, fingertip, nail (the whole
    plate), lunula and free_edge (parts of the plate), nail_fold (the skin folds around it);
    knuckle (3, H, W): MCP, PIP, DIP strengths."""
    palmar = an.palmar
    distal = in_bones(an, DISTAL_BONES).astype(np.float64)
    u = an.u
    fingertip = distal * smoothstep(0.35, 0.75, u)
    pad = palmar * distal * smoothstep(0.15, 0.45, u)
    # nail plate: distal segment, dorsal, within about +-60 degrees, from ~46 % to ~94 % of the
    # segment (which runs to the skin tip). Its borders are sharp (~0.3 mm): a nail reads as a
    # nail through its outline, the fold's shadow and the free edge.
    tm = float(np.median(an.texel_mm))
    du = 0.3 / max(float(np.median(an.seg_len[list(DISTAL_BONES)])), 1.0)  # 0.3 mm along u
    nail = (distal * smoothstep(0.46 - du, 0.46 + du, u) * (1 - smoothstep(0.94 - du, 0.94 + du, u))
            * smoothstep(0.42, 0.50, an.side_cos) * (1 - palmar))
    # lunula: the whitish crescent at the base, larger at the midline
    crescent = u - 0.05 * np.clip(1 - an.side_cos, 0, 1) / 0.5
    lunula = nail * (1 - smoothstep(0.53 - du, 0.53 + du, crescent))
    # free edge: the opaque distal rim of the plate past the hyponychium
    free_edge = nail * smoothstep(0.87 - du, 0.87 + du, u)
    # nail folds (eponychium / cuticle and the lateral folds): a ~1.2 mm band around the plate
    from scipy import ndimage

    ring = ndimage.gaussian_filter(nail, 0.7 / tm, truncate=3.0)
    fold = np.clip(2.5 * ring * (1 - nail), 0, 1) * distal * (1 - palmar) * (u < 0.9)
    knuckle = np.zeros((3,) + an.bone.shape)
    for j, kind in FINGER_JOINTS:
        s = _joint_axial(an, j)
        if s is None:
            continue
        s_mm, near = s
        sigma = (6.0, 4.0, 3.2)[kind]
        knuckle[kind] = np.maximum(
            knuckle[kind],
            near * np.exp(-0.5 * (s_mm / sigma) ** 2) * smoothstep(0.3, 0.85, an.side_cos),
        )
    return {
        "palm": palmar,
        "dorsum": 1 - palmar,
        "pad": pad,
        "fingertip": fingertip,
        "nail": nail,
        "lunula": lunula,
        "free_edge": free_edge,
        "nail_fold": fold,
        "knuckle": knuckle,
    }


_JOINT_BONES = {}


def _joint_axial(an, j):
    """Signed distance (mm) along the joint's axis from joint j (its bisector of the two bones
    meeting there), and a 0/1 mask of texels on those two bones."""
    from ...constants import JOINT_BONE, JOINT_PARENTS

    b_out = JOINT_BONE[j]
    b_in = JOINT_BONE[JOINT_PARENTS[j]]
    if b_out < 0 or b_in < 0:
        return None
    a = an.seg_axis[b_in] + an.seg_axis[b_out]
    a = a / np.linalg.norm(a)
    s = ((an_pos(an) - an.joints[j]) * a).sum(-1)
    near = np.isin(an.bone, (b_in, b_out)).astype(np.float64)
    # soften the bone-membership edge (~1 mm) so creases and patches fade instead of stopping
    from scipy import ndimage

    tm = float(np.median(an.texel_mm))
    near = ndimage.gaussian_filter(near, 1.0 / tm, truncate=3.0)
    return s, near


def an_pos(an):
    return an._pos


def attach_positions(an, raster):
    an._pos = raster.pos
    an._normal = raster.normal
    return an
