"""Per-hand ground truth: bone poses reproduce the posed bones, volumes, boxes, the z-buffer
and the visible fraction."""

import numpy as np
import pytest

from nimble_addon import dataset as ds
from nimble_addon import ground_truth as gt
from nimble_addon.constants import BONE_HEAD_JOINT, BONE_NAMES


def camera_on(points, size=(160, 120), azimuth=30, elevation=40):
    K = ds.intrinsics(*size, 50)
    cam = ds.frame_points(points, ds.direction_from_angles(azimuth, elevation), K, size,
                          margin=0.1)
    return K, ds.world_to_camera_opencv(cam)


@pytest.mark.parametrize("side", ["right", "left"])
def test_bone_poses_carry_the_rest_bones_to_the_posed_ones(model, side):
    rng = np.random.default_rng(7)
    theta, beta, root = rng.standard_normal(30), rng.standard_normal(20), rng.standard_normal(3)
    out = model.forward(theta=theta, beta=beta, root_rotation=root, side=side)
    rest = model.forward(pose_aa=np.zeros((20, 3)), beta=beta, side=side)
    mw = np.eye(4)
    mw[:3, 3] = [0.1, -0.2, 0.3]
    m2w = gt.model_to_world(mw)
    K, w2c = camera_on(gt.transform(out.skin_v[0], m2w))
    poses = gt.bone_poses(out.pose_aa[0], out.joints[0], m2w, w2c, side)
    a = m2w[:3, :3] / np.linalg.norm(m2w[:3, :3], axis=0)
    a_c = w2c[:3, :3] @ a
    part = np.asarray(model.bone_part)
    for b in (0, 2, 7, 13, 19):
        p_rest = rest.bone_v[0][part == b] - rest.joints[0][BONE_HEAD_JOINT[b]]
        posed_w = gt.transform(out.bone_v[0][part == b], m2w)
        pw = poses["world"][BONE_NAMES[b]]
        np.testing.assert_allclose((p_rest * 1e-3) @ a.T @ pw["rotation"].T + pw["translation"],
                                   posed_w, atol=2e-5)  # 0.02 mm (bone pose correctives)
        pc = poses["camera"][BONE_NAMES[b]]
        np.testing.assert_allclose((p_rest * 1e-3) @ a_c.T @ pc["rotation"].T
                                   + pc["translation"], gt.transform(posed_w, w2c), atol=2e-5)
        np.testing.assert_allclose(np.linalg.det(pw["rotation"]), 1.0, atol=1e-9)


def test_muscle_volumes_match_both_ways_and_sides(model):
    out = model.forward()
    left = model.forward(side="left")
    tets = gt.muscle_group_volumes(model, out.muscle_v[0])
    assert set(tets) == set(model.muscle_group_names) and all(v > 100 for v in tets.values())
    assert gt.muscle_group_volumes(model, left.muscle_v[0]) == pytest.approx(tets, rel=1e-9)
    import dataclasses

    surface_only = dataclasses.replace(model, muscle_tets=None)
    surf = gt.muscle_group_volumes(surface_only, out.muscle_v[0])
    for name in tets:
        assert surf[name] == pytest.approx(tets[name], rel=0.05), name


def test_rasterize_front_mesh_wins_and_areas_match():
    size = (64, 48)
    K = ds.intrinsics(*size, 50)
    w2c = np.eye(4)  # camera at the origin looking along +z (OpenCV)
    square = np.array([[-0.1, -0.1, 1.0], [0.1, -0.1, 1.0], [0.1, 0.1, 1.0], [-0.1, 0.1, 1.0]])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    near = square * [0.5, 0.5, 0.8]  # nearer, projects to a 0.625 smaller square
    ids, depth, amodal = gt.rasterize([(square, faces), (near, faces)], K, w2c, size)
    u, v = np.meshgrid(np.arange(size[0]), np.arange(size[1]))

    def centres_inside(half):  # pixel centres inside a centred square of that half-size (px)
        return int(((np.abs(u - K[0, 2]) <= half) & (np.abs(v - K[1, 2]) <= half)).sum())

    assert amodal[..., 0].sum() == centres_inside(0.1 * K[0, 0])
    assert amodal[..., 1].sum() == centres_inside(0.0625 * K[0, 0])
    assert (ids == 2).sum() == amodal[..., 1].sum()
    assert (ids == 1).sum() == amodal[..., 0].sum() - amodal[..., 1].sum()
    np.testing.assert_allclose(depth[ids == 1], 1.0)
    np.testing.assert_allclose(depth[ids == 2], 0.8)
    assert gt.visible_fraction(ids, amodal, 1) == pytest.approx(1 - 0.625 ** 2, abs=0.06)


