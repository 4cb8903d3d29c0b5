"""Skin wrinkles: a Cloth modifier on the skin surface, after skinning and pose correctives.

``set_wrinkles(arm, True)`` sets the simulation up on a hand; ``set_wrinkles(arm, False)``
removes everything it added, so the skin evaluates exactly as before. Baking is in
``rendering/wrinkle_bake.py``, the Geometry Nodes groups around the cloth in
``rendering/wrinkle_nodes.py``. See docs/WRINKLES.md.

What is added (all named here, nothing else is touched):

- on the skin: the Cloth modifier ``MODIFIER`` at the end of the stack (after the shape keys,
  the Armature modifier and the optional collision Shrinkwrap), between two small Geometry
  Nodes modifiers: ``STORE_MODIFIER`` records the plain skinned positions just before the
  cloth, ``LIMIT_MODIFIER`` after it caps each vertex's cloth offset at ``MAX_OFFSET`` (a
  safety net: the skin never leaves the plain surface by more than that) and drops the
  attribute again; the pin vertex group
  ``PIN_GROUP`` (``nimble_addon.wrinkle_weights.pin_weights``); the vertex group
  ``NOCOLLIDE_GROUP`` (the fully pinned vertices: triangles made of them are left out of
  object collisions, which keeps collision cheap); the vertex group ``NOSELF_GROUP``
  (everything outside the purlicue web, left out of self-collisions, the costliest part); a
  muted shape key ``REST_KEY`` holding the unposed, shaped skin (the cloth's rest lengths come
  from it, so a posed still frame folds too);
- a Collision modifier ``COLLIDER_MODIFIER`` on the hand's muscle and bone meshes (an existing
  collision modifier is reused and left in place);
- a collection ``<hand> Wrinkle Colliders`` (not linked to the scene, kept in saved files by a
  fake user) holding those meshes, so a hand's skin collides with its own tissues only.
"""

import numpy as np

import bpy
from mathutils.bvhtree import BVHTree

from ..nimble_addon import MUSCLE_GROUP_NAMES
from ..nimble_addon import wrinkle_weights as ww
from ..nimble_addon.armature import skin_faces
from ..nimble_addon.constants import BONE_HEAD_JOINT, BONE_TAIL_JOINT, blender_to_model
from ..rig.forearm import stump_hidden
from ..rig.models import get_model
from ..rig.side import axes, bone_names
from ..rig.util import hand_meshes
from .wrinkle_nodes import (
    FINAL_COLLISION_MODIFIER,
    MAX_OFFSET,
    MODIFIER,
    remove_limit_modifiers,
    set_final_collision,
    set_limit_modifiers,
)

#: skin closer than this (m) to a muscle or bone at rest starts inside the collision envelope
#: (cloth distance + collider thickness, 2 mm at Blender's minimums), where Blender's
#: response pushes the wrong way; such skin is left out of object collisions and held by a
#: pin spring of at least NEAR_COLLIDER_PIN instead
NEAR_COLLIDER = 0.0025
NEAR_COLLIDER_PIN = 0.5
COLLIDER_MODIFIER = "NIMBLE Wrinkle Collider"
PIN_GROUP = "nimble_wrinkle_pin"
NOCOLLIDE_GROUP = "nimble_wrinkle_pinned"
NOSELF_GROUP = "nimble_wrinkle_no_self"
REST_KEY = "nimble_wrinkle_rest"
COLLECTION_SUFFIX = " Wrinkle Colliders"
#: custom property on tissue meshes whose collision modifier we added (and so remove again)
_ADDED_COLLIDER = "nimble_wrinkle_collider"
#: the skin's record of what its bake was made from (``wrinkle_bake``)
BAKE_PROP = "nimble_wrinkle_bake"

