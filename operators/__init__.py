"""Thin operators (``NIMBLE_OT_*`` <-> ``nimble.*``): they gather arguments and call ``rig`` /
``rendering``. Each submodule lists its classes in ``classes``; add new submodules below."""

import bpy

from . import hand_ops
from . import wrinkle_ops
from . import render_ops
from . import io_ops

_SUBMODULES = (
    hand_ops,
    wrinkle_ops,
    render_ops,
    io_ops,
)  # e.g. (hand_ops, render_ops); each has a ``classes`` tuple

classes = tuple(cls for module in _SUBMODULES for cls in module.classes)

register, unregister = bpy.utils.register_classes_factory(classes)
