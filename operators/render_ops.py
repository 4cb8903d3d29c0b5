"""Rendering operators (thin: the work is in ``rendering``): set a hand up for Cycles, apply a
render preset, load an HDRI world, frame the camera, switch skin / x-ray / cutaway."""

import numpy as np

import bpy
from bpy.props import EnumProperty, StringProperty

from ..rendering import camera, forearm, material, presets, world
from ..rig.models import get_model
from ..rig.params import evaluated_vertices
from ..rig.util import active_hand, hand_meshes
from .progress import Progress


def _settings(context):
    return context.scene.nimble_render


class _HandOperator:
    @classmethod
    def poll(cls, context):
        if active_hand(context) is None:
            cls.poll_message_set("Select a NIMBLE hand (its armature or one of its meshes)")
            return False
        return True


def _skin_points(arm, context):
    ev = evaluated_vertices(arm, context.evaluated_depsgraph_get())
    pts = [co for _, co in ev.values()]
    if "skin" in ev:
        pts = [ev["skin"][1]]
    return np.concatenate(pts)


class NIMBLE_OT_render_setup(_HandOperator, bpy.types.Operator):
    """Set the hand up for Cycles: PCA skin (with the hand's α), bone and muscle materials,
    the chosen HDRI world and render preset, and a camera framing the hand"""

    bl_idname = "nimble.render_setup"
    bl_label = "Set Up for Rendering"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        arm = active_hand(context)
        s = _settings(context)
        try:
            with Progress(context, "NIMBLE render set-up") as progress:
                progress(0, 4, "materials")
                model = get_model(arm.nimble.model_path)
                meshes = hand_meshes(arm)
                material.setup_hand_materials(meshes, model, alpha=np.array(arm.nimble.alpha),
                                              name=arm.name)
                forearm.refresh_rig_forearm(arm)
                material.set_view_mode(meshes, s.view_mode, xray_strength=s.xray_strength,
                                       scene=context.scene)
                progress(1, 4, "preset")
                presets.apply_preset(context.scene, s.preset)
                progress(2, 4, "world")
                world.setup_world(context.scene, s.hdri, s.hdri_rotation, s.hdri_strength)
                progress(3, 4, "camera")
                camera.frame_hand(context.scene, _skin_points(arm, context), azimuth=s.azimuth,
                                  elevation=s.elevation, focal_mm=s.focal_mm, margin=s.margin)
                progress(4, 4, "done")
        except Exception as exc:  # noqa: BLE001 - report in the UI
            self.report({"ERROR"}, f"render set-up failed: {exc}")
            return {"CANCELLED"}
        return {"FINISHED"}


class NIMBLE_OT_apply_render_preset(bpy.types.Operator):
    """Apply a NIMBLE render preset (samples, denoising, resolution, light paths, colour
    management) to the scene"""

    bl_idname = "nimble.apply_render_preset"
    bl_label = "Apply Render Preset"
    bl_options = {"REGISTER", "UNDO"}

    preset: StringProperty(name="Preset", default="")

    def execute(self, context):
        name = self.preset or _settings(context).preset
        try:
            presets.apply_preset(context.scene, name)
        except ValueError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, f"render preset '{name}' applied")
        return {"FINISHED"}


class NIMBLE_OT_set_hdri(bpy.types.Operator):
    """Light the scene with a NIMBLE HDRI world (rotation and strength from the panel)"""

    bl_idname = "nimble.set_hdri"
    bl_label = "Use HDRI World"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        s = _settings(context)
        try:
            world.setup_world(context.scene, s.hdri, s.hdri_rotation, s.hdri_strength)
        except ValueError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return {"FINISHED"}


class NIMBLE_OT_frame_hand(_HandOperator, bpy.types.Operator):
    """Aim and move the camera so the hand fills the frame, from the panel's direction or a
    random one"""

    bl_idname = "nimble.frame_hand"
    bl_label = "Frame Hand"
    bl_options = {"REGISTER", "UNDO"}

    direction: EnumProperty(name="Direction", items=(
        ("PANEL", "Panel", "Azimuth and elevation from the panel"),
        ("RANDOM", "Random", "A uniformly random direction"),
    ), default="PANEL")

    def execute(self, context):
        s = _settings(context)
        arm = active_hand(context)
        pts = _skin_points(arm, context)
        if self.direction == "RANDOM":
            camera.frame_hand(context.scene, pts, focal_mm=s.focal_mm, margin=s.margin)
        else:
            camera.frame_hand(context.scene, pts, azimuth=s.azimuth, elevation=s.elevation,
                              focal_mm=s.focal_mm, margin=s.margin)
        return {"FINISHED"}


class NIMBLE_OT_set_view_mode(_HandOperator, bpy.types.Operator):
    """Show the skin opaque, as x-ray (muscles and bones through it), or cut away"""

    bl_idname = "nimble.set_view_mode"
    bl_label = "Set View Mode"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        s = _settings(context)
        meshes = hand_meshes(active_hand(context))
        if material.find_skin_material(meshes.get("skin")) is None:
            self.report({"ERROR"}, "set the hand up for rendering first")
            return {"CANCELLED"}
        material.set_view_mode(meshes, s.view_mode, xray_strength=s.xray_strength,
                               scene=context.scene)
        return {"FINISHED"}


classes = (
    NIMBLE_OT_render_setup,
    NIMBLE_OT_apply_render_preset,
    NIMBLE_OT_set_hdri,
    NIMBLE_OT_frame_hand,
    NIMBLE_OT_set_view_mode,
)