#: Skin-like cloth parameters (Blender units: metres, kilograms, 24 fps). See docs/WRINKLES.md.
SKIN_PARAMETERS = {
    "quality": 5,                 # solver steps per frame
    "mass": 0.02,                 # kg per vertex (effective; scaled for stability, see docs)
    "air_damping": 5.0,           # skin moves in tissue, not air: strong velocity damping
    "tension_stiffness": 40.0,    # stretch resistance (skin stretches little)
    "compression_stiffness": 40.0,  # compression resistance: compressed skin buckles -> folds
    "shear_stiffness": 10.0,
    "bending_stiffness": 0.05,    # skin is thin and bends easily: fine folds
    "tension_damping": 5.0,
    "compression_damping": 5.0,
    "shear_damping": 5.0,
    "bending_damping": 0.5,
    "shrink_min": 0.0,            # pre-tension: rest lengths this much shorter than the rest skin
    "pin_stiffness": 50.0,        # spring to the skinned surface (x the pin weight): the
                                  # subcutaneous tissue that keeps skin from sinking in
    "bending_model": "ANGULAR",
    "use_dynamic_mesh": False,    # rest lengths stay those of the unposed skin
    "use_pressure": False,        # tried: volume pressure did not stop the web sinking in
    "use_internal_springs": False,  # tried: helped less than the pin springs, and slower
}
COLLISION_PARAMETERS = {
    "use_collision": True,
    "distance_min": 0.001,        # 1 mm from the muscles and bones (Blender's minimum)
    "collision_quality": 2,
    "use_self_collision": True,
    "self_distance_min": 0.001,   # 1 mm between skin layers in a fold (Blender's minimum)
    "friction": 2.0,
}
COLLIDER_PARAMETERS = {
    "thickness_outer": 0.001,     # Blender's minimum
    "use_culling": False,         # culling pushed skin near the bones inwards (measured)
    "thickness_inner": 0.002,
    "cloth_friction": 2.0,
    "damping": 0.5,
}

def to_model(points_blender, arm):
    """(..., 3) Blender coordinates (object space of the hand ``arm``'s meshes) -> model mm of
    the right hand: a left hand's points come back to the right hand it mirrors, as
    ``wrinkle_weights`` expects."""
    return blender_to_model(points_blender, axes(arm))


# --------------------------------------------------------------------------- lookup
def skin_of(arm):
    skin = hand_meshes(arm).get("skin")
    if skin is None:
        raise ValueError(f"{arm.name!r} has no skin mesh: wrinkles need the skin tissue")
    return skin


def wrinkle_modifier(arm):
    """The hand's cloth modifier, or None when wrinkles are off."""
    skin = hand_meshes(arm).get("skin")
    return None if skin is None else skin.modifiers.get(MODIFIER)


def is_enabled(arm):
    return wrinkle_modifier(arm) is not None


# --------------------------------------------------------------------------- geometry in
def _co(mesh_or_key_data, n):
    out = np.empty(3 * n, dtype=np.float32)
    mesh_or_key_data.foreach_get("co", out)
    return out.reshape(n, 3).astype(np.float64)


def _faces(me):
    n = len(me.polygons)
    tot = np.empty(n, dtype=np.int32)
    me.polygons.foreach_get("loop_total", tot)
    loops = np.empty(len(me.loops), dtype=np.int32)
    me.loops.foreach_get("vertex_index", loops)
    if n and np.all(tot == 3):
        return loops.reshape(-1, 3)
    start = np.empty(n, dtype=np.int32)
    me.polygons.foreach_get("loop_start", start)
    tris = []
    for s, t in zip(start, tot):  # fan-triangulate the rare non-triangles
        for k in range(1, t - 1):
            tris.append((loops[s], loops[s + k], loops[s + k + 1]))
    return np.array(tris, dtype=np.int64).reshape(-1, 3)


