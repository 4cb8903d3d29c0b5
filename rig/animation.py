"""Pose library, keyframes (hemisphere-consistent quaternion keys), preset animation and the
bake to exact slerp."""

import numpy as np

import bpy

from ..nimble_addon.armature import bone_quaternion_path
from ..nimble_addon.rotations import quat_continuity, quat_normalize, slerp
from . import pose as pose_mod
from . import side as side_mod
from .actions import fcurves_of
from .models import get_model
from .util import tag_hand


# --------------------------------------------------------------------------- pose library
def preset_names(arm):
    try:
        return sorted(get_model(arm.nimble.model_path).pose_presets or {})
    except Exception:  # noqa: BLE001
        return []


def apply_pose(arm, name, update=True):
    """Pose the hand exactly as library pose ``name`` (the wrist keeps the hand's root
    rotation). θ is set to the nearest PCA pose without re-posing the bones."""
    model = get_model(arm.nimble.model_path)
    presets = model.pose_presets or {}
    if name not in presets:
        known = ", ".join(sorted(presets)) or "none"
        raise KeyError(f"no pose named {name!r} in this hand's model (library: {known})")
    aa = np.array(presets[name], dtype=np.float64).reshape(20, 3)
    aa[0] = np.array(arm.nimble.root_rotation)
    pose_mod.set_pose_aa(arm, aa)
    props = arm.nimble
    was = props.suppress_updates
    props.suppress_updates = True
    try:
        props.theta = np.clip(model.theta_from_pose_aa(aa), -10, 10).tolist()
    finally:
        props.suppress_updates = was
    tag_hand(arm)
    if update:
        bpy.context.view_layer.update()


# --------------------------------------------------------------------------- keyframes
def quat_fcurves(arm, bone_name):
    fcurves = fcurves_of(arm)  # slotted (4.4+) or legacy (4.2, 4.3) actions
    if fcurves is None:
        return None
    fcs = [fcurves.find(bone_quaternion_path(bone_name), index=i) for i in range(4)]
    return fcs if all(fc is not None for fc in fcs) else None


def _previous_key(fcs, frame):
    """Values (4,) of the last key before ``frame`` on the quaternion F-curves, or None."""
    best = None
    for fc in fcs:
        for kp in fc.keyframe_points:
            f = kp.co[0]
            if f < frame - 1e-4 and (best is None or f > best):
                best = f
    if best is None:
        return None
    vals = []
    for fc in fcs:
        hit = [kp.co[1] for kp in fc.keyframe_points if abs(kp.co[0] - best) < 1e-4]
        vals.append(hit[0] if hit else fc.evaluate(best))
    return np.array(vals)


def keyframe_pose(arm, frame=None):
    """Insert quaternion keys for all 20 bones (the carpal is the root) at ``frame`` (default:
    the current frame). Each key is negated if needed to lie on the same hemisphere as the
    previous key on its F-curves, so interpolation takes the short way."""
    scene = bpy.context.scene
    frame = scene.frame_current if frame is None else frame
    pbs = arm.pose.bones
    for name in side_mod.bone_names(arm):
        pb = pbs[name]
        if pb.rotation_mode != "QUATERNION":
            pb.rotation_mode = "QUATERNION"
        q = np.array(tuple(pb.rotation_quaternion))
        fcs = quat_fcurves(arm, name)
        if fcs is not None:
            prev = _previous_key(fcs, frame)
            if prev is not None and np.dot(prev, q) < 0:
                pb.rotation_quaternion = tuple(-q)
        pb.keyframe_insert("rotation_quaternion", frame=frame, group=name)
        fcs = fcs or quat_fcurves(arm, name)
        if fcs is not None:
            enforce_continuity(fcs)
    tag_hand(arm)


def enforce_continuity(fcs):
    """Negate the quaternion keys (all four channels at a frame) that lie on the other
    hemisphere from the key before them, walking forward from the first key. The rotations
    are unchanged; only the interpolation between keys is fixed. Returns the number of
    frames flipped."""
    by_frame = {}
    for i, fc in enumerate(fcs):
        for kp in fc.keyframe_points:
            by_frame.setdefault(round(kp.co[0], 4), [None] * 4)[i] = kp
    frames = [f for f in sorted(by_frame) if all(k is not None for k in by_frame[f])]
    flipped = 0
    prev = None
    for f in frames:
        kps = by_frame[f]
        q = np.array([kp.co[1] for kp in kps])
        if prev is not None and np.dot(prev, q) < 0:
            for kp in kps:
                kp.co[1] = -kp.co[1]
                kp.handle_left[1] = -kp.handle_left[1]
                kp.handle_right[1] = -kp.handle_right[1]
            q = -q
            flipped += 1
        prev = q
    if flipped:
        for fc in fcs:
            fc.update()
    return flipped


def animate_presets(arm, names, frame_start=1, frame_step=20, hold=0):
    """Key library poses ``names`` one after the other, ``frame_step`` frames apart (and held
    ``hold`` frames each). Returns the last keyed frame."""
    frame = frame_start
    for i, name in enumerate(names):
        apply_pose(arm, name, update=False)
        keyframe_pose(arm, frame)
        if hold > 0:
            keyframe_pose(arm, frame + hold)
            frame += hold
        if i < len(names) - 1:
            frame += frame_step
    scene = bpy.context.scene
    if scene.frame_end < frame:
        scene.frame_end = int(np.ceil(frame))
    bpy.context.view_layer.update()
    return frame


def bake_slerp(arm, frame_start=None, frame_end=None):
    """Replace the component-wise interpolation between quaternion keys by exact slerp: a
    linear key on every whole frame between existing keys (constant angular speed).
    Returns the number of bones baked."""
    baked = 0
    for name in side_mod.bone_names(arm):
        fcs = quat_fcurves(arm, name)
        if fcs is None:
            continue
        frames = sorted({round(kp.co[0], 4) for fc in fcs for kp in fc.keyframe_points})
        if frame_start is not None:
            frames = [f for f in frames if f >= frame_start]
        if frame_end is not None:
            frames = [f for f in frames if f <= frame_end]
        if len(frames) < 2:
            continue
        keys = np.array([[fc.evaluate(f) for fc in fcs] for f in frames])
        keys = quat_continuity(quat_normalize(keys))
        samples = []
        for (f0, q0), (f1, q1) in zip(zip(frames, keys), zip(frames[1:], keys[1:])):
            inner = np.arange(np.floor(f0) + 1, np.ceil(f1))
            inner = inner[(inner > f0) & (inner < f1)]
            if len(inner):
                qs = slerp(q0, q1, (inner - f0) / (f1 - f0))
                samples.extend(zip(inner.tolist(), qs))
        samples.extend(zip(frames, keys))
        for i, fc in enumerate(fcs):
            for f, q in samples:
                fc.keyframe_points.insert(f, float(q[i]), options={"FAST"})
            for kp in fc.keyframe_points:
                if frames[0] <= kp.co[0] <= frames[-1]:
                    kp.interpolation = "LINEAR"
            fc.update()
        baked += 1
    tag_hand(arm)
    return baked
