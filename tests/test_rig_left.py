"""Left hands in Blender: bones ``<bone>.L``, the mirrored model -> Blender map, geometry equal
to ``forward(side="left")`` within 0.01 mm through the properties and bone by bone, the same
anatomical pose for the same θ, outward faces."""

import numpy as np
import pytest

from blender_helpers import (  # noqa: F401 - fixtures
    add_hand,
    addon,
    addon_zip,
    bpy_clean,
    geometry_errors,
    requires_bpy,
    rig,
    toy_packaged_file,
)

pytestmark = requires_bpy
TOL_MM = 0.01


def _signed_volume(obj):
    import bpy

    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    me = ev.to_mesh()
    try:
        co = np.empty(3 * len(me.vertices), np.float32)
        me.vertices.foreach_get("co", co)
        co = co.reshape(-1, 3).astype(np.float64)
        me.calc_loop_triangles()
        tri = np.empty(3 * len(me.loop_triangles), np.int32)
        me.loop_triangles.foreach_get("vertices", tri)
        f = tri.reshape(-1, 3)
    finally:
        ev.to_mesh_clear()
    a, b, c = co[f[:, 0]], co[f[:, 1]], co[f[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def test_left_hand_matches_the_core(bpy_clean, addon, toy_packaged_file):
    import nimble_addon

    bpy = bpy_clean
    model = nimble_addon.load_model(toy_packaged_file)
    right = add_hand(bpy, toy_packaged_file, name="Right")
    left = add_hand(bpy, toy_packaged_file, name="Left", side="LEFT")
    side = rig(addon, "side")
    assert side.side_of(left) == "left" and side.side_of(right) == "right"
    assert sorted(b.name for b in left.data.bones) == sorted(n + ".L"
                                                             for n in nimble_addon.BONE_NAMES)
    assert sorted(b.name for b in right.data.bones) == sorted(nimble_addon.BONE_NAMES)
    skin = rig(addon, "util").hand_meshes(left)["skin"]
    assert {g.name for g in skin.vertex_groups} == {n + ".L" for n in nimble_addon.BONE_NAMES}

    params, pose = rig(addon, "params"), rig(addon, "pose")
    rng = np.random.default_rng(13)
    for _ in range(2):
        theta, beta = rng.normal(size=30), rng.normal(size=20)
        root = rng.normal(size=3) * 0.8
        for arm in (right, left):
            params.set_hand_params(arm, theta=theta, beta=beta, root_rotation=root)
        ref = model.forward(theta=theta, beta=beta, root_rotation=root, side="left").vertices[0]
        errs = geometry_errors(addon, left, ref)
        assert set(errs) == {"skin", "muscle", "bone"}
        assert max(errs.values()) < TOL_MM, errs
        # θ is anatomical: both hands read back the same per-bone pose
        np.testing.assert_allclose(pose.current_pose_aa(left), pose.current_pose_aa(right),
                                   atol=1e-5)  # float32 quaternions
        # bone by bone
        q = rng.normal(size=(20, 4))
        q[:, 0] = np.abs(q[:, 0]) + 1.5
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        pose.set_bone_quats(left, q, keep_hemisphere=False)
        bpy.context.view_layer.update()
        aa = pose.current_pose_aa(left)
        ref = model.forward(pose_aa=aa, beta=beta, side="left").vertices[0]
        errs = geometry_errors(addon, left, ref)
        assert max(errs.values()) < TOL_MM, errs
    for arm in (right, left):
        meshes = rig(addon, "util").hand_meshes(arm)
        for tissue in ("skin", "bone"):
            assert _signed_volume(meshes[tissue]) > 0, (arm.name, tissue)


def test_bad_side_leaves_the_scene_unchanged(bpy_clean, addon, toy_packaged_file):
    bpy = bpy_clean
    before = sorted(o.name for o in bpy.data.objects)
    with pytest.raises(TypeError):
        bpy.ops.nimble.add_hand(model_path=str(toy_packaged_file), side="BOTH")
    with pytest.raises(ValueError, match="side"):
        rig(addon, "hand").add_hand(bpy.context, model_path=str(toy_packaged_file), side="up")
    assert sorted(o.name for o in bpy.data.objects) == before


def test_wrinkle_maps_of_a_left_hand_are_the_right_hands(bpy_clean, addon, toy_packaged_file):
    """The cloth set-up reads a left hand back into the right hand's model frame, so its rest
    skin and joints, pin weights and self-collision mask are the right hand's, vertex by
    vertex."""
    import importlib

    bpy = bpy_clean
    W = importlib.import_module(addon.__name__ + ".rendering.wrinkles")
    right = add_hand(bpy, toy_packaged_file, name="Right")
    left = add_hand(bpy, toy_packaged_file, name="Left", side="LEFT")
    beta = np.random.default_rng(5).normal(size=20)
    params = rig(addon, "params")
    for arm in (right, left):
        params.set_hand_params(arm, beta=beta)
    skin = {a: W.skin_of(a) for a in (right, left)}
    to_model = importlib.import_module(addon.__name__ + ".nimble_addon.constants").blender_to_model
    axes = rig(addon, "side").axes
    rest = {a: to_model(W.rest_skin(a, skin[a]), axes(a)) for a in (right, left)}
    joints = {a: to_model(W.rest_joints(a), axes(a)) for a in (right, left)}
    assert np.abs(rest[left] - rest[right]).max() < TOL_MM
    assert np.abs(joints[left] - joints[right]).max() < TOL_MM
    assert np.abs(W.compute_pin_weights(left) - W.compute_pin_weights(right)).max() < 1e-6
    assert np.array_equal(W.compute_self_collision_mask(left),
                          W.compute_self_collision_mask(right))
