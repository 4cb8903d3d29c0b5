"""Build a NIMBLE hand: an armature with 20 deform bones and one mesh object per tissue,
with vertex groups, shape keys (β and pose correctives), drivers, attributes and materials.
See docs/RIG.md."""

import numpy as np

import bpy

from ..nimble_addon.armature import (
    beta_key_name,
    corrective_columns,
    corrective_name,
    feature_coefficients,
    feature_expression,
    merged_weights,
    tissue_parts,
)
from ..nimble_addon.constants import (
    BONE_NAMES,
    BONE_PARENTS,
    N_BONES,
    N_SHAPE_PCA,
    TISSUES_OUTSIDE_IN,
    model_to_blender,
)
from ..nimble_addon.constants import TISSUES as MODEL_TISSUE_ORDER  # the vertex order
from ..nimble_addon.handedness import check_side, mirror_blender
from ..nimble_addon.mesh import outward_faces
from . import collision
from . import plain_materials as mats
from . import pose as pose_mod
from . import shape as shape_mod
from . import side as side_mod
from .models import get_rig_data, stored_path
from .util import armature_edit_mode, tag_hand

TISSUES = TISSUES_OUTSIDE_IN
COLLISION_MODIFIER = collision.MODIFIER_NAME
ARMATURE_MODIFIER = "NIMBLE Armature"
# Called as hook(skin_object, model, name) once the skin mesh exists, before the hand is posed:
# ``rendering.material`` registers the textured skin here (the rig never imports rendering).
SKIN_MATERIAL_HOOKS = []


def _make_mesh(name, co, faces):
    me = bpy.data.meshes.new(name)
    me.vertices.add(len(co))
    me.vertices.foreach_set("co", np.asarray(co, dtype=np.float32).ravel())
    nf = len(faces)
    if nf:
        me.loops.add(3 * nf)
        me.loops.foreach_set("vertex_index", np.asarray(faces, dtype=np.int32).ravel())
        me.polygons.add(nf)
        me.polygons.foreach_set("loop_start", np.arange(0, 3 * nf, 3, dtype=np.int32))
    me.update(calc_edges=True)
    return me


class _Created:
    """Datablocks made during a build, removed again if the build fails."""

    def __init__(self):
        self.blocks = []

    def add(self, block):
        self.blocks.append(block)
        return block

    def remove_all(self):
        alive = []
        for block in self.blocks:
            try:
                block.name  # raises ReferenceError once the block is gone
            except ReferenceError:
                continue
            alive.append(block)
        bpy.data.batch_remove(alive)


def add_hand(context, model_path="", tissues=TISSUES, name="NIMBLE Hand", side="RIGHT",
             progress=None):
    """Build a hand in ``context.collection``; returns the armature object.

    side: "RIGHT" or "LEFT" (any case): a left hand is the mirror image, with bones named
    ``<bone>.L`` and the same anatomical pose for the same θ (``rig/side.py``).

    model_path: "" = the packaged model (or the preference's default path), else a packaged
    .npz or the authors' folder / NIMBLE_DICT_9137.pkl. tissues: any of "skin", "muscle",
    "bone". Raises (ModelNotFoundError, ValueError, ...) before touching the scene when the
    model cannot be loaded; if building fails half-way, everything made is removed again.
    """
    tissues = tuple(t for t in TISSUES if t in {str(x).lower() for x in tissues})
    if not tissues:
        raise ValueError("tissues: choose at least one of 'skin', 'muscle', 'bone'")
    side = check_side(side)
    data = get_rig_data(model_path)  # raises before anything is created
    keep_path = stored_path(model_path)
    model = data.model
    progress = progress or (lambda done, total, what="": None)

    view_layer = context.view_layer
    prev_active = view_layer.objects.active
    prev_mode = prev_active.mode if prev_active is not None else "OBJECT"
    if prev_mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    prev_selected = [o for o in view_layer.objects if o.select_get()]
    collection = context.collection or context.scene.collection
    created = _Created()
    try:
        arm = _build(context, data, model, tissues, name, keep_path, collection, created, side,
                     progress)
    except BaseException:
        created.remove_all()
        for o in prev_selected:
            try:
                o.select_set(True)
            except (ReferenceError, RuntimeError):
                pass
        view_layer.objects.active = prev_active
        if prev_mode != "OBJECT" and prev_active is not None:
            try:
                bpy.ops.object.mode_set(mode=prev_mode)
            except RuntimeError:
                pass
        raise
    return arm


