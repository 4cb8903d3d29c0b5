"""Export to engines (glTF / FBX), and pose / animation files in and out."""

import shutil

import numpy as np

import bpy
from bpy.props import BoolProperty, EnumProperty, IntProperty, StringProperty

from ..rig import pose_library as lib
from ..rig.export import export_hand
from ..rig.forearm import forearm_of
from ..rig.util import active_hand as _active_hand
from .hand_ops import _HandOperator
from .progress import Progress

_FORMAT_ITEMS = (
    ("GLTF", "glTF 2.0", "glTF binary (.glb) or separate (.gltf)"),
    ("FBX", "FBX", "Autodesk FBX (.fbx)"),
)
_CORRECTIVE_ITEMS = (
    ("KEYS", "Shape Keys, Animated Weights",
     "One shape key per pose corrective, its weight keyed on every frame"),
    ("FRAMES", "Baked per Frame", "One shape key per frame with that frame's correctives"),
    ("NONE", "None", "No pose correctives (linear blend skinning only)"),
)


class NIMBLE_OT_export(_HandOperator, bpy.types.Operator):
    """Export the active hand for game engines (β baked into the mesh, the bones' evaluated
    animation, pose correctives as shape keys)"""

    bl_idname = "nimble.export"
    bl_label = "Export Hand (glTF / FBX)"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(subtype="FILE_PATH", options={"SKIP_SAVE"})
    format: EnumProperty(name="Format", items=_FORMAT_ITEMS, default="GLTF")
    correctives: EnumProperty(name="Correctives", items=_CORRECTIVE_ITEMS, default="KEYS")
    include_muscles: BoolProperty(name="Muscles", default=False)
    include_bones: BoolProperty(name="Bones", default=False)
    include_forearm: BoolProperty(name="Forearm", description="The hand's forearm (if it has "
                                  "one), its own mesh; the skin's stump is left out",
                                  default=True)
    frame_start: IntProperty(name="Start", description="First frame (-1: the scene's)",
                             default=-1)
    frame_end: IntProperty(name="End", description="Last frame (-1: the scene's)", default=-1)

    def invoke(self, context, event):
        if not self.filepath:
            ext = ".glb" if self.format == "GLTF" else ".fbx"
            self.filepath = bpy.path.ensure_ext(bpy.path.abspath("//nimble_hand"), ext)
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        arm = _active_hand(context)
        tissues = ["skin"] + (["muscle"] if self.include_muscles else []) \
            + (["bone"] if self.include_bones else [])
        if self.include_forearm and forearm_of(arm) is not None:
            tissues.append("forearm")
        scene = context.scene
        start = scene.frame_start if self.frame_start < 0 else self.frame_start
        end = scene.frame_end if self.frame_end < 0 else self.frame_end
        if end < start:
            self.report({"ERROR"}, f"Frame range {start}..{end} is empty")
            return {"CANCELLED"}
        try:
            with Progress(context, "NIMBLE export") as progress:
                info = export_hand(arm, bpy.path.abspath(self.filepath), self.format,
                                   tissues, np.arange(start, end + 1), self.correctives,
                                   progress)
        except Exception as exc:  # noqa: BLE001 - report, leave the scene as it was
            self.report({"ERROR"}, f"Export failed: {exc}")
            return {"CANCELLED"}
        self.report({"INFO"}, f"Exported {info['frames']} frames to {info['path']} "
                    f"in {info['seconds']:.1f} s")
        return {"FINISHED"}


classes = (NIMBLE_OT_export,)


class NIMBLE_OT_pose_library(_HandOperator, bpy.types.Operator):
    """Your own pose library (stored in the extension's user folder, shared by all files):
    save, apply, rename or delete a pose"""

    bl_idname = "nimble.pose_library"
    bl_label = "Pose Library"
    bl_options = {"REGISTER", "UNDO"}

    action: EnumProperty(name="Action", items=(
        ("SAVE", "Save", "Save the current pose under the name"),
        ("APPLY", "Apply", "Pose the hand as the saved pose"),
        ("RENAME", "Rename", "Rename the saved pose"),
        ("DELETE", "Delete", "Delete the saved pose"),
    ), default="APPLY")
    name: StringProperty(name="Name")
    new_name: StringProperty(name="New Name")

    def invoke(self, context, event):
        if self.action in {"SAVE", "RENAME"}:
            return context.window_manager.invoke_props_dialog(self)
        return self.execute(context)

    def execute(self, context):
        arm = _active_hand(context)
        try:
            if self.action == "SAVE":
                lib.save_pose(arm, self.name)
            elif self.action == "APPLY":
                lib.apply_user_pose(arm, self.name)
            elif self.action == "RENAME":
                lib.rename_pose(self.name, self.new_name)
            else:
                lib.delete_pose(self.name)
        except (ValueError, OSError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return {"FINISHED"}


class NIMBLE_OT_import_poses(_HandOperator, bpy.types.Operator):
    """Import a pose or an animation (.json / .npz: pose_aa, quaternions or θ, with frames;
    the batch's annotation files too) onto the active hand, or into the pose library"""

    bl_idname = "nimble.import_poses"
    bl_label = "Import Pose / Animation"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(subtype="FILE_PATH", options={"SKIP_SAVE"})
    filter_glob: StringProperty(default="*.json;*.npz", options={"HIDDEN"})
    to_library: BoolProperty(name="Into the Pose Library", default=False)

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        try:
            if self.to_library:
                path = lib.import_to_library(self.filepath)
                self.report({"INFO"}, f"Added {path.stem} to the pose library")
            else:
                n = lib.import_animation(_active_hand(context), self.filepath)
                self.report({"INFO"}, f"Keyed {n} poses")
        except (ValueError, OSError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return {"FINISHED"}


class NIMBLE_OT_export_poses(_HandOperator, bpy.types.Operator):
    """Export the active hand's animation (scene frame range), or a library pose, as .json /
    .npz"""

    bl_idname = "nimble.export_poses"
    bl_label = "Export Pose / Animation"
    bl_options = {"REGISTER"}

    filepath: StringProperty(subtype="FILE_PATH", options={"SKIP_SAVE"})
    library_pose: StringProperty(name="Library Pose",
                                 description="Export this saved pose instead of the animation")

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        try:
            if self.library_pose:
                src = lib.pose_path(self.library_pose)
                if not src.exists():
                    raise ValueError(f"no saved pose named {self.library_pose!r}")
                if not self.filepath.lower().endswith(".json"):
                    raise ValueError("library poses export as .json")
                shutil.copyfile(src, self.filepath)
            else:
                lib.export_animation(_active_hand(context), self.filepath)
        except (ValueError, OSError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return {"FINISHED"}


classes = classes + (NIMBLE_OT_pose_library, NIMBLE_OT_import_poses, NIMBLE_OT_export_poses)
