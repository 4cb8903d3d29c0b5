"""Fingertip IK: a target empty at each fingertip and a pole empty above each finger's middle
joint, with an IK constraint on each digit's distal bone (chain: the three phalanges; for the
thumb distal, proximal and metacarpal). The pose correctives read the bones' evaluated local
rotations (``pose.add_corrective_driver``), so the skin follows the solved chain.

Target and pole empties are children of the armature object, named
``"<hand> IK <digit>"`` and ``"<hand> IK <digit> pole"``."""

import numpy as np

import bpy
from mathutils import Vector

from ..nimble_addon.constants import BONE_NAMES
from ..nimble_addon.fingertip_ik import pole_angle, pole_name, target_name
from . import pose as pose_mod
from . import side as side_mod
from .util import tag_hand

#: digit -> (distal bone, chain length, middle bone the pole sits above); right-hand names
#: (``_bone`` gives the hand's own)
DIGITS = {
    "thumb": ("dis1", 3, "pro1"),
    "index": ("dis2", 3, "int2"),
    "middle": ("dis3", 3, "int3"),
    "ring": ("dis4", 3, "int4"),
    "little": ("dis5", 3, "int5"),
}
CONSTRAINT_NAME = "NIMBLE Fingertip IK"
#: Pole distance from the middle joint, as a multiple of the chain's length.
POLE_DISTANCE = 1.0


def _bone(arm, name):
    return arm.pose.bones[side_mod.bone_names(arm)[BONE_NAMES.index(name)]]


def _empty(name, arm, location_arm, size, shape, collection):
    obj = bpy.data.objects.get(name)
    if obj is None:
        obj = bpy.data.objects.new(name, None)
        collection.objects.link(obj)
    obj.empty_display_type = shape
    obj.empty_display_size = size
    obj.parent = arm
    obj.matrix_parent_inverse.identity()
    obj.location = location_arm
    obj["nimble_ik"] = True
    return obj


def add_fingertip_ik(arm, context=None):
    """Add (or re-place) the targets, poles and IK constraints at the hand's current pose, so
    enabling IK does not move the fingers. Returns {digit: (target, pole)}."""
    context = context or bpy.context
    context.view_layer.update()
    collection = arm.users_collection[0] if arm.users_collection else context.scene.collection
    made = {}
    for digit, (tip_bone, chain, mid_bone) in DIGITS.items():
        pb = _bone(arm, tip_bone)
        base = pb
        for _ in range(chain - 1):
            base = base.parent
        tip = pb.tail.copy()
        mid = _bone(arm, mid_bone)
        chain_len = sum((b.tail - b.head).length for b in (pb, pb.parent, base))
        # the pole lies on the dorsal side of the finger's flexion plane: the middle joint
        # pushed away from the line base -> tip (fingers rest slightly flexed); for a straight
        # chain the bone's z axis (the rig's dorsal side) is used
        line = (tip - base.head).normalized()
        off = mid.head - base.head
        off = off - line * off.dot(line)
        if off.length < 1e-5:
            off = -(mid.matrix.to_3x3() @ Vector((0, 0, 1)))
        dorsal = -off.normalized()
        pole_loc = mid.head + dorsal * chain_len * POLE_DISTANCE
        size = chain_len * 0.15
        target = _empty(target_name(arm, digit), arm, tip, size, "SPHERE", collection)
        pole = _empty(pole_name(arm, digit), arm, pole_loc, size * 0.6, "CONE", collection)
        con = pb.constraints.get(CONSTRAINT_NAME) or pb.constraints.new("IK")
        con.name = CONSTRAINT_NAME
        con.target = target
        con.pole_target = pole
        con.chain_count = chain
        con.use_tail = True
        con.use_stretch = False
        con.iterations = 500
        x_axis = base.matrix.to_3x3() @ Vector((1, 0, 0))
        con.pole_angle = pole_angle(base.head, base.tail, x_axis, tip, pole_loc)
        made[digit] = (target, pole)
    for b in arm.pose.bones:
        b.ik_stretch = 0.0
    tag_hand(arm)
    context.view_layer.update()
    return made


def remove_fingertip_ik(arm, keep_pose=True, context=None):
    """Remove the IK constraints and empties. ``keep_pose``: first copy the solved rotations
    into the bones' own channels (the pose stays where IK put it)."""
    context = context or bpy.context
    if keep_pose:
        depsgraph = context.evaluated_depsgraph_get()
        pose_mod.set_pose_aa(arm, pose_mod.evaluated_pose_aa(arm, depsgraph))
    for digit, (tip_bone, _, _) in DIGITS.items():
        pb = _bone(arm, tip_bone)
        con = pb.constraints.get(CONSTRAINT_NAME)
        if con is not None:
            pb.constraints.remove(con)
        for name in (target_name(arm, digit), pole_name(arm, digit)):
            obj = bpy.data.objects.get(name)
            if obj is not None and obj.get("nimble_ik"):
                bpy.data.objects.remove(obj)
    tag_hand(arm)
    context.view_layer.update()


def has_ik(arm):
    return any(_bone(arm, b).constraints.get(CONSTRAINT_NAME) is not None
               for b, _, _ in DIGITS.values())


def on_ik_changed(arm):
    """``use_fingertip_ik`` update: add or remove the IK set-up."""
    try:
        if arm.nimble.use_fingertip_ik and not has_ik(arm):
            add_fingertip_ik(arm)
        elif not arm.nimble.use_fingertip_ik and has_ik(arm):
            remove_fingertip_ik(arm)
    except Exception as exc:  # noqa: BLE001 - an update callback must not raise
        print(f"NIMBLE: {arm.name}: could not change the fingertip IK: {exc}")


def fingertip_positions(arm, depsgraph=None):
    """{digit: (3,) world-space evaluated tail of the distal bone} (numpy)."""
    depsgraph = depsgraph or bpy.context.evaluated_depsgraph_get()
    ev = arm.evaluated_get(depsgraph)
    mw = ev.matrix_world
    names = dict(zip(BONE_NAMES, side_mod.bone_names(arm)))
    return {d: np.array(mw @ ev.pose.bones[names[b]].tail) for d, (b, _, _) in DIGITS.items()}
