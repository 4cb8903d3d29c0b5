"""Keyframes (short-way interpolation across a quaternion sign flip), the pose library,
preset animation, the slerp bake, random / reset, semantic sliders, and failed builds."""

import numpy as np
import pytest

from blender_helpers import (  # noqa: F401 - fixtures
    addon,
    addon_zip,
    clear_scene,
    geometry_errors,
    requires_bpy,
    rig,
    snapshot_scene,
    toy_packaged_file,
)

pytestmark = requires_bpy


@pytest.fixture
def hand(addon, toy_packaged_file):
    import bpy

    clear_scene()
    assert bpy.ops.nimble.add_hand(model_path=str(toy_packaged_file)) == {"FINISHED"}
    yield bpy.context.view_layer.objects.active
    clear_scene()


def _angle(q0, q1):
    d = abs(float(np.dot(q0, q1)) / (np.linalg.norm(q0) * np.linalg.norm(q1)))
    return 2 * np.degrees(np.arccos(min(1.0, d)))


def _quat_about(axis, degrees):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    h = np.radians(degrees) / 2
    return np.concatenate([[np.cos(h)], np.sin(h) * axis])


def test_keyframes_across_sign_flip_take_the_short_way(addon, hand):
    import bpy

    anim = rig(addon, "animation")
    pb = hand.pose.bones["pro2"]
    q_a = _quat_about((1, 0, 0), 170)
    q_b = -_quat_about((1, 0, 0), 190)  # = rotation of 190°, i.e. -170°... as a quaternion
    # q_a and q_b are 20° apart as rotations, but their components have a negative dot.
    assert np.dot(q_a, q_b) < 0 or np.dot(q_a, -q_b) < 0
    q_b = -q_b if np.dot(q_a, q_b) > 0 else q_b
    assert np.dot(q_a, q_b) < 0
    bpy.context.scene.frame_set(1)
    pb.rotation_quaternion = tuple(q_a)
    assert bpy.ops.nimble.keyframe_pose() == {"FINISHED"}
    bpy.context.scene.frame_set(11)
    pb.rotation_quaternion = tuple(q_b)
    assert bpy.ops.nimble.keyframe_pose() == {"FINISHED"}
    fcs = anim.quat_fcurves(hand, "pro2")
    assert fcs is not None and all(len(fc.keyframe_points) == 2 for fc in fcs)
    k0 = np.array([fc.keyframe_points[0].co[1] for fc in fcs])
    k1 = np.array([fc.keyframe_points[1].co[1] for fc in fcs])
    assert np.dot(k0, k1) > 0  # the second key was stored on the first one's hemisphere
    assert _angle(k1, q_b) < 1e-3  # ... as the same rotation
    bpy.context.scene.frame_set(6)
    mid = np.array(tuple(hand.pose.bones["pro2"].rotation_quaternion))
    # half way: 10° from either key (the long way would be ~170°)
    assert abs(_angle(mid, q_a) - 10) < 2 and abs(_angle(mid, q_b) - 10) < 2
    # every bone got keys, the root (carpal) too
    for name in ("carpal", "met1", "dis5"):
        assert anim.quat_fcurves(hand, name) is not None


def test_bake_slerp_matches_exact_slerp(addon, hand):
    import bpy

    from nimble_addon.rotations import slerp

    anim = rig(addon, "animation")
    pb = hand.pose.bones["int3"]
    q_a, q_b = _quat_about((0, 1, 0), 0), _quat_about((1, 1, 0), 120)
    pb.rotation_quaternion = tuple(q_a)
    anim.keyframe_pose(hand, 1)
    pb.rotation_quaternion = tuple(q_b)
    anim.keyframe_pose(hand, 9)
    assert bpy.ops.nimble.bake_slerp() == {"FINISHED"}
    for frame in (3, 5, 8):
        bpy.context.scene.frame_set(frame)
        got = np.array(tuple(hand.pose.bones["int3"].rotation_quaternion))
        want = slerp(q_a, q_b, (frame - 1) / 8)
        assert _angle(got / np.linalg.norm(got), want) < 0.05


def test_pose_library_and_animation(addon, hand, toy_packaged_file):
    import bpy

    import nimble_addon

    model = nimble_addon.load_model(toy_packaged_file)
    params = rig(addon, "params")
    params.set_hand_params(hand, root_rotation=(0.2, -0.1, 0.3), beta=np.full(20, 0.4))
    assert bpy.ops.nimble.apply_pose(name="fist") == {"FINISHED"}
    aa = np.array(model.pose_presets["fist"])
    aa[0] = (0.2, -0.1, 0.3)
    errs = geometry_errors(
        addon, hand, model.forward(pose_aa=aa, beta=np.full(20, 0.4)).vertices[0]
    )
    assert max(errs.values()) < 0.01, errs
    with pytest.raises(RuntimeError, match="no pose named"):
        bpy.ops.nimble.apply_pose(name="no-such-pose")
    bpy.context.scene.frame_set(1)
    assert bpy.ops.nimble.animate_presets(names="flat, fist", frame_step=10) == {"FINISHED"}
    bpy.context.scene.frame_set(11)
    errs = geometry_errors(
        addon, hand, model.forward(pose_aa=aa, beta=np.full(20, 0.4)).vertices[0]
    )
    assert max(errs.values()) < 0.01, errs


