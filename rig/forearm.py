"""The forearm of a rig hand (``armature.nimble.forearm_mm``, 0 = none): its own mesh object
"<hand> forearm", a child of the armature, grown from the skin's wrist loop by
``nimble_addon.forearm`` (see docs/RIG.md).

- Vertices at the mean shape, 20 β shape keys driven like the skin's (``nimble.beta[i]``):
  every forearm point is a fixed linear combination of the shaped skin and bone vertices, so
  the keys are exact. Pose corrective keys (``pose_<bone>_<a><c>``, the skin's drivers) hold
  the wrist loop's columns scaled by ``seam_blend``; the vertex groups blend the loop's
  skinning weights into the carpal's the same way. An Armature modifier does the rest, so
  the evaluated forearm equals ``forearm_from_forward``: ring 0 is the posed skin loop.
- The skin's stump (the vertices past the cut) loses its faces, and the edges only they use,
  in the mesh data itself (``hide_stump``; ``show_stump`` puts them back in a new hand's
  order): every vertex stays, so vertex indices, shape keys, vertex groups, the cloth's rest
  key and measurements do not change, and nothing is evaluated per update for it.
- ``obj["nimble_tissue"] = "forearm"``, object pass index ``OBJECT_PASS_INDEX``; its material
  comes from ``FOREARM_MATERIAL_HOOKS`` (``rendering.forearm`` registers the skin-continuing
  material there; the rig never imports rendering), else the skin's plain material.
"""

import numpy as np

import bmesh
import bpy

from ..nimble_addon import forearm as core
from ..nimble_addon.armature import (
    beta_key_name,
    corrective_columns,
    corrective_name,
    feature_coefficients,
    feature_expression,
    merged_weights,
    skin_faces,
)
from ..nimble_addon.constants import N_SHAPE_PCA, model_to_blender
from ..nimble_addon.forward import regress_joints
from ..nimble_addon.mesh import edge_keys, face_keys, positions_in
from ..nimble_addon.pass_index import TISSUE_INDEX
from . import pose as pose_mod
from . import shape as shape_mod
from . import side as side_mod
from .mesh_data import make_mesh, vertex_groups
from .models import get_model
from .plain_materials import SKIN_COLOR
from .util import tag_hand

TISSUE = "forearm"
OBJECT_PASS_INDEX = TISSUE_INDEX["forearm"]
ARMATURE_MODIFIER = "NIMBLE Armature"
SEAM_MODIFIER = "NIMBLE Seam Normals"
SEAM_GROUP = "NIMBLE seam"
FADE_ATTR = "nimble_forearm_fade"
COLOUR_ATTR = "nimble_forearm_colour"
SUBSURFACE_ATTR = "nimble_seam_subsurface"
#: Called as hook(forearm_object, skin_object, model, armature) once the forearm exists.
FOREARM_MATERIAL_HOOKS = []


def forearm_of(arm):
    """The hand's forearm object, or None."""
    return next((c for c in arm.children if c.get("nimble_tissue") == TISSUE), None)


def skin_of(arm):
    return next((c for c in arm.children if c.get("nimble_tissue") == "skin"), None)


# --------------------------------------------------------------------------- the stump
def _mesh_faces(me):
    """(F, 3) the triangle mesh's faces."""
    loops = np.empty(len(me.loops), dtype=np.int32)
    me.loops.foreach_get("vertex_index", loops)
    return loops.reshape(-1, 3)


def stump_hidden(me, model):
    """Whether the skin mesh ``me`` has (some of) its stump's faces taken out: fewer faces than
    the model's skin."""
    return len(me.polygons) < len(model.skin_f)


def hide_stump(me, layout):
    """Take the stump's faces (a vertex in ``layout.hidden``) and the edges only they use out of
    the skin mesh ``me``. Every vertex stays, so vertex indices, shape keys, vertex groups
    and point attributes do not change (bmesh keeps the shape-key layers). Returns the number
    of faces taken out (0 when they are out already)."""
    stump = np.flatnonzero(layout.hidden[_mesh_faces(me)].any(axis=1))
    if not len(stump):
        return 0
    bm = bmesh.new()
    try:
        bm.from_mesh(me)
        bm.faces.ensure_lookup_table()
        doomed = [bm.faces[i] for i in stump.tolist()]
        edges = {e for f in doomed for e in f.edges}
        for f in doomed:
            bm.faces.remove(f)
        for e in edges:
            if not e.link_faces:
                bm.edges.remove(e)  # (the vertices stay)
        bm.to_mesh(me)
    finally:
        bm.free()
    me.update()
    return len(stump)


