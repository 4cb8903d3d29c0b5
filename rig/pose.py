"""θ -> pose-bone quaternions, bone quaternions -> model rotations, and the pose-corrective
drivers (see docs/RIG.md).

Frames: the core's bone rotation R_b is a model-frame rotation. With C the model->Blender
rotation and O_b the bone's rest orientation in armature space (``bone.matrix_local``), the
pose-bone quaternion is Q_b = O_b^T (C R_b C^T) O_b, and back R_b = N_b M(Q_b) N_b^T with
N_b = C^T O_b.
"""

import numpy as np

from ..nimble_addon.armature import bone_quats_to_model, model_to_bone_quats
from ..nimble_addon.constants import N_BONES
from ..nimble_addon.pose_controls import apply_controls
from ..nimble_addon.rotations import aa_to_matrix, matrix_to_aa
from . import side as side_mod
from .controls import control_matrix_for
from .models import get_model


def bone_orientations(arm):
    """(20, 3, 3) rest orientations O_b (armature space) of the hand's bones."""
    bones = arm.data.bones
    return np.array([np.array(bones[name].matrix_local)[:3, :3]
                     for name in side_mod.bone_names(arm)])


def current_quats(arm):
    """(20, 4) pose-bone quaternions (as set, not normalized)."""
    pbs = arm.pose.bones
    return np.array([tuple(pbs[name].rotation_quaternion) for name in side_mod.bone_names(arm)])


def current_pose_aa(arm):
    """(20, 3) model axis-angles of the hand's current (original, not evaluated) bone pose."""
    return matrix_to_aa(bone_quats_to_model(bone_orientations(arm), current_quats(arm),
                                            side_mod.axes(arm)))


def evaluated_pose_aa(arm, depsgraph):
    """(20, 3) model axis-angles of the evaluated pose (after animation, drivers and
    constraints): each bone's rotation relative to its parent and rest frame."""
    ev = arm.evaluated_get(depsgraph)
    bones, pbs = ev.data.bones, ev.pose.bones
    local = []
    for name in side_mod.bone_names(arm):
        b, pb = bones[name], pbs[name]
        mp = np.array(pb.matrix)
        if pb.parent is not None:
            rest_rel = np.linalg.inv(np.array(b.parent.matrix_local)) @ np.array(b.matrix_local)
            m = np.linalg.inv(rest_rel) @ np.linalg.inv(np.array(pb.parent.matrix)) @ mp
        else:
            m = np.linalg.inv(np.array(b.matrix_local)) @ mp
        r = m[:3, :3]
        u, _, vt = np.linalg.svd(r)  # strip float noise (and any scale)
        local.append(u @ vt)
    n = np.einsum("ji,bjk->bik", side_mod.axes(arm), bone_orientations(arm))
    rot = np.einsum("bij,bjk,blk->bil", n, np.array(local), n)
    return matrix_to_aa(rot)


def set_bone_quats(arm, quats, keep_hemisphere=True):
    """Write (20, 4) quaternions to the pose bones (rotation mode QUATERNION). With
    keep_hemisphere each is negated if that brings it closer to the bone's current value."""
    pbs = arm.pose.bones
    for name, q in zip(side_mod.bone_names(arm), quats):
        pb = pbs[name]
        if pb.rotation_mode != "QUATERNION":
            pb.rotation_mode = "QUATERNION"
        if keep_hemisphere and np.dot(tuple(pb.rotation_quaternion), q) < 0:
            q = -q
        pb.rotation_quaternion = tuple(q)


def set_pose_aa(arm, pose_aa):
    """Pose the bones from model axis-angles (20, 3) (row 0 is the root)."""
    rot = aa_to_matrix(np.asarray(pose_aa, dtype=np.float64).reshape(N_BONES, 3))
    set_bone_quats(arm, model_to_bone_quats(bone_orientations(arm), rot, side_mod.axes(arm)))


def theta_pose_aa(arm):
    """(20, 3) pose axis-angles for the hand's θ, root rotation and semantic pose controls."""
    props = arm.nimble
    model = get_model(props.model_path)
    aa = model.theta_to_pose_aa(np.array(props.theta), np.array(props.root_rotation))[0]
    values = np.array(getattr(props, "pose_controls", ()))
    if values.size and np.any(values != 0):
        aa = apply_controls(aa, values, control_matrix_for(arm))
    return aa


def apply_theta(arm):
    """Pose the bones from ``arm.nimble.theta`` and ``root_rotation``."""
    set_pose_aa(arm, theta_pose_aa(arm))


# --------------------------------------------------------------------------- correctives
def key_value_path(key, key_block):
    """Driver path of a shape key's value by *index*: the depsgraph resolves a driver's path on
    every evaluation, and by name that is a string search through all key blocks (with ~500
    drivers it cost more than the shape keys themselves). Index paths are O(1)-ish; they stay
    valid as long as keys are not reordered or removed (docs/RIG.md)."""
    return f"key_blocks[{list(key.key_blocks).index(key_block)}].value"


def add_corrective_driver(key_block, arm, bone_name, expression, index=None):
    key = key_block.id_data
    path = key_value_path(key, key_block) if index is None else f"key_blocks[{index}].value"
    fc = key.driver_add(path)
    while len(fc.modifiers):
        fc.modifiers.remove(fc.modifiers[0])
    drv = fc.driver
    drv.type = "SCRIPTED"
    for comp in "WXYZ":
        var = drv.variables.new()
        var.name = comp.lower()
        var.type = "TRANSFORMS"
        t = var.targets[0]
        t.id = arm
        t.bone_target = bone_name
        t.transform_type = f"ROT_{comp}"
        t.rotation_mode = "QUATERNION"
        # LOCAL_SPACE: the bone's evaluated rotation relative to its parent and rest frame,
        # after keys, drivers, constraints and IK (tests/test_rig_ik_controls.py poses the
        # fingers by IK); TRANSFORM_SPACE would read the channel before constraints.
        t.transform_space = "LOCAL_SPACE"
    drv.expression = expression
    return fc
