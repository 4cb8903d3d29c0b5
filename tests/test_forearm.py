"""The forearm (nimble_addon.forearm): reach, watertight seam, linearity in the shaped vertices,
rigid with the root, no inverted triangle over the wrist's range of motion. Core only, no bpy."""

import numpy as np
import pytest

from nimble_addon import forearm as fa
from nimble_addon.loading import PACKAGED_MODEL_PATH, load_model
from nimble_addon.rotations import aa_to_matrix, matrix_to_aa

pytestmark = pytest.mark.skipif(not PACKAGED_MODEL_PATH.is_file(),
                                reason="the packaged model is not built")


@pytest.fixture(scope="module")
def model():
    return load_model()


@pytest.fixture(scope="module")
def layout(model):
    return fa.build_layout(model, 240.0)


def _face_normals(v, f):
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def _outward(layout, v, j0):
    """Face normal . outward radial direction (from the forearm axis) per face."""
    f = layout.faces
    c = v[f].mean(1) - j0
    radial = c - np.outer(c @ layout.axis, layout.axis)
    radial /= np.maximum(np.linalg.norm(radial, axis=1, keepdims=True), 1e-9)
    return (_face_normals(v, f) * radial).sum(1)


@pytest.mark.parametrize("length", [120.0, 240.0])
def test_reach_past_the_wrist_joint(model, length):
    lay = fa.build_layout(model, length)
    out = model.forward()
    v = fa.forearm_from_forward(model, lay, out)[0]
    reach = ((v - out.joints[0, 0]) @ lay.axis).max()
    assert reach >= length - 1e-6
    assert reach <= length + 2.0


def test_bad_length_is_refused(model):
    for bad in (0.0, -5.0, float("nan"), 8.0):
        with pytest.raises(ValueError, match="forearm length"):
            fa.build_layout(model, bad)


def test_seam_is_the_skin_loop_and_hidden_skin_is_proximal(model, layout):
    out = model.forward(theta=np.full(30, 0.5), root_rotation=[0.3, -0.2, 0.4])
    v = fa.forearm_from_forward(model, layout, out)[0]
    n = len(layout.loop)
    np.testing.assert_allclose(v[:n], out.skin_v[0, layout.loop])
    assert not layout.hidden[layout.loop].any()
    # every face of the tube is used twice per edge except at the seam loop (watertight tube)
    f = layout.faces
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), 1)
    _, cnt = np.unique(e, axis=0, return_counts=True)
    assert (cnt == 1).sum() == n and (cnt <= 2).all()


def test_faces_point_outwards_at_rest(model, layout):
    out = model.forward()
    v = fa.forearm_from_forward(model, layout, out)[0]
    d = _outward(layout, v, out.joints[0, 0])
    tube = layout.t_mm[layout.faces].max(1) <= layout.ring_t[-len(fa.END_RINGS) - 1]
    assert (d[tube] > 0.5).all()  # the tube's faces face away from its axis
    assert (d > 0.0).all()  # the rounded end's too


def test_linear_in_the_shaped_vertices(model, layout):
    rng = np.random.default_rng(0)
    b1, b2 = rng.normal(size=20), rng.normal(size=20)

    def rest(beta):
        return fa.forearm_rest(layout, fa.shaped_rest_skin(model, beta), model.rest_joints(beta))[0]

    lhs = rest(0.5 * (b1 + b2))
    rhs = 0.5 * (rest(b1) + rest(b2))
    np.testing.assert_allclose(lhs, rhs, atol=1e-6)
    # and it follows beta: girth and length change
    assert np.abs(rest(b1) - rest(b2)).max() > 1.0


def _wrist_rotation(layout, flex_deg, dev_deg, pro_deg):
    """Root rotation: flexion about the wrist's lateral axis (e1 x axis ~ palm plane normal
    is e2), deviation about the palm normal, pronation about the forearm axis."""
    r = (aa_to_matrix(np.radians(pro_deg) * layout.axis[None])[0]
         @ aa_to_matrix(np.radians(dev_deg) * layout.e2[None])[0]
         @ aa_to_matrix(np.radians(flex_deg) * layout.e1[None])[0])
    return matrix_to_aa(r[None])[0]


@pytest.mark.parametrize("flex,dev,pro", [(-80, 0, 0), (80, 0, 0), (0, -30, 0), (0, 20, 0),
                                          (0, 0, -90), (0, 0, 90), (60, 20, 90), (-80, -30, -90)])
def test_no_inverted_triangle_over_the_wrist_range(model, layout, flex, dev, pro):
    rot = _wrist_rotation(layout, flex, dev, pro)
    rest_out = model.forward()
    rest_n = _face_normals(fa.forearm_from_forward(model, layout, rest_out)[0], layout.faces)
    for theta in (np.zeros(30), np.random.default_rng(1).normal(size=30)):
        out = model.forward(theta=theta, root_rotation=rot)
        v = fa.forearm_from_forward(model, layout, out)[0]
        r = aa_to_matrix(rot[None])[0]
        n = _face_normals(v, layout.faces)
        assert ((n * (rest_n @ r.T)).sum(1) > 0.2).all()


