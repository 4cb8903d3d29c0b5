"""Right and left hands on the bpy side.

A left hand is the mirror image of the right hand across the model's sagittal plane
(``nimble_addon/handedness.py``: model z -> -z), which is Blender y -> -y under
MODEL_TO_BLENDER. The rig builds it with the mirrored model -> Blender map
``axes(arm) = MIRROR_BLENDER @ C`` (still applied as points @ axes.T), so every place that
maps model points, displacements or rotations uses the side's map and θ keeps its anatomical
meaning: pose-bone quaternions are Q_b = O_b^T (A R_b A^T) O_b with A = axes(arm), a proper
rotation on both sides. A left hand's bones and vertex groups take the NIMBLE names with
Blender's ``.L`` suffix; a right hand's keep the plain names.
"""

import bpy

from ..nimble_addon.handedness import axes_for, check_side, names_for

SIDE_KEY = "nimble_side"


def side_of(arm):
    """'right' or 'left' for a hand armature (hands built before sides existed are right)."""
    return "left" if isinstance(arm, bpy.types.ID) and arm.get(SIDE_KEY) == "left" else "right"


def set_side(arm, side):
    """Record the side (an ID property of the armature object)."""
    if not isinstance(arm, bpy.types.ID):
        raise TypeError(f"set_side: expected a Blender object, got {type(arm).__name__}")
    arm[SIDE_KEY] = check_side(side)


def axes(arm):
    return axes_for(side_of(arm))


def bone_names(arm):
    return names_for(side_of(arm))
