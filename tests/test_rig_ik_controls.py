"""Blender side of the artist's controls: the semantic sliders pose only their finger's bones,
the skin is textured right after add_hand, and a hand posed by fingertip IK matches the model
evaluated at the bones' evaluated rotations (so the correctives follow the IK)."""

import numpy as np
import pytest

from blender_helpers import (  # noqa: F401 - fixtures
    addon,
    addon_zip,
    clear_scene,
    geometry_errors,
    requires_bpy,
    requires_packaged,
    rig,
    toy_packaged_file,
)

pytestmark = requires_bpy
TOL_MM = 0.01


@pytest.fixture
def bpy_clean(addon):
    import bpy

    clear_scene()
    yield bpy
    clear_scene()


def _add(bpy, path="", **kw):
    assert bpy.ops.nimble.add_hand(model_path=str(path), **kw) == {"FINISHED"}
    return bpy.context.view_layer.objects.active


@requires_packaged
def test_packaged_hand_is_textured_and_ik_matches_forward(bpy_clean, addon):
    """One packaged hand (the build is the expensive part) for three checks."""
    import nimble_addon

    bpy = bpy_clean
    from nimble_addon.pose_controls import CONTROL_NAMES, bones_of

    arm = _add(bpy)
    # 1. Textured from the start: Base Color is fed by the diffuse mean + delta images
    skin = rig(addon, "util").hand_meshes(arm)["skin"]
    mat = skin.data.materials[0]
    bsdf = mat.node_tree.nodes["Skin BSDF"]
    assert bsdf.inputs["Base Color"].is_linked
    seen, stack = set(), [bsdf.inputs["Base Color"].links[0].from_node]
    while stack:
        node = stack.pop()
        if node.name in seen:
            continue
        seen.add(node.name)
        stack.extend(link.from_node for inp in node.inputs for link in inp.links)
    images = {mat.node_tree.nodes[n].image.name for n in ("diffuse mean", "diffuse delta")}
    assert {"diffuse mean", "diffuse delta"} <= seen, seen
    assert all(bpy.data.images[i].size[0] > 0 for i in images)

    # 2. Curling one finger with its slider moves only that finger's bones
    pose = rig(addon, "pose")
    props = arm.nimble
    before = pose.current_quats(arm)
    values = [0.0] * len(CONTROL_NAMES)
    values[CONTROL_NAMES.index("middle_curl")] = 0.8
    props.pose_controls = values
    after = pose.current_quats(arm)
    moved = {nimble_addon.BONE_NAMES[b] for b in
             np.flatnonzero(np.abs(np.abs((before * after).sum(axis=1)) - 1) > 1e-7)}
    assert moved == {nimble_addon.BONE_NAMES[b] for b in bones_of("middle_curl")}
    model = nimble_addon.load_model()
    ref = model.forward(pose_aa=pose.current_pose_aa(arm)).vertices[0]
    bpy.context.view_layer.update()
    assert max(geometry_errors(addon, arm, ref).values()) < TOL_MM

    # 3. Fingertip IK: enabling keeps the pose; moving targets poses the fingers, and the
    #    skin equals forward(pose_aa = evaluated rotations), correctives included
    ik = rig(addon, "ik")
    tips0 = ik.fingertip_positions(arm)
    props.use_fingertip_ik = True
    assert ik.has_ik(arm)
    tips1 = ik.fingertip_positions(arm)
    for d in tips0:
        assert np.linalg.norm(tips1[d] - tips0[d]) < 1e-4, d  # metres: < 0.1 mm
    aa_before = pose.evaluated_pose_aa(arm, bpy.context.evaluated_depsgraph_get())
    channels = pose.current_pose_aa(arm)
    for digit, shift in (("index", (0.0, 0.0, -0.02)), ("ring", (0.0, -0.015, -0.015)),
                         ("thumb", (0.01, 0.0, -0.01))):
        t = bpy.data.objects[ik.target_name(arm, digit)]
        t.location = tuple(np.array(t.location) + shift)
    bpy.context.view_layer.update()
    dg = bpy.context.evaluated_depsgraph_get()
    aa = pose.evaluated_pose_aa(arm, dg)
    assert np.abs(aa - aa_before).max() > 0.2  # IK moved the bones
    assert np.allclose(pose.current_pose_aa(arm), channels, atol=1e-9)  # channels did not
    errs = geometry_errors(addon, arm, model.forward(pose_aa=aa).vertices[0])
    assert max(errs.values()) < TOL_MM, errs
    # and the correctives do matter in that pose (the test would fail without them)
    off = nimble_addon.load_model()
    off.all_pbs = np.zeros_like(off.all_pbs)
    diff = np.abs(off.forward(pose_aa=aa).vertices[0] - model.forward(pose_aa=aa).vertices[0])
    assert diff.max() > 10 * TOL_MM, diff.max()
    # turning IK off keeps the solved pose in the bones' own channels
    props.use_fingertip_ik = False
    assert not ik.has_ik(arm)
    assert not any(o.get("nimble_ik") for o in bpy.data.objects)
    bpy.context.view_layer.update()
    assert np.abs(pose.current_pose_aa(arm) - aa).max() < 1e-5


