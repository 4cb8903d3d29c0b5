"""The bpy-free forward pass: properties of the maths, and agreement with an independent
loop-per-vertex implementation of DESIGN.md (tests/reference.py)."""

import numpy as np
import pytest

import nimble_addon
from reference import reference_forward, reference_textures, squeeze
from toy_model import toy_official_dict, toy_texture_dict


@pytest.fixture(scope="module")
def model(toy_official_folder):
    return nimble_addon.load_model(toy_official_folder)


@pytest.fixture(scope="module")
def raw():
    return toy_official_dict(0, quirks=True)


def _rng(seed):
    return np.random.default_rng(seed)


def test_rest_pose_reproduces_shaped_template(model):
    rng = _rng(1)
    beta = rng.normal(size=20)
    zero_pose = np.zeros((20, 3))
    out = model.forward(dtype=np.float64, pose_aa=zero_pose, beta=beta)
    # all_pbs @ (R - I) vanishes at R = I, and identity transforms leave v_shaped as it is.
    beta_real = beta * model.shape_pm_std[:20] + model.shape_pm_mean[:20]
    shaped = model.vert + (model.shape_basis[:20].T @ beta_real).reshape(-1, 3)
    np.testing.assert_allclose(out.vertices[0], shaped, atol=1e-9)
    np.testing.assert_allclose(out.joints[0], out.rest_joints[0], atol=1e-9)


def test_joints_are_regressed_from_bone_vertices(model):
    beta = _rng(2).normal(size=20)
    out = model.forward(dtype=np.float64, pose_aa=np.zeros((20, 3)), beta=beta)
    expected = model.jreg_bone @ out.bone_v[0]
    np.testing.assert_allclose(out.rest_joints[0], expected, atol=1e-9)


def test_single_bone_vertices_move_rigidly(model):
    rng = _rng(3)
    theta, beta = rng.normal(size=30), rng.normal(size=20)
    # Rigid only without correctives: drop them for this check.
    rigid = nimble_addon.NimbleModel(**{**model.__dict__, "all_pbs": np.zeros_like(model.all_pbs)})
    rest = rigid.forward(dtype=np.float64, pose_aa=np.zeros((20, 3)), beta=beta).vertices[0]
    posed = rigid.forward(
        dtype=np.float64,
        theta=theta,
        beta=beta,
        root_rotation=rng.normal(size=3),
        translation=rng.normal(size=3) * 20,
    ).vertices[0]
    one_hot = np.flatnonzero(np.isclose(model.all_sw.max(axis=1), 1.0))
    by_joint = model.all_sw[one_hot].argmax(axis=1)
    assert len(np.unique(by_joint)) == 20
    for j in np.unique(by_joint):
        idx = one_hot[by_joint == j]
        d_rest = np.linalg.norm(rest[idx, None] - rest[None, idx], axis=-1)
        d_posed = np.linalg.norm(posed[idx, None] - posed[None, idx], axis=-1)
        np.testing.assert_allclose(d_posed, d_rest, atol=1e-9)
        # ... and it really is a rotation (not a reflection): signed volume kept.
        a, b, c, d = idx[:4]
        def vol(p):
            return np.linalg.det(np.stack([p[b] - p[a], p[c] - p[a], p[d] - p[a]]))

        assert np.isclose(vol(posed), vol(rest), atol=1e-6)


def test_batch_equals_items(model):
    rng = _rng(4)
    b = 5
    args = dict(theta=rng.normal(size=(b, 30)), beta=rng.normal(size=(b, 20)),
                root_rotation=rng.normal(size=(b, 3)), translation=rng.normal(size=(b, 3)))
    batch = model.forward(dtype=np.float64, **args)
    assert batch.vertices.shape == (b, model.n_vertices, 3)
    assert batch.joints.shape == (b, 25, 3)
    for i in range(b):
        one = model.forward(dtype=np.float64, **{k: v[i] for k, v in args.items()})
        assert one.vertices.shape[0] == 1
        np.testing.assert_allclose(one.vertices[0], batch.vertices[i], atol=1e-9)
        np.testing.assert_allclose(one.joints[0], batch.joints[i], atol=1e-9)


