"""The rig's maths without Blender (``nimble_addon.armature``, ``nimble_addon.mesh``): which
pose correctives get shape keys, outward face winding, components, bone weights and the
corrective drivers' quadratic forms."""

import numpy as np
import pytest

from nimble_addon import armature, mesh
from nimble_addon.constants import BONE_NAMES, JOINT_BONE, N_BONES, N_JOINTS
from nimble_addon.rotations import aa_to_matrix


def test_corrective_columns_skip_only_negligible_keys():
    rng = np.random.default_rng(0)
    pbs = rng.normal(size=(50, 3, 171))
    pbs[:, :, 5] = 0.0
    pbs[:, :, 7] = 1e-6
    pbs[:, :, 9] = 2e-4
    pbs[:, :, 11] = 0.3
    keep = armature.corrective_columns(pbs, tolerance_mm=1e-3)
    assert 5 not in keep and 7 not in keep and 9 not in keep
    assert 11 in keep and len(keep) == 171 - 3
    dropped = [k for k in range(171) if k not in keep]
    assert 2 * np.abs(pbs[:, :, dropped]).max(axis=(0, 1)).sum() <= 1e-3


def test_corrective_columns_bound_is_per_vertex():
    """Small columns that move different vertices are skipped together (the bound is per
    vertex), and the skipped keys never move a vertex by more than the tolerance, whatever the
    bone rotations."""
    import nimble_addon.forward as fw
    from nimble_addon.rotations import aa_to_matrix

    rng = np.random.default_rng(1)
    pbs = np.zeros((40, 3, 171))
    pbs[:, :, 0] = rng.normal(size=(40, 3))  # a real corrective: kept
    for k in range(1, 171):  # each small column touches its own vertices only
        v = rng.integers(0, 40, size=2)
        pbs[v, :, k] = rng.uniform(-1, 1, size=(2, 3)) * 1e-4
    keep = armature.corrective_columns(pbs, tolerance_mm=1e-3)
    assert keep[0] == 0 and len(keep) < 60  # a bound summed over columns would keep ~160
    dropped = [k for k in range(171) if k not in keep]
    for _ in range(20):
        p = fw.pose_features(aa_to_matrix(rng.normal(size=(1, 20, 3)) * 2.0))[0]  # (171,)
        err = np.linalg.norm(pbs[:, :, dropped] @ p[dropped], axis=1).max()
        assert err <= 1e-3


def test_outward_faces():
    # a unit cube wound inward, and a small inward cube inside a big outward one (a cavity)
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    out_tris = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])
    def vol(co, f):
        return np.einsum("ij,ij->", co[f[:, 0]], np.cross(co[f[:, 1]], co[f[:, 2]]))

    if vol(corners, out_tris) < 0:
        out_tris = out_tris[:, ::-1]
    inward = out_tris[:, ::-1]
    faces, flipped = mesh.outward_faces(corners, inward)
    assert flipped.all() and vol(corners, faces) > 0
    big = corners * 10 - 5
    small = corners - 0.5
    co = np.vstack([big, small])
    f = np.vstack([out_tris, inward + 8])  # the cavity's faces point into the cavity
    faces, flipped = mesh.outward_faces(co, f)
    assert not flipped.any()
    # an open surface is left alone
    faces, flipped = mesh.outward_faces(corners, inward[:-2])
    assert not flipped.any()


def test_face_and_edge_keys_find_faces_among_others():
    rng = np.random.default_rng(4)
    n = 6000
    faces = np.array([rng.choice(n, 3, replace=False) for _ in range(500)])
    keys = mesh.face_keys(faces, n)
    assert len(np.unique(keys)) == len(faces)
    # the corner order counts for faces, not for edges
    assert mesh.face_keys(faces[:, [1, 2, 0]], n)[0] != keys[0]
    assert np.array_equal(mesh.edge_keys(faces[:, [1, 0]], n), mesh.edge_keys(faces[:, :2], n))
    pick = rng.permutation(len(faces))[:200]
    strangers = faces[:5, ::-1]  # reversed: not among the faces
    found = mesh.positions_in(np.concatenate([keys[pick], mesh.face_keys(strangers, n)]), keys)
    assert np.array_equal(found[:200], pick)
    assert np.all(found[200:] == len(faces))
    assert np.all(mesh.positions_in(keys[:3], np.array([], np.int64)) == 0)


def test_skin_faces_are_the_rig_skin_faces_of_either_side(model):
    from nimble_addon.handedness import axes_for

    right, uv = armature.skin_faces(model)
    left, _ = armature.skin_faces(model, axes_for("left"))
    assert right.shape == left.shape == model.faces("skin").shape
    # the same triangles; a mirrored hand winds some the other way to keep them outward
    assert np.array_equal(np.sort(right, axis=1), np.sort(model.faces("skin"), axis=1))
    assert np.array_equal(np.sort(left, axis=1), np.sort(right, axis=1))
    assert not np.array_equal(left, right)
    assert uv is None or uv.shape == right.shape + (2,)


def test_connected_components_and_planar_uv():
    faces = np.array([[0, 1, 2], [2, 1, 3], [4, 5, 6]])
    labels = mesh.connected_components(8, faces)
    assert labels.tolist() == [0, 0, 0, 0, 1, 1, 1, 2]  # vertex 7 is alone
    pts = np.random.default_rng(0).normal(size=(50, 3)) * [5.0, 1.0, 0.1]
    uv = mesh.planar_uv(pts)
    assert uv.shape == (50, 2) and uv.min() >= 0 and uv.max() <= 1
    assert np.allclose(uv[:, 0], (pts[:, 0] - pts[:, 0].min()) / np.ptp(pts[:, 0]))