def rest_skin(arm, skin):
    """(N, 3) the unposed skin at the hand's current β, Blender coordinates: the Basis key
    plus the β keys (``beta_XX``) at the hand's β (or at their current values)."""
    me = skin.data
    n = len(me.vertices)
    keys = me.shape_keys
    if keys is None:
        return _co(me.vertices, n)
    basis = keys.reference_key
    co = _co(basis.data, n)
    beta = None
    props = getattr(arm, "nimble", None)
    if props is not None and getattr(props, "is_hand", False):
        beta = np.array(props.beta)
    for kb in keys.key_blocks:
        if not kb.name.startswith("beta_") or kb.mute:
            continue
        try:
            value = float(beta[int(kb.name[5:])]) if beta is not None else kb.value
        except (ValueError, IndexError):
            value = kb.value
        if value:
            co += value * (_co(kb.data, n) - _co(kb.relative_key.data, n))
    return co


def rest_joints(arm):
    """(25, 3) the armature's rest joints, Blender coordinates (heads and tails of the 20
    bones, in the armature object's space)."""
    j = np.zeros((25, 3))
    bones = arm.data.bones

    for i, name in enumerate(bone_names(arm)):
        b = bones.get(name)
        if b is None:
            raise ValueError(f"{arm.name!r}: bone {name!r} missing; not a NIMBLE hand armature")
        j[BONE_HEAD_JOINT[i]] = tuple(b.head_local)
        j[BONE_TAIL_JOINT[i]] = tuple(b.tail_local)
    return j


def _palmar_points(arm):
    """Vertices (model mm) of the palmar muscle groups, when the hand has muscles."""
    muscle = hand_meshes(arm).get("muscle")
    if muscle is None:
        return None
    me = muscle.data
    attr = me.attributes.get("nimble_group")
    if attr is None:
        return None
    n = len(me.vertices)
    groups = np.empty(n, dtype=np.int32)
    attr.data.foreach_get("value", groups)
    wanted = [MUSCLE_GROUP_NAMES.index(g) for g in ww.PALMAR_MUSCLES]
    sel = np.isin(groups, wanted)
    return to_model(_co(me.vertices, n)[sel], arm) if sel.any() else None


def _surface_mask(skin):
    attr = skin.data.attributes.get("nimble_surface")
    if attr is None:
        return None
    out = np.empty(len(skin.data.vertices), dtype=bool)
    attr.data.foreach_get("value", out)
    return out


def compute_pin_weights(arm, floor=ww.PIN_FLOOR):
    """(N,) pin weights for the hand's skin (``wrinkle_weights.pin_weights`` on the rest skin
    and rest joints, mapped to model mm)."""
    skin = skin_of(arm)
    v = to_model(rest_skin(arm, skin), arm)
    joints = to_model(rest_joints(arm), arm)
    return ww.pin_weights(v, _whole_skin_faces(arm, skin), joints, _surface_mask(skin),
                          _palmar_points(arm), floor=floor)


def _whole_skin_faces(arm, skin):
    """(F, 3) the skin's faces including the stump's (out of the mesh while the hand has a
    forearm), so the pin map does not depend on the forearm."""
    model = get_model(arm.nimble.model_path)
    if stump_hidden(skin.data, model):
        return skin_faces(model, axes(arm))[0]
    return _faces(skin.data)


def _rest_co(obj):
    me = obj.data
    keys = me.shape_keys
    src = me.vertices if keys is None else keys.reference_key.data
    return _co(src, len(me.vertices))


def near_colliders(arm, skin=None, distance=NEAR_COLLIDER):
    """(N,) bool: skin surface vertices within ``distance`` (m) of the hand's muscle or bone
    surface in the rest pose."""
    skin = skin or skin_of(arm)
    co = _rest_co(skin)
    faces = _faces(skin.data)
    on_face = np.zeros(len(co), dtype=bool)
    on_face[faces.ravel()] = True
    near = np.zeros(len(co), dtype=bool)
    idx = np.flatnonzero(on_face)
    for tissue, obj in hand_meshes(arm).items():
        if tissue not in ("muscle", "bone") or not len(obj.data.polygons):
            continue
        d = surface_distances(co[idx], _rest_co(obj), _faces(obj.data))
        near[idx[d < distance]] = True
    return near


