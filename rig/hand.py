"""Build a NIMBLE hand: an armature with 20 deform bones and one mesh object per tissue,
with vertex groups, shape keys (β and pose correctives), drivers, attributes and materials.
See docs/RIG.md."""

import numpy as np

import bpy

from ..nimble_addon.armature import (
    beta_key_name,
    corner_uv,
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
    N_SHAPE_PCA,
    TISSUES_OUTSIDE_IN,
    model_to_blender,
)
from ..nimble_addon.constants import TISSUES as MODEL_TISSUE_ORDER  # the vertex order
from ..nimble_addon.forearm import forearm_length
from ..nimble_addon.handedness import check_side, mirror_blender
from ..nimble_addon.mesh import outward_faces
from . import collision
from . import forearm as forearm_mod
from . import plain_materials as mats
from . import pose as pose_mod
from . import shape as shape_mod
from . import side as side_mod
from .mesh_data import make_mesh, vertex_groups
from .models import get_rig_data, stored_path
from .util import armature_edit_mode, tag_hand

TISSUES = TISSUES_OUTSIDE_IN
COLLISION_MODIFIER = collision.MODIFIER_NAME
ARMATURE_MODIFIER = "NIMBLE Armature"
# Called as hook(skin_object, model, name) once the skin mesh exists, before the hand is posed:
# ``rendering.material`` registers the textured skin here (the rig never imports rendering).
SKIN_MATERIAL_HOOKS = []
#: The forearm a new hand gets (mm past the wrist joint; ``armature.nimble.forearm_mm``).
DEFAULT_FOREARM_MM = 240.0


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
             progress=None, forearm_mm=DEFAULT_FOREARM_MM):
    """Build a hand in ``context.collection``; returns the armature object.

    side: "RIGHT" or "LEFT" (any case): a left hand is the mirror image, with bones named
    ``<bone>.L`` and the same anatomical pose for the same θ (``rig/side.py``).

    model_path: "" = the packaged model (or the preference's default path), else a packaged
    .npz or the authors' folder / NIMBLE_DICT_9137.pkl. tissues: any of "skin", "muscle",
    "bone". forearm_mm: the forearm's reach past the wrist joint (0 = none; ``rig/forearm.py``;
    a model whose skin has no wrist loop gets none). Raises (ModelNotFoundError, ValueError,
    ...) before touching the scene when the model cannot be loaded; if building fails
    half-way, everything made is removed again.
    """
    tissues = tuple(t for t in TISSUES if t in {str(x).lower() for x in tissues})
    if not tissues:
        raise ValueError("tissues: choose at least one of 'skin', 'muscle', 'bone'")
    side = check_side(side)
    forearm_mm = forearm_length(forearm_mm)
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
                     progress, forearm_mm)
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