def test_hand_record_boxes_and_visible_fraction(model):
    out = model.forward(side="left")
    skin = gt.transform(out.skin_v[0], gt.model_to_world())
    size = (160, 120)
    K, w2c = camera_on(skin, size)
    ids, depth, amodal = gt.rasterize([(skin, model.skin_f)], K, w2c, size)
    rec = gt.hand_record(model, out, K, w2c, size, ids=ids, amodal=amodal, mesh_id=1)
    assert rec["side"] == "left" and rec["keypoint_convention"] == "dataset21"
    vis = rec["keypoints_visibility"]
    assert set(vis) <= {1, 2} and 2 in vis  # all in the image, some hidden by the hand itself
    assert 1 in vis
    assert rec["keypoints_alt"]["convention"] == "nimble_joints21"
    assert rec["visible_fraction"] == pytest.approx(1.0, abs=0.02)
    x, y, w, h = rec["bbox"]
    ys, xs = np.nonzero(ids)
    assert abs(x - xs.min()) < 1.5 and abs(x + w - xs.max()) < 1.5
    assert abs(y - ys.min()) < 1.5 and abs(y + h - ys.max()) < 1.5
    np.testing.assert_allclose(np.asarray(rec["keypoints_cam"])[:, 2], rec["keypoints_depth"])
    # the bones lie inside the skin's box
    bx, by, bw, bh = rec["bbox_tissues"]["bone"]
    assert bx >= x and by >= y and bx + bw <= x + w and by + bh <= y + h
    # zoomed in, the hand leaves the image: the visible fraction drops
    K2 = K.copy()
    K2[:2, :2] *= 3
    ids2, _, am2 = gt.rasterize([(skin, model.skin_f)], K2, w2c, size)
    rec2 = gt.hand_record(model, out, K2, w2c, size, ids=ids2, amodal=am2, mesh_id=1)
    assert 0.05 < rec2["visible_fraction"] < 0.5


def test_box_is_clipped_or_none():
    assert gt.box_xywh([[-10, -10], [5, 5]], (10, 10)) == [-0.5, -0.5, 5.5, 5.5]
    assert gt.box_xywh([[20, 20], [30, 30]], (10, 10)) is None


def test_a_hand_in_front_hides_the_keypoints_behind_it(model):
    out = model.forward(pose_aa=model.pose_presets.get("flat", np.zeros((20, 3))))
    back = np.eye(4)
    front = np.eye(4)
    front[:3, 3] = [0.0, 0.0, 0.06]  # 6 cm nearer the camera above
    skin = gt.transform(out.skin_v[0], gt.model_to_world(back))
    size = (128, 96)
    K = ds.intrinsics(*size, 50)
    cam = ds.frame_points(skin, np.array([0.0, 0.0, 1.0]), K, size, margin=0.3)
    w2c = ds.world_to_camera_opencv(cam)
    alone, _ = gt.annotate_hands(model, [(out, back)], K, w2c, size)
    both, ids = gt.annotate_hands(model, [(out, back), (out, front)], K, w2c, size)
    v_alone = np.asarray(alone[0]["keypoints_visibility"])
    v_behind = np.asarray(both[0]["keypoints_visibility"])
    v_front = np.asarray(both[1]["keypoints_visibility"])
    assert (v_alone == 2).sum() >= 10
    assert (v_behind == 2).sum() < (v_alone == 2).sum() / 2
    np.testing.assert_array_equal(v_front, v_alone)  # the front hand sees what it saw alone
    assert both[0]["visible_fraction"] < 0.5 < both[1]["visible_fraction"]
    assert set(np.unique(ids)) == {0, 1, 2}
