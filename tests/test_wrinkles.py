"""Skin wrinkles: the pin weight map and the fold measure (numpy), the cloth set-up,
bake and exact restore on a stand-in finger (always runs with bpy), the operator on a toy
hand, and the checks on the packaged hand's thumb-adduction sequence (skips until the
packaged model is built).

The checks at the last frame of a bend / adduction sequence: the fold is deeper with cloth
than without (``wrinkle_weights.fold_depth``); every cloth vertex is within 4 mm of the plain
skinned surface; no NaN; no skin surface vertex inside a muscle; turning wrinkles off gives
the plain result back exactly. Tests use few frames and low solver quality; the benchmark
(benchmarks/bench_wrinkles.py) measures the real settings.
"""

import importlib

import numpy as np
import pytest

from nimble_addon import wrinkle_weights as ww
from nimble_addon.constants import blender_to_model

MAX_DEVIATION_MM = 4.0


# --------------------------------------------------------------------------- numpy only
def _grid(n=21, size=20.0, ripple=0.0, waves=4):
    x, y = np.meshgrid(np.linspace(0, size, n), np.linspace(0, size, n))
    z = ripple * np.sin(2 * np.pi * waves * x / size)
    v = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    f = []
    for i in range(n - 1):
        for j in range(n - 1):
            a = i * n + j
            f += [(a, a + 1, a + n + 1), (a, a + n + 1, a + n)]
    return v, np.array(f)


def test_fold_depth_is_zero_on_a_plane_and_grows_with_the_ripple():
    v, f = _grid()
    inner = np.all((v[:, :2] > 4) & (v[:, :2] < 16), axis=1)
    flat = ww.fold_depth(v, f, inner)
    small = ww.fold_depth(_grid(ripple=0.3)[0], f, inner)
    big = ww.fold_depth(_grid(ripple=1.0)[0], f, inner)
    assert flat < 1e-9
    assert 0 < small < big
    # the measure is in mm and roughly the ripple's RMS (0.707 x amplitude) for fine ripples
    assert 0.3 < big < 1.0


def test_fold_depth_ignores_smooth_bending():
    # a gently curved cylinder patch scores far less than a wrinkled one of the same size
    v, f = _grid()
    curved = v.copy()
    curved[:, 2] = 0.01 * (v[:, 0] - 10) ** 2
    inner = np.all((v[:, :2] > 4) & (v[:, :2] < 16), axis=1)
    assert ww.fold_depth(curved, f, inner) < 0.2 * ww.fold_depth(_grid(ripple=0.5)[0], f, inner)


def test_winding_numbers_inside_and_outside_a_closed_box():
    from toy_model import BOX_FACES

    corners = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                        [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=float) * 10
    pts = np.array([[5, 5, 5], [15, 5, 5], [5, 5, -1], [9.9, 0.1, 5]])
    inside = ww.points_inside(pts, corners, BOX_FACES)
    assert inside.tolist() == [True, False, False, True]


def test_pin_weights_on_the_toy_model(toy_official_folder):
    import nimble_addon

    model = nimble_addon.load_model(toy_official_folder)
    skin = model.vert[model.tissue_slices["skin"]]
    joints = model.rest_joints()[0]
    pin = ww.pin_weights(skin, model.skin_f, joints, model.skin_v_surface_mask)
    assert pin.shape == (len(skin),)
    assert np.all((pin >= 0) & (pin <= 1))
    assert np.all(pin[~model.skin_v_surface_mask] == 1.0)  # the interior is always pinned
    assert np.isclose(pin.min(), ww.PIN_FLOOR) and (pin == 1.0).any()
    # the free part includes the skin near the thumb-index web
    web = ww.purlicue_region(skin, joints)
    assert web.any() and pin[web].mean() < pin.mean()


def _packaged_model():
    from blender_helpers import packaged_model_available

    if not packaged_model_available():
        pytest.skip("the packaged model nimble_addon/data/nimble_model.npz is not built yet")
    import nimble_addon

    return nimble_addon.load_model()


