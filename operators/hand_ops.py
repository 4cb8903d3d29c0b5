"""Operators for building and driving NIMBLE hands (thin: the work is in ``rig``)."""

import os

import bpy
from bpy.props import EnumProperty, FloatProperty, IntProperty, StringProperty

from ..rig.animation import animate_presets, apply_pose, bake_slerp, keyframe_pose, preset_names
from ..rig.hand import add_hand
from ..rig.models import default_model_path
from ..rig.params import on_pose_changed, randomize, reset
from ..rig.util import active_hand
from .progress import Progress

_TISSUE_ITEMS = (
    ("skin", "Skin", "The skin surface"),
    ("muscle", "Muscles", "The seven muscle groups"),
    ("bone", "Bones", "The 20 bones"),
)
_WHAT_ITEMS = (
    ("pose", "Pose", "Pose components θ and the wrist rotation"),
    ("shape", "Shape", "Shape components β"),
    ("appearance", "Appearance", "Appearance components α"),
)


class _HandOperator:
    @classmethod
    def poll(cls, context):
        if active_hand(context) is None:
            cls.poll_message_set("Select a NIMBLE hand (its armature or one of its meshes)")
            return False
        return True


def _menu_add(self, context):
    self.layout.operator(NIMBLE_OT_add_hand.bl_idname, text="NIMBLE Hand",
                         icon="OUTLINER_OB_ARMATURE")


class NIMBLE_OT_add_hand(bpy.types.Operator):
    """Add a NIMBLE hand (bones, muscles and skin) with pose, shape and appearance sliders"""

    bl_idname = "nimble.add_hand"
    bl_label = "Add NIMBLE Hand"
    bl_options = {"REGISTER", "UNDO"}

    model_path: StringProperty(
        name="Model",
        description="Empty: the packaged model (or the default set in the preferences). "
        "Otherwise a packaged .npz file or the folder with the authors' NIMBLE_DICT_9137.pkl",
        default="",
    )
    tissues: EnumProperty(
        name="Tissues", description="Which tissues to build", items=_TISSUE_ITEMS,
        options={"ENUM_FLAG"}, default={"skin", "muscle", "bone"},
    )
    name: StringProperty(name="Name", description="Name of the new hand", default="NIMBLE Hand")
    side: EnumProperty(
        name="Side", description="Right hand, or its mirror image (bones named <bone>.L)",
        items=(("RIGHT", "Right", "A right hand"), ("LEFT", "Left", "A left hand")),
        default="RIGHT",
    )
    forearm_mm: FloatProperty(
        name="Forearm (mm)", description="Forearm grown from the wrist: its reach past the "
        "wrist joint (0 = none)", default=240.0, min=0.0, max=1000.0, soft_max=400.0,
        precision=0, step=100,
    )

    def invoke(self, context, event):
        # From the UI an empty path means the preferences' default model (if one is set);
        # from Python, "" is the packaged model.
        if not self.model_path:
            self.model_path = default_model_path()
        return self.execute(context)

    def execute(self, context):
        try:
            with Progress(context, "NIMBLE add hand") as progress:
                arm = add_hand(context, self.model_path, tuple(self.tissues), self.name,
                               side=self.side, progress=progress, forearm_mm=self.forearm_mm)
        except Exception as exc:  # noqa: BLE001 - report any failure, leave the scene alone
            self.report({"ERROR"}, f"Could not add the NIMBLE hand: {exc}")
            return {"CANCELLED"}
        self.report({"INFO"}, f"Added {arm.name}")
        return {"FINISHED"}

    @classmethod
    def register(cls):
        bpy.types.VIEW3D_MT_add.append(_menu_add)

    @classmethod
    def unregister(cls):
        bpy.types.VIEW3D_MT_add.remove(_menu_add)


class NIMBLE_OT_add_hand_from_files(bpy.types.Operator):
    """Add a hand from the authors' NIMBLE files (the folder with NIMBLE_DICT_9137.pkl) or a
    packaged .npz model"""

    bl_idname = "nimble.add_hand_from_files"
    bl_label = "Add Hand from Model Files"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(subtype="FILE_PATH", options={"SKIP_SAVE"})
    directory: StringProperty(subtype="DIR_PATH", options={"SKIP_SAVE"})
    filter_glob: StringProperty(default="*.pkl;*.npz", options={"HIDDEN"})
    tissues: EnumProperty(
        name="Tissues", items=_TISSUE_ITEMS, options={"ENUM_FLAG"},
        default={"skin", "muscle", "bone"},
    )

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        path = self.filepath if self.filepath and os.path.isfile(self.filepath) else self.directory
        if not path:
            self.report({"ERROR"}, "Choose the folder with NIMBLE_DICT_9137.pkl or a .npz file")
            return {"CANCELLED"}
        try:
            arm = add_hand(context, path, tuple(self.tissues))
        except Exception as exc:  # noqa: BLE001
            self.report({"ERROR"}, f"Could not add the NIMBLE hand from {path}: {exc}")
            return {"CANCELLED"}
        self.report({"INFO"}, f"Added {arm.name}")
        return {"FINISHED"}


