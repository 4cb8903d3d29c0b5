"""Plain viewport materials for the tissues (one per bone part, one per muscle group, one skin
material per hand). The rendering module replaces / extends the skin material (α hookup)."""

import colorsys
import zlib

import bpy

from .nodes import node_tree

SKIN_COLOR = (0.80, 0.57, 0.47, 1.0)


def _principled(mat, color, roughness=0.5):
    mat.diffuse_color = color
    bsdf = node_tree(mat).nodes.get("Principled BSDF")
    if bsdf is not None:
        bsdf.inputs["Base Color"].default_value = color
        bsdf.inputs["Roughness"].default_value = roughness
    return mat


def _shared(name, color, roughness, created=None):
    mat = bpy.data.materials.get(name)
    if mat is None:
        mat = _principled(bpy.data.materials.new(name), color, roughness)
        if created is not None:
            created.add(mat)
    return mat


def bone_material(bone_name, created=None):
    return _shared(f"NIMBLE bone {bone_name}", (0.89, 0.85, 0.75, 1.0), 0.6, created)


def muscle_material(group_name, created=None):
    h = (zlib.crc32(group_name.encode()) % 1000) / 1000.0 * 0.06
    r, g, b = colorsys.hsv_to_rgb(h, 0.65, 0.55)
    return _shared(f"NIMBLE muscle {group_name}", (r, g, b, 1.0), 0.45, created)


def new_skin_material(hand_name):
    mat = _principled(bpy.data.materials.new(f"{hand_name} skin"), SKIN_COLOR, 0.45)
    mat["nimble_skin"] = True
    return mat