def test_batch_of_one_broadcasts(model):
    rng = _rng(5)
    beta = rng.normal(size=20)
    theta = rng.normal(size=(3, 30))
    out = model.forward(dtype=np.float64, theta=theta, beta=beta)
    for i in range(3):
        np.testing.assert_allclose(
            out.vertices[i], model.forward(dtype=np.float64, theta=theta[i], beta=beta).vertices[0]
        )


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("dtype, tol", [(np.float64, 1e-6), (np.float32, 1e-3)])
def test_vectorized_agrees_with_slow_reference(model, raw, seed, dtype, tol):
    rng = _rng(10 + seed)
    theta, beta = rng.normal(size=30), rng.normal(size=20)
    root, trans = rng.normal(size=3) * 0.7, rng.normal(size=3) * 15
    out = model.forward(dtype=dtype, theta=theta, beta=beta, root_rotation=root,
                        translation=trans)
    assert out.vertices.dtype == dtype and out.joints.dtype == dtype
    ref_v, ref_j = reference_forward(raw, theta, beta, root, trans)
    assert np.abs(out.vertices[0] - ref_v).max() < tol
    assert np.abs(out.joints[0] - ref_j).max() < tol


def test_pose_aa_bypasses_pca_and_root_rotation_replaces_row0(model, raw):
    rng = _rng(20)
    aa = rng.normal(size=(20, 3)) * 0.5
    root = rng.normal(size=3)
    out = model.forward(dtype=np.float64, pose_aa=aa, root_rotation=root)
    ref_aa = aa.copy()
    ref_aa[0] = root
    ref_v, ref_j = reference_forward(raw, pose_aa=ref_aa)
    assert np.abs(out.vertices[0] - ref_v).max() < 1e-6
    assert np.abs(out.joints[0] - ref_j).max() < 1e-6
    np.testing.assert_allclose(out.pose_aa[0], ref_aa)


def test_theta_to_pose_aa_matches_forward(model):
    theta = _rng(21).normal(size=(2, 30))
    aa = model.theta_to_pose_aa(theta)
    a = model.forward(dtype=np.float64, theta=theta).vertices
    b = model.forward(dtype=np.float64, pose_aa=aa).vertices
    np.testing.assert_allclose(a, b, atol=1e-9)


def test_translation_moves_everything(model):
    t = np.array([3.0, -7.0, 11.0])
    base = model.forward(dtype=np.float64, theta=np.ones(30) * 0.3)
    moved = model.forward(dtype=np.float64, theta=np.ones(30) * 0.3, translation=t)
    np.testing.assert_allclose(
        moved.vertices - base.vertices, np.broadcast_to(t, base.vertices.shape)
    )
    np.testing.assert_allclose(moved.joints - base.joints, np.broadcast_to(t, base.joints.shape))


def test_tissue_outputs_split_the_vertices(model):
    out = model.forward(dtype=np.float64, )
    n = out.bone_v.shape[1] + out.muscle_v.shape[1] + out.skin_v.shape[1]
    assert n == model.n_vertices
    np.testing.assert_array_equal(np.concatenate([out.bone_v, out.muscle_v, out.skin_v], 1),
                                  out.vertices)


def test_textures_match_reference(model):
    rng = _rng(30)
    alpha = rng.normal(size=(2, 10))
    maps = model.textures(alpha)
    assert set(maps) == {"diffuse", "normal", "spec"}
    for i in range(2):
        ref = reference_textures(toy_texture_dict(0), alpha[i])
        for name in maps:
            assert maps[name].shape == (2,) + ref[name].shape
            assert np.abs(maps[name][i] - ref[name]).max() < 1e-5
    assert all(m.min() >= 0 and m.max() <= 1 for m in maps.values())


def test_low_resolution_components_are_upsampled_consistently(model):
    """A TextureSpace whose components are stored at half resolution equals the full-res one
    built from the same upsampled components."""
    space = model.textures_space["diffuse"]
    low = space.basis[:, ::2, ::2]
    half = nimble_addon.TextureSpace(mean=space.mean, basis=low, std=space.std)
    full_basis = nimble_addon.model.upsample_bilinear(low, *space.size)
    full = nimble_addon.TextureSpace(mean=space.mean, basis=full_basis, std=space.std)
    alpha = _rng(31).normal(size=(1, 10))
    np.testing.assert_allclose(half.evaluate(alpha), full.evaluate(alpha), atol=1e-6)