def stump_vertices(me, model, axes):
    """(n,) bool: the vertices of the skin mesh ``me`` that only its stump's faces use (all
    False while they are in)."""
    faces, _ = skin_faces(model, axes)
    out = np.zeros(len(me.vertices), dtype=bool)
    out[faces.ravel()] = True
    out[_mesh_faces(me).ravel()] = False
    return out


def _new_mesh_edges(faces, n):
    """(E, 2) the edges Blender gives a new mesh of n vertices with ``faces`` (F, 3), in its
    order (a new hand's skin is made that way: ``make_mesh``)."""
    tmp = make_mesh("nimble stump edges", np.zeros((n, 3)), faces)
    try:
        edges = np.empty(2 * len(tmp.edges), dtype=np.int64)
        tmp.edges.foreach_get("vertices", edges)
    finally:
        bpy.data.meshes.remove(tmp)
    return edges.reshape(-1, 2)


def show_stump(me, model, axes):
    """Give the skin mesh ``me`` its stump's faces back: afterwards its faces, their corners'
    UVs and its edges are those of a new hand's skin of the side ``axes``, in the same order.
    Returns the number of faces put back."""
    if not stump_hidden(me, model):
        return 0
    faces, uv = skin_faces(model, axes)
    n = len(me.vertices)
    # each face's place among a new hand's (faces not in the model go last)
    have_index = positions_in(face_keys(_mesh_faces(me), n), face_keys(faces, n))
    missing = np.setdiff1d(np.arange(len(faces)), have_index)
    fresh_edges = _new_mesh_edges(faces, n)
    bm = bmesh.new()
    try:
        bm.from_mesh(me)
        bm.verts.ensure_lookup_table()
        layer = bm.loops.layers.uv.get("UVMap") or bm.loops.layers.uv.active
        smooth = next((f.smooth for f in bm.faces), True)
        for i in missing.tolist():
            f = bm.faces.new([bm.verts[j] for j in faces[i].tolist()])
            f.smooth = smooth
            if layer is not None and uv is not None:
                for loop, t in zip(f.loops, uv[i].tolist()):
                    loop[layer].uv = t
        face_rank = np.concatenate([have_index, missing])
        bm.faces.index_update()
        bm.faces.sort(key=lambda f: face_rank[f.index])
        bm.edges.index_update()
        edge_rank = positions_in(
            edge_keys([(e.verts[0].index, e.verts[1].index) for e in bm.edges], n),
            edge_keys(fresh_edges, n))
        bm.edges.sort(key=lambda e: edge_rank[e.index])
        bm.to_mesh(me)
    finally:
        bm.free()
    now = np.empty(2 * len(me.edges), dtype=np.int64)
    me.edges.foreach_get("vertices", now)
    if np.array_equal(edge_keys(now, n), edge_keys(fresh_edges, n)):
        # the same edges in the same order; the ones bmesh made may run the other way
        me.edges.foreach_set("vertices", fresh_edges.astype(np.int32).ravel())
    me.update()
    return len(missing)


def set_seam_subsurface(skin_me, forearm_me, layout):
    """The point attribute ``SUBSURFACE_ATTR`` on both meshes (``seam_subsurface_damping``:
    what the renders' materials take off the subsurface weight near the seam)."""
    for me, values in zip((skin_me, forearm_me), core.seam_subsurface_damping(layout)):
        if me is None:
            continue
        attr = me.attributes.get(SUBSURFACE_ATTR) or me.attributes.new(SUBSURFACE_ATTR, "FLOAT",
                                                                         "POINT")
        attr.data.foreach_set("value", values.astype(np.float32))


def _remove_seam_subsurface(skin):
    attr = skin.data.attributes.get(SUBSURFACE_ATTR)
    if attr is not None:
        skin.data.attributes.remove(attr)