class _Template:
    """What every tissue of a new hand is built from: the mean-shape vertices ``v0`` (V, 3,
    model mm), the std-scaled β basis (20, 3V), the corrective driver expressions (171) and
    the side's model -> Blender map and bone names."""

    def __init__(self, model, arm, axes, names):
        beta_real0 = model.shape_pm_mean[:N_SHAPE_PCA].astype(np.float64)
        self.basis = np.asarray(model.shape_basis[:N_SHAPE_PCA], dtype=np.float64)
        # v at β = 0 (the shape mean is baked into the basis; β keys carry std-scaled
        # components)
        self.v0 = (np.asarray(model.vert, dtype=np.float64)
                   + (beta_real0 @ self.basis).reshape(-1, 3))
        self.std = np.asarray(model.shape_pm_std[:N_SHAPE_PCA], dtype=np.float64)
        self.all_pbs = np.asarray(model.all_pbs)
        self.axes, self.names = axes, names
        coef = feature_coefficients(pose_mod.bone_orientations(arm), axes)
        self.expressions = [feature_expression(coef[k // 9, k % 9]) for k in range(9 * 19)]


def _build(context, data, model, tissues, name, keep_path, collection, created, side="right",
           progress=None, forearm_mm=0.0):
    progress = progress or (lambda done, total, what="": None)
    arm = _new_armature(context, data, name, keep_path, collection, created, side)
    props = arm.nimble
    tpl = _Template(model, arm, side_mod.axes(arm), side_mod.bone_names(arm))
    meshes = {}
    steps = len(tissues) + 2
    for tissue in MODEL_TISSUE_ORDER:
        if tissue in tissues:
            progress(len(meshes) + 1, steps, tissue)
            meshes[tissue] = _tissue_object(arm, model, tissue, tpl, collection, created)
    if "skin" in meshes and "muscle" in meshes:
        _add_collision(meshes["skin"], meshes["muscle"], created)
    progress(steps - 1, steps, "skin material")
    if "skin" in meshes:
        # the PCA skin right away (Material Preview shows the textures), by the hook that
        # rendering registers
        for hook in list(SKIN_MATERIAL_HOOKS):
            hook(meshes["skin"], model, arm.name)
        if forearm_mm:
            forearm_mod.build_forearm(arm, forearm_mm, model=model, created=created)
    props.forearm_mm = forearm_mm if "skin" in meshes else 0.0
    props.suppress_updates = False
    pose_mod.apply_theta(arm)  # θ = 0 is the model's mean pose, not the rest pose
    shape_mod.sync_semantic_from_beta(arm)  # the measurement sliders show the mean hand, not 0 mm
    tag_hand(arm, meshes=True)
    progress(steps, steps, "done")
    return arm


def _new_armature(context, data, name, keep_path, collection, created, side):
    """The armature object with its 20 bones at the mean hand's rest joints, selected and
    active; its ``nimble`` properties set up (updates suppressed until the build ends)."""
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
    heads, tails = (mirror_blender(x, side)
                    for x in data.bone_head_tail(np.zeros(N_SHAPE_PCA)))
    with armature_edit_mode(arm, context) as edit_bones:
        for bname in names:
            edit_bones.new(bname).use_deform = True
        for i, bname in enumerate(names):
            if BONE_PARENTS[i] >= 0:
                edit_bones[bname].parent = edit_bones[names[BONE_PARENTS[i]]]
                edit_bones[bname].use_connect = False
        shape_mod.set_bones_rest(edit_bones, heads, tails, names=names)
    for pb in arm.pose.bones:
        pb.rotation_mode = "QUATERNION"
    return arm


def _tissue_object(arm, model, tissue, tpl, collection, created):
    """One tissue's mesh object: vertices, faces, attributes, materials, UVs, vertex groups,
    β and corrective shape keys with their drivers, and the Armature modifier."""
    sl = model.tissue_slices[tissue]
    co = model_to_blender(tpl.v0[sl], axes=tpl.axes)
    faces, flipped = outward_faces(co, model.faces(tissue))
    me = created.add(make_mesh(f"{arm.name} {tissue}", co, faces))
    obj = created.add(bpy.data.objects.new(f"{arm.name} {tissue}", me))
    collection.objects.link(obj)
    obj.parent = arm
    obj["nimble_tissue"] = tissue
    attr = me.attributes.new("nimble_vertex", "INT", "POINT")
    attr.data.foreach_set("value", np.arange(sl.start, sl.stop, dtype=np.int32))
    weights = merged_weights(np.asarray(model.all_sw[sl], dtype=np.float64))
    _tissue_materials(arm, model, tissue, me, faces, flipped, weights, created)
    vertex_groups(obj, weights, tpl.names)
    _shape_keys(arm, obj, tissue, co, tpl, sl)
    mod = obj.modifiers.new(ARMATURE_MODIFIER, "ARMATURE")
    mod.object = arm
    mod.use_vertex_groups = True
    mod.use_bone_envelopes = False
    mod.use_deform_preserve_volume = False
    return obj


def _tissue_materials(arm, model, tissue, me, faces, flipped, weights, created):
    """Part / group attributes and material slots (bones, muscles); the plain skin material,
    the surface attribute and the UV map (skin)."""
    parts = tissue_parts(model, tissue, weights)
    if tissue == "bone":
        _part_attributes(me, "nimble_part", parts, faces)
        for bname in BONE_NAMES:
            me.materials.append(mats.bone_material(bname, created))
        return
    if tissue == "muscle":
        _part_attributes(me, "nimble_group", parts, faces)
        for gname in model.muscle_group_names[: max(7, int(parts.max()) + 1)]:
            me.materials.append(mats.muscle_material(gname, created))
        return
    me.materials.append(created.add(mats.new_skin_material(arm.name)))
    surf = np.asarray(model.skin_v_surface_mask, dtype=bool)
    sattr = me.attributes.new("nimble_surface", "BOOLEAN", "POINT")
    sattr.data.foreach_set("value", surf.tolist())
    loops_uv = corner_uv(model, flipped)
    if loops_uv is not None:
        me.uv_layers.new(name="UVMap").data.foreach_set("uv", loops_uv.ravel())


def _shape_keys(arm, obj, tissue, co, tpl, sl):
    """Basis, the 20 β keys and the non-negligible pose correctives, each with its driver."""
    basis_kb = obj.shape_key_add(name="Basis", from_mix=False)
    key = obj.data.shape_keys
    key.use_relative = True
    key.name = f"{arm.name} {tissue} keys"
    for i in range(N_SHAPE_PCA):
        disp = model_to_blender(tpl.basis[i].reshape(-1, 3)[sl] * tpl.std[i], translate=False,
                                axes=tpl.axes)
        kb = obj.shape_key_add(name=beta_key_name(i), from_mix=False)
        kb.slider_min, kb.slider_max = -shape_mod.SLIDER_LIMIT, shape_mod.SLIDER_LIMIT
        kb.points.foreach_set("co", (co + disp).astype(np.float32).ravel())
        kb.relative_key = basis_kb
        shape_mod.add_beta_driver(kb, arm, i, index=len(key.key_blocks) - 1)
    # (171, n, 3) displacements in Blender metres, contiguous per feature
    pbs = tpl.all_pbs[sl]
    pbs_bl = model_to_blender(np.ascontiguousarray(np.moveaxis(pbs, 2, 0)), translate=False,
                              axes=tpl.axes)
    keep = corrective_columns(pbs)
    obj["nimble_correctives_skipped"] = int(9 * 19 - len(keep))
    for k in keep:
        kb = obj.shape_key_add(name=corrective_name(k), from_mix=False)
        kb.slider_min, kb.slider_max = -shape_mod.SLIDER_LIMIT, shape_mod.SLIDER_LIMIT
        kb.points.foreach_set("co", (co + pbs_bl[k]).astype(np.float32).ravel())
        kb.relative_key = basis_kb
        pose_mod.add_corrective_driver(kb, arm, tpl.names[k // 9 + 1], tpl.expressions[k],
                                       index=len(key.key_blocks) - 1)


def _add_collision(skin, muscle, created):
    """The skin-muscle collision modifier, off until ``use_collision`` turns it on."""
    had_group = bpy.data.node_groups.get(collision.GROUP_NAME) is not None
    mod = collision.add_modifier(skin, muscle, COLLISION_MODIFIER)
    if not had_group:
        created.add(mod.node_group)
    mod.show_viewport = False
    mod.show_render = False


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
