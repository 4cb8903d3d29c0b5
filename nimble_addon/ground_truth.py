"""Per-hand ground truth for a rendered image, numpy only.

Every function takes world-frame geometry (Blender world metres, z up: a hand's model
millimetres mapped by its object's ``matrix_world @ MODEL_TO_BLENDER``) and an OpenCV camera
(K (3, 3), world_to_camera (4, 4); ``nimble_addon.dataset``). ``hand_record`` gathers one
hand's annotation; ``rasterize`` draws the hands' skins into an id and depth buffer, for the
visible fraction and for masks when no index pass was rendered.

Bone poses: a bone's posed points are p' = R (p - J_rest) + J, with R its global rotation
and J its head joint, so (R, J) is its 6-DoF pose relative to its rest placement (rest axes =
the model axes). In world or camera coordinates R becomes A R A^-1 (A the frame's rotation)
and J the mapped joint.
"""

import numpy as np

from .constants import (BONE_HEAD_JOINT, BONE_NAMES, BONE_PARENTS, JOINT_PARENTS,
                        KEYPOINT21_FROM_JOINT25, MODEL_TO_BLENDER)
from .dataset import project
from .handedness import mirror_rotations
from .rotations import aa_to_matrix, matrix_to_quat

GROUND_TRUTH_VERSION = 1


def model_to_world(matrix_world=None):
    """(4, 4): model millimetres -> world metres for a hand object at ``matrix_world``."""
    m = np.asarray(MODEL_TO_BLENDER, dtype=np.float64)
    return m if matrix_world is None else np.asarray(matrix_world, dtype=np.float64) @ m


def transform(points, matrix):
    """points (..., 3), matrix (4, 4) -> (..., 3)."""
    p = np.asarray(points, dtype=np.float64)
    m = np.asarray(matrix, dtype=np.float64)
    return p @ m[:3, :3].T + m[:3, 3]


def box_xywh(uv, image_size, clip=True):
    """COCO box [x, y, w, h] (pixels, top-left corner of the top-left pixel is (-0.5, -0.5))
    of projected points uv (N, 2); clipped to the image, None when nothing is inside."""
    uv = np.asarray(uv, dtype=np.float64)
    uv = uv[np.all(np.isfinite(uv), axis=1)]
    if uv.size == 0:
        return None
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    if clip:
        w, h = image_size
        lo = np.maximum(lo, -0.5)
        hi = np.minimum(hi, [w - 0.5, h - 0.5])
        if np.any(hi <= lo):
            return None
    return [float(lo[0]), float(lo[1]), float(hi[0] - lo[0]), float(hi[1] - lo[1])]


def global_bone_rotations(pose_aa, side="right"):
    """pose_aa (20, 3) -> (20, 3, 3) global rotations of the bones in model axes (mirrored for
    a left hand: M R M)."""
    local = aa_to_matrix(np.asarray(pose_aa, dtype=np.float64)[None])[0]
    out = np.empty_like(local)
    for b, parent in enumerate(BONE_PARENTS):  # parents precede children
        out[b] = local[b] if parent < 0 else out[parent] @ local[b]
    return mirror_rotations(out) if side == "left" else out


def _rotation_part(matrix):
    r = np.asarray(matrix, dtype=np.float64)[:3, :3]
    return r / np.linalg.norm(r, axis=0, keepdims=True)


def bone_poses(pose_aa, joints_model, model_to_world_m, world_to_camera, side="right"):
    """{"world": {bone: pose}, "camera": {bone: pose}}, pose = {"rotation" (3, 3),
    "quaternion" (w, x, y, z), "translation" (3,) metres}; joints_model (25, 3) posed mm."""
    rot = global_bone_rotations(pose_aa, side)
    a_w = _rotation_part(model_to_world_m)
    a_c = _rotation_part(world_to_camera) @ a_w
    heads = np.asarray(joints_model)[list(BONE_HEAD_JOINT)]
    t_w = transform(heads, model_to_world_m)
    t_c = transform(t_w, world_to_camera)
    out = {"world": {}, "camera": {}}
    for frame, a, t in (("world", a_w, t_w), ("camera", a_c, t_c)):
        r = a @ rot @ a.T
        q = matrix_to_quat(r)
        for b, name in enumerate(BONE_NAMES):
            out[frame][name] = {"rotation": r[b], "quaternion": q[b], "translation": t[b]}
    return out


