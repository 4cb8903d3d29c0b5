"""The add-on's preferences: the default model path and a folder of the user's own HDRIs."""

import bpy
from bpy.props import StringProperty

from ..nimble_addon.loading import PACKAGED_MODEL_PATH

ADDON_PACKAGE = __package__.rpartition(".")[0]


class NIMBLE_AP_preferences(bpy.types.AddonPreferences):
    bl_idname = ADDON_PACKAGE

    default_model_path: StringProperty(
        name="Default Model",
        description="Model used when none is given: a packaged .npz file or the folder with the "
        "authors' NIMBLE_DICT_9137.pkl. Leave empty to use the model shipped with the add-on",
        subtype="FILE_PATH",
        default="",
    )

    hdri_folder: StringProperty(
        name="HDRI Folder",
        description="A folder of your own .exr/.hdr environment maps, added to the shipped ones "
        "(renders and dataset jobs pick among all; the folder is only read)",
        subtype="DIR_PATH",
        default="",
    )

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "default_model_path")
        layout.prop(self, "hdri_folder")
        if PACKAGED_MODEL_PATH.is_file():
            layout.label(text="Packaged model installed", icon="CHECKMARK")
        else:
            layout.label(text="The packaged model is not installed: set a default model",
                         icon="ERROR")


classes = (NIMBLE_AP_preferences,)