def test_merged_weights_keep_the_sum_and_give_tips_to_the_distal_bone():
    w = np.random.default_rng(2).random((30, N_JOINTS))
    merged = armature.merged_weights(w)
    assert merged.shape == (30, N_BONES) and np.allclose(merged.sum(1), w.sum(1))
    tips = [j for j in range(N_JOINTS) if JOINT_BONE[j] < 0 and j > 0]
    assert len(tips) == 5
    only_tip = np.zeros((1, N_JOINTS))
    only_tip[0, tips[1]] = 1.0
    assert np.flatnonzero(armature.merged_weights(only_tip)[0]).tolist() == [
        JOINT_BONE[tips[1] - 1]]


def test_feature_coefficients_reproduce_the_pose_feature():
    """For any rest orientations O_b and bone rotation R_b, the quadratic form in the pose-bone
    quaternion Q_b = N_b^T R_b N_b equals (R_b - I), the pose feature the correctives use."""
    rng = np.random.default_rng(3)
    orient = aa_to_matrix(rng.normal(size=(N_BONES, 3)))
    rot = aa_to_matrix(rng.normal(size=(N_BONES, 3)))
    q = armature.model_to_bone_quats(orient, rot)  # (20, 4)
    assert np.allclose(armature.bone_quats_to_model(orient, q), rot, atol=1e-9)
    coef = armature.feature_coefficients(orient)  # (19, 9, 10)
    w, x, y, z = q[1:].T
    mono = np.stack([w * w, x * x, y * y, z * z, w * x, w * y, w * z, x * y, x * z, y * z], -1)
    feature = np.einsum("bkm,bm->bk", coef, mono)
    assert np.allclose(feature, (rot[1:] - np.eye(3)).reshape(N_BONES - 1, 9), atol=1e-9)
    # the driver expression of bone 3's feature (R - I)[0, 1] evaluates to the same number
    expr = armature.feature_expression(coef[3, 1])
    value = eval(expr, {}, dict(zip("wxyz", q[4])))
    assert np.isclose(value, rot[4, 0, 1])
    names = {armature.corrective_name(k) for k in range(9 * 19)}
    assert len(names) == 171 and all(n.split("_")[1] in BONE_NAMES for n in names)


def test_corrective_index_inverts_corrective_name():
    assert [armature.corrective_index(armature.corrective_name(k)) for k in range(171)] == \
        list(range(171))
    for other in ("beta_00", "pose_nobone_01", "pose_pro2_3", "pose_pro2_ab", "Basis"):
        assert armature.corrective_index(other) is None


def test_split_feature_weights_rebuild_the_feature_within_0_1():
    rng = np.random.default_rng(0)
    feats = armature.corrective_features(rng.normal(scale=0.6, size=(20, 3)))
    assert feats.shape == (171,)
    assert np.all(feats[[9 * b + 4 * a for b in range(19) for a in range(3)]] <= 1e-12)
    for k in (0, 1, 4, 5, 169, 170):
        diagonal = (k % 9) // 3 == (k % 9) % 3
        values = np.linspace(-2.0, 0.0, 9) if diagonal else np.linspace(-1.0, 1.0, 9)
        parts = armature.split_feature_weights(values, k)
        assert [suffix for _, suffix, _ in parts] == (["_neg"] if diagonal else ["_pos", "_neg"])
        rebuilt = sum(sign * armature.FEATURE_BOUND[k] * w for sign, _, w in parts)
        assert np.allclose(rebuilt, values)
        assert all(w.min() >= 0.0 and w.max() <= 1.0 for _, _, w in parts)


def test_pole_angle_is_the_signed_roll_from_the_bone_x_axis():
    from nimble_addon.fingertip_ik import pole_angle

    head, tail = np.zeros(3), np.array([0.0, 1.0, 0.0])  # the base bone along +y
    tip = np.array([0.0, 2.0, 0.5])
    for deg in (0.0, 30.0, 90.0, -60.0, 150.0):
        # the chain's plane contains the bone axis; the pole lies off that plane
        r = np.radians(deg)
        x = np.array([np.cos(r), 0.0, -np.sin(r)])  # bone x axis rotated about y by deg
        angle = pole_angle(head, tail, x, tip, np.array([0.0, 1.0, -1.0]))
        # rotating x about +y by the angle gives the projected pole direction (up to scale)
        projected = np.cross(np.cross(tip - head, np.array([0.0, 1.0, -1.0]) - head), tail - head)
        c, s = np.cos(angle), np.sin(angle)
        turned = np.array([c * x[0] + s * x[2], x[1], -s * x[0] + c * x[2]])
        assert np.allclose(np.cross(turned, projected), 0.0, atol=1e-9)
        assert turned @ projected > 0


def test_pose_names_are_safe_file_names():
    from nimble_addon.pose_files import check_pose_name

    assert check_pose_name("  Fist 2.b-c_ ") == "Fist 2.b-c_"
    for bad in ("", "../up", "a/b", ".hidden", "x" * 64):
        with pytest.raises(ValueError, match="pose name"):
            check_pose_name(bad)