def test_random_reset_and_semantic(addon, hand):
    import bpy

    assert bpy.ops.nimble.randomize(what="pose", seed=3) == {"FINISHED"}
    assert np.any(np.array(hand.nimble.theta) != 0)
    assert bpy.ops.nimble.randomize(what="shape", seed=3) == {"FINISHED"}
    assert bpy.ops.nimble.randomize(what="appearance", seed=3) == {"FINISHED"}
    assert np.any(np.array(hand.nimble.alpha) != 0)
    for what in ("pose", "shape", "appearance"):
        assert bpy.ops.nimble.reset(what=what) == {"FINISHED"}
    assert not any(hand.nimble.theta) and not any(hand.nimble.beta) and not any(hand.nimble.alpha)
    # semantic sliders set β through the regressor (β = M m + offset)
    import nimble_addon

    sem = nimble_addon.load_model(rig(addon, "models").resolve_path(hand.nimble.model_path)) \
        .shape_semantic
    hand.nimble.semantic[0] = hand.nimble.semantic[0] + 5.0  # 5 mm longer
    m = np.array(hand.nimble.semantic[:2])
    want = sem["matrix"] @ m + sem["offset"]
    assert np.allclose(hand.nimble.beta, want, atol=1e-5)


def test_failed_builds_leave_the_scene_unchanged(addon, hand, tmp_path, toy_packaged_file,
                                                  monkeypatch):
    import bpy

    hand.select_set(True)
    before = snapshot_scene()
    with pytest.raises(RuntimeError, match="no such file"):
        bpy.ops.nimble.add_hand(model_path=str(tmp_path / "missing"))
    assert snapshot_scene() == before
    bad = tmp_path / "not_a_model.npz"
    bad.write_bytes(b"PK\x03\x04 definitely not a zip")
    with pytest.raises(RuntimeError, match="Could not add"):
        bpy.ops.nimble.add_hand(model_path=str(bad))
    assert snapshot_scene() == before
    (tmp_path / "folder").mkdir()
    with pytest.raises(RuntimeError, match="Could not add"):
        bpy.ops.nimble.add_hand(model_path=str(tmp_path / "folder"))
    assert snapshot_scene() == before
    # a failure half-way through the build removes everything made so far
    pose = rig(addon, "pose")
    calls = {"n": 0}
    real = pose.add_corrective_driver

    def flaky(*a, **k):
        calls["n"] += 1
        if calls["n"] > 200:
            raise RuntimeError("simulated failure")
        return real(*a, **k)

    monkeypatch.setattr(pose, "add_corrective_driver", flaky)
    with pytest.raises(RuntimeError, match="simulated failure"):
        bpy.ops.nimble.add_hand(model_path=str(toy_packaged_file))
    assert calls["n"] > 200
    assert snapshot_scene() == before
    # ... also from pose mode (the build leaves it; a failure comes back to it)
    bpy.context.view_layer.objects.active = hand
    bpy.ops.object.mode_set(mode="POSE")
    before = snapshot_scene()
    assert before["mode"] == "POSE"
    with pytest.raises(RuntimeError, match="simulated failure"):
        bpy.ops.nimble.add_hand(model_path=str(toy_packaged_file))
    assert snapshot_scene() == before
    bpy.ops.object.mode_set(mode="OBJECT")


def test_key_inserted_between_keys_keeps_the_sequence_continuous(addon, hand):
    import bpy

    anim = rig(addon, "animation")
    pb = hand.pose.bones["met4"]
    q1, q2, q3 = (_quat_about((0, 0, 1), a) for a in (0, 170, 340))
    for frame, q in ((1, q1), (21, -q3)):
        pb.rotation_quaternion = tuple(q)
        anim.keyframe_pose(hand, frame)
    pb.rotation_quaternion = tuple(-q2)
    anim.keyframe_pose(hand, 11)
    fcs = anim.quat_fcurves(hand, "met4")
    keys = np.array([[kp.co[1] for kp in fc.keyframe_points] for fc in fcs]).T  # (3, 4)
    assert all(np.dot(keys[i], keys[i + 1]) >= 0 for i in range(2))
    for got, want in zip(keys, (q1, q2, q3)):
        assert _angle(got, want) < 1e-3
    for fc in fcs:  # linear: the normalized mid-point of a lerp is exactly the slerp's
        for kp in fc.keyframe_points:
            kp.interpolation = "LINEAR"
    bpy.context.scene.frame_set(16)  # half way from 170° to 340°: 255°, 85° from either
    mid = np.array(tuple(pb.rotation_quaternion))
    assert abs(_angle(mid, q2) - 85) < 0.5 and abs(_angle(mid, q3) - 85) < 0.5
