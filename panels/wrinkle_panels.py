"""The Wrinkles panel (3D View > N > NIMBLE > Wrinkles)."""

import bpy

from ..rendering import wrinkles
from ..rig.util import active_hand
from .hand_panels import _HandPanel


class VIEW3D_PT_nimble_wrinkles(_HandPanel, bpy.types.Panel):
    bl_label = "Wrinkles"
    bl_idname = "VIEW3D_PT_nimble_wrinkles"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        arm = active_hand(context)
        layout.prop(arm.nimble, "use_wrinkles", text="Skin Wrinkles (Cloth)")
        mod = wrinkles.wrinkle_modifier(arm)
        if mod is None:
            layout.label(text="Off: the skin follows the bones exactly", icon="INFO")
            return
        pc = mod.point_cache
        col = layout.column(align=True)
        col.label(text=f"Frames {pc.frame_start}-{pc.frame_end}: "
                       f"{'baked' if pc.is_baked else 'not baked'}")
        row = layout.row(align=True)
        row.operator("nimble.bake_wrinkles", icon="PHYSICS")
        row.operator("nimble.free_wrinkles", text="", icon="TRASH")
        col = layout.column(align=True)
        col.prop(mod.settings, "quality", text="Steps per Frame")
        col.prop(mod.settings, "compression_stiffness", text="Compression")
        col.prop(mod.settings, "bending_stiffness", text="Bending")
        col.prop(mod.settings, "shrink_min", text="Pre-tension (Shrink)")


classes = (VIEW3D_PT_nimble_wrinkles,)
