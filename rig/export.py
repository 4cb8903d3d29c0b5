"""Export a hand to game engines (glTF 2.0 / FBX) through Blender's own exporters.

Drivers do not survive export, so the exported copy is plain data: an armature with the
hand's rest bones (β already moves them) and one action holding the bones' *evaluated*
rotations on every frame (keys, drivers, constraints and IK included); the chosen tissues with
the current β baked into the mesh; and the pose correctives either

- ``"KEYS"``: shape keys per corrective feature (the rig's ``pose_*`` keys) whose weights are
  keyed on every frame from the feature's value p_k = (R_b - I)[a, c] of the evaluated
  rotations (exact: the correctives are linear in the features); each signed feature is split
  into a ``_pos`` and a ``_neg`` key so every weight lies in [0, 1]
  (``nimble_addon.armature.split_feature_weights``), or
- ``"FRAMES"``: one shape key per frame holding that frame's whole corrective displacement,
  weight 1 on its frame and 0 elsewhere (constant interpolation).

The copies live in a temporary collection of the scene, exported as the selection and removed
afterwards; the hand, the selection and the active object are restored.
"""

import time

import numpy as np

import bmesh
import bpy

from ..nimble_addon.armature import (
    FEATURE_BOUND,
    corrective_features,
    corrective_index,
    split_feature_weights,
)
from ..nimble_addon.constants import N_BONES
from ..nimble_addon.rotations import aa_to_matrix, quat_continuity
from . import pose as pose_mod
from . import forearm as forearm_mod
from . import side as side_mod
from .actions import ensure_action, fcurve_new
from .forearm import forearm_of
from .models import get_model
from .util import hand_meshes

FORMATS = ("GLTF", "FBX")
CORRECTIVE_MODES = ("KEYS", "FRAMES", "NONE")


def _key_offsets(obj):
    """(basis (n, 3), {name: (n, 3) offset}) of a rig mesh's shape keys."""
    key = obj.data.shape_keys
    n = len(obj.data.vertices)

    def co(kb):
        a = np.empty(3 * n, dtype=np.float32)
        kb.data.foreach_get("co", a)
        return a.reshape(n, 3).astype(np.float64)

    basis = co(key.key_blocks[0])
    return basis, {kb.name: co(kb) - basis for kb in key.key_blocks[1:]}


def sample_animation(arm, frames, progress=None):
    """Evaluated model axis-angles (F, 20, 3) and bone quaternions (F, 20, 4) (hemisphere-
    continuous per bone) on ``frames``. Restores the current frame."""
    scene = bpy.context.scene
    current = scene.frame_current, scene.frame_subframe
    orient = pose_mod.bone_orientations(arm)
    axes = side_mod.axes(arm)
    aas, quats = [], []
    try:
        for i, f in enumerate(frames):
            scene.frame_set(int(np.floor(f)), subframe=float(f - np.floor(f)))
            dg = bpy.context.evaluated_depsgraph_get()
            aa = pose_mod.evaluated_pose_aa(arm, dg)
            aas.append(aa)
            quats.append(pose_mod.model_to_bone_quats(orient, aa_to_matrix(aa), axes))
            if progress is not None:
                progress(i + 1, len(frames))
    finally:
        scene.frame_set(current[0], subframe=current[1])
    q = np.array(quats)
    for b in range(N_BONES):
        q[:, b] = quat_continuity(q[:, b])
    return np.array(aas), q


def _key_curves(id_block, path, values_by_index, frames, name, interpolation="LINEAR"):
    """Key ``path[index]`` of ``id_block`` at ``frames`` with the (F,) value arrays in
    ``values_by_index`` ({index: values}); index None for a scalar property."""
    action = ensure_action(id_block, name)
    for index, values in values_by_index.items():
        fc = fcurve_new(id_block, action, path, 0 if index is None else index,
                        group=path.split('"')[1] if '"' in path else None)
        fc.keyframe_points.add(len(frames))
        co = np.empty(2 * len(frames), dtype=np.float32)
        co[0::2] = frames
        co[1::2] = values
        fc.keyframe_points.foreach_set("co", co)
        fc.keyframe_points.foreach_set(
            "interpolation",
            [bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items[interpolation].value]
            * len(frames))
        fc.update()
    return action