def test_rigid_with_the_root(model, layout):
    rot = _wrist_rotation(layout, 40, 10, 30)
    out0, out1 = model.forward(), model.forward(root_rotation=rot, translation=[5, -3, 2])
    v0 = fa.forearm_from_forward(model, layout, out0)[0]
    v1 = fa.forearm_from_forward(model, layout, out1)[0]
    n = len(layout.loop)
    r = aa_to_matrix(rot[None])[0]
    j0 = out0.joints[0, 0]
    expect = (v0[n:] - j0) @ r.T + out1.joints[0, 0]
    np.testing.assert_allclose(v1[n:], expect, atol=1e-6)


def test_left_hand_forearm_is_the_mirror_image(model, layout):
    from nimble_addon.handedness import forward_side, mirror_points

    kw = dict(theta=np.full(30, 0.3), beta=np.full(20, 0.2), root_rotation=[0.2, 0.5, -0.1])
    right = fa.forearm_from_forward(model, layout, model.forward(**kw), kw["beta"])
    left = fa.forearm_from_forward(model, layout, forward_side(model, "left", **kw), kw["beta"])
    np.testing.assert_allclose(left, mirror_points(right), atol=1e-9)
    np.testing.assert_array_equal(fa.side_faces(layout, "left")[:, [0, 2, 1]], layout.faces)


def _deviation_from_rigid(model, layout, out):
    """(R + 1, n, 3) each ring's offset from the root's rigid motion of its rest points (the
    end's pole left out)."""
    n = len(layout.loop)
    v = fa.forearm_from_forward(model, layout, out)[0]
    rest = fa.forearm_rest(layout, fa.shaped_rest_skin(model), out.rest_joints)[0]
    r = aa_to_matrix(np.asarray(out.pose_aa, dtype=np.float64)[:, 0])[0]
    t = out.joints[0, 0] - r @ out.rest_joints[0, 0]
    return (v - (rest @ r.T + t))[:-1].reshape(-1, n, 3)


def test_wrist_loop_deformation_fades_out_over_the_first_rings(model, layout):
    """Ring 0 moves with the hand's wrist skin (pose correctives, skinning); the next rings
    take a smoothly decreasing share of that, and from SEAM_BLEND_MM on the forearm is rigid
    with the root: no step between ring 0 and ring 1."""
    rng = np.random.default_rng(4)
    n = len(layout.loop)
    ring_blend = layout.seam_blend[::n][: len(layout.ring_t) + 1]
    for _ in range(3):
        out = model.forward(theta=rng.normal(size=30) * 1.5, root_rotation=rng.normal(size=3),
                            dtype=np.float64)
        dev = _deviation_from_rigid(model, layout, out)
        size = np.linalg.norm(dev[0], axis=1).max()
        assert size > 0.1  # the correctives do move the wrist loop
        rigid = layout.ring_t >= fa.SEAM_BLEND_MM
        assert np.abs(dev[1:][rigid]).max() < 1e-6
        # ring r keeps about its share of the loop's offset (the weights blend too)
        for r in (1, 2, 3):
            share = np.linalg.norm(dev[r] - ring_blend[r] * dev[0], axis=1).max()
            assert share < 0.02 * size + 1e-3
        step = np.linalg.norm(dev[1] - dev[0], axis=1).max()
        assert step < 0.15 * size


def test_skinning_weights_and_correctives_blend_from_the_loop(model, layout):
    w = fa.forearm_weights(layout)
    n = len(layout.loop)
    np.testing.assert_allclose(w.sum(1), 1.0, atol=1e-9)
    skin = model.tissue_slices["skin"]
    np.testing.assert_allclose(w[:n], np.asarray(model.all_sw[skin])[layout.loop])
    far = layout.seam_blend == 0
    assert far.any() and np.all(w[far, 0] == 1.0)
    c = fa.forearm_correctives(layout)
    np.testing.assert_allclose(c[:n], np.asarray(model.all_pbs[skin])[layout.loop])
    assert np.all(c[far] == 0)


def test_seam_subsurface_damping_is_one_on_the_loop_and_fades_within_its_length(model, layout):
    skin, arm = fa.seam_subsurface_damping(layout)
    n = len(layout.loop)
    assert np.all(skin[layout.loop] == 1.0) and np.all(arm[:n] == 1.0)
    assert np.all((skin >= 0) & (skin <= 1)) and np.all((arm >= 0) & (arm <= 1))
    far_skin = layout.skin_t_mm < layout.skin_t_mm[layout.loop].min() - fa.SEAM_SUBSURFACE_MM
    assert far_skin.any() and np.all(skin[far_skin] == 0.0)
    assert np.all(arm[layout.t_mm >= fa.SEAM_SUBSURFACE_MM] == 0.0)
    assert 0 < skin[~far_skin & ~layout.hidden].min() < 1  # a smooth fade, not a step
