"""The N-panel (``VIEW3D_PT_nimble_*``, category "NIMBLE"), preferences and property groups.
Each submodule lists its classes in ``classes`` (property groups before what uses them)."""

import bpy

from . import hand_panels, preferences, properties
from . import wrinkle_panels
from . import render_panels

_SUBMODULES = (
    properties,
    preferences,
    hand_panels,
    wrinkle_panels,
    render_panels,
)  # e.g. (..., render_panels)

classes = tuple(cls for module in _SUBMODULES for cls in module.classes)

_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register():
    _register_classes()


def unregister():
    _unregister_classes()