def _build(context, data, model, tissues, name, keep_path, collection, created, side="right",
           progress=None):
    progress = progress or (lambda done, total, what="": None)
    view_layer = context.view_layer
    arm_data = created.add(bpy.data.armatures.new(name))
    arm_data.display_type = "OCTAHEDRAL"
    arm = created.add(bpy.data.objects.new(name, arm_data))
    collection.objects.link(arm)
    arm.show_in_front = True
    for o in view_layer.objects:
        o.select_set(False)
    view_layer.objects.active = arm
    arm.select_set(True)

    props = arm.nimble
    props.suppress_updates = True
    props.is_hand = True
    props.model_path = keep_path
    side_mod.set_side(arm, side)
    names = side_mod.names_for(side)
    axes = side_mod.axes_for(side)
    heads, tails = (mirror_blender(x, side)
                    for x in data.bone_head_tail(np.zeros(N_SHAPE_PCA)))
    with armature_edit_mode(arm, context) as edit_bones:
        for i, bname in enumerate(names):
            eb = edit_bones.new(bname)
            eb.use_deform = True
        for i, bname in enumerate(names):
            if BONE_PARENTS[i] >= 0:
                edit_bones[bname].parent = edit_bones[names[BONE_PARENTS[i]]]
                edit_bones[bname].use_connect = False
        shape_mod.set_bones_rest(edit_bones, heads, tails, names=names)
    for pb in arm.pose.bones:
        pb.rotation_mode = "QUATERNION"
    orient = pose_mod.bone_orientations(arm)
    coef = feature_coefficients(orient, axes)
    expressions = [feature_expression(coef[k // 9, k % 9]) for k in range(9 * 19)]

    # v at β = 0 (the shape mean is baked into the basis; β keys carry std-scaled components)
    beta_real0 = model.shape_pm_mean[:N_SHAPE_PCA].astype(np.float64)
    basis = np.asarray(model.shape_basis[:N_SHAPE_PCA], dtype=np.float64)
    v0 = np.asarray(model.vert, dtype=np.float64) + (beta_real0 @ basis).reshape(-1, 3)
    std = np.asarray(model.shape_pm_std[:N_SHAPE_PCA], dtype=np.float64)
    slices = model.tissue_slices
    all_pbs = np.asarray(model.all_pbs)

    meshes = {}
    steps = len(tissues) + 2
    for tissue in MODEL_TISSUE_ORDER:
        if tissue not in tissues:
            continue
        progress(len(meshes) + 1, steps, tissue)
        sl = slices[tissue]
        co = model_to_blender(v0[sl], axes=axes)
        faces, flipped = outward_faces(co, model.faces(tissue))
        me = created.add(_make_mesh(f"{name} {tissue}", co, faces))
        obj = created.add(bpy.data.objects.new(f"{arm.name} {tissue}", me))
        collection.objects.link(obj)
        obj.parent = arm
        obj["nimble_tissue"] = tissue
        meshes[tissue] = obj

        attr = me.attributes.new("nimble_vertex", "INT", "POINT")
        attr.data.foreach_set("value", np.arange(sl.start, sl.stop, dtype=np.int32))
        weights = merged_weights(np.asarray(model.all_sw[sl], dtype=np.float64))
        parts = tissue_parts(model, tissue, weights)
        if tissue == "bone":
            _part_attributes(me, "nimble_part", parts, faces)
            for i, bname in enumerate(BONE_NAMES):
                me.materials.append(mats.bone_material(bname, created))
        elif tissue == "muscle":
            _part_attributes(me, "nimble_group", parts, faces)
            for gname in model.muscle_group_names[: max(7, int(parts.max()) + 1)]:
                me.materials.append(mats.muscle_material(gname, created))
        else:
            me.materials.append(created.add(mats.new_skin_material(arm.name)))
            surf = np.asarray(model.skin_v_surface_mask, dtype=bool)
            sattr = me.attributes.new("nimble_surface", "BOOLEAN", "POINT")
            sattr.data.foreach_set("value", surf.tolist())
            if model.skin_uv is not None and model.skin_uv_f is not None \
                    and len(model.skin_uv_f) == len(faces):
                uv = me.uv_layers.new(name="UVMap")
                uv_f = np.asarray(model.skin_uv_f, dtype=np.int64).copy()
                uv_f[flipped] = uv_f[flipped][:, ::-1]
                loops_uv = np.asarray(model.skin_uv, dtype=np.float32)[uv_f]
                uv.data.foreach_set("uv", loops_uv.ravel())
        _vertex_groups(obj, weights, names)

        # shape keys: basis, β components, pose correctives (non-zero only)
        basis_kb = obj.shape_key_add(name="Basis", from_mix=False)
        key = me.shape_keys
        key.use_relative = True
        key.name = f"{arm.name} {tissue} keys"
        for i in range(N_SHAPE_PCA):
            disp = model_to_blender(basis[i].reshape(-1, 3)[sl] * std[i], translate=False,
                                    axes=axes)
            kb = obj.shape_key_add(name=beta_key_name(i), from_mix=False)
            kb.slider_min, kb.slider_max = -shape_mod.SLIDER_LIMIT, shape_mod.SLIDER_LIMIT
            kb.points.foreach_set("co", (co + disp).astype(np.float32).ravel())
            kb.relative_key = basis_kb
            shape_mod.add_beta_driver(kb, arm, i, index=len(key.key_blocks) - 1)
        # (171, n, 3) displacements in Blender metres, contiguous per feature
        pbs_bl = model_to_blender(np.ascontiguousarray(np.moveaxis(all_pbs[sl], 2, 0)),
                                  translate=False, axes=axes)
        keep = corrective_columns(all_pbs[sl])
        obj["nimble_correctives_skipped"] = int(9 * 19 - len(keep))
        for k in keep:
            kb = obj.shape_key_add(name=corrective_name(k), from_mix=False)
            kb.slider_min, kb.slider_max = -shape_mod.SLIDER_LIMIT, shape_mod.SLIDER_LIMIT
            kb.points.foreach_set("co", (co + pbs_bl[k]).astype(np.float32).ravel())
            kb.relative_key = basis_kb
            pose_mod.add_corrective_driver(kb, arm, names[k // 9 + 1], expressions[k],
                                           index=len(key.key_blocks) - 1)

        mod = obj.modifiers.new(ARMATURE_MODIFIER, "ARMATURE")
        mod.object = arm
        mod.use_vertex_groups = True
        mod.use_bone_envelopes = False
        mod.use_deform_preserve_volume = False

    if "skin" in meshes and "muscle" in meshes:
        had_group = bpy.data.node_groups.get(collision.GROUP_NAME) is not None
        mod = collision.add_modifier(meshes["skin"], meshes["muscle"], COLLISION_MODIFIER)
        if not had_group:
            created.add(mod.node_group)
        mod.show_viewport = False
        mod.show_render = False

    progress(steps - 1, steps, "skin material")
    if "skin" in meshes:
        # the PCA skin right away (Material Preview shows the textures), by the hook that
        # rendering registers
        for hook in list(SKIN_MATERIAL_HOOKS):
            hook(meshes["skin"], model, arm.name)
    props.suppress_updates = False
    pose_mod.apply_theta(arm)  # θ = 0 is the model's mean pose, not the rest pose
    shape_mod.sync_semantic_from_beta(arm)  # the measurement sliders show the mean hand, not 0 mm
    tag_hand(arm, meshes=True)
    progress(steps, steps, "done")
    return arm


def _part_attributes(me, name, parts, faces):
    """INT point attribute ``name`` and face attribute ``name + '_face'``; material index =
    the part of each face's first vertex."""
    a = me.attributes.new(name, "INT", "POINT")
    a.data.foreach_set("value", parts.astype(np.int32))
    if len(faces):
        fparts = parts[np.asarray(faces)[:, 0]].astype(np.int32)
        fa = me.attributes.new(name + "_face", "INT", "FACE")
        fa.data.foreach_set("value", fparts)
        me.polygons.foreach_set("material_index", fparts)


def _vertex_groups(obj, weights, names=BONE_NAMES):
    groups = [obj.vertex_groups.new(name=b) for b in names]
    rows, cols = np.nonzero(weights > 0)
    vals = weights[rows, cols]
    for b in range(N_BONES):
        sel = cols == b
        idx, w = rows[sel], vals[sel]
        vg = groups[b]
        # group identical weights (rigid parts have many 1.0s) to cut the number of calls
        uniq, inv = np.unique(w, return_inverse=True)
        if len(uniq) < 0.5 * len(w):
            for u, val in enumerate(uniq):
                vg.add(idx[inv == u].tolist(), float(val), "REPLACE")
        else:
            for i, val in zip(idx.tolist(), w.tolist()):
                vg.add([i], val, "REPLACE")

