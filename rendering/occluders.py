"""Occluders: primitives with PBR materials placed between the camera and the hand (partly
hiding it) or under it, from the sample's ``occluders`` list (``dataset.draw_occluder``).
They carry object pass index ``OCCLUDER_INDEX`` (the tissue-index pass) and count in the
keypoint visibility (``blocked``).
"""

import math

import numpy as np

import bpy
from mathutils import Vector
from mathutils.bvhtree import BVHTree

from ..nimble_addon.pass_index import OCCLUDER_INDEX
from ..rig.nodes import node_tree

COLLECTION = "NIMBLE Occluders"
_MAKERS = {
    "cube": lambda: bpy.ops.mesh.primitive_cube_add(size=1.0),
    "sphere": lambda: bpy.ops.mesh.primitive_uv_sphere_add(radius=0.5, segments=24,
                                                           ring_count=12),
    "cylinder": lambda: bpy.ops.mesh.primitive_cylinder_add(radius=0.25, depth=1.0,
                                                            vertices=24),
    "torus": lambda: bpy.ops.mesh.primitive_torus_add(major_radius=0.35, minor_radius=0.12),
    "cone": lambda: bpy.ops.mesh.primitive_cone_add(radius1=0.4, depth=1.0, vertices=24),
}


def clear(scene):
    coll = bpy.data.collections.get(COLLECTION)
    if coll is None:
        return
    for obj in list(coll.objects):
        me = obj.data
        bpy.data.objects.remove(obj)
        if me is not None and me.users == 0:
            bpy.data.meshes.remove(me)


def _collection(scene):
    coll = bpy.data.collections.get(COLLECTION)
    if coll is None:
        coll = bpy.data.collections.new(COLLECTION)
    if coll.name not in scene.collection.children:
        scene.collection.children.link(coll)
    return coll


def _material(i, spec):
    name = f"NIMBLE Occluder {i}"
    mat = bpy.data.materials.get(name) or bpy.data.materials.new(name)
    nt = node_tree(mat)
    bsdf = nt.nodes.get("Principled BSDF")
    if nt.nodes.get("NIMBLE Noise") is None:
        noise = nt.nodes.new("ShaderNodeTexNoise")
        noise.name = "NIMBLE Noise"
        mix = nt.nodes.new("ShaderNodeMix")
        mix.name = "NIMBLE Tint"
        mix.data_type = "RGBA"
        mix.blend_type = "MULTIPLY"
        bump = nt.nodes.new("ShaderNodeBump")
        bump.name = "NIMBLE Bump"
        nt.links.new(noise.outputs["Color"], mix.inputs["B"])
        nt.links.new(mix.outputs["Result"], bsdf.inputs["Base Color"])
        nt.links.new(noise.outputs["Fac"], bump.inputs["Height"])
        nt.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
    nt.nodes["NIMBLE Noise"].inputs["Scale"].default_value = spec["noise_scale"]
    mix = nt.nodes["NIMBLE Tint"]
    mix.inputs["Factor"].default_value = spec["noise_strength"]
    mix.inputs["A"].default_value = (*spec["base_color"], 1.0)
    nt.nodes["NIMBLE Bump"].inputs["Strength"].default_value = 0.3 * spec["noise_strength"]
    bsdf.inputs["Roughness"].default_value = spec["roughness"]
    bsdf.inputs["Metallic"].default_value = spec["metallic"]
    return mat


def place(scene, occluders, keypoints, camera_origin, hand_points):
    """Build the occluders of a sample. keypoints (21, 3), hand_points (N, 3) world metres;
    camera_origin (3,). Returns the objects."""
    clear(scene)
    if not occluders:
        return []
    coll = _collection(scene)
    lo, hi = hand_points.min(axis=0), hand_points.max(axis=0)
    size = float(np.linalg.norm(hi - lo))
    centre = 0.5 * (lo + hi)
    cam = np.asarray(camera_origin, dtype=np.float64)
    view = centre - cam
    view /= np.linalg.norm(view)
    side = np.cross(view, [0.0, 0.0, 1.0])
    if np.linalg.norm(side) < 1e-6:
        side = np.cross(view, [0.0, 1.0, 0.0])
    side /= np.linalg.norm(side)
    up = np.cross(side, view)
    objs = []
    for i, o in enumerate(occluders):
        _MAKERS[o["shape"]]()
        obj = bpy.context.active_object
        for c in list(obj.users_collection):
            c.objects.unlink(obj)
        coll.objects.link(obj)
        obj.name = f"NIMBLE Occluder {i}"
        s = o["size"] * size
        if o["where"] == "front":
            kp = np.asarray(keypoints[o["target"]], dtype=np.float64)
            # On the camera ray to the keypoint, shifted sideways by part of its own size.
            p = kp + (cam - kp) * o["place"]
            p = p + (o["offset"][0] * side + o["offset"][1] * up) * s
        else:  # under the hand: below its lowest point, seen past it
            p = centre.copy()
            p[2] = lo[2] - 0.5 * s
            p[:2] += np.asarray(o["offset"]) * size * 0.5
            s *= 2.0
        obj.location = p.tolist()
        obj.scale = (s, s, s)
        obj.rotation_euler = [math.radians(a) for a in o["rotation"]]
        obj.pass_index = OCCLUDER_INDEX
        obj.data.materials.clear()
        obj.data.materials.append(_material(i, o["material"]))
        for poly in obj.data.polygons:
            poly.use_smooth = o["shape"] != "cube"
        objs.append(obj)
    bpy.context.view_layer.update()
    return objs


def blocked(objs, camera_origin, points):
    """(K,) bool: the camera ray to each point hits an occluder before the point."""
    out = np.zeros(len(points), dtype=bool)
    if not objs:
        return out
    deps = bpy.context.evaluated_depsgraph_get()
    trees = [BVHTree.FromObject(o, deps) for o in objs]
    mats = [o.matrix_world.copy() for o in objs]
    origin = Vector(tuple(float(x) for x in camera_origin))
    for k, p in enumerate(np.asarray(points, dtype=np.float64)):
        target = Vector(tuple(p))
        for tree, m in zip(trees, mats):
            inv = m.inverted()
            o_l, t_l = inv @ origin, inv @ target
            d = t_l - o_l
            hit = tree.ray_cast(o_l, d.normalized(), d.length)
            if hit[0] is not None:
                out[k] = True
                break
    return out