class NIMBLE_OT_apply_pose(_HandOperator, bpy.types.Operator):
    """Pose the active hand as a pose from the model's library"""

    bl_idname = "nimble.apply_pose"
    bl_label = "Apply Library Pose"
    bl_options = {"REGISTER", "UNDO"}

    name: StringProperty(name="Pose", description="Name of the library pose (e.g. fist)")

    def execute(self, context):
        try:
            apply_pose(active_hand(context), self.name)
        except Exception as exc:  # noqa: BLE001
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return {"FINISHED"}


class NIMBLE_OT_randomize(_HandOperator, bpy.types.Operator):
    """Draw random parameters from the model's prior"""

    bl_idname = "nimble.randomize"
    bl_label = "Random"
    bl_options = {"REGISTER", "UNDO"}

    what: EnumProperty(name="What", items=_WHAT_ITEMS, default="pose")
    spread: FloatProperty(name="Spread", description="Standard deviations of the prior to use",
                          default=1.0, min=0.0, soft_max=3.0)
    seed: IntProperty(name="Seed", description="Random seed (-1: a new one each time)",
                      default=-1, min=-1)

    def execute(self, context):
        randomize(active_hand(context), (self.what,), self.spread,
                  None if self.seed < 0 else self.seed)
        return {"FINISHED"}


class NIMBLE_OT_reset(_HandOperator, bpy.types.Operator):
    """Reset parameters to the mean hand"""

    bl_idname = "nimble.reset"
    bl_label = "Reset"
    bl_options = {"REGISTER", "UNDO"}

    what: EnumProperty(name="What", items=_WHAT_ITEMS, default="pose")

    def execute(self, context):
        reset(active_hand(context), (self.what,))
        return {"FINISHED"}


class NIMBLE_OT_pose_from_sliders(_HandOperator, bpy.types.Operator):
    """Pose the bones from the pose sliders again (discarding hand-posed bone rotations)"""

    bl_idname = "nimble.pose_from_sliders"
    bl_label = "Pose Bones from Sliders"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        on_pose_changed(active_hand(context))
        return {"FINISHED"}


class NIMBLE_OT_keyframe_pose(_HandOperator, bpy.types.Operator):
    """Insert rotation keys for all bones of the active hand at the current frame (kept on the
    same quaternion hemisphere as the previous keys, so joints never spin the long way)"""

    bl_idname = "nimble.keyframe_pose"
    bl_label = "Keyframe Pose"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        keyframe_pose(active_hand(context), context.scene.frame_current)
        return {"FINISHED"}


class NIMBLE_OT_animate_presets(_HandOperator, bpy.types.Operator):
    """Key a sequence of library poses along the timeline, starting at the current frame"""

    bl_idname = "nimble.animate_presets"
    bl_label = "Animate Library Poses"
    bl_options = {"REGISTER", "UNDO"}

    names: StringProperty(name="Poses",
                          description="Comma-separated library pose names (empty: all of them)",
                          default="")
    frame_step: IntProperty(name="Frames Between Poses", default=20, min=1)
    hold: IntProperty(name="Hold", description="Frames each pose is held", default=0, min=0)

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context):
        arm = active_hand(context)
        names = [n.strip() for n in self.names.split(",") if n.strip()] or preset_names(arm)
        if not names:
            self.report({"ERROR"}, "This hand's model has no pose library")
            return {"CANCELLED"}
        try:
            last = animate_presets(arm, names, context.scene.frame_current, self.frame_step,
                                   self.hold)
        except Exception as exc:  # noqa: BLE001
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, f"Keyed {len(names)} poses up to frame {last:g}")
        return {"FINISHED"}


class NIMBLE_OT_bake_slerp(_HandOperator, bpy.types.Operator):
    """Bake the hand's rotation keys to exact spherical interpolation (a key on every frame)"""

    bl_idname = "nimble.bake_slerp"
    bl_label = "Bake Exact Rotation Interpolation"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        n = bake_slerp(active_hand(context))
        if n == 0:
            self.report({"WARNING"}, "No rotation keys to bake")
            return {"CANCELLED"}
        self.report({"INFO"}, f"Baked {n} bones")
        return {"FINISHED"}


classes = (
    NIMBLE_OT_add_hand,
    NIMBLE_OT_add_hand_from_files,
    NIMBLE_OT_apply_pose,
    NIMBLE_OT_randomize,
    NIMBLE_OT_reset,
    NIMBLE_OT_pose_from_sliders,
    NIMBLE_OT_keyframe_pose,
    NIMBLE_OT_animate_presets,
    NIMBLE_OT_bake_slerp,
)