def muscle_group_volumes(model, muscle_v):
    """Posed muscle vertices (NM, 3) mm -> {group name: volume mm^3}, from the tetrahedra
    when the model has them, else from each group's closed surface."""
    groups = np.asarray(model.muscle_group) if model.muscle_group is not None else None
    if groups is None:
        return {}
    v = np.asarray(muscle_v, dtype=np.float64)
    if model.muscle_tets is not None and len(model.muscle_tets):
        t = np.asarray(model.muscle_tets)
        a, b, c, d = (v[t[:, i]] for i in range(4))
        vol = np.abs(np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a))) / 6.0
        g = groups[t[:, 0]]
    else:
        f = np.asarray(model.muscle_f)
        a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        vol = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
        g = groups[f[:, 0]]
    sums = np.bincount(g, weights=vol, minlength=len(model.muscle_group_names))
    return {name: float(abs(sums[i])) for i, name in enumerate(model.muscle_group_names)}


# --------------------------------------------------------------------------- rasterizing
def rasterize(meshes, K, world_to_camera, image_size):
    """Z-buffer the triangle meshes, one id each (1, 2, ...), at pixel centres.

    meshes: list of (points (N, 3) world, faces (F, 3)). Returns (ids (H, W) uint16, 0 where
    no mesh is, depth (H, W) metres, inf where no mesh is, amodal (H, W, n) bool: each mesh's
    own silhouette, whatever is in front of it)."""
    w, h = int(image_size[0]), int(image_size[1])
    depth = np.full((h, w), np.inf)
    ids = np.zeros((h, w), np.uint16)
    amodal = np.zeros((h, w, len(meshes)), bool)
    for mesh_id, (points, faces) in enumerate(meshes, 1):
        uv, z = project(points, K, world_to_camera)
        f = np.asarray(faces)
        tri_uv, tri_z = uv[f], z[f]  # (F, 3, 2), (F, 3)
        ok = np.all(tri_z > 1e-6, axis=1) & np.all(np.isfinite(tri_uv), axis=(1, 2))
        lo = np.ceil(tri_uv.min(axis=1)).astype(np.int64)
        hi = np.floor(tri_uv.max(axis=1)).astype(np.int64)
        lo = np.maximum(lo, 0)
        hi = np.minimum(hi, [w - 1, h - 1])
        ok &= np.all(hi >= lo, axis=1)
        pix, zs = _covered_pixels(tri_uv[ok], tri_z[ok], lo[ok], hi[ok], w)
        amodal.reshape(-1, len(meshes))[pix, mesh_id - 1] = True
        flat_depth = depth.reshape(-1)
        before = flat_depth.copy()
        np.minimum.at(flat_depth, pix, zs)
        won = (zs == flat_depth[pix]) & (zs < before[pix])
        ids.reshape(-1)[pix[won]] = mesh_id
    return ids, depth, amodal