def compute_self_collision_mask(arm):
    """(N,) bool: the skin vertices that take part in self-collision (the purlicue web)."""
    skin = skin_of(arm)
    return ww.self_collision_mask(to_model(rest_skin(arm, skin), arm),
                                  to_model(rest_joints(arm), arm))


# --------------------------------------------------------------------------- set up / remove
def _set_group(obj, name, weights):
    vg = obj.vertex_groups.get(name)
    if vg is not None:
        obj.vertex_groups.remove(vg)
    vg = obj.vertex_groups.new(name=name)
    weights = np.asarray(weights, dtype=np.float64)
    # group identical weights to keep the number of calls small
    quant = np.round(weights, 4)
    for val in np.unique(quant):
        if val <= 0.0:
            continue
        vg.add(np.flatnonzero(quant == val).tolist(), float(val), "REPLACE")
    return vg


def set_rest_key(arm, skin):
    """Create or refresh ``REST_KEY`` (value 0: no effect on the evaluated mix)."""
    co = rest_skin(arm, skin)
    keys = skin.data.shape_keys
    if keys is None:
        return None  # no shape keys: the mesh itself is the rest shape
    kb = keys.key_blocks.get(REST_KEY)
    if kb is None:
        kb = skin.shape_key_add(name=REST_KEY, from_mix=False)
        kb.relative_key = keys.reference_key
    kb.value = 0.0
    kb.mute = True  # never part of the mix; the cloth reads its coordinates directly
    kb.data.foreach_set("co", co.astype(np.float32).ravel())
    return kb


def _collider_collection(arm, create=True):
    name = arm.name + COLLECTION_SUFFIX
    coll = bpy.data.collections.get(name)
    if coll is None and create:
        coll = bpy.data.collections.new(name)
        # not linked to the scene (its objects are already there); the fake user keeps it in
        # saved files (the cloth's pointer alone does not)
        coll.use_fake_user = True
    return coll


