"""Baking the wrinkles' cloth simulation (headless-safe): ``bake_wrinkles`` over a frame range,
``ensure_baked_for_frame`` / ``ensure_scene_baked`` only when the bake does not cover a frame or
its inputs (β, pose or pose keys, range) changed, and ``bake_before_render``, the renderers'
hook. See docs/WRINKLES.md."""

import hashlib

import numpy as np

import bpy

from .wrinkles import (
    BAKE_PROP,
    enable_wrinkles,
    is_enabled,
    set_rest_key,
    skin_of,
    wrinkle_modifier,
)

def _bake_with_operator(skin, mod, scene):
    """Bake with ``bpy.ops.ptcache.bake`` (context override: the cache, object and scene)."""
    with bpy.context.temp_override(scene=scene, object=skin, active_object=skin,
                                   point_cache=mod.point_cache):
        res = bpy.ops.ptcache.bake(bake=True)
    return "FINISHED" in res


def _bake_by_stepping(mod, scene):
    """Fill the cache by evaluating every frame in order (the fallback; memory cache)."""
    pc = mod.point_cache
    old = scene.frame_current, scene.frame_subframe
    try:
        for f in range(pc.frame_start, pc.frame_end + 1):
            scene.frame_set(f)
    finally:
        scene.frame_set(old[0], subframe=old[1])


def free_bake(arm):
    """Drop the hand's baked or cached simulation (it re-simulates on the next evaluation)."""
    mod = wrinkle_modifier(arm)
    if mod is None:
        return
    skin = skin_of(arm)
    if mod.point_cache.is_baked:
        with bpy.context.temp_override(scene=bpy.context.scene, object=skin,
                                       active_object=skin, point_cache=mod.point_cache):
            bpy.ops.ptcache.free_bake()
    # any settings write invalidates the memory cache
    mod.settings.quality = mod.settings.quality
    skin.update_tag()


def bake_wrinkles(arm, frame_start=None, frame_end=None, refresh=True):
    """Bake the hand's wrinkle simulation over frame_start..frame_end (default: the scene's
    range). Turns wrinkles on if they are off. With ``refresh`` the rest shape (β) is updated
    first. Returns the modifier. Works headless."""
    scene = bpy.context.scene
    mod = wrinkle_modifier(arm)
    if mod is None:
        mod = enable_wrinkles(arm)
    skin = skin_of(arm)
    fs = int(scene.frame_start if frame_start is None else frame_start)
    fe = int(scene.frame_end if frame_end is None else frame_end)
    if fe < fs:
        raise ValueError(f"frame_end ({fe}) is before frame_start ({fs})")
    free_bake(arm)
    if refresh:
        set_rest_key(arm, skin)
    pc = mod.point_cache
    if pc.frame_end < fs:  # keep start <= end while moving the range
        pc.frame_end = fe
        pc.frame_start = fs
    else:
        pc.frame_start = fs
        pc.frame_end = fe
    bpy.context.view_layer.update()
    try:
        ok = _bake_with_operator(skin, mod, scene)
    except RuntimeError:
        ok = False
    if not ok or not pc.is_baked:
        _bake_by_stepping(mod, scene)
    skin[BAKE_PROP] = _fingerprint(arm, pc.frame_start, pc.frame_end) if pc.is_baked else ""
    return mod


#: frames simulated before a still frame of an unanimated hand, so the folds can form
SETTLE_FRAMES = 12


def _action_keys(arm):
    """Keyframe coordinates of the armature's action (layered or legacy), as bytes."""
    ad = arm.animation_data
    act = None if ad is None else ad.action
    if act is None:
        return b""
    out = [act.name.encode()]
    fcurve_sets = [bag.fcurves for layer in getattr(act, "layers", ()) for strip in layer.strips
                   for bag in getattr(strip, "channelbags", ())]
    if not hasattr(act, "layers"):  # Blender 4.2 / 4.3 legacy actions
        fcurve_sets = [act.fcurves]
    for fcurves in fcurve_sets:
        for fc in fcurves:
            co = np.empty(2 * len(fc.keyframe_points), dtype=np.float64)
            fc.keyframe_points.foreach_get("co", co)
            out += [fc.data_path.encode(), str(fc.array_index).encode(), co.tobytes()]
    return b"|".join(out)


