"""The Render panel (3D View > N > NIMBLE > Render) and its scene settings
(``scene.nimble_render``)."""

import json
from pathlib import Path

import bpy
from bpy.props import EnumProperty, FloatProperty, PointerProperty

from ..rendering import forearm, material, world
from ..rig.util import active_hand, hand_meshes

_ROOT = Path(__file__).resolve().parents[1]


def _preset_items():
    items = []
    for p in sorted((_ROOT / "render_presets").glob("*.json")):
        try:
            desc = json.loads(p.read_text()).get("description", "")
        except (OSError, ValueError):
            desc = ""
        items.append((p.stem, p.stem.capitalize(), desc))
    order = {"preview": 0, "final": 1, "dataset": 2}
    items.sort(key=lambda it: (order.get(it[0], 9), it[0]))
    return tuple(items) or (("preview", "Preview", ""),)


def _hdri_items():
    try:
        cat = json.loads((_ROOT / "hdri" / "hdri.json").read_text())
    except (OSError, ValueError):
        cat = {}
    return tuple((n, n.capitalize(), cat[n].get("description", "")) for n in sorted(cat)) or (
        ("studio", "Studio", ""),)


# Blender needs the enum strings kept alive: module-level tuples.
PRESET_ITEMS = _preset_items()
HDRI_ITEMS = _hdri_items()
_HDRI_ENUM = []


def _hdri_enum(self, context):
    """The shipped maps, then those of the preferences' HDRI folder."""
    items = list(HDRI_ITEMS)
    try:
        for name in sorted(world.user_maps(world.preference_dirs())):
            items.append((name, name, "from the preferences' HDRI folder"))
    except ValueError:
        pass
    _HDRI_ENUM[:] = items
    return _HDRI_ENUM


def _world_update(self, context):
    if context.scene.world is not None and context.scene.world.get("nimble_hdri"):
        try:
            world.setup_world(context.scene, self.hdri, self.hdri_rotation, self.hdri_strength)
        except ValueError:
            pass


def _view_update(self, context):
    arm = active_hand(context)
    if arm is not None:
        material.set_view_mode(hand_meshes(arm), self.view_mode,
                               xray_strength=self.xray_strength, scene=context.scene)


class NimbleRenderSettings(bpy.types.PropertyGroup):
    preset: EnumProperty(name="Preset", items=PRESET_ITEMS, default=PRESET_ITEMS[0][0])
    hdri: EnumProperty(name="HDRI", items=_hdri_enum, update=_world_update)
    hdri_rotation: FloatProperty(name="Rotation", description="HDRI rotation about z (degrees)",
                                 default=0.0, min=-360.0, max=360.0, update=_world_update)
    hdri_strength: FloatProperty(name="Strength", description="Relative to the map's "
                                 "calibrated exposure", default=1.0, min=0.0, soft_max=10.0,
                                 update=_world_update)
    view_mode: EnumProperty(name="View", items=(
        ("skin", "Skin", "Opaque skin"),
        ("xray", "X-ray", "Translucent skin: muscles and bones show through"),
        ("cutaway", "Cutaway", "Cut the skin by the 'NIMBLE Cut Plane' empty (+z side removed)"),
    ), default="skin", update=_view_update)
    xray_strength: FloatProperty(name="X-ray", default=0.85, min=0.0, max=1.0,
                                 subtype="FACTOR", update=_view_update)
    azimuth: FloatProperty(name="Azimuth", default=-70.0, min=-360.0, max=360.0)
    elevation: FloatProperty(name="Elevation", default=35.0, min=-90.0, max=90.0)
    focal_mm: FloatProperty(name="Focal Length", default=50.0, min=1.0, max=5000.0,
                            unit="CAMERA")
    margin: FloatProperty(name="Margin", default=0.08, min=0.0, max=0.9, subtype="FACTOR")

    @classmethod
    def register(cls):
        bpy.types.Scene.nimble_render = PointerProperty(type=cls)
        material.register_handlers()
        forearm.register_hooks()

    @classmethod
    def unregister(cls):
        forearm.unregister_hooks()
        material.unregister_handlers()
        del bpy.types.Scene.nimble_render


class VIEW3D_PT_nimble_render(bpy.types.Panel):
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "NIMBLE"
    bl_label = "Render"
    bl_idname = "VIEW3D_PT_nimble_render"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        s = context.scene.nimble_render
        layout = self.layout
        layout.operator("nimble.render_setup", icon="SHADING_RENDERED")
        box = layout.box()
        row = box.row(align=True)
        row.prop(s, "preset", text="")
        op = row.operator("nimble.apply_render_preset", text="Apply", icon="PRESET")
        op.preset = s.preset
        box = layout.box()
        box.prop(s, "hdri")
        col = box.column(align=True)
        col.prop(s, "hdri_rotation")
        col.prop(s, "hdri_strength")
        box.operator("nimble.set_hdri", icon="WORLD")
        box = layout.box()
        box.prop(s, "view_mode", expand=True)
        if s.view_mode == "xray":
            box.prop(s, "xray_strength", slider=True)
        box = layout.box()
        col = box.column(align=True)
        col.prop(s, "azimuth")
        col.prop(s, "elevation")
        col.prop(s, "focal_mm")
        col.prop(s, "margin", slider=True)
        row = box.row(align=True)
        row.operator("nimble.frame_hand", icon="CAMERA_DATA").direction = "PANEL"
        row.operator("nimble.frame_hand", text="Random", icon="FILE_REFRESH").direction = "RANDOM"


classes = (NimbleRenderSettings, VIEW3D_PT_nimble_render)