def build_export_copy(arm, tissues=("skin",), frames=(1,), correctives="KEYS", progress=None):
    """Make the plain copy (armature + tissues) in a temporary collection of the current scene;
    returns (collection, armature copy, {tissue: mesh copy})."""
    if correctives not in CORRECTIVE_MODES:
        raise ValueError(f"correctives: expected one of {CORRECTIVE_MODES}, got {correctives!r}")
    meshes = hand_meshes(arm)
    if forearm_of(arm) is not None:
        meshes["forearm"] = forearm_of(arm)
    missing = [t for t in tissues if t not in meshes]
    if missing:
        raise ValueError(f"tissues: {arm.name!r} has no {', '.join(missing)}")
    frames = np.asarray(frames, dtype=np.float64)
    aas, quats = sample_animation(arm, frames, progress)
    collection = bpy.data.collections.new(f"{arm.name} export")
    bpy.context.scene.collection.children.link(collection)
    try:
        arm_data = arm.data.copy()
        arm_copy = bpy.data.objects.new(arm.name, arm_data)
        collection.objects.link(arm_copy)
        bpy.context.view_layer.update()  # builds the copy's pose
        arm_copy.matrix_world = arm.matrix_world.copy()
        arm_copy.animation_data_clear()
        for pb in arm_copy.pose.bones:
            pb.rotation_mode = "QUATERNION"
            for c in list(pb.constraints):
                pb.constraints.remove(c)
        for b, name in enumerate(side_mod.bone_names(arm)):
            path = f'pose.bones["{name}"].rotation_quaternion'
            _key_curves(arm_copy, path, {i: quats[:, b, i] for i in range(4)}, frames,
                        f"{arm.name} action")
        copies = {}
        feats = np.array([corrective_features(a) for a in aas])  # (F, 171)
        for tissue in tissues:
            # with the forearm, the skin's stump (its faces are out while the hand has a
            # forearm) is left out; without it, the skin's copy gets its stump faces back
            drop = stump = None
            model = get_model(arm.nimble.model_path) if tissue == "skin" else None
            if model is not None and forearm_mod.stump_hidden(meshes[tissue].data, model):
                stump = model, side_mod.axes(arm)
                if "forearm" in tissues:
                    drop, stump = forearm_mod.stump_vertices(meshes[tissue].data, *stump), None
            copies[tissue] = _mesh_copy(arm, meshes[tissue], arm_copy, collection, frames,
                                        feats, correctives, drop, stump)
    except BaseException:
        remove_export_copy(collection)
        raise
    return collection, arm_copy, copies


def _delete_vertices(me, drop):
    bm = bmesh.new()
    bm.from_mesh(me)
    bm.verts.ensure_lookup_table()
    bmesh.ops.delete(bm, geom=[bm.verts[i] for i in np.flatnonzero(drop)], context="VERTS")
    bm.to_mesh(me)
    bm.free()


def _mesh_copy(arm, obj, arm_copy, collection, frames, feats, correctives, drop=None,
               stump=None):
    """The plain, skinned copy of ``obj``; ``drop`` (n,) bool: vertices left out; ``stump``:
    (model, side axes) to give a skin copy its stump faces back."""
    basis, offsets = _key_offsets(obj)
    co = basis.copy()
    beta_keys = {}
    pose_keys = {}
    for kb in obj.data.shape_keys.key_blocks[1:]:
        k = corrective_index(kb.name)
        if k is None:
            beta_keys[kb.name] = kb
        else:
            pose_keys[kb.name] = k
    for name, kb in beta_keys.items():
        if not kb.mute:
            co += offsets[name] * kb.value  # the β drivers' current values
    me = obj.data.copy()
    copy = bpy.data.objects.new(obj.name, me)
    collection.objects.link(copy)
    copy.shape_key_clear()
    for m in list(copy.modifiers):
        copy.modifiers.remove(m)
    me.vertices.foreach_set("co", co.astype(np.float32).ravel())
    me.update()
    if stump is not None:
        forearm_mod.show_stump(me, *stump)
    if drop is not None and drop.any():
        _delete_vertices(me, drop)
        co, offsets = co[~drop], {k: v[~drop] for k, v in offsets.items()}
    copy.parent = arm_copy
    copy.matrix_parent_inverse = obj.matrix_parent_inverse.copy()
    mod = copy.modifiers.new("Armature", "ARMATURE")
    mod.object = arm_copy
    use = arm.nimble.use_correctives and correctives != "NONE" and pose_keys
    if not use:
        return copy
    copy.shape_key_add(name="Basis", from_mix=False)
    if correctives == "KEYS":
        for name in sorted(pose_keys, key=pose_keys.get):
            k = pose_keys[name]
            for sign, suffix, weights in split_feature_weights(feats[:, k], k):
                kb = copy.shape_key_add(name=name + suffix, from_mix=False)
                scale = sign * FEATURE_BOUND[k]
                kb.data.foreach_set("co", (co + scale * offsets[name]).astype(np.float32).ravel())
                _key_curves(me.shape_keys, f'key_blocks["{kb.name}"].value', {None: weights},
                            frames, f"{obj.name} correctives")
    else:
        names = sorted(pose_keys, key=pose_keys.get)
        stack = np.stack([offsets[n] for n in names])  # (K, n, 3)
        cols = np.array([pose_keys[n] for n in names])
        key = None
        for i, f in enumerate(frames):
            kb = copy.shape_key_add(name=f"correctives {f:g}", from_mix=False)
            disp = np.einsum("k,knc->nc", feats[i, cols], stack)
            kb.data.foreach_set("co", (co + disp).astype(np.float32).ravel())
            key = me.shape_keys
            onehot = (np.arange(len(frames)) == i).astype(np.float64)
            _key_curves(key, f'key_blocks["{kb.name}"].value', {None: onehot}, frames,
                        f"{obj.name} correctives", interpolation="CONSTANT")
    return copy


