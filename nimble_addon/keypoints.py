"""The 21 hand keypoints in the convention of real hand datasets ("dataset21").

FreiHAND, InterHand2.6M, HO-3D and MediaPipe annotate 21 points in one order (wrist; thumb
CMC, MCP, IP, tip; index, middle, ring, little MCP, PIP, DIP, tip; ``KEYPOINT21_NAMES``) and
put them where an annotator sees them on a hand:

- wrist: the centre of the wrist's cross-section at the distal wrist crease;
- CMC, MCP, PIP, DIP, IP: the joint centres;
- tips: on the skin, at the end of the fingertip.

The NIMBLE joints differ at the ends: the root joint sits inside the carpus and the ``_end``
joints inside the fingertip. "dataset21" is a fixed linear regressor on the skin vertices,
(21, NS), so it follows pose, shape and side (the mirror is linear) exactly like the skin:

- wrist: the perimeter-weighted centroid of the skin section by the plane normal to the hand
  axis (wrist joint -> middle MCP joint) at the distal wrist crease, which the template puts
  ``WRIST_CREASE_OFFSET`` palm lengths proximal of the wrist joint (the crease the appearance
  model draws there). Each section point is a blend of one skin edge's two vertices.
- joints: a sum-to-one combination of the skin vertices around each joint, fitted by least
  squares to the NIMBLE joint centres on hands drawn from the pose and shape priors.
- tips: the point where the distal phalanx axis (DIP -> fingertip joint) leaves the skin on the
  template, as barycentric weights of the skin face it crosses.

"nimble_joints21" is the earlier choice (the 21 of the 25 NIMBLE joints, ``keypoints21``),
kept for comparison. The packaged model ships its regressor
(``data/keypoints_dataset21.npz``, written by ``python -m nimble_addon.build.keypoints``);
another model gets its own, fitted on first use (about a second) and cached on the model.
"""

from pathlib import Path

import numpy as np

from .constants import KEYPOINT21_FROM_JOINT25, KEYPOINT21_NAMES, N_POSE_PCA, N_SHAPE_PCA
from .constants import keypoints21 as _joint_keypoints

CONVENTIONS = ("dataset21", "nimble_joints21")
DATASET21 = "dataset21"
JOINTS21 = "nimble_joints21"
KEYPOINT_NAMES = KEYPOINT21_NAMES

#: The distal wrist crease, in palm lengths (wrist joint -> middle MCP joint) along the hand
#: axis from the wrist joint: negative is proximal.
WRIST_CREASE_OFFSET = -0.035
#: Joint keypoints: NIMBLE joint index per keypoint (1..3 thumb, then MCP, PIP, DIP per
#: finger); tips: (DIP joint, fingertip joint) per digit, keypoint indices 4, 8, 12, 16, 20.
JOINT_KEYPOINTS = tuple(k for k in range(21) if k != 0 and k % 4 != 0)
TIP_KEYPOINTS = (4, 8, 12, 16, 20)
TIP_AXES = ((3, 4), (8, 9), (13, 14), (18, 19), (23, 24))

#: Fit settings: hands drawn from the priors, skin vertices per joint, ridge weight.
FIT_HANDS = 96
FIT_SEED = 1300
FIT_VERTICES = 64
FIT_RIDGE = 1e-5

PACKAGED_REGRESSOR_PATH = Path(__file__).resolve().parent / "data" / "keypoints_dataset21.npz"


# --------------------------------------------------------------------------- geometry
def palm_axis(joints):
    """(unit hand axis (3,) wrist -> middle MCP, palm length mm) of joints (25, 3)."""
    d = joints[11] - joints[0]
    length = float(np.linalg.norm(d))
    return d / length, length


def crease_plane(joints):
    """(point (3,), unit normal (3,)) of the distal wrist crease plane of joints (25, 3)."""
    axis, length = palm_axis(joints)
    return joints[0] + WRIST_CREASE_OFFSET * length * axis, axis