def add_seam_normals(forearm_obj, skin_obj, n_loop):
    """Render-time custom normals on the forearm's ring 0 (its first ``n_loop`` vertices)
    copied from the evaluated skin: each object would otherwise shade the shared loop with its
    own faces' normals only, which draws a thin line along the seam. Render only: the
    transfer builds a search tree of the skin on every evaluation (~40 ms on the packaged
    hand), too slow for the viewport."""
    group = forearm_obj.vertex_groups.get(SEAM_GROUP) or forearm_obj.vertex_groups.new(
        name=SEAM_GROUP)
    group.add(list(range(int(n_loop))), 1.0, "REPLACE")
    mod = forearm_obj.modifiers.get(SEAM_MODIFIER) or forearm_obj.modifiers.new(
        SEAM_MODIFIER, "DATA_TRANSFER")
    mod.object = skin_obj
    mod.use_loop_data = True
    mod.data_types_loops = {"CUSTOM_NORMAL"}
    mod.loop_mapping = "NEAREST_NORMAL"
    mod.vertex_group = SEAM_GROUP
    mod.show_viewport = False
    mod.show_render = True
    return mod


# --------------------------------------------------------------------------- building
def _shaped_rest(model, layout, axes):
    """Blender-space forearm at β = 0 (V, 3) and its β key offsets (20, V, 3)."""
    sl = model.tissue_slices
    basis = np.asarray(model.shape_basis[:N_SHAPE_PCA], dtype=np.float64)
    std = np.asarray(model.shape_pm_std[:N_SHAPE_PCA], dtype=np.float64)
    mean = np.asarray(model.shape_pm_mean[:N_SHAPE_PCA], dtype=np.float64)
    v0 = np.asarray(model.vert, dtype=np.float64) + (mean @ basis).reshape(-1, 3)
    dv = (basis * std[:, None]).reshape(N_SHAPE_PCA, -1, 3)  # per unit normalized β
    nb = int(model.bone_v_sep)
    jreg = np.asarray(model.jreg_bone, dtype=np.float64)
    skin = np.concatenate([v0[None, sl["skin"]], dv[:, sl["skin"]]])
    joints = regress_joints(jreg, np.concatenate([v0[None, :nb], dv[:, :nb]]))
    rest = core.forearm_rest(layout, skin, joints)  # linear: row i > 0 is key i's offset
    return model_to_blender(rest[0], axes=axes), model_to_blender(rest[1:], translate=False,
                                                                  axes=axes)


