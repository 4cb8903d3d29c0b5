"""Model cache for the bpy side: ``get_model(path)`` loads a NIMBLE model once per resolved path.

``""`` means the packaged model; when it is not available the add-on preference's default path
is used. Per-model derived data the rig needs (template joint directions, joint regressor in
β, ...) is cached next to the model in ``RigData``.
"""

import os
from pathlib import Path

import bpy

from ..nimble_addon import ModelNotFoundError
from ..nimble_addon.armature import RigData
from ..nimble_addon.loading import PACKAGED_MODEL_PATH, ModelCache

#: The top package of the extension (``bl_ext.<repo>.nimble_hand`` when installed).
ADDON_PACKAGE = __package__.rpartition(".")[0]

#: RigData per resolved model path (``RIG_DATA.clear()`` forgets them).
RIG_DATA = ModelCache(RigData)


def preferences():
    """The add-on's preferences, or None when the add-on is not registered (plain import)."""
    try:
        addon = bpy.context.preferences.addons.get(ADDON_PACKAGE)
    except Exception:  # noqa: BLE001 - no context (e.g. while Blender starts)
        return None
    return None if addon is None else addon.preferences


def default_model_path():
    prefs = preferences()
    return "" if prefs is None else str(getattr(prefs, "default_model_path", "") or "")


def resolve_path(path=""):
    """The key a model is cached under: an absolute path string (the packaged file for "").

    "" resolves to the packaged model when it exists, else to the preference's default path.
    Raises ModelNotFoundError when neither is available.
    """
    path = str(path or "").strip()
    if not path:
        if PACKAGED_MODEL_PATH.is_file():
            return str(PACKAGED_MODEL_PATH)
        fallback = default_model_path().strip()
        if not fallback:
            raise ModelNotFoundError(
                f"the packaged NIMBLE model is not installed ({PACKAGED_MODEL_PATH} is missing) "
                "and no default model path is set in the add-on preferences. Choose the folder "
                "with the authors' NIMBLE_DICT_9137.pkl, or a packaged .npz file."
            )
        path = fallback
    try:
        path = bpy.path.abspath(path)
    except Exception:  # noqa: BLE001
        pass
    return str(Path(os.path.expanduser(path)).resolve())


def stored_path(path=""):
    """What a hand stores as its model_path: "" for the packaged model, else the resolved path."""
    resolved = resolve_path(path)
    return "" if resolved == str(PACKAGED_MODEL_PATH.resolve()) else resolved


def get_model(path=""):
    """The NimbleModel for ``path`` ("" = packaged, else a packaged .npz or the authors' folder),
    loaded once per resolved path (reloaded when the file changes)."""
    return get_rig_data(path).model


def get_rig_data(path=""):
    """RigData (model + derived arrays) for ``path``; cached like ``get_model``."""
    return RIG_DATA.get(resolve_path(path))