def _covered_pixels(tri_uv, tri_z, lo, hi, width):
    """Pixel centres inside each triangle, all triangles at once (bucketed by box size).
    Returns (flat pixel index (P,), perspective-correct depth (P,))."""
    size = (hi - lo + 1).max(axis=1)
    pix_all, z_all = [], []
    prev = 0
    s = 1
    while prev < (size.max() if size.size else 0):
        sel = np.flatnonzero((size > prev) & (size <= s))
        prev, s = s, 2 * s
        if sel.size == 0:
            continue
        n = prev
        oy, ox = np.divmod(np.arange(n * n), n)
        for chunk in np.array_split(sel, max(1, sel.size * n * n // 2_000_000 + 1)):
            px = lo[chunk, 0][:, None] + ox[None]
            py = lo[chunk, 1][:, None] + oy[None]
            valid = (px <= hi[chunk, 0][:, None]) & (py <= hi[chunk, 1][:, None])
            t = tri_uv[chunk]
            x0, y0 = t[:, 0, 0][:, None], t[:, 0, 1][:, None]
            x1, y1 = t[:, 1, 0][:, None], t[:, 1, 1][:, None]
            x2, y2 = t[:, 2, 0][:, None], t[:, 2, 1][:, None]
            det = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
            good = np.abs(det) > 1e-12
            det = np.where(good, det, 1.0)
            b1 = ((px - x0) * (y2 - y0) - (x2 - x0) * (py - y0)) / det
            b2 = ((x1 - x0) * (py - y0) - (px - x0) * (y1 - y0)) / det
            b0 = 1.0 - b1 - b2
            inside = valid & good & (b0 >= 0) & (b1 >= 0) & (b2 >= 0)
            z = tri_z[chunk]
            # perspective-correct depth: 1/z is linear in screen space
            inv_z = b0 / z[:, 0:1] + b1 / z[:, 1:2] + b2 / z[:, 2:3]
            pix_all.append((py * width + px)[inside])
            z_all.append(1.0 / inv_z[inside])
    if not pix_all:
        return np.zeros(0, np.int64), np.zeros(0)
    return np.concatenate(pix_all), np.concatenate(z_all)


def visible_fraction(ids, amodal, mesh_id, full_area=None):
    """Visible pixels of mesh ``mesh_id`` (1-based) over its whole silhouette. ``full_area``:
    the silhouette's area without the image border's clipping, when known (pixels)."""
    total = float(amodal[..., mesh_id - 1].sum() if full_area is None else full_area)
    return 0.0 if total == 0 else float((ids == mesh_id).sum() / total)


def silhouette_area_unclipped(points, faces, K, world_to_camera):
    """Area (pixels) of a mesh's silhouette ignoring the image border (rasterized on a canvas
    that holds its whole projection)."""
    uv, _ = project(points, K, world_to_camera)
    lo = np.floor(uv.min(axis=0)) - 1
    hi = np.ceil(uv.max(axis=0)) + 1
    k = np.array(K, dtype=np.float64)
    k[:2, 2] -= lo
    size = (int(hi[0] - lo[0]) + 1, int(hi[1] - lo[1]) + 1)
    _, _, amodal = rasterize([(points, faces)], k, world_to_camera, size)
    return float(amodal.sum())


# --------------------------------------------------------------------------- one hand
def camera_centre(world_to_camera):
    """World position (3,) of an OpenCV camera."""
    w2c = np.asarray(world_to_camera, dtype=np.float64)
    return -w2c[:3, :3].T @ w2c[:3, 3]


def skin_face_joints(model):
    """(F_skin,) the joint whose transform moves each skin face most (its vertices' summed
    skinning weights), cached on the model."""
    cached = model.__dict__.get("_skin_face_joints")
    if cached is None:
        sw = np.asarray(model.all_sw)[model.tissue_slices["skin"]]
        cached = sw[model.skin_f].sum(axis=1).argmax(axis=1)
        model.__dict__["_skin_face_joints"] = cached
    return cached


def keypoint_joint_neighbourhood(joint):
    """The joints whose skin regions show keypoint ``joint`` (25-joint index): the joint, its
    parent and its children (a fingertip: the distal phalanx; the wrist: carpus and palm)."""
    near = {joint, JOINT_PARENTS[joint]} | {c for c, p in enumerate(JOINT_PARENTS) if p == joint}
    near.discard(-1)
    return near


def keypoint_visibility(keypoints_world, keypoint_joints, uv, image_size, camera_origin,
                        meshes, own):
    """COCO visibility per keypoint (K,): 2 visible, 1 hidden, 0 outside the image.

    A keypoint lies inside the hand, so "visible" means that the camera ray towards it first
    meets this hand's skin on the region around the keypoint (faces skinned mostly to its
    joint, the joint's parent or its children: ``keypoint_joint_neighbourhood``), not another
    finger, the palm from behind, or another hand. keypoint_joints (K,) 25-joint indices
    (fingertips: their ``_end`` joints); meshes: [(points (N, 3) world, faces (F, 3), face
    joints (F,)), ...] of every hand in the image; own: this hand's index in meshes."""
    from .keypoints import ray_surface_hits

    w, h = image_size
    kp = np.asarray(keypoints_world, dtype=np.float64)
    inside = ((uv[:, 0] >= -0.5) & (uv[:, 0] < w - 0.5) & (uv[:, 1] >= -0.5)
              & (uv[:, 1] < h - 0.5))
    out = np.zeros(len(kp), np.int64)
    for k in np.flatnonzero(inside):
        ray = kp[k] - camera_origin
        ray /= np.linalg.norm(ray)
        first, hit_mesh, hit_joint = np.inf, -1, -1
        for m, (points, faces, face_joints) in enumerate(meshes):
            t, fi, _ = ray_surface_hits(camera_origin, ray, points, faces)
            if t.size and t[0] < first:
                first, hit_mesh, hit_joint = float(t[0]), m, int(face_joints[fi[0]])
        shown = hit_mesh == own and hit_joint in keypoint_joint_neighbourhood(
            int(keypoint_joints[k]))
        out[k] = 2 if shown or hit_mesh < 0 else 1
    return out


def hand_record(model, out, K, world_to_camera, image_size, matrix_world=None, index=0,
                convention="dataset21", ids=None, amodal=None, mesh_id=None, occluders=None):
    """The annotation of one hand (plain lists and floats).

    out: the hand's ForwardOutput (batch 1, model mm; its ``side``); matrix_world: the hand
    object's (4, 4) (None = identity); ids, amodal, mesh_id: ``rasterize`` buffers and this
    hand's id in them, for the visible fraction (skipped when None); occluders: every
    hand's (points, faces, face joints) in the image, this one at ``index`` (default: this
    hand alone); see ``keypoint_visibility``."""
    from .constants import keypoints21
    from .keypoints import dataset21

    side = getattr(out, "side", "right")
    m2w = model_to_world(matrix_world)
    w2c = np.asarray(world_to_camera, dtype=np.float64)
    kp_model = {"dataset21": dataset21(model, out.skin_v[0]),
                "nimble_joints21": keypoints21(out.joints[0])}
    if convention not in kp_model:
        raise ValueError(f"convention: expected one of {sorted(kp_model)}, got {convention!r}")

    def keypoint_block(points_model):
        world = transform(points_model, m2w)
        uv, z = project(world, K, w2c)
        return {"world": world, "camera": transform(world, w2c), "uv": uv, "depth": z}

    main = keypoint_block(kp_model[convention])
    other = "nimble_joints21" if convention == "dataset21" else "dataset21"
    alt = keypoint_block(kp_model[other])
    joints_world = transform(out.joints[0], m2w)
    boxes = {}
    for tissue in ("skin", "muscle", "bone"):
        sl = model.tissue_slices[tissue]
        uv, _ = project(transform(out.vertices[0, sl], m2w), K, w2c)
        boxes[tissue] = box_xywh(uv, image_size)
    rec = {
        "hand_index": int(index),
        "side": side,
        "keypoint_convention": convention,
        "keypoints_3d": main["world"],
        "keypoints_cam": main["camera"],
        "keypoints_2d": main["uv"],
        "keypoints_depth": main["depth"],
        "keypoints_alt": {"convention": other, "keypoints_3d": alt["world"],
                          "keypoints_cam": alt["camera"], "keypoints_2d": alt["uv"]},
        "joints_3d": joints_world,
        "joints_cam": transform(joints_world, w2c),
        "bbox": boxes["skin"],
        "bbox_tissues": boxes,
        "bone_poses": bone_poses(out.pose_aa[0], out.joints[0], m2w, w2c, side),
        "muscle_volumes_mm3": muscle_group_volumes(model, out.muscle_v[0]),
        "model_to_world": m2w,
    }
    if ids is not None and mesh_id is not None:
        skin_w = transform(out.skin_v[0], m2w)
        full = silhouette_area_unclipped(skin_w, model.skin_f, K, w2c)
        rec["visible_fraction"] = visible_fraction(ids, amodal, mesh_id, full)
        rec["mask_id"] = int(mesh_id)
    skin_w = transform(out.skin_v[0], m2w)
    if occluders is None:
        occluders, own = [(skin_w, model.skin_f, skin_face_joints(model))], 0
    else:
        own = index
    rec["keypoints_visibility"] = keypoint_visibility(
        main["world"], KEYPOINT21_FROM_JOINT25, main["uv"], image_size, camera_centre(w2c),
        occluders, own)
    if getattr(out, "mano_v", None) is not None:
        rec["mano_vertices_3d"] = transform(out.mano_v[0], m2w)
    return rec


def annotate_hands(model, hands, K, world_to_camera, image_size, convention="dataset21"):
    """Records and the hand-id mask of the hands in one image.

    hands: list of (ForwardOutput (batch 1), matrix_world (4, 4) or None). Returns (records
    [hand_record, ...], ids (H, W) uint8: 0 = no hand, k + 1 = hand k in front)."""
    meshes, m2ws = [], []
    for out, matrix_world in hands:
        m2w = model_to_world(matrix_world)
        m2ws.append(m2w)
        meshes.append((transform(out.skin_v[0], m2w), model.skin_f, skin_face_joints(model)))
    ids, depth, amodal = rasterize([m[:2] for m in meshes], K, world_to_camera, image_size)
    records = [hand_record(model, out, K, world_to_camera, image_size, matrix_world=mw,
                           index=k, convention=convention, ids=ids, amodal=amodal,
                           mesh_id=k + 1, occluders=meshes)
               for k, (out, mw) in enumerate(hands)]
    return records, ids.astype(np.uint8)