def test_pin_weights_on_the_packaged_hand_free_where_skin_folds():
    model = _packaged_model()
    skin = model.vert[model.tissue_slices["skin"]]
    joints = model.rest_joints()[0]
    surf = np.asarray(model.skin_v_surface_mask, dtype=bool)
    pin = ww.pin_weights(skin, model.skin_f, joints, surf)
    web = ww.purlicue_region(skin, joints, radius=8.0) & surf
    assert web.sum() > 20
    assert pin[web].mean() < ww.PIN_FLOOR + 0.1, "the purlicue must be free to fold"
    # fingertips (near the _end joints) and the wrist stay pinned
    for tip in (4, 9, 14, 19, 24):
        near = (np.linalg.norm(skin - joints[tip], axis=1) < 6) & surf
        if near.any():
            assert pin[near].min() > 0.99, tip
    wrist = (np.linalg.norm(skin - joints[0], axis=1) < 10) & surf
    if wrist.any():
        assert pin[wrist].mean() > 0.9
    assert 0.05 < np.mean(pin[surf] < 0.999) < 0.7  # a part, not all, of the skin is free


# --------------------------------------------------------------------------- Blender
from blender_helpers import (  # noqa: E402,F401 - fixtures
    addon,
    addon_zip,
    clear_scene,
    requires_bpy,
    toy_packaged_file,
)


def _bake(W):
    return importlib.import_module(W.__name__.rpartition(".")[0] + ".wrinkle_bake")


def _nodes(W):
    return importlib.import_module(W.__name__.rpartition(".")[0] + ".wrinkle_nodes")


@pytest.fixture
def W(addon):
    clear_scene()
    yield importlib.import_module(addon.__name__ + ".rendering.wrinkles")
    clear_scene()


def _surface_distance(points, plain, faces):
    from mathutils.bvhtree import BVHTree

    tree = BVHTree.FromPolygons(plain.tolist(), faces.tolist())
    return np.array([tree.find_nearest(p)[3] for p in points])


def _state(obj):
    """What enabling wrinkles may touch on an object, comparably."""
    keys = obj.data.shape_keys
    return {
        "modifiers": [(m.name, m.type) for m in obj.modifiers],
        "groups": [g.name for g in obj.vertex_groups],
        "keys": [] if keys is None else [k.name for k in keys.key_blocks],
        "props": sorted(k for k in obj.keys() if not k.startswith("_")),
    }


@requires_bpy
def test_standin_cloth_folds_within_limits_and_turns_off_exactly(W):
    import bpy

    import wrinkle_standin as S

    arm, skin, muscle, bone = S.build_standin()
    S.animate_bend(arm, np.radians(40), 1, 12)
    scene = bpy.context.scene
    scene.frame_set(12)
    plain = S.evaluated_co(skin)
    before = {o.name: _state(o) for o in (skin, muscle, bone)}
    n_coll = len(bpy.data.collections)

    W.set_wrinkles(arm, True, pin_weights=S.free_weights(skin), quality=3)
    mods = [m.name for m in skin.modifiers]
    # after skinning; the skin-muscle collision once more at the very end
    assert mods[-4:] == [_nodes(W).STORE_MODIFIER, W.MODIFIER, _nodes(W).LIMIT_MODIFIER,
                         W.FINAL_COLLISION_MODIFIER]
    assert mods.index("NIMBLE Armature") < mods.index(W.MODIFIER)
    mod = W.wrinkle_modifier(arm)
    assert mod.settings.vertex_group_mass == W.PIN_GROUP
    assert mod.collision_settings.use_collision and mod.collision_settings.use_self_collision
    assert mod.settings.effector_weights.gravity == 0
    assert mod.settings.rest_shape_key.name == W.REST_KEY
    for obj in (muscle, bone):
        assert any(m.type == "COLLISION" for m in obj.modifiers)
        assert obj.name in mod.collision_settings.collection.objects

    _bake(W).bake_wrinkles(arm, 1, 12)
    assert mod.point_cache.is_baked and _bake(W).is_baked_for_frame(arm, 12)
    scene.frame_set(12)
    cloth = S.evaluated_co(skin)
    faces = W._faces(skin.data)
    region = S.fold_region(skin)
    assert np.all(np.isfinite(cloth))
    depth_plain = ww.fold_depth(plain * 1000, faces, region)
    depth_cloth = ww.fold_depth(cloth * 1000, faces, region)
    assert depth_cloth > 1.5 * depth_plain, (depth_plain, depth_cloth)
    assert _surface_distance(cloth, plain, faces).max() * 1000 < MAX_DEVIATION_MM
    muscle_co = S.evaluated_co(muscle)
    assert not ww.points_inside(cloth, muscle_co, W._faces(muscle.data)).any()
    pinned = S.free_weights(skin) >= 0.999
    assert np.array_equal(cloth[pinned], plain[pinned])  # pinned skin follows exactly

    W.set_wrinkles(arm, False)
    scene.frame_set(12)
    assert np.array_equal(S.evaluated_co(skin), plain)
    assert {o.name: _state(o) for o in (skin, muscle, bone)} == before
    assert len(bpy.data.collections) == n_coll


