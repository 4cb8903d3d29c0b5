"""Small bpy helpers shared by the rig modules."""

from contextlib import contextmanager

import bpy


def is_hand(obj):
    return obj is not None and obj.type == "ARMATURE" and bool(getattr(obj, "nimble", None)) \
        and obj.nimble.is_hand


def hand_of(obj):
    """The hand armature for an object: itself, or the armature a tissue mesh belongs to."""
    while obj is not None:
        if is_hand(obj):
            return obj
        obj = obj.parent
    return None


def active_hand(context):
    """The hand of the active object (see ``hand_of``), or None."""
    return hand_of(context.active_object)


def hand_meshes(arm):
    """{tissue: mesh object} of a hand armature's model tissues (its children with a
    ``nimble_tissue`` of bone, muscle or skin; the forearm, skin grown past the model's
    wrist, is ``rig.forearm.forearm_of``)."""
    return {c["nimble_tissue"]: c for c in arm.children
            if c.get("nimble_tissue") in ("bone", "muscle", "skin")}


def find_hands(scene):
    """All NIMBLE hand armatures in ``scene``."""
    return [o for o in scene.objects if is_hand(o)]


def tag_hand(arm, meshes=False):
    """Tag the armature so the drivers that read it (shape keys) re-run after a property
    write. Not 'TIME': that would re-evaluate the armature's action and override a pose just
    set (keys take over again on the next frame change, as everywhere in Blender). With
    ``meshes`` the tissue meshes and their shape keys are tagged too; that re-copies every
    shape key for evaluation (~10 ms on the full model), so it is only for structural edits."""
    arm.update_tag(refresh={"OBJECT"})
    if not meshes:
        return
    for child in arm.children:
        if "nimble_tissue" in child:
            child.update_tag(refresh={"OBJECT", "DATA"})
            key = getattr(child.data, "shape_keys", None)
            if key is not None:
                key.update_tag()


def _mode_set(mode):
    """``bpy.ops.object.mode_set`` without the Python wrapper's two view-layer updates per
    call (each re-evaluates the whole scene; a β change would pay four of them)."""
    try:
        from _bpy import ops as _ops  # deferred: Blender's private module; bpy.ops if absent

        return _ops.call("object.mode_set", {"mode": mode})
    except (ImportError, AttributeError):
        return bpy.ops.object.mode_set(mode=mode)


@contextmanager
def armature_edit_mode(arm, context=None):
    """Edit mode on ``arm`` for the duration of the block (headless-safe); yields edit_bones.

    Makes ``arm`` the active object for the switch, then restores the previous mode and the
    previous active object. If the armature is already in edit mode its edit bones are used
    as they are.
    """
    if arm.data.is_editmode:
        yield arm.data.edit_bones
        return
    context = context or bpy.context
    view_layer = context.view_layer
    if view_layer.objects.get(arm.name) is None:
        raise RuntimeError(f"{arm.name!r} is not in the current view layer; cannot edit its bones")
    prev_active = view_layer.objects.active
    prev_mode = arm.mode
    other_mode = prev_active.mode if prev_active is not None and prev_active != arm else "OBJECT"
    if other_mode != "OBJECT":
        # Leave the other object's mode first (mode switches act on the active object).
        _mode_set("OBJECT")
    hidden = arm.hide_get(view_layer=view_layer), arm.hide_viewport
    arm.hide_viewport = False
    arm.hide_set(False, view_layer=view_layer)
    view_layer.objects.active = arm
    try:
        _mode_set("EDIT")
        yield arm.data.edit_bones
    finally:
        if arm.data.is_editmode:
            _mode_set("OBJECT" if prev_mode == "EDIT" else prev_mode)
        arm.hide_set(hidden[0], view_layer=view_layer)
        arm.hide_viewport = hidden[1]
        view_layer.objects.active = prev_active
        if other_mode != "OBJECT" and prev_active is not None:
            try:
                _mode_set(other_mode)
            except RuntimeError:
                pass