def plane_section(points, faces, origin, normal, radius=60.0):
    """The section of a surface by a plane, near ``origin``.

    points (N, 3); faces (F, 3). Returns (segments (S, 2, 3), edge_vertices (S, 2, 2) the two
    vertex indices of the edge each segment end lies on, edge_t (S, 2) the blend along that
    edge). Only triangles with a vertex within ``radius`` of origin count (one section ring).
    """
    s = (points - origin) @ normal
    near = np.linalg.norm(points - origin, axis=1) < radius
    f = faces[near[faces].any(axis=1)]
    sf = s[f]
    crosses = (sf.min(axis=1) < 0) & (sf.max(axis=1) >= 0)
    f, sf = f[crosses], sf[crosses]
    ends_v, ends_t = [], []
    for a, b in ((0, 1), (1, 2), (2, 0)):
        sa, sb = sf[:, a], sf[:, b]
        cut = (sa < 0) != (sb < 0)
        t = np.where(cut, sa / np.where(cut, sa - sb, 1.0), np.nan)
        ends_v.append(np.stack([f[:, a], f[:, b]], axis=1))
        ends_t.append(t)
    ends_v = np.stack(ends_v, axis=1)  # (S, 3 edges, 2)
    ends_t = np.stack(ends_t, axis=1)  # (S, 3)
    keep = ~np.isnan(ends_t)
    # each crossing triangle has exactly two cut edges (vertices on the plane count as >= 0)
    order = np.argsort(~keep, axis=1, kind="stable")[:, :2]
    rows = np.arange(len(f))[:, None]
    ev, et = ends_v[rows, order], ends_t[rows, order]
    p = points[ev[..., 0]] * (1 - et[..., None]) + points[ev[..., 1]] * et[..., None]
    return p, ev, et


def section_centre(points, faces, origin, normal):
    """Perimeter-weighted centroid (3,) of the plane section near ``origin``."""
    seg, _, _ = plane_section(points, faces, origin, normal)
    lengths = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
    return (lengths[:, None] * seg.mean(axis=1)).sum(axis=0) / lengths.sum()


def crease_centre(skin_v, skin_f, joints):
    """The centre (3,) of the skin section at the distal wrist crease of one hand."""
    origin, normal = crease_plane(joints)
    return section_centre(skin_v, skin_f, origin, normal)


def ray_surface_hits(origin, direction, points, faces):
    """All crossings of the ray origin + t direction (t > 0) with triangles.
    Returns (t (H,), face index (H,), barycentric (H, 3)), sorted by t."""
    a, b, c = points[faces[:, 0]], points[faces[:, 1]], points[faces[:, 2]]
    e1, e2 = b - a, c - a
    pv = np.cross(direction, e2)
    det = (e1 * pv).sum(axis=1)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tv = origin - a
    u = (tv * pv).sum(axis=1) * inv
    qv = np.cross(tv, e1)
    v = (qv * direction).sum(axis=1) * inv
    t = (qv * e2).sum(axis=1) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    idx = np.flatnonzero(hit)
    idx = idx[np.argsort(t[idx])]
    bary = np.stack([1 - u[idx] - v[idx], u[idx], v[idx]], axis=1)
    return t[idx], idx, bary


# --------------------------------------------------------------------------- the regressor
def _template(model):
    out = model.forward(pose_aa=np.zeros((20, 3)), dtype=np.float64)
    return out.skin_v[0], out.joints[0]


def _surface_vertices(model):
    used = np.unique(model.skin_f)
    mask = np.asarray(model.skin_v_surface_mask, dtype=bool)
    surf = used[mask[used]] if mask.any() else used
    return surf


