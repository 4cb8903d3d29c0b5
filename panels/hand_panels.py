"""The NIMBLE sidebar tab (3D View > N > NIMBLE): Model, Pose, Shape, Appearance, Animation."""

import bpy

from ..nimble_addon.appearance_semantic import CONTROLS as APPEARANCE_CONTROLS
from ..nimble_addon.pose_controls import CONTROLS as POSE_CONTROLS
from ..rig.animation import preset_names
from ..rig.appearance_controls import regressor_for
from ..rig.labels import component_labels
from ..rig.models import get_model
from ..rig.pose_library import user_pose_names
from ..rig.shape import semantic_names
from ..rig.util import active_hand


class _NimblePanel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "NIMBLE"


class _HandPanel(_NimblePanel):
    @classmethod
    def poll(cls, context):
        return active_hand(context) is not None


def _model_error(path):
    try:
        get_model(path)
    except Exception as exc:  # noqa: BLE001
        return str(exc)
    return ""


def _vector_sliders(layout, props, name, labels, count=None):
    col = layout.column(align=True)
    n = len(getattr(props, name)) if count is None else count
    for i in range(n):
        col.prop(props, name, index=i, text=labels(i), slider=True)


def _user_poses(layout):
    box = layout.box()
    row = box.row()
    row.label(text="My Poses")
    row.operator("nimble.pose_library", text="Save", icon="ADD").action = "SAVE"
    for n in user_pose_names():
        row = box.row(align=True)
        op = row.operator("nimble.pose_library", text=n)
        op.action, op.name = "APPLY", n
        op = row.operator("nimble.pose_library", text="", icon="GREASEPENCIL")
        op.action, op.name = "RENAME", n
        op = row.operator("nimble.pose_library", text="", icon="X")
        op.action, op.name = "DELETE", n
    row = box.row(align=True)
    row.operator("nimble.import_poses", text="Import", icon="IMPORT")
    row.operator("nimble.export_poses", text="Export", icon="EXPORT")


def _pose_controls(layout, props):
    col = layout.column(align=True)
    for i, (_, label, _) in enumerate(POSE_CONTROLS):
        col.prop(props, "pose_controls", index=i, text=label, slider=True)


def _component_label(arm, what):
    """i -> the slider label of component i of θ / β / α (its measured effect, if known)."""
    labels = component_labels(arm, what)
    return lambda i: labels[i] if i < len(labels) else f"Component {i + 1}"


class VIEW3D_PT_nimble_model(_NimblePanel, bpy.types.Panel):
    bl_label = "Model"
    bl_idname = "VIEW3D_PT_nimble_model"

    def draw(self, context):
        layout = self.layout
        col = layout.column(align=True)
        col.operator("nimble.add_hand", text="Add Hand", icon="OUTLINER_OB_ARMATURE")
        col.operator("nimble.add_hand_from_files", text="Add Hand from Authors' Files…",
                     icon="FILE_FOLDER")
        arm = active_hand(context)
        if arm is None:
            layout.label(text="Select a hand to edit it", icon="INFO")
            return
        props = arm.nimble
        box = layout.box()
        box.label(text=arm.name, icon="ARMATURE_DATA")
        box.label(text=f"Model: {props.model_path or 'packaged'}")
        error = _model_error(props.model_path)
        if error:
            col = box.column()
            col.alert = True
            col.label(text="Model not found: sliders are inactive", icon="ERROR")
            col.prop(props, "model_path", text="Path")
        box.prop(props, "use_correctives")
        row = box.row(align=True)
        row.prop(props, "use_collision")
        sub = row.row()
        sub.enabled = props.use_collision
        sub.prop(props, "collision_in_viewport", text="In Viewport")
        box.prop(props, "use_wrinkles")
        box.prop(props, "forearm_mm")


class VIEW3D_PT_nimble_pose(_HandPanel, bpy.types.Panel):
    bl_label = "Pose"
    bl_idname = "VIEW3D_PT_nimble_pose"

    def draw(self, context):
        layout = self.layout
        arm = active_hand(context)
        props = arm.nimble
        layout.prop(props, "root_rotation", text="Wrist Rotation")
        names = preset_names(arm)
        if names:
            layout.label(text="Pose Library")
            grid = layout.grid_flow(columns=2, align=True)
            for n in names:
                grid.operator("nimble.apply_pose", text=n.replace("_", " ").title()).name = n
        _user_poses(layout)
        row = layout.row(align=True)
        row.operator("nimble.randomize", text="Random Pose", icon="MOD_NOISE").what = "pose"
        row.operator("nimble.reset", text="Reset", icon="LOOP_BACK").what = "pose"
        layout.operator("nimble.pose_from_sliders", icon="POSE_HLT")
        _pose_controls(layout, props)
        layout.prop(props, "use_fingertip_ik")
        layout.prop(props, "show_pose_components",
                    icon="DISCLOSURE_TRI_DOWN" if props.show_pose_components
                    else "DISCLOSURE_TRI_RIGHT")
        if props.show_pose_components:
            _vector_sliders(layout, props, "theta", _component_label(arm, "theta"))


class VIEW3D_PT_nimble_shape(_HandPanel, bpy.types.Panel):
    bl_label = "Shape"
    bl_idname = "VIEW3D_PT_nimble_shape"

    def draw(self, context):
        layout = self.layout
        props = active_hand(context).nimble
        names = semantic_names(active_hand(context))
        if names:
            col = layout.column(align=True)
            for i, n in enumerate(names):
                label = n[:-3] if n.endswith("_mm") else n
                col.prop(props, "semantic", index=i,
                         text=f"{label.replace('_', ' ').capitalize()} (mm)")
        row = layout.row(align=True)
        row.operator("nimble.randomize", text="Random Shape", icon="MOD_NOISE").what = "shape"
        row.operator("nimble.reset", text="Reset", icon="LOOP_BACK").what = "shape"
        layout.label(text="Shape Components")
        _vector_sliders(layout, props, "beta", _component_label(active_hand(context), "beta"))


class VIEW3D_PT_nimble_appearance(_HandPanel, bpy.types.Panel):
    bl_label = "Appearance"
    bl_idname = "VIEW3D_PT_nimble_appearance"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        props = active_hand(context).nimble
        row = layout.row(align=True)
        row.operator("nimble.randomize", text="Random Appearance",
                     icon="MOD_NOISE").what = "appearance"
        row.operator("nimble.reset", text="Reset", icon="LOOP_BACK").what = "appearance"
        if regressor_for(active_hand(context)) is not None:
            col = layout.column(align=True)
            for i, (_, label, _) in enumerate(APPEARANCE_CONTROLS):
                col.prop(props, "appearance_controls", index=i, text=label)
            layout.label(text="Components")
        _vector_sliders(layout, props, "alpha", _component_label(active_hand(context), "alpha"))


class VIEW3D_PT_nimble_animation(_HandPanel, bpy.types.Panel):
    bl_label = "Animation"
    bl_idname = "VIEW3D_PT_nimble_animation"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        layout.operator("nimble.keyframe_pose", icon="KEY_HLT")
        layout.operator("nimble.animate_presets", icon="SEQUENCE")
        layout.operator("nimble.bake_slerp", icon="IPO_SINE")
        layout.operator("nimble.export", icon="EXPORT")


classes = (
    VIEW3D_PT_nimble_model,
    VIEW3D_PT_nimble_pose,
    VIEW3D_PT_nimble_shape,
    VIEW3D_PT_nimble_appearance,
    VIEW3D_PT_nimble_animation,
)
