"""β: shape keys per PCA component (driven by ``nimble.beta[i]``) and the rest joints that
follow β (bone heads moved in edit mode; rest orientations stay fixed)."""

import numpy as np

from ..nimble_addon.constants import BONE_NAMES, N_SHAPE_PCA
from ..nimble_addon.handedness import mirror_blender
from . import side as side_mod
from .models import get_model, get_rig_data
from .util import armature_edit_mode

SLIDER_LIMIT = 10.0  # Blender's hard limit for shape-key slider_min / slider_max


def add_beta_driver(key_block, arm, i, index=None):
    key = key_block.id_data
    path = f"key_blocks[{index}].value" if index is not None else \
        f"key_blocks[{list(key.key_blocks).index(key_block)}].value"
    fc = key.driver_add(path)
    while len(fc.modifiers):
        fc.modifiers.remove(fc.modifiers[0])
    drv = fc.driver
    drv.type = "AVERAGE"
    var = drv.variables.new()
    var.name = "beta"
    var.type = "SINGLE_PROP"
    t = var.targets[0]
    t.id_type = "OBJECT"
    t.id = arm
    t.data_path = f"nimble.beta[{i}]"
    return fc


def set_bones_rest(edit_bones, heads, tails, rolls=None, names=BONE_NAMES):
    for i, name in enumerate(names):
        eb = edit_bones[name]
        eb.head = tuple(heads[i])
        eb.tail = tuple(tails[i])
        eb.roll = 0.0 if rolls is None else rolls[i]


def semantic_names(arm):
    """Names of the hand model's measurements (as many as the property holds), () if none."""
    try:
        names = get_model(arm.nimble.model_path).semantic_names()
    except Exception:  # noqa: BLE001 - a panel or callback: the model file may have moved
        return ()
    return names[: len(arm.nimble.semantic)]


def sync_semantic_from_beta(arm):
    """Set the measurement sliders to the measurements of the hand's β (no update runs)."""
    names = semantic_names(arm)
    if not names:
        return
    model = get_model(arm.nimble.model_path)
    values = model.semantic_from_beta(np.array(arm.nimble.beta), n=len(names))
    props = arm.nimble
    was = props.suppress_updates
    props.suppress_updates = True
    try:
        sem = list(props.semantic)
        sem[: len(names)] = values.tolist()
        props.semantic = sem
    finally:
        props.suppress_updates = was


def update_rest_joints(arm, context=None):
    """Move the rest bones to the joints of the hand's current β (heads at the joints, fixed
    directions and rolls, so pose-bone quaternions keep their meaning). Pose and keys are
    untouched. Returns True when the bones were moved."""
    data = get_rig_data(arm.nimble.model_path)
    side = side_mod.side_of(arm)
    heads, tails = (mirror_blender(x, side)
                    for x in data.bone_head_tail(np.array(arm.nimble.beta[:N_SHAPE_PCA])))
    current = np.array([tuple(arm.data.bones[n].head_local) for n in side_mod.bone_names(arm)])
    if np.abs(current - heads).max() < 1e-9 and not arm.data.is_editmode:
        return False
    with armature_edit_mode(arm, context) as edit_bones:
        set_bones_rest(edit_bones, heads, tails, names=side_mod.bone_names(arm))
    return True