def test_upsample_bilinear_preserves_constants_and_linear_ramps():
    img = np.full((1, 4, 4, 3), 0.25, dtype=np.float32)
    up = nimble_addon.model.upsample_bilinear(img, 16, 16)
    np.testing.assert_allclose(up, 0.25)
    ramp = np.arange(8, dtype=np.float64)[None, None, :, None] * np.ones((1, 8, 8, 1))
    up = nimble_addon.model.upsample_bilinear(ramp, 8, 16)
    # texel-centre alignment: interior of a linear ramp stays linear, slope halves
    np.testing.assert_allclose(np.diff(up[0, 0, 2:-2, 0]), 0.5)


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(theta=np.zeros(29)), ["theta", "30"]),
        (dict(beta=np.zeros((2, 3, 20))), ["beta"]),
        (dict(root_rotation=np.zeros(4)), ["root_rotation", "3"]),
        (dict(translation=[1.0, np.nan, 0.0]), ["translation", "NaN"]),
        (dict(theta=np.full(30, np.inf)), ["theta", "infinite"]),
        (dict(pose_aa=np.zeros((19, 3))), ["pose_aa", "(20, 3)"]),
        (dict(theta=np.zeros((2, 30)), beta=np.zeros((3, 20))), ["batch"]),
        (dict(thetta=np.zeros(30)), ["thetta"]),
        (dict(theta=np.zeros(30), pose_aa=np.zeros((20, 3))), ["theta", "pose_aa"]),
        (dict(theta="abc"), ["theta"]),
    ],
)
def test_bad_arguments_raise_value_error_naming_them(model, kwargs, words):
    with pytest.raises(ValueError) as info:
        model.forward(dtype=np.float64, **kwargs)
    for w in words:
        assert w in str(info.value)


def test_bad_alpha_raises(model):
    with pytest.raises(ValueError, match="alpha"):
        model.textures(np.zeros(9))
    with pytest.raises(ValueError, match="alpha"):
        model.textures(np.full(10, np.nan))


def test_geometry_only_model_textures_raise_clearly(tmp_path):
    from toy_model import write_toy_official

    folder = write_toy_official(tmp_path / "geo", textures=False)
    m = nimble_addon.load_model(folder)
    assert not m.has_textures
    with pytest.raises(nimble_addon.TexturesUnavailableError, match="NIMBLE_TEX_DICT.pkl"):
        m.textures(np.zeros(10))
    # geometry still works
    assert m.forward(dtype=np.float64, theta=np.zeros(30)).skin_v.shape[0] == 1


def test_keypoints21_drops_the_metacarpal_bases():
    j = np.arange(25 * 3, dtype=float).reshape(25, 3)
    k = nimble_addon.keypoints21(j)
    assert k.shape == (21, 3)
    kept = {int(r[0]) // 3 for r in k}
    assert kept == set(range(25)) - {5, 10, 15, 20}
    assert nimble_addon.KEYPOINT21_NAMES[0] == "wrist" and len(nimble_addon.KEYPOINT21_NAMES) == 21
    # batched
    assert nimble_addon.keypoints21(np.zeros((4, 25, 2))).shape == (4, 21, 2)
    with pytest.raises(ValueError):
        nimble_addon.keypoints21(np.zeros((21, 3)))


def test_names_follow_design_order():
    assert len(nimble_addon.JOINT_NAMES) == 25 and len(nimble_addon.BONE_NAMES) == 20
    assert nimble_addon.JOINT_NAMES[:5] == ("carpal", "met1", "pro1", "dis1", "dis1_end")
    assert nimble_addon.BONE_NAMES[4:8] == ("met2", "pro2", "int2", "dis2")
    # every joint's parent precedes it; tips have no bone
    for j, p in enumerate(nimble_addon.JOINT_PARENTS):
        assert p < j
    assert [j for j, b in enumerate(nimble_addon.JOINT_BONE) if b < 0] == [4, 9, 14, 19, 24]


def test_model_to_blender_is_scaled_rotation_to_z_up():
    m = nimble_addon.MODEL_TO_BLENDER
    r = m[:3, :3] * 1000.0
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(r), 1.0)
    np.testing.assert_allclose(r @ [0, 1, 0], [0, 0, 1])  # model up (y) -> Blender up (z)


def test_squeeze_helper_is_consistent_with_loader(model, raw):
    s = squeeze(raw)
    np.testing.assert_array_equal(model.vert, s["vert"])
    assert model.bone_v_sep == s["bone_v_sep"]