def enable_wrinkles(arm, pin_weights=None, frame_start=None, frame_end=None,
                    max_offset=MAX_OFFSET, self_collision=None, pin_floor=ww.PIN_FLOOR,
                    **overrides):
    """Set up (or refresh) the cloth simulation on the hand's skin; returns the modifier.

    pin_weights: (N,) to use instead of the computed map (stand-ins, experiments).
    pin_floor: the lowest pin weight of the computed map (``wrinkle_weights.PIN_FLOOR``).
    self_collision: (N,) bool, the vertices that self-collide (default: the purlicue web for a
    hand with computed weights, every free vertex with given ``pin_weights``).
    frame_start/end: the simulation range (default: the scene's). max_offset: cap (m) on how
    far the cloth may move a vertex from its plain position (None: no cap). overrides: cloth
    settings (keys of ``SKIN_PARAMETERS``) or collision settings (``COLLISION_PARAMETERS``).
    """
    skin = skin_of(arm)
    scene = bpy.context.scene
    cloth_over = {k: v for k, v in overrides.items() if k in SKIN_PARAMETERS}
    coll_over = {k: v for k, v in overrides.items() if k in COLLISION_PARAMETERS}
    unknown = set(overrides) - set(cloth_over) - set(coll_over)
    if unknown:
        raise TypeError(f"unknown wrinkle settings: {sorted(unknown)}")
    pin = compute_pin_weights(arm, pin_floor) if pin_weights is None \
        else np.asarray(pin_weights, float)
    if pin.shape != (len(skin.data.vertices),):
        raise ValueError(f"pin_weights: expected {len(skin.data.vertices)} values, got {pin.shape}")
    pin = np.clip(pin, 0.0, 1.0)
    if self_collision is None:
        self_collision = compute_self_collision_mask(arm) if pin_weights is None else pin < 0.999
    self_collision = np.asarray(self_collision, dtype=bool) & (pin < 0.999)
    near = near_colliders(arm, skin)
    pin = np.where(near, np.maximum(pin, NEAR_COLLIDER_PIN), pin)
    _set_group(skin, PIN_GROUP, pin)
    _set_group(skin, NOCOLLIDE_GROUP, ((pin >= 0.999) | near).astype(np.float64))
    _set_group(skin, NOSELF_GROUP, (~self_collision).astype(np.float64))
    rest_kb = set_rest_key(arm, skin)

    existing = skin.modifiers.get(MODIFIER)
    coll = existing.collision_settings.collection if existing is not None else None
    coll = coll or _collider_collection(arm)
    for tissue, obj in hand_meshes(arm).items():
        if tissue not in ("muscle", "bone"):
            continue
        col_mod = next((m for m in obj.modifiers if m.type == "COLLISION"), None)
        if col_mod is None:
            obj.modifiers.new(COLLIDER_MODIFIER, "COLLISION")
            obj[_ADDED_COLLIDER] = True
            for k, v in COLLIDER_PARAMETERS.items():
                setattr(obj.collision, k, v)
        if coll.objects.get(obj.name) is None:
            coll.objects.link(obj)

    mod = skin.modifiers.get(MODIFIER)
    if mod is None:
        mod = skin.modifiers.new(MODIFIER, "CLOTH")
    # last in the stack: after the Armature modifier and the optional collision Shrinkwrap
    index = list(skin.modifiers).index(mod)
    if index != len(skin.modifiers) - 1:
        skin.modifiers.move(index, len(skin.modifiers) - 1)
    set_limit_modifiers(skin, max_offset)
    set_final_collision(arm, skin)
    s, c = mod.settings, mod.collision_settings
    for k, v in {**SKIN_PARAMETERS, **cloth_over}.items():
        setattr(s, k, v)
    s.vertex_group_mass = PIN_GROUP
    s.effector_weights.gravity = 0.0  # skin is held by the tissue under it
    s.rest_shape_key = rest_kb if rest_kb is not None else None
    for k, v in {**COLLISION_PARAMETERS, **coll_over}.items():
        setattr(c, k, v)
    c.collection = coll
    # these groups *exclude*: triangles with all vertices in them do not collide
    c.vertex_group_object_collisions = NOCOLLIDE_GROUP
    c.vertex_group_self_collisions = NOSELF_GROUP
    pc = mod.point_cache
    pc.frame_start = int(scene.frame_start if frame_start is None else frame_start)
    pc.frame_end = int(scene.frame_end if frame_end is None else frame_end)
    skin.update_tag()
    return mod


def enable_with_collision(arm):
    """Wrinkles as the renderers use them: the rig's skin-muscle collision on *in the
    viewport too* (the cloth is baked through the viewport evaluation, which skips the
    render-only collision), so the cloth starts from skin outside the muscles; then
    ``use_wrinkles`` (its update sets the cloth up)."""
    props = arm.nimble
    props.use_collision = True
    props.collision_in_viewport = True
    props.use_wrinkles = True


def disable_wrinkles(arm):
    """Remove everything ``enable_wrinkles`` added; the skin evaluates exactly as before."""
    meshes = hand_meshes(arm)
    skin = meshes.get("skin")
    coll = None
    if skin is not None:
        mod = skin.modifiers.get(MODIFIER)
        if mod is not None:
            coll = mod.collision_settings.collection  # found even if the hand was renamed
            skin.modifiers.remove(mod)
        remove_limit_modifiers(skin)
        final = skin.modifiers.get(FINAL_COLLISION_MODIFIER)
        if final is not None:
            skin.modifiers.remove(final)
        for name in (PIN_GROUP, NOCOLLIDE_GROUP, NOSELF_GROUP):
            vg = skin.vertex_groups.get(name)
            if vg is not None:
                skin.vertex_groups.remove(vg)
        keys = skin.data.shape_keys
        kb = None if keys is None else keys.key_blocks.get(REST_KEY)
        if kb is not None:
            active = skin.active_shape_key_index
            skin.shape_key_remove(kb)
            skin.active_shape_key_index = min(active, len(skin.data.shape_keys.key_blocks) - 1)
        if BAKE_PROP in skin:
            del skin[BAKE_PROP]
        skin.update_tag()
    for obj in meshes.values():
        if obj.get(_ADDED_COLLIDER):
            col_mod = obj.modifiers.get(COLLIDER_MODIFIER)
            if col_mod is not None:
                obj.modifiers.remove(col_mod)
            del obj[_ADDED_COLLIDER]
            obj.update_tag()
    coll = coll or _collider_collection(arm, create=False)
    if coll is not None and coll.name.endswith(COLLECTION_SUFFIX):
        bpy.data.collections.remove(coll)