@requires_bpy
def test_still_frame_bake_is_redone_when_the_pose_changes(W):
    import bpy

    import wrinkle_standin as S

    arm, skin, muscle, bone = S.build_standin(n_around=24, n_along=30)
    scene = bpy.context.scene
    scene.frame_start = scene.frame_end = 1
    S.bend(arm, np.radians(40))
    W.enable_wrinkles(arm, pin_weights=S.free_weights(skin), quality=2)
    assert _bake(W).ensure_baked_for_frame(arm, 1, settle_frames=6)
    pc = W.wrinkle_modifier(arm).point_cache
    assert (pc.frame_start, pc.frame_end) == (-5, 1) and pc.is_baked
    assert not _bake(W).ensure_baked_for_frame(arm, 1, settle_frames=6)  # nothing changed
    S.bend(arm, np.radians(20))
    assert not _bake(W).is_baked_for_frame(arm, 1)
    assert _bake(W).ensure_baked_for_frame(arm, 1, settle_frames=6)
    assert _bake(W).ensure_scene_baked(scene, [1]) == []
    assert _bake(W).bake_before_render(scene) == []  # the renderers' hook: nothing to do
    S.bend(arm, np.radians(30))
    assert _bake(W).bake_before_render(scene) == [arm]  # a new pose: baked again
    scene.frame_set(1)
    assert np.all(np.isfinite(S.evaluated_co(skin)))


@requires_bpy
def test_operator_and_property_on_a_toy_hand(W, toy_packaged_file):
    import bpy

    assert bpy.ops.nimble.add_hand(model_path=str(toy_packaged_file)) == {"FINISHED"}
    arm = bpy.context.view_layer.objects.active
    skin = W.skin_of(arm)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 4

    def evaluated():
        dg = bpy.context.evaluated_depsgraph_get()
        ev = skin.evaluated_get(dg)
        me = ev.to_mesh()
        co = np.array([v.co[:] for v in me.vertices])
        ev.to_mesh_clear()
        return co

    plain = evaluated()
    before = _state(skin)
    assert bpy.ops.nimble.bake_wrinkles() == {"FINISHED"}
    assert arm.nimble.use_wrinkles and W.is_enabled(arm)
    assert W.wrinkle_modifier(arm).point_cache.is_baked
    pin = np.zeros(len(skin.data.vertices))
    vg = skin.vertex_groups[W.PIN_GROUP]
    for v in skin.data.vertices:
        for g in v.groups:
            if g.group == vg.index:
                pin[v.index] = g.weight
    expected = W.compute_pin_weights(arm)
    expected = np.where(W.near_colliders(arm), np.maximum(expected, W.NEAR_COLLIDER_PIN), expected)
    assert np.allclose(pin, expected, atol=2e-4)
    scene.frame_set(4)
    assert np.all(np.isfinite(evaluated()))
    assert bpy.ops.nimble.free_wrinkles() == {"FINISHED"}
    arm.nimble.use_wrinkles = False
    scene.frame_set(1)
    assert not W.is_enabled(arm)
    assert np.array_equal(evaluated(), plain)
    assert _state(skin) == before


