"""Evaluated geometry of every tissue equals NimbleModel.forward (0.01 mm), with parameters set
through the properties and with bones posed directly; β keeps pose keys; correctives toggle;
collision; several hands."""

import numpy as np
import pytest

from blender_helpers import (  # noqa: F401 - fixtures
    add_hand,
    addon,
    addon_zip,
    bpy_clean,
    geometry_errors,
    requires_bpy,
    requires_packaged,
    rig,
    toy_packaged_file,
)

pytestmark = requires_bpy
TOL_MM = 0.01


def _check_random(addon, arm, model, rng, n=3):
    params, pose = rig(addon, "params"), rig(addon, "pose")
    for _ in range(n):
        theta, beta = rng.normal(size=30), rng.normal(size=20) * 1.5
        root = rng.normal(size=3) * 0.8
        params.set_hand_params(arm, theta=theta, beta=beta, root_rotation=root)
        ref = model.forward(theta=theta, beta=beta, root_rotation=root).vertices[0]
        errs = geometry_errors(addon, arm, ref)
        assert set(errs) == {"skin", "muscle", "bone"}
        assert max(errs.values()) < TOL_MM, errs
        # the same hand, posed bone by bone (random rotations, any hemisphere)
        q = rng.normal(size=(20, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        q[:, 0] = np.abs(q[:, 0]) + 1.0  # moderate rotations (keep mesh sane)
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        q[rng.random(20) < 0.5] *= -1
        pose.set_bone_quats(arm, q, keep_hemisphere=False)
        arm.update_tag()
        import bpy

        bpy.context.view_layer.update()
        aa = pose.current_pose_aa(arm)
        ref = model.forward(pose_aa=aa, beta=beta).vertices[0]
        errs = geometry_errors(addon, arm, ref)
        assert max(errs.values()) < TOL_MM, errs


def test_geometry_matches_forward_authors_layout(bpy_clean, addon, toy_official_folder):
    import nimble_addon

    model = nimble_addon.load_model(toy_official_folder)
    arm = add_hand(bpy_clean, toy_official_folder)
    # as built: θ = β = 0 is the mean pose of the mean hand
    errs = geometry_errors(addon, arm, model.forward().vertices[0])
    assert max(errs.values()) < TOL_MM, errs
    _check_random(addon, arm, model, np.random.default_rng(0))


def test_geometry_matches_forward_packaged_format(bpy_clean, addon, toy_packaged_file):
    import nimble_addon

    model = nimble_addon.load_model(toy_packaged_file)
    arm = add_hand(bpy_clean, toy_packaged_file)
    _check_random(addon, arm, model, np.random.default_rng(1), n=2)


@requires_packaged
def test_geometry_matches_forward_packaged_model(bpy_clean, addon):
    import nimble_addon

    model = nimble_addon.load_model()
    arm = add_hand(bpy_clean, "")
    assert arm.nimble.model_path == ""
    _check_random(addon, arm, model, np.random.default_rng(2), n=1)


def test_failed_build_removes_what_it_made(bpy_clean, addon, toy_packaged_file, monkeypatch):
    """A build that fails half-way (here: at the collision modifier, after the armature,
    meshes and materials exist) leaves the file as it was."""
    bpy = bpy_clean
    hand = rig(addon, "hand")
    kinds = ("objects", "meshes", "armatures", "materials", "node_groups")
    before = {k: sorted(b.name for b in getattr(bpy.data, k)) for k in kinds}

    def fail(*args, **kwargs):
        raise RuntimeError("made-up failure")

    monkeypatch.setattr(hand.collision, "add_modifier", fail)
    with pytest.raises(RuntimeError, match="made-up failure"):
        hand.add_hand(bpy.context, model_path=str(toy_packaged_file))
    assert {k: sorted(b.name for b in getattr(bpy.data, k)) for k in kinds} == before


def test_structure(bpy_clean, addon, toy_packaged_file):
    import nimble_addon
    from nimble_addon import BONE_HEAD_JOINT, BONE_NAMES, BONE_TAIL_JOINT

    bpy = bpy_clean
    model = nimble_addon.load_model(toy_packaged_file)
    arm = add_hand(bpy, toy_packaged_file)
    util, pose = rig(addon, "util"), rig(addon, "pose")
    assert util.find_hands(bpy.context.scene) == [arm]
    assert [b.name for b in arm.data.bones] == list(BONE_NAMES)
    assert all(b.use_deform for b in arm.data.bones)
    j = model.rest_joints()[0] @ np.asarray(nimble_addon.MODEL_TO_BLENDER)[:3, :3].T
    heads = np.array([b.head_local for b in arm.data.bones])
    tails = np.array([b.tail_local for b in arm.data.bones])
    assert np.abs(heads - j[list(BONE_HEAD_JOINT)]).max() < 1e-6
    assert np.abs(tails - j[list(BONE_TAIL_JOINT)]).max() < 1e-6
    meshes = util.hand_meshes(arm)
    assert set(meshes) == {"skin", "muscle", "bone"}
    for tissue, obj in meshes.items():
        assert obj.parent == arm and obj["nimble_tissue"] == tissue
        assert np.allclose(np.array(obj.matrix_world), np.eye(4))
        attr = obj.data.attributes["nimble_vertex"]
        assert attr.data_type == "INT" and attr.domain == "POINT"
        sl = model.tissue_slices[tissue]
        idx = np.array([d.value for d in attr.data])
        assert np.array_equal(idx, np.arange(sl.start, sl.stop))
        assert {g.name for g in obj.vertex_groups} >= set(BONE_NAMES)
        keys = obj.data.shape_keys.key_blocks
        betas = [k for k in keys if k.name.startswith("beta_")]
        assert len(betas) == 20 and all(k.slider_min <= -5 and k.slider_max >= 5 for k in betas)
        drivers = obj.data.shape_keys.animation_data.drivers
        driven = {obj.data.shape_keys.path_resolve(d.data_path.rsplit(".", 1)[0]).name: d
                  for d in drivers}
        assert set(driven) == {k.name for k in keys[1:]}  # every key but the basis
        pose_drivers = [d for n, d in driven.items() if n.startswith("pose_")]
        assert pose_drivers and all(d.driver.is_simple_expression and d.driver.is_valid
                                    and len(d.driver.variables) == 4 for d in pose_drivers)
        assert all(driven[k.name].driver.variables[0].targets[0].data_path
                   == f"nimble.beta[{i}]" for i, k in enumerate(betas))
    assert np.allclose(np.array(arm.matrix_world), np.eye(4))
    assert len(meshes["bone"].data.materials) == 20
    assert len(meshes["muscle"].data.materials) == 7
    assert "nimble_part" in meshes["bone"].data.attributes
    assert "nimble_group" in meshes["muscle"].data.attributes
    # 20 bones x their pose bones' quaternion mode
    assert all(pb.rotation_mode == "QUATERNION" for pb in arm.pose.bones)
    assert pose.current_quats(arm).shape == (20, 4)


def test_tissue_subset_and_several_hands(bpy_clean, addon, toy_packaged_file, toy_official_folder):
    import nimble_addon

    bpy = bpy_clean
    util, params = rig(addon, "util"), rig(addon, "params")
    a = add_hand(bpy, toy_packaged_file, tissues={"skin"})
    b = add_hand(bpy, toy_official_folder)
    assert set(util.hand_meshes(a)) == {"skin"}
    assert set(util.find_hands(bpy.context.scene)) == {a, b}
    model = nimble_addon.load_model(toy_official_folder)
    params.set_hand_params(a, theta=np.ones(30) * 0.5)
    params.set_hand_params(b, beta=np.ones(20) * -0.5)
    ea = geometry_errors(addon, a, model.forward(theta=np.ones(30) * 0.5).vertices[0])
    eb = geometry_errors(addon, b, model.forward(beta=np.ones(20) * -0.5).vertices[0])
    assert max(ea.values()) < TOL_MM and max(eb.values()) < TOL_MM


def test_beta_keeps_pose_keys_and_orientations(bpy_clean, addon, toy_packaged_file):
    bpy = bpy_clean
    params, pose, anim = rig(addon, "params"), rig(addon, "pose"), rig(addon, "animation")
    arm = add_hand(bpy, toy_packaged_file)
    params.set_hand_params(arm, theta=np.full(30, 0.3))
    anim.keyframe_pose(arm, 1)
    params.set_hand_params(arm, theta=np.full(30, -0.3))
    anim.keyframe_pose(arm, 10)
    fcurves_of = rig(addon, "actions").fcurves_of
    before = {(fc.data_path, fc.array_index): [tuple(k.co) for k in fc.keyframe_points]
              for fc in fcurves_of(arm)}
    orient = pose.bone_orientations(arm)
    heads = np.array([b.head_local for b in arm.data.bones])
    params.set_hand_params(arm, beta=np.full(20, 1.0))
    after = {(fc.data_path, fc.array_index): [tuple(k.co) for k in fc.keyframe_points]
             for fc in fcurves_of(arm)}
    assert after == before
    assert np.abs(pose.bone_orientations(arm) - orient).max() < 1e-5
    assert np.abs(np.array([b.head_local for b in arm.data.bones]) - heads).max() > 1e-4
    assert arm.mode == "OBJECT" and bpy.context.view_layer.objects.active == arm
    # from pose mode, with another object active: the mode and the active object come back
    hand_mesh = rig(addon, "util").hand_meshes(arm)["skin"]
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="POSE")
    params.set_hand_params(arm, beta=np.full(20, -0.5))
    assert arm.mode == "POSE" and bpy.context.view_layer.objects.active == arm
    bpy.ops.object.mode_set(mode="OBJECT")
    bpy.context.view_layer.objects.active = hand_mesh
    params.set_hand_params(arm, beta=np.full(20, 0.5))
    assert bpy.context.view_layer.objects.active == hand_mesh and arm.mode == "OBJECT"
    assert np.abs(pose.evaluated_pose_aa(arm, bpy.context.evaluated_depsgraph_get())
                  - pose.current_pose_aa(arm)).max() < 1e-4


def test_correctives_toggle(bpy_clean, addon, toy_packaged_file):
    import nimble_addon

    bpy = bpy_clean
    params = rig(addon, "params")
    model = nimble_addon.load_model(toy_packaged_file)
    arm = add_hand(bpy, toy_packaged_file)
    theta = np.full(30, 0.7)
    params.set_hand_params(arm, theta=theta)
    with_c = model.forward(theta=theta).vertices[0]
    arm.nimble.use_correctives = False
    bpy.context.view_layer.update()
    nopbs = nimble_addon.NimbleModel(**{**model.__dict__, "all_pbs": np.zeros_like(model.all_pbs)})
    errs = geometry_errors(addon, arm, nopbs.forward(theta=theta).vertices[0])
    assert max(errs.values()) < TOL_MM, errs
    arm.nimble.use_correctives = True
    bpy.context.view_layer.update()
    assert max(geometry_errors(addon, arm, with_c).values()) < TOL_MM


def _signed_distances(bpy, util, arm, skin, muscle):
    """Signed distance (m) of each skin surface vertex to the toy's convex muscle boxes
    (negative inside)."""
    import mathutils

    meshes = util.hand_meshes(arm)
    me = meshes["muscle"].data
    faces = np.array([tuple(p.vertices) for p in me.polygons])
    bvh = mathutils.bvhtree.BVHTree.FromPolygons([tuple(v) for v in muscle], faces.tolist())
    surface = np.array([d.value for d in meshes["skin"].data.attributes["nimble_surface"].data])
    group = np.array([d.value for d in me.attributes["nimble_group"].data])
    assert len(np.unique(group)) == 7

    def inside(p):
        for g in np.unique(group):
            fs = faces[group[faces[:, 0]] == g]
            a, b, c = muscle[fs[:, 0]], muscle[fs[:, 1]], muscle[fs[:, 2]]
            if np.all(np.einsum("ij,ij->i", p - a, np.cross(b - a, c - a)) < 0):
                return True
        return False

    out = np.full(len(skin), np.inf)
    for i in np.flatnonzero(surface):
        dist = bvh.find_nearest(mathutils.Vector(skin[i]))[3]
        out[i] = -dist if inside(skin[i]) else dist
    return out


def test_collision_keeps_skin_outside_muscles(bpy_clean, addon, toy_packaged_file):
    bpy = bpy_clean
    params, hand = rig(addon, "params"), rig(addon, "hand")
    arm = add_hand(bpy, toy_packaged_file)
    # the toy's muscles are seven boxes; strong poses twist them into shapes with no clear
    # inside, so check at the mean pose of a slightly larger hand
    params.set_hand_params(arm, beta=np.full(20, 0.3))
    mod = rig(addon, "util").hand_meshes(arm)["skin"].modifiers[hand.COLLISION_MODIFIER]
    assert mod.type == "NODES" and not mod.show_viewport and not mod.show_render  # off
    items = {i.name: i.identifier for i in mod.node_group.interface.items_tree
             if getattr(i, "in_out", None) == "INPUT"}
    assert abs(mod[items["Offset"]] - 0.002) < 1e-9  # the documented default
    ev = params.evaluated_vertices(arm)
    skin0, muscle = ev["skin"][1], ev["muscle"][1]
    before = _signed_distances(bpy, rig(addon, "util"), arm, skin0, muscle)
    # the toy's skin is far from its muscles: pick an offset that makes some vertices collide
    offset = float(np.sort(before)[2]) + 0.0005
    mod[items["Offset"]] = offset
    arm.nimble.use_collision = True
    assert mod.show_render and not mod.show_viewport  # render-only by default
    arm.nimble.collision_in_viewport = True
    bpy.context.view_layer.update()
    ev = params.evaluated_vertices(arm)
    skin1 = ev["skin"][1]
    assert np.abs(ev["muscle"][1] - muscle).max() < 1e-9
    after = _signed_distances(bpy, rig(addon, "util"), arm, skin1, muscle)
    assert after.min() >= offset - 2e-5, (after.min(), offset)
    moved = np.linalg.norm(skin1 - skin0, axis=1) > 1e-7
    assert moved.sum() >= 3
    assert not np.any(moved & (before > offset + 1e-5))  # vertices far enough stay put
    arm.nimble.use_collision = False
    bpy.context.view_layer.update()
    assert np.abs(params.evaluated_vertices(arm)["skin"][1] - skin0).max() < 1e-9


def test_undo_restores_shape_joints_and_build(bpy_clean, addon, toy_packaged_file):
    bpy = bpy_clean
    anim = rig(addon, "animation")
    arm = add_hand(bpy, toy_packaged_file)
    name = arm.name
    anim.keyframe_pose(arm, 1)
    heads0 = np.array([b.head_local for b in arm.data.bones])
    bpy.ops.ed.undo_push(message="before shape")
    arm.nimble.beta = [1.0] * 20  # what a slider drag does: one property write ...
    bpy.context.view_layer.update()
    bpy.ops.ed.undo_push(message="Shape")  # ... then the UI's undo push
    arm = bpy.data.objects[name]
    assert np.abs(np.array([b.head_local for b in arm.data.bones]) - heads0).max() > 1e-4
    assert bpy.ops.ed.undo() == {"FINISHED"}
    arm = bpy.data.objects[name]
    assert not any(arm.nimble.beta)
    assert np.abs(np.array([b.head_local for b in arm.data.bones]) - heads0).max() < 1e-7
    assert anim.quat_fcurves(arm, "pro2") is not None
    assert arm.mode == "OBJECT"
    # the build itself is one undo step (pushed by the UI after the operator; from Python
    # the test pushes it)
    n = len(bpy.data.objects)
    bpy.ops.ed.undo_push(message="before add")
    assert bpy.ops.nimble.add_hand(model_path=str(toy_packaged_file)) == {"FINISHED"}
    bpy.ops.ed.undo_push(message="Add NIMBLE Hand")
    assert len(bpy.data.objects) == n + 4
    assert bpy.ops.ed.undo() == {"FINISHED"}
    assert len(bpy.data.objects) == n


def _winding_numbers(points, verts, faces):
    """Generalized winding numbers of points (P, 3) w.r.t. a closed triangle mesh."""
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    out = np.zeros(len(points))
    for i in range(0, len(points), 128):
        p = points[i:i + 128, None, :]
        x, y, z = a[None] - p, b[None] - p, c[None] - p
        lx, ly, lz = (np.linalg.norm(v, axis=2) for v in (x, y, z))
        det = np.einsum("pfi,pfi->pf", x, np.cross(y, z))
        den = (lx * ly * lz + np.einsum("pfi,pfi->pf", x, y) * lz
               + np.einsum("pfi,pfi->pf", y, z) * lx + np.einsum("pfi,pfi->pf", z, x) * ly)
        out[i:i + 128] = np.arctan2(det, den).sum(axis=1) / (2 * np.pi)
    return out


@requires_packaged
def test_collision_on_packaged_model(bpy_clean, addon):
    """In a fist the packaged skin comes closer than 2 mm to the muscles (some vertices are
    inside); with collision every surface vertex is >= 2 mm outside (inside = winding
    number > 1/2)."""
    import mathutils

    bpy = bpy_clean
    params, util = rig(addon, "params"), rig(addon, "util")
    arm = add_hand(bpy, "")
    bpy.ops.nimble.apply_pose(name="fist")
    meshes = util.hand_meshes(arm)
    faces = np.array([tuple(p.vertices) for p in meshes["muscle"].data.polygons])
    surface = np.array([d.value for d in meshes["skin"].data.attributes["nimble_surface"].data])

    def signed():
        ev = params.evaluated_vertices(arm)
        skin, muscle = ev["skin"][1][surface], ev["muscle"][1]
        bvh = mathutils.bvhtree.BVHTree.FromPolygons([tuple(v) for v in muscle], faces.tolist())
        dist = np.array([bvh.find_nearest(mathutils.Vector(p))[3] for p in skin])
        near = dist < 0.01
        inside = np.zeros(len(skin), dtype=bool)
        inside[near] = _winding_numbers(skin[near], muscle, faces) > 0.5
        return np.where(inside, -dist, dist)

    before = signed()
    assert (before < 0.002).sum() > 0
    arm.nimble.use_collision = True
    arm.nimble.collision_in_viewport = True
    bpy.context.view_layer.update()
    after = signed()
    assert after.min() >= 0.002 - 2e-5, after.min()


@requires_packaged
def test_geometry_full_size_with_correctives(bpy_clean, addon, tmp_path):
    """The packaged model with dense random pose correctives added (the packaged model may
    ship without them): full-size meshes, ~500 corrective keys, still within 0.01 mm."""
    import nimble_addon

    model = nimble_addon.load_model()
    rng = np.random.default_rng(11)
    model.all_pbs = rng.normal(size=model.all_pbs.shape) * 0.5
    path = nimble_addon.save_packaged(model, tmp_path / "with_pbs.npz")
    model = nimble_addon.load_model(path)  # float32 round trip
    arm = add_hand(bpy_clean, path)
    _check_random(addon, arm, model, np.random.default_rng(3), n=1)


@requires_packaged
def test_packaged_presets_and_measurement_sliders(bpy_clean, addon):
    """On the packaged model: every library pose applied with the operator gives exactly the
    preset's geometry; the measurement sliders start at the mean hand's measurements and a
    requested hand length / breadth is what the resulting hand measures (docs/MODEL.md
    definitions, on the rest pose)."""
    import nimble_addon
    from nimble_addon.build.template import hand_breadth, hand_length

    bpy = bpy_clean
    model = nimble_addon.load_model()
    arm = add_hand(bpy, "")
    assert model.pose_presets, "the packaged model has no pose library"
    for name, aa in sorted(model.pose_presets.items()):
        assert bpy.ops.nimble.apply_pose(name=name) == {"FINISHED"}
        aa = np.array(aa, dtype=np.float64).reshape(20, 3).copy()
        aa[0] = 0.0  # the wrist keeps the hand's root rotation
        errs = geometry_errors(addon, arm, model.forward(pose_aa=aa).vertices[0])
        assert max(errs.values()) < TOL_MM, (name, errs)

    def measure(beta):
        real = np.asarray(beta) * model.shape_pm_std[:20] + model.shape_pm_mean[:20]
        v = model.vert + (real @ model.shape_basis[:20]).reshape(-1, 3)
        joints = model.jreg_bone @ v[: model.bone_v_sep]
        skin = v[model.skin_v_sep:][np.asarray(model.skin_v_surface_mask, dtype=bool)]
        return hand_length(None, skin_v=skin, joints=joints), \
            hand_breadth(None, skin_v=skin, joints=joints)

    assert np.allclose(arm.nimble.semantic[:2], measure(np.zeros(20)), atol=0.5)
    for length, breadth in ((175.0, 78.0), (195.0, 90.0)):
        arm.nimble.semantic = (length, breadth, 0.0, 0.0)
        bpy.context.view_layer.update()
        got = measure(arm.nimble.beta)
        assert abs(got[0] - length) < 0.5 and abs(got[1] - breadth) < 0.5, got
        assert np.allclose(arm.nimble.semantic[:2], (length, breadth), atol=0.05)
        # the hand keeps the last library pose
        errs = geometry_errors(addon, arm, model.forward(
            pose_aa=aa, beta=np.array(arm.nimble.beta)).vertices[0])
        assert max(errs.values()) < TOL_MM, errs