def set_wrinkles(arm, value, **kwargs):
    """Turn a hand's wrinkles on (set up the cloth) or off (remove it, restoring the plain
    skin exactly). Called by ``armature.nimble.use_wrinkles``'s update."""
    if value:
        return enable_wrinkles(arm, **kwargs)
    disable_wrinkles(arm)
    return None


# --------------------------------------------------------------------------- measuring
def evaluated_co(obj, depsgraph=None):
    """(N, 3) evaluated vertex positions of a mesh object (object space)."""
    dg = depsgraph or bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(dg)
    me = ev.to_mesh()
    try:
        out = np.empty(3 * len(me.vertices), dtype=np.float32)
        me.vertices.foreach_get("co", out)
    finally:
        ev.to_mesh_clear()
    return out.reshape(-1, 3).astype(np.float64)


def surface_distances(points, surface_co, faces):
    """(M,) distances from points to the triangle surface (surface_co, faces), same units."""
    tree = BVHTree.FromPolygons(np.asarray(surface_co).tolist(), np.asarray(faces).tolist())
    return np.array([tree.find_nearest(p)[3] for p in np.asarray(points)], dtype=np.float64)


def compare(arm, plain, cloth, region=None):
    """The checks' numbers for one frame: plain and cloth evaluated skins (N, 3), Blender
    coordinates. region: (N,) bool for the fold measure (default: the purlicue, see
    ``wrinkle_weights.purlicue_region``). Returns a dict (mm)."""
    meshes = hand_meshes(arm)
    skin = meshes["skin"]
    faces = _faces(skin.data)
    # the surface: vertices in a face (with a forearm the stump's vertices are in none) and,
    # when the mesh says so, on the outside
    surf = np.zeros(len(plain), dtype=bool)
    surf[faces.ravel()] = True
    outside = _surface_mask(skin)
    if outside is not None:
        surf &= outside
    if region is None:
        region = ww.purlicue_region(to_model(rest_skin(arm, skin), arm),
                                    to_model(rest_joints(arm), arm))
        region = region & surf
    out = {
        "fold_depth_plain_mm": ww.fold_depth(to_model(plain, arm), faces, region),
        "fold_depth_cloth_mm": ww.fold_depth(to_model(cloth, arm), faces, region),
        "region_vertices": int(np.count_nonzero(region)),
        "finite": bool(np.all(np.isfinite(cloth))),
    }
    moved = np.flatnonzero(surf & np.any(cloth != plain, axis=1))
    dev = surface_distances(cloth[moved], plain, faces) if len(moved) else np.zeros(1)
    out["max_offset_from_plain_surface_mm"] = float(dev.max() * 1000.0)
    out["max_vertex_offset_mm"] = float(np.linalg.norm(cloth - plain, axis=1).max() * 1000.0)
    muscle = meshes.get("muscle")
    if muscle is not None:
        mco, mf = evaluated_co(muscle), _faces(muscle.data)
        out["skin_vertices_inside_muscle_cloth"] = int(
            ww.points_inside(cloth[surf], mco, mf, margin=0.001).sum())
        out["skin_vertices_inside_muscle_plain"] = int(
            ww.points_inside(plain[surf], mco, mf, margin=0.001).sum())
    return out