def _corrective_keys(obj, arm, layout, co, axes, names, created_basis):
    """Pose corrective keys: the loop's columns scaled by ``seam_blend``, with the drivers the
    skin's keys have."""
    cols = core.forearm_correctives(layout)
    keep = corrective_columns(cols)
    obj["nimble_correctives_skipped"] = int(cols.shape[-1] - len(keep))
    if not len(keep):
        return
    coef = feature_coefficients(pose_mod.bone_orientations(arm), axes)
    disp = model_to_blender(np.ascontiguousarray(np.moveaxis(cols[:, :, keep], 2, 0)),
                            translate=False, axes=axes)
    key = obj.data.shape_keys
    for k, d in zip(keep, disp):
        kb = obj.shape_key_add(name=corrective_name(k), from_mix=False)
        kb.slider_min, kb.slider_max = -shape_mod.SLIDER_LIMIT, shape_mod.SLIDER_LIMIT
        kb.points.foreach_set("co", (co + d).astype(np.float32).ravel())
        kb.relative_key = created_basis
        pose_mod.add_corrective_driver(kb, arm, names[k // 9 + 1],
                                       feature_expression(coef[k // 9, k % 9]),
                                       index=len(key.key_blocks) - 1)
    mute = not arm.nimble.use_correctives
    for kb in key.key_blocks:
        if kb.name.startswith("pose_"):
            kb.mute = mute


def _mesh(arm, model, layout, uv, co, side):
    me = make_mesh(f"{arm.name} forearm", co, core.side_faces(layout, side))
    if uv is not None:
        layer = me.uv_layers.new(name="UVMap")
        layer.data.foreach_set("uv", (uv[:, [0, 2, 1]] if side == "left" else uv).ravel())
    fade = me.attributes.new(FADE_ATTR, "FLOAT", "POINT")
    fade.data.foreach_set("value", layout.fade.astype(np.float32))
    colour = me.attributes.new(COLOUR_ATTR, "FLOAT_COLOR", "POINT")
    colour.data.foreach_set("color", np.tile(np.float32(SKIN_COLOR), layout.n_vertices))
    return me


def build_forearm(arm, length_mm, model=None, created=None):
    """Grow the forearm (``length_mm`` past the wrist joint) on a hand that has none; returns
    the object, or None when the model's skin has no wrist loop (a message says so)."""
    model = model or get_model(arm.nimble.model_path)
    skin = skin_of(arm)
    if skin is None:
        raise ValueError(f"{arm.name!r} has no skin: the forearm grows from it")
    try:
        layout, uv = core.cached_layout(model, length_mm)
    except ValueError as exc:  # e.g. the toy models' skin: no single wrist loop
        print(f"NIMBLE: {arm.name}: no forearm: {exc}")
        return None
    side = side_mod.side_of(arm)
    axes, names = side_mod.axes(arm), side_mod.bone_names(arm)
    co, beta_offsets = _shaped_rest(model, layout, axes)
    me = _mesh(arm, model, layout, uv, co, side)
    if created is not None:
        created.add(me)
    obj = bpy.data.objects.new(f"{arm.name} forearm", me)
    if created is not None:
        created.add(obj)
    for coll in arm.users_collection:
        coll.objects.link(obj)
    obj.parent = arm
    obj["nimble_tissue"] = TISSUE
    obj["nimble_forearm_mm"] = float(length_mm)
    obj.pass_index = OBJECT_PASS_INDEX
    vertex_groups(obj, merged_weights(core.forearm_weights(layout)), names)
    basis = obj.shape_key_add(name="Basis", from_mix=False)
    key = me.shape_keys
    key.use_relative = True
    key.name = f"{arm.name} forearm keys"
    for i in range(N_SHAPE_PCA):
        kb = obj.shape_key_add(name=beta_key_name(i), from_mix=False)
        kb.slider_min, kb.slider_max = -shape_mod.SLIDER_LIMIT, shape_mod.SLIDER_LIMIT
        kb.points.foreach_set("co", (co + beta_offsets[i]).astype(np.float32).ravel())
        kb.relative_key = basis
        shape_mod.add_beta_driver(kb, arm, i, index=len(key.key_blocks) - 1)
    _corrective_keys(obj, arm, layout, co, axes, names, basis)
    mod = obj.modifiers.new(ARMATURE_MODIFIER, "ARMATURE")
    mod.object = arm
    mod.use_vertex_groups = True
    mod.use_bone_envelopes = False
    add_seam_normals(obj, skin, len(layout.loop))
    set_seam_subsurface(skin.data, me, layout)
    for hook in list(FOREARM_MATERIAL_HOOKS):
        hook(obj, skin, model, arm)
    if not len(me.materials) and len(skin.data.materials):
        me.materials.append(skin.data.materials[0])
    hide_stump(skin.data, layout)
    return obj


def remove_forearm(arm, model=None, keep_stump=False):
    """Remove the hand's forearm (and its mesh and material when nothing else uses them) and
    give the skin its stump back (unless ``keep_stump``: a forearm is built again right
    away). Returns whether there was one."""
    obj = forearm_of(arm)
    skin = skin_of(arm)
    if skin is not None and not keep_stump:
        show_stump(skin.data, model or get_model(arm.nimble.model_path), side_mod.axes(arm))
        _remove_seam_subsurface(skin)
    if obj is None:
        return False
    me = obj.data
    mats = [m for m in me.materials if m is not None and m.get("nimble_forearm")]
    bpy.data.objects.remove(obj)
    if me.users == 0:
        bpy.data.meshes.remove(me)
    for m in mats:
        if m.users == 0:
            bpy.data.materials.remove(m)
    return True


def set_forearm(arm, length_mm):
    """Make the hand's forearm ``length_mm`` long (0: none). Only the forearm is rebuilt; the
    hand's pose, shape and appearance stay. Returns the forearm object or None."""
    length = core.forearm_length(length_mm)
    current = forearm_of(arm)
    if current is not None and length and \
            abs(float(current.get("nimble_forearm_mm", -1)) - length) < 1e-9:
        return current
    remove_forearm(arm, keep_stump=bool(length) and current is not None)
    obj = build_forearm(arm, length) if length else None
    tag_hand(arm, meshes=True)
    return obj


def on_forearm_changed(arm):
    """``forearm_mm``'s update."""
    if arm.nimble.suppress_updates:
        return
    try:
        set_forearm(arm, arm.nimble.forearm_mm)
    except Exception as exc:  # noqa: BLE001 - an update callback must not raise
        print(f"NIMBLE: {arm.name}: could not rebuild the forearm: {exc}")
