"""Left hands in the core: the exact mirror of the right hand, outward faces, shared UVs."""

import numpy as np
import pytest

from nimble_addon import handedness


@pytest.fixture(scope="module")
def params():
    rng = np.random.default_rng(13)
    return dict(theta=rng.standard_normal((3, 30)), beta=rng.standard_normal((3, 20)),
                root_rotation=rng.standard_normal((3, 3)) * 0.5)


def signed_volume(v, f):
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def test_left_is_the_exact_mirror_of_the_right(model, params):
    t = np.array([[10.0, -20.0, 30.0]])
    right = model.forward(**params, dtype=np.float64)
    left = model.forward(**params, translation=t, side="left", dtype=np.float64)
    m = np.array([1.0, 1.0, -1.0])
    assert left.side == "left" and right.side == "right"
    np.testing.assert_array_equal(left.vertices, right.vertices * m + t)
    np.testing.assert_array_equal(left.skin_v, right.skin_v * m + t)
    np.testing.assert_array_equal(left.bone_v, right.bone_v * m + t)
    np.testing.assert_array_equal(left.joints, right.joints * m + t)
    np.testing.assert_array_equal(left.rest_joints, right.rest_joints * m)
    np.testing.assert_array_equal(left.pose_aa, right.pose_aa)  # θ is anatomical
    np.testing.assert_allclose(model.keypoints(left.skin_v), model.keypoints(right.skin_v) * m + t,
                               atol=1e-9)
    # a left hand is not a right hand: the mirror changes the geometry
    assert np.abs(left.skin_v - right.skin_v).max() > 10.0
    # float32 (the default) stays float32 and is the same mirror within rounding
    left32 = model.forward(**params, translation=t, side="left")
    right32 = model.forward(**params)
    assert left32.vertices.dtype == np.float32 and left32.joints.dtype == np.float32
    np.testing.assert_array_equal(left32.vertices, (right32.vertices * m).astype(np.float32)
                                  + t.astype(np.float32))


def test_translation_is_added_after_the_mirror(model):
    t = np.array([5.0, 6.0, 7.0])
    a = model.forward(side="left", translation=t, dtype=np.float64)
    b = model.forward(side="left", dtype=np.float64)
    np.testing.assert_allclose(a.joints - b.joints, np.broadcast_to(t, a.joints.shape), atol=1e-12)


def test_faces_stay_outward_on_both_sides(model, params):
    right = model.forward(**params)
    left = model.forward(**params, side="left")
    for tissue, vr, vl in (("bone", right.bone_v, left.bone_v),
                           ("muscle", right.muscle_v, left.muscle_v),
                           ("skin", right.skin_v, left.skin_v)):
        fr = handedness.faces(model, tissue, "right")
        fl = handedness.faces(model, tissue, "left")
        vol_r, vol_l = signed_volume(vr[0], fr), signed_volume(vl[0], fl)
        assert vol_r > 0 and vol_l > 0, tissue
        assert vol_l == pytest.approx(vol_r, rel=1e-9), tissue
        # without re-winding the mirrored mesh would be inside out
        assert signed_volume(vl[0], fr) < 0, tissue


def tangent_frame(p, uv):
    """Per-triangle tangent, bitangent sign and normal as a renderer derives them (MikkTSpace:
    T = dP/du, N from the winding, B = sign · N × T with sign from the UV orientation)."""
    e1, e2 = p[1] - p[0], p[2] - p[0]
    d1, d2 = uv[1] - uv[0], uv[2] - uv[0]
    r = 1.0 / (d1[0] * d2[1] - d2[0] * d1[1])
    tangent = (e1 * d2[1] - e2 * d1[1]) * r
    bitangent = (e2 * d1[0] - e1 * d2[0]) * r
    n = np.cross(e1, e2)
    n /= np.linalg.norm(n)
    tangent = tangent - (tangent @ n) * n
    tangent /= np.linalg.norm(tangent)
    sign = np.sign(np.cross(n, tangent) @ bitangent)
    return tangent, sign, n


def decode(tangent_normal, p, uv):
    t, s, n = tangent_frame(p, uv)
    return tangent_normal[0] * t + tangent_normal[1] * s * np.cross(n, t) + tangent_normal[2] * n


def test_tangent_space_normal_map_decodes_to_the_mirrored_normal(model):
    """The left hand reuses the UVs and maps: with re-wound faces the decoded normal is the
    mirror of the right hand's, on every skin face tried."""
    out = model.forward()
    left = model.forward(side="left")
    f_r = model.skin_f
    f_l = handedness.faces(model, "skin", "left")
    uv_f_r = model.skin_uv_f
    uv_f_l = handedness.rewind_faces(uv_f_r)
    rng = np.random.default_rng(3)
    m = np.diag([1.0, 1.0, -1.0])
    for i in rng.choice(len(f_r), 50, replace=False):
        tn = rng.normal(size=3) * [0.4, 0.4, 0.2] + [0, 0, 1]
        tn /= np.linalg.norm(tn)
        n_r = decode(tn, out.skin_v[0][f_r[i]], model.skin_uv[uv_f_r[i]])
        n_l = decode(tn, left.skin_v[0][f_l[i]], model.skin_uv[uv_f_l[i]])
        np.testing.assert_allclose(n_l, m @ n_r, atol=1e-9)


def test_side_is_validated(model):
    assert handedness.check_side("LEFT") == "left"
    with pytest.raises(ValueError, match="side"):
        model.forward(side="both")
    with pytest.raises(ValueError, match="translation"):
        model.forward(side="left", translation=[1.0, 2.0])
