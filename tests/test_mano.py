"""The skin in MANO's topology from a registration file of the authors' layout (a synthetic
one: the real NIMBLE_MANO_VREG.pkl is not redistributable)."""

import pickle
import shutil

import numpy as np
import pytest

from nimble_addon import load_model, load_official
from nimble_addon.mano import MANO_VREG_FILE, ManoUnavailableError, has_mano


def write_vreg(folder, n_faces, registrations=20, seed=0, **override):
    rng = np.random.default_rng(seed)
    fidx = rng.integers(0, n_faces, (registrations, 778))
    bary = rng.dirichlet(np.ones(3), (registrations, 778))
    d = {"lmk_faces_idx": fidx, "lmk_bary_coords": bary}
    d.update(override)
    with open(folder / MANO_VREG_FILE, "wb") as fh:
        pickle.dump(d, fh)
    return fidx, bary


@pytest.fixture()
def toy_with_vreg(toy_official_folder, tmp_path):
    folder = tmp_path / "model"
    shutil.copytree(toy_official_folder, folder)
    return folder


def test_mano_vertices_are_the_registered_blends(toy_with_vreg):
    probe = load_official(toy_with_vreg)
    fidx, bary = write_vreg(toy_with_vreg, probe.skin_f.shape[0])
    model = load_official(toy_with_vreg)
    assert has_mano(model)
    rng = np.random.default_rng(1)
    out = model.forward(theta=rng.standard_normal((2, 30)), mano=True)
    assert out.mano_v.shape == (2, 778, 3)
    corners = out.skin_v[:, model.skin_f[fidx]]  # (B, R, 778, 3, 3)
    expected = (corners * bary[None, ..., None]).sum(axis=3).mean(axis=1)
    np.testing.assert_allclose(out.mano_v, expected, atol=1e-9)
    left = model.forward(theta=rng.standard_normal((1, 30)), mano=True, side="left",
                         translation=[1.0, 2.0, 3.0])
    right = model.forward(pose_aa=left.pose_aa, mano=True)
    np.testing.assert_allclose(left.mano_v, right.mano_v * [1, 1, -1] + [1, 2, 3], atol=1e-9)


def test_single_registration_layout(toy_with_vreg):
    probe = load_official(toy_with_vreg)
    fidx, bary = write_vreg(toy_with_vreg, probe.skin_f.shape[0], registrations=1)
    write_vreg(toy_with_vreg, probe.skin_f.shape[0], registrations=1,
               lmk_faces_idx=fidx[0], lmk_bary_coords=bary[0])
    out = load_official(toy_with_vreg).forward(mano=True)
    assert out.mano_v.shape == (1, 778, 3)


@pytest.mark.parametrize("override, message", [
    ({"lmk_faces_idx": np.zeros((20, 700), int)}, "778"),
    ({"lmk_faces_idx": np.full((20, 778), 10 ** 6)}, "face indices"),
    ({"lmk_bary_coords": np.full((20, 778, 3), 0.5)}, "summing to 1"),
])
def test_bad_registration_is_refused(toy_with_vreg, override, message):
    probe = load_official(toy_with_vreg)
    write_vreg(toy_with_vreg, probe.skin_f.shape[0], **override)
    model = load_official(toy_with_vreg)
    with pytest.raises(ValueError, match=message):
        model.forward(mano=True)


def test_packaged_model_has_no_mano():
    model = load_model()
    assert not has_mano(model)
    with pytest.raises(ManoUnavailableError, match=MANO_VREG_FILE):
        model.forward(mano=True)


def test_hand_records_carry_the_mano_vertices(toy_with_vreg):
    from nimble_addon import dataset as ds
    from nimble_addon import ground_truth as gt

    probe = load_official(toy_with_vreg)
    write_vreg(toy_with_vreg, probe.skin_f.shape[0])
    model = load_official(toy_with_vreg)
    out = model.forward(mano=True, side="left")
    skin = gt.transform(out.skin_v[0], gt.model_to_world())
    K = ds.intrinsics(64, 64, 50)
    w2c = ds.world_to_camera_opencv(ds.frame_points(skin, [0.0, 0.0, 1.0], K, (64, 64)))
    (rec,), _ = gt.annotate_hands(model, [(out, None)], K, w2c, (64, 64))
    np.testing.assert_allclose(rec["mano_vertices_3d"], gt.transform(out.mano_v[0],
                                                                     gt.model_to_world()))
