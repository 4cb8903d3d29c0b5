"""Operators for skin wrinkles (thin: the work is in ``rendering.wrinkles``)."""

import time

import bpy

from ..rendering import wrinkle_bake, wrinkles
from ..rig.util import active_hand
from .progress import Progress, frame_progress


class _WrinkleOperator:
    @classmethod
    def poll(cls, context):
        arm = active_hand(context)
        if arm is None:
            cls.poll_message_set("Select a NIMBLE hand (its armature or one of its meshes)")
            return False
        if not any(c.get("nimble_tissue") == "skin" for c in arm.children):
            cls.poll_message_set("This hand has no skin")
            return False
        return True


class NIMBLE_OT_bake_wrinkles(_WrinkleOperator, bpy.types.Operator):
    """Simulate and bake the skin wrinkles of the active hand over the scene's frame range
    (turns wrinkles on if they are off)"""

    bl_idname = "nimble.bake_wrinkles"
    bl_label = "Bake Wrinkles"
    bl_options = {"REGISTER"}

    def execute(self, context):
        arm = active_hand(context)
        scene = context.scene
        t0 = time.perf_counter()
        try:
            if not arm.nimble.use_wrinkles:
                arm.nimble.use_wrinkles = True  # its update sets the cloth up
            if not wrinkles.is_enabled(arm):
                wrinkles.enable_wrinkles(arm)
            with Progress(context, "NIMBLE wrinkles") as progress, \
                    frame_progress(progress, scene.frame_start, scene.frame_end):
                wrinkle_bake.bake_wrinkles(arm, scene.frame_start, scene.frame_end)
        except Exception as exc:  # noqa: BLE001 - report, do not raise into the UI
            self.report({"ERROR"}, f"Could not bake the wrinkles: {exc}")
            return {"CANCELLED"}
        n = scene.frame_end - scene.frame_start + 1
        dt = time.perf_counter() - t0
        self.report({"INFO"}, f"Baked wrinkles of {arm.name}: {n} frames in {dt:.1f} s")
        return {"FINISHED"}


class NIMBLE_OT_free_wrinkles(_WrinkleOperator, bpy.types.Operator):
    """Delete the baked wrinkle simulation of the active hand (it is simulated again when
    played or rendered)"""

    bl_idname = "nimble.free_wrinkles"
    bl_label = "Delete Wrinkle Bake"
    bl_options = {"REGISTER"}

    def execute(self, context):
        wrinkle_bake.free_bake(active_hand(context))
        return {"FINISHED"}


classes = (NIMBLE_OT_bake_wrinkles, NIMBLE_OT_free_wrinkles)