def test_correctives_follow_a_copy_rotation_constraint(bpy_clean, addon, toy_packaged_file):
    """Constraints other than IK: a bone turned by a Copy Rotation constraint gets the
    correctives of its evaluated rotation."""
    import nimble_addon

    bpy = bpy_clean
    arm = _add(bpy, toy_packaged_file)
    pose = rig(addon, "pose")
    driver = bpy.data.objects.new("rotator", None)
    bpy.context.scene.collection.objects.link(driver)
    driver.rotation_euler = (0.9, -0.4, 0.5)
    for name in ("int3", "pro2"):
        con = arm.pose.bones[name].constraints.new("COPY_ROTATION")
        con.target = driver
        con.target_space = "WORLD"
        con.owner_space = "LOCAL"
    bpy.context.view_layer.update()
    aa = pose.evaluated_pose_aa(arm, bpy.context.evaluated_depsgraph_get())
    assert np.abs(aa - pose.current_pose_aa(arm)).max() > 0.3  # the constraint moved bones
    model = nimble_addon.load_model(str(toy_packaged_file))
    errs = geometry_errors(addon, arm, model.forward(pose_aa=aa).vertices[0])
    assert max(errs.values()) < TOL_MM, errs
    # the correctives of the channels' pose would be visibly different
    channels = pose.current_pose_aa(arm)
    wrong = model.forward(pose_aa=aa).vertices[0] - model.forward(pose_aa=channels).vertices[0]
    lbs = nimble_addon.load_model(str(toy_packaged_file))
    lbs.all_pbs = np.zeros_like(lbs.all_pbs)
    wrong -= lbs.forward(pose_aa=aa).vertices[0] - lbs.forward(pose_aa=channels).vertices[0]
    assert np.abs(wrong).max() > 10 * TOL_MM
    bpy.data.objects.remove(driver)


@requires_packaged
def test_appearance_sliders_set_alpha(bpy_clean, addon):
    from nimble_addon.appearance_semantic import load_regressor

    bpy = bpy_clean
    arm = _add(bpy, "", tissues={"skin"})
    props = arm.nimble
    props.appearance_controls = (6.0, 30.0, 1.0)
    expected = load_regressor().alpha([6.0, 30.0, 1.0])
    assert np.allclose(np.array(props.alpha), expected, atol=1e-5)
    props.alpha = [0.0] * 10  # the sliders follow α changes made elsewhere
    assert np.allclose(load_regressor().alpha(np.array(props.appearance_controls)),
                       load_regressor().alpha(load_regressor().values_from_alpha(np.zeros(10))))


@requires_packaged
def test_left_hand_controls_and_ik(bpy_clean, addon):
    """A left hand: the curl slider moves that finger's ``.L`` bones the same anatomical way
    as on a right hand, and fingertip IK keeps the skin equal to the mirrored core."""
    import nimble_addon
    from nimble_addon.pose_controls import CONTROL_NAMES

    bpy = bpy_clean
    pose, ik = rig(addon, "pose"), rig(addon, "ik")
    right = _add(bpy, "", tissues={"skin"}, name="Right")
    left = _add(bpy, "", tissues={"skin"}, name="Left", side="LEFT")
    values = [0.0] * len(CONTROL_NAMES)
    values[CONTROL_NAMES.index("index_curl")] = 0.6
    values[CONTROL_NAMES.index("thumb_opposition")] = 0.5
    for arm in (right, left):
        arm.nimble.pose_controls = values
    np.testing.assert_allclose(pose.current_pose_aa(left), pose.current_pose_aa(right),
                               atol=1e-5)
    left.nimble.use_fingertip_ik = True
    t = bpy.data.objects[ik.target_name(left, "middle")]
    t.location = tuple(np.array(t.location) + (0.0, 0.0, -0.02))
    bpy.context.view_layer.update()
    aa = pose.evaluated_pose_aa(left, bpy.context.evaluated_depsgraph_get())
    assert np.abs(aa - pose.current_pose_aa(left)).max() > 0.1
    model = nimble_addon.load_model()
    errs = geometry_errors(addon, left, model.forward(pose_aa=aa, side="left").vertices[0])
    assert max(errs.values()) < TOL_MM, errs