def fit_dataset21(model, n_hands=FIT_HANDS, seed=FIT_SEED):
    """Fit the "dataset21" regressor of a model -> dense (21, NS) float64, rows sum to 1."""
    skin0, joints0 = _template(model)
    ns = skin0.shape[0]
    faces = np.asarray(model.skin_f)
    reg = np.zeros((21, ns))
    # wrist: the crease section of the template, perimeter weighted (a skin that does not
    # reach the crease, e.g. a toy model, gets the wrist joint fitted like the other joints)
    origin, normal = crease_plane(joints0)
    seg, ev, et = plane_section(skin0, faces, origin, normal)
    lengths = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
    fitted = list(JOINT_KEYPOINTS)
    if lengths.sum() > 0:
        w_end = 0.5 * lengths / lengths.sum()
        for end in range(2):
            np.add.at(reg[0], ev[:, end, 0], w_end * (1 - et[:, end]))
            np.add.at(reg[0], ev[:, end, 1], w_end * et[:, end])
    else:
        fitted.insert(0, 0)
    # tips: where the distal phalanx axis leaves the template skin
    for k, (dip, tip) in zip(TIP_KEYPOINTS, TIP_AXES):
        d = joints0[tip] - joints0[dip]
        d /= np.linalg.norm(d)
        t, fi, bary = ray_surface_hits(joints0[dip], d, skin0, faces)
        if t.size == 0:
            raise ValueError(f"keypoints: the axis of digit tip {KEYPOINT_NAMES[k]} does not "
                             "leave the skin; the model's skin is not closed around it")
        np.add.at(reg[k], faces[fi[0]], bary[0])
    # joints: least squares on hands from the priors
    rng = np.random.default_rng(seed)
    theta = np.clip(rng.standard_normal((n_hands, N_POSE_PCA)), -2.0, 2.0)
    beta = np.clip(rng.standard_normal((n_hands, N_SHAPE_PCA)), -2.0, 2.0)
    out = model.forward(theta=theta, beta=beta, dtype=np.float64)
    skins, joints = out.skin_v, out.joints
    surf = _surface_vertices(model)
    for k in fitted:
        j = KEYPOINT21_FROM_JOINT25[k]
        near = surf[np.argsort(np.linalg.norm(skin0[surf] - joints0[j], axis=1))[:FIT_VERTICES]]
        x = skins[:, near]  # (N, K, 3)
        # min |sum_k w_k x_k - J|^2 + ridge |w|^2  s.t. sum w = 1: write w = 1/K + Z c with
        # Z an orthonormal basis of the sum-zero subspace.
        a = x.transpose(0, 2, 1).reshape(-1, near.size)
        b = joints[:, j].reshape(-1)
        kk = near.size
        w0 = np.full(kk, 1.0 / kk)
        z = np.linalg.svd(np.eye(kk) - 1.0 / kk)[0][:, : kk - 1]
        az = a @ z
        scale = np.trace(az.T @ az) / (kk - 1)
        c = np.linalg.solve(az.T @ az + FIT_RIDGE * scale * np.eye(kk - 1),
                            az.T @ (b - a @ w0) - FIT_RIDGE * scale * (z.T @ w0))
        reg[k, near] = w0 + z @ c
    return reg


def _fingerprint(model):
    """Numbers that identify a model's skin: (NS, rounded sum of the rest skin, face count)."""
    sl = model.tissue_slices["skin"]
    rest = np.asarray(model.vert[sl])
    return np.array([rest.shape[0], round(float(np.abs(rest).sum()), 3),
                     model.skin_f.shape[0]], dtype=np.float64)


def save_regressor(model, reg, path):
    """Write a regressor (21, NS) sparsely: per row its non-zero vertices and weights."""
    rows, cols = np.nonzero(reg)
    np.savez_compressed(path, rows=rows.astype(np.int16), cols=cols.astype(np.int32),
                        weights=reg[rows, cols], shape=np.array(reg.shape),
                        fingerprint=_fingerprint(model))


def load_regressor(model, path):
    """The regressor (21, NS) in ``path`` if it was fitted for this model's skin, else None."""
    try:
        with np.load(path, allow_pickle=False) as f:
            if not np.allclose(f["fingerprint"], _fingerprint(model), rtol=0, atol=1e-3):
                return None
            reg = np.zeros(tuple(f["shape"]))
            reg[f["rows"], f["cols"]] = f["weights"]
            return reg
    except (OSError, KeyError, ValueError):
        return None


def dataset21_regressor(model):
    """The "dataset21" keypoint regressor of a model: dense (21, NS) float64 on the skin
    vertices, each row summing to 1 (keypoints = regressor @ skin_v). Cached on the model."""
    reg = model.__dict__.get("_dataset21_regressor")
    if reg is None:
        reg = load_regressor(model, PACKAGED_REGRESSOR_PATH)
        if reg is None:
            reg = fit_dataset21(model)
        reg.setflags(write=False)
        model.__dict__["_dataset21_regressor"] = reg
    return reg


def dataset21(model, skin_v):
    """Posed skins (B, NS, 3) (or (NS, 3)) -> "dataset21" keypoints (B, 21, 3) (or (21, 3))."""
    skin_v = np.asarray(skin_v, dtype=np.float64)
    reg = dataset21_regressor(model)
    if skin_v.shape[-2:] != (reg.shape[1], 3):
        raise ValueError(f"skin_v: expected (..., {reg.shape[1]}, 3), got {skin_v.shape}")
    return np.einsum("kn,...nc->...kc", reg, skin_v)


def keypoints_of(model, out, convention=DATASET21):
    """The 21 keypoints (B, 21, 3) of a ForwardOutput in a named convention."""
    if convention == DATASET21:
        return dataset21(model, out.skin_v)
    if convention == JOINTS21:
        return _joint_keypoints(out.joints)
    raise ValueError(f"convention: expected one of {list(CONVENTIONS)}, got {convention!r}")