def is_animated(arm):
    return len(_action_keys(arm)) > 0 and b"rotation_quaternion" in _action_keys(arm)


def _fingerprint(arm, frame_start, frame_end):
    """What a bake depends on besides the cloth settings: range, β, the pose or its keys."""
    h = hashlib.sha1(repr((int(frame_start), int(frame_end))).encode())
    props = getattr(arm, "nimble", None)
    if props is not None and getattr(props, "is_hand", False):
        h.update(np.array(props.beta, dtype=np.float64).tobytes())
        h.update(repr(bool(props.use_correctives)).encode())
    keys = _action_keys(arm)
    h.update(keys)
    if not keys:  # a still pose: the bones' current rotations
        for pb in arm.pose.bones:
            h.update(np.array(pb.rotation_quaternion, dtype=np.float64).tobytes())
            h.update(np.array(pb.location, dtype=np.float64).tobytes())
    return h.hexdigest()


def is_baked_for_frame(arm, frame):
    """True when wrinkles are off, or the bake covers ``frame`` and its inputs (β, pose or
    pose keys, range) have not changed since."""
    mod = wrinkle_modifier(arm)
    if mod is None:
        return True
    pc = mod.point_cache
    if not (pc.is_baked and not pc.is_outdated and pc.frame_start <= frame <= pc.frame_end):
        return False
    skin = skin_of(arm)
    return skin.get(BAKE_PROP) == _fingerprint(arm, pc.frame_start, pc.frame_end)


def bake_range_for_frame(arm, frame, settle_frames=SETTLE_FRAMES):
    """The frames to simulate so that ``frame`` shows the folds: an animated hand from the
    scene start (or ``settle_frames`` before ``frame`` if it is at or before the start); a
    hand in a still pose ``settle_frames`` frames of that pose before ``frame``."""
    frame = int(frame)
    scene = bpy.context.scene
    if is_animated(arm) and scene.frame_start < frame:
        return int(scene.frame_start), frame
    return frame - int(settle_frames), frame


def ensure_baked_for_frame(arm, frame, settle_frames=SETTLE_FRAMES):
    """Make sure frame ``frame`` of the hand's wrinkles is simulated, for rendering: nothing
    when wrinkles are off or a current bake covers it; else bake ``bake_range_for_frame``.
    Returns True when it baked. Call it after posing and before rendering each frame (it is
    cheap when nothing changed)."""
    if wrinkle_modifier(arm) is None or is_baked_for_frame(arm, frame):
        return False
    fs, fe = bake_range_for_frame(arm, frame, settle_frames)
    bake_wrinkles(arm, fs, fe)
    return True


def hands_with_wrinkles(scene):
    """Hand armatures in ``scene`` whose wrinkles are on."""
    return [o for o in scene.objects if o.type == "ARMATURE" and is_enabled(o)]


def ensure_scene_baked(scene, frames, settle_frames=SETTLE_FRAMES):
    """For the batch CLI: bake every wrinkled hand in ``scene`` so that all ``frames`` (ints)
    are covered by a current bake. Returns the hands that were baked."""
    frames = sorted({int(f) for f in frames})
    baked = []
    if not frames:
        return baked
    for arm in hands_with_wrinkles(scene):
        if all(is_baked_for_frame(arm, f) for f in frames):
            continue
        fs = min(bake_range_for_frame(arm, frames[0], settle_frames)[0], frames[0])
        bake_wrinkles(arm, fs, frames[-1])
        baked.append(arm)
    return baked


def bake_before_render(scene=None, frames=None):
    """The renderers' hook: before rendering ``frames`` (default: the current frame), bake
    every hand in the scene whose wrinkles are on, if its bake does not cover them. A no-op
    (and cheap) when no hand has wrinkles. Returns the hands that were baked."""
    scene = scene or bpy.context.scene
    frames = [scene.frame_current] if frames is None else list(frames)
    baked = ensure_scene_baked(scene, frames)
    if baked:
        scene.frame_set(scene.frame_current)  # re-evaluate with the fresh cache
    return baked