def remove_export_copy(collection):
    """Remove the temporary collection, its objects and every datablock only they used."""
    objs = list(collection.objects)
    datas = [o.data for o in objs if o.data is not None]
    keys = [getattr(d, "shape_keys", None) for d in datas]
    actions = []
    for block in [*objs, *[k for k in keys if k is not None]]:
        ad = getattr(block, "animation_data", None)
        if ad is not None and ad.action is not None:
            actions.append(ad.action)
    for o in objs:
        bpy.data.objects.remove(o)
    bpy.data.collections.remove(collection)
    for d in datas:
        coll = bpy.data.armatures if isinstance(d, bpy.types.Armature) else bpy.data.meshes
        if d.users == 0:
            coll.remove(d)
    for a in actions:
        if a.users == 0:
            bpy.data.actions.remove(a)


def _call(op, **kw):
    """Run an exporter with the options this Blender version has (names differ across 4.2 -
    5.0; the ones missing there are left at their defaults)."""
    known = op.get_rna_type().properties.keys()
    return op(**{k: v for k, v in kw.items() if k in known})


def animation_frames(arm, scene=None):
    """Whole frames scene.frame_start..frame_end (the range the animation is exported over)."""
    scene = scene or bpy.context.scene
    return np.arange(scene.frame_start, scene.frame_end + 1, dtype=np.float64)


def export_hand(arm, filepath, fmt="GLTF", tissues=("skin",), frames=None, correctives="KEYS",
                progress=None):
    """Write ``arm`` (β baked, animation on ``frames``, default the scene range) to
    ``filepath`` as glTF (.glb / .gltf) or FBX. tissues: of "skin", "muscle", "bone" and
    "forearm" (its own mesh, skinned to the same armature; the skin then leaves its stump
    out). ``progress(done, total, what)`` is called
    while sampling and exporting. Returns {"seconds", "frames", "path"}."""
    fmt = str(fmt).upper()
    if fmt not in FORMATS:
        raise ValueError(f"format: expected one of {FORMATS}, got {fmt!r}")
    if not filepath:
        raise ValueError("filepath: give the file to write")
    t0 = time.perf_counter()
    frames = animation_frames(arm) if frames is None else np.asarray(frames, dtype=np.float64)
    if frames.ndim != 1 or len(frames) == 0 or not np.all(np.isfinite(frames)):
        raise ValueError("frames: expected a non-empty list of frame numbers")
    steps = len(frames) + 1

    def sampled(done, total):
        if progress is not None:
            progress(done, steps, "sampling frames")

    collection, arm_copy, copies = build_export_copy(arm, tissues, frames, correctives, sampled)
    try:
        if progress is not None:
            progress(len(frames), steps, f"writing {fmt}")
        view_layer = bpy.context.view_layer
        selected = [o for o in view_layer.objects if o.select_get()]
        active = view_layer.objects.active
        for o in selected:
            o.select_set(False)
        for o in collection.objects:
            o.select_set(True)
        view_layer.objects.active = arm_copy
        scene = bpy.context.scene
        scene_range = scene.frame_start, scene.frame_end
        scene.frame_start, scene.frame_end = int(frames[0]), int(np.ceil(frames[-1]))
        try:
            if fmt == "GLTF":
                fmt_name = "GLTF_SEPARATE" if str(filepath).lower().endswith(".gltf") else "GLB"
                # one glTF animation for the bones and the shape-key weights (importers play
                # one animation at a time)
                _call(bpy.ops.export_scene.gltf, filepath=str(filepath), export_format=fmt_name,
                      use_selection=True, export_animations=True,
                      export_animation_mode="SCENE", export_anim_scene_split_object=False,
                      export_frame_range=True, export_force_sampling=True, export_morph=True,
                      export_morph_animation=True, export_skins=True, export_apply=False,
                      export_materials="EXPORT")
            else:
                _call(bpy.ops.export_scene.fbx, filepath=str(filepath), use_selection=True,
                      object_types={"ARMATURE", "MESH"}, add_leaf_bones=False, bake_anim=True,
                      bake_anim_use_all_actions=False, bake_anim_use_nla_strips=False,
                      bake_anim_force_startend_keying=True, use_mesh_modifiers=False,
                      armature_nodetype="NULL", axis_forward="-Z", axis_up="Y")
        finally:
            scene.frame_start, scene.frame_end = scene_range
            for o in collection.objects:
                o.select_set(False)
            for o in selected:
                o.select_set(True)
            view_layer.objects.active = active
    finally:
        remove_export_copy(collection)
    if progress is not None:
        progress(steps, steps, "done")
    return {"seconds": time.perf_counter() - t0, "frames": len(frames), "path": str(filepath)}
