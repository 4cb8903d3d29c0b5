"""Actions on both Blender APIs: slotted (layered) actions from Blender 4.4 on, legacy actions
whose F-curves hang off the action itself on 4.2 and 4.3."""

import bpy
from bpy_extras import anim_utils


def slotted():
    """True when actions have slots (Blender >= 4.4)."""
    return "slots" in bpy.types.Action.bl_rna.properties


def ensure_action(id_block, name):
    """The action animating ``id_block`` (created and assigned if there is none)."""
    ad = id_block.animation_data or id_block.animation_data_create()
    if ad.action is None:
        ad.action = bpy.data.actions.new(name)
    return ad.action


def fcurves_of(id_block):
    """The F-curve collection animating ``id_block`` (its slot's channelbag, or the legacy
    action's ``fcurves``), or None."""
    ad = getattr(id_block, "animation_data", None)
    if ad is None or ad.action is None:
        return None
    if not slotted():
        return ad.action.fcurves
    slot = ad.action_slot
    if slot is None:
        return None
    cb = anim_utils.action_get_channelbag_for_slot(ad.action, slot)
    return None if cb is None else cb.fcurves


def fcurve_new(id_block, action, data_path, index=0, group=None):
    """A new (or the existing) F-curve for ``data_path[index]`` of ``id_block`` in ``action``."""
    if slotted():
        try:
            return action.fcurve_ensure_for_datablock(id_block, data_path, index=index,
                                                      group_name=group or "")
        except TypeError:  # Blender 4.4 / 4.5: no group argument
            return action.fcurve_ensure_for_datablock(id_block, data_path, index=index)
    fc = action.fcurves.find(data_path, index=index)
    if fc is None:
        fc = action.fcurves.new(data_path, index=index, action_group=group or "")
    return fc
