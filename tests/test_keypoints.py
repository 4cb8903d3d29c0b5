"""The "dataset21" keypoints: wrist at the crease-section centre, joints at the NIMBLE joint
centres, tips on the skin; the shipped regressor is the one the fit gives."""

import numpy as np
import pytest

from nimble_addon import keypoints as kp
from nimble_addon import keypoints21, load_official


@pytest.fixture(scope="module")
def unseen(model):
    rng = np.random.default_rng(2027)  # not the fit's seed
    return model.forward(theta=np.clip(rng.standard_normal((24, 30)), -2, 2),
                         beta=np.clip(rng.standard_normal((24, 20)), -2, 2),
                         root_rotation=rng.standard_normal((24, 3)))


def test_regressor_rows_sum_to_one_and_are_sparse(model):
    reg = kp.dataset21_regressor(model)
    sl = model.tissue_slices["skin"]
    assert reg.shape == (21, sl.stop - sl.start)
    np.testing.assert_allclose(reg.sum(axis=1), 1.0, atol=1e-9)
    assert (np.count_nonzero(reg, axis=1) <= 200).all()
    assert kp.dataset21_regressor(model) is reg  # cached


def test_shipped_regressor_is_the_fitted_one(model):
    shipped = kp.load_regressor(model, kp.PACKAGED_REGRESSOR_PATH)
    assert shipped is not None, "keypoints_dataset21.npz does not match the packaged model"
    np.testing.assert_allclose(shipped, kp.fit_dataset21(model), atol=1e-9)


def test_wrist_is_at_the_crease_section_centre(model):
    rng = np.random.default_rng(4)
    betas = np.vstack([np.zeros(20), np.clip(rng.standard_normal((12, 20)) * 1.5, -2.5, 2.5)])
    out = model.forward(beta=betas)
    k = model.keypoints(out.skin_v)
    for i in range(len(betas)):
        centre = kp.crease_centre(out.skin_v[i], model.skin_f, out.joints[i])
        assert np.linalg.norm(k[i, 0] - centre) < 5.0


def test_wrist_is_proximal_of_the_wrist_joint(model):
    out = model.forward()
    axis, length = kp.palm_axis(out.joints[0])
    along = (model.keypoints(out.skin_v)[0, 0] - out.joints[0, 0]) @ axis
    assert along == pytest.approx(kp.WRIST_CREASE_OFFSET * length, abs=1.0)


def test_joint_keypoints_are_the_joint_centres_on_unseen_hands(model, unseen):
    k = model.keypoints(unseen.skin_v)[:, kp.JOINT_KEYPOINTS]
    j = keypoints21(unseen.joints)[:, kp.JOINT_KEYPOINTS]
    err = np.linalg.norm(k - j, axis=-1)
    assert err.mean() < 0.5 and err.max() < 4.0


def test_tips_are_on_the_skin_beyond_the_fingertip_joints(model, unseen):
    k = model.keypoints(unseen.skin_v)
    reg = kp.dataset21_regressor(model)
    for kpi, (dip, tip) in zip(kp.TIP_KEYPOINTS, kp.TIP_AXES):
        verts = np.flatnonzero(reg[kpi])
        # three vertices of one skin face: the keypoint lies on the posed surface
        assert len(verts) == 3
        assert any(set(f) == set(verts) for f in model.skin_f[(model.skin_f == verts[0]).any(1)])
        axis = unseen.joints[:, tip] - unseen.joints[:, dip]
        beyond = np.einsum("bc,bc->b", k[:, kpi] - unseen.joints[:, tip], axis)
        assert (beyond > 0).all()


def test_both_conventions_by_name(model):
    out = model.forward()
    np.testing.assert_array_equal(kp.keypoints_of(model, out, "nimble_joints21"),
                                  keypoints21(out.joints))
    np.testing.assert_array_equal(kp.keypoints_of(model, out, "dataset21"),
                                  model.keypoints(out.skin_v))
    with pytest.raises(ValueError, match="convention"):
        kp.keypoints_of(model, out, "mano16")
    with pytest.raises(ValueError, match="skin_v"):
        model.keypoints(out.bone_v)


def test_another_model_gets_its_own_fit(toy_official_folder):
    toy = load_official(toy_official_folder)
    assert kp.load_regressor(toy, kp.PACKAGED_REGRESSOR_PATH) is None
    out = toy.forward()
    k = toy.keypoints(out.skin_v)
    assert k.shape == (1, 21, 3) and np.all(np.isfinite(k))