# --------------------------------------------------------------------------- packaged hand
N_FRAMES = 8


@pytest.fixture
def adducted_hand(W):
    """The packaged hand keyed from ``flat`` (frame 1) to ``thumb_adduction`` (N_FRAMES)."""
    import bpy

    _packaged_model()
    assert bpy.ops.nimble.add_hand() == {"FINISHED"}
    arm = bpy.context.view_layer.objects.active
    anim = importlib.import_module(W.__name__.rpartition(".")[0].rpartition(".")[0]
                                   + ".rig.animation")
    names = anim.preset_names(arm)
    if "thumb_adduction" not in names or "flat" not in names:
        pytest.skip(f"the packaged pose library lacks flat / thumb_adduction ({names})")
    anim.animate_presets(arm, ["flat", "thumb_adduction"], frame_start=1,
                         frame_step=N_FRAMES - 1)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, N_FRAMES
    return arm


def _evaluated(obj):
    import bpy

    dg = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(dg)
    me = ev.to_mesh()
    co = np.empty(3 * len(me.vertices), dtype=np.float32)
    me.vertices.foreach_get("co", co)
    ev.to_mesh_clear()
    return co.reshape(-1, 3).astype(np.float64)


@requires_bpy
def test_packaged_thumb_adduction_purlicue_folds(W, adducted_hand):
    import bpy

    arm = adducted_hand
    scene = bpy.context.scene
    meshes = {c["nimble_tissue"]: c for c in arm.children if "nimble_tissue" in c}
    skin, muscle = meshes["skin"], meshes["muscle"]
    # the cloth starts from the skin kept outside the muscles (the modifier stack: skinning,
    # correctives, collision, cloth); LBS + correctives alone leave a few vertices inside
    arm.nimble.use_collision = True
    arm.nimble.collision_in_viewport = True
    scene.frame_set(N_FRAMES)
    plain = _evaluated(skin)
    before = _state(skin)

    arm.nimble.use_wrinkles = True
    assert W.is_enabled(arm)
    _bake(W).bake_wrinkles(arm, 1, N_FRAMES)
    scene.frame_set(N_FRAMES)
    cloth = _evaluated(skin)
    assert np.all(np.isfinite(cloth))

    faces = W._faces(skin.data)
    surf = W._surface_mask(skin)
    on_face = np.zeros(len(surf), dtype=bool)
    on_face[faces.ravel()] = True  # (a forearm takes the stump's faces out)
    surf &= on_face
    rest_mm = blender_to_model(W.rest_skin(arm, skin))
    joints_mm = blender_to_model(W.rest_joints(arm))
    region = ww.purlicue_region(rest_mm, joints_mm) & surf
    d_plain = ww.fold_depth(blender_to_model(plain), faces, region)
    d_cloth = ww.fold_depth(blender_to_model(cloth), faces, region)
    print(f"purlicue fold depth: plain {d_plain:.3f} mm, cloth {d_cloth:.3f} mm")
    assert d_cloth > d_plain

    dev = _surface_distance(cloth[surf], plain, faces) * 1000
    assert dev.max() < MAX_DEVIATION_MM, dev.max()
    muscle_co = _evaluated(muscle)
    inside = ww.points_inside(cloth[surf], muscle_co, W._faces(muscle.data), margin=0.001)
    assert not inside.any(), f"{inside.sum()} skin vertices inside a muscle"

    arm.nimble.use_wrinkles = False
    scene.frame_set(N_FRAMES)
    assert np.array_equal(_evaluated(skin), plain)
    assert _state(skin) == before
