"""An exported folder read the way the authors' torch layer and demo read it, emulated with
numpy: the same file loading (``np.load(..., allow_pickle=True)`` of the pickles), the same
type conversion (int64 arrays stay integers, every other array becomes float32, Python ints
stay ints), the keys their constructor reads with ``.squeeze()``, the reshapes their forward
pass and texture code perform (maps reshaped to 1024 x 1024 x 3), their geodesic soft
weights, and the OBJ their demo writes from the UV file. Then the emulated forward pass is
compared with ``NimbleModel.forward`` of the folder loaded back."""

import numpy as np
import pytest

import nimble_addon
from nimble_addon.constants import KEYPOINT21_FROM_JOINT25
from toy_model import toy_official_dict, toy_texture_dict

# What their constructor reads from the model pickle, and what it does with it.
SQUEEZED_KEYS = ("vert", "face", "all_sw", "all_pbs", "jreg_mano", "jreg_bone", "shape_basis",
                 "shape_pm_std", "shape_pm_mean", "pose_basis", "pose_mean", "pose_pm_std",
                 "pose_pm_mean")
UNSQUEEZED_FACE_KEYS = ("bone_f", "muscle_f", "skin_f")
TEX_SIZE = 1024  # hard-coded in their layer


def their_conversion(value):
    """How their loader turns a loaded value into a tensor (emulated as numpy)."""
    if isinstance(value, int):
        return value
    if isinstance(value, np.ndarray):
        return value if value.dtype == np.int64 else value.astype(np.float32)
    if isinstance(value, dict):
        return {k: their_conversion(v) for k, v in value.items()}
    return value


def their_soft_weights(gd, cutoff=30.0, sigma=50.0):
    """Their collision's geodesic soft weights, as they compute them (row-normalized)."""
    d = gd.copy()
    d[d == 0] = 1e5
    d[d > cutoff] = 1e5
    w = np.exp(-d / sigma)
    norm = np.linalg.norm(w, axis=1)
    w = w / (norm[:, None] + 1e-6)
    w[norm == 0] = 0
    return w


def rodrigues_via_quaternion(aa):
    """Their axis-angle to matrix conversion (through a unit quaternion), (N, 3) -> (N, 3, 3)."""
    angle = np.linalg.norm(aa + 1e-8, axis=1, keepdims=True)
    axis = aa / angle
    w = np.cos(angle / 2)[:, 0]
    x, y, z = (np.sin(angle / 2) * axis).T
    return np.stack([w * w + x * x - y * y - z * z, 2 * x * y - 2 * w * z, 2 * w * y + 2 * x * z,
                     2 * w * z + 2 * x * y, w * w - x * x + y * y - z * z, 2 * y * z - 2 * w * x,
                     2 * x * z - 2 * w * y, 2 * w * x + 2 * y * z, w * w - x * x - y * y + z * z],
                    axis=1).reshape(-1, 3, 3)


def their_forward(pm, tex, theta, beta, alpha):
    """Their forward pass with pose PCA and without collision, in float32 numpy, reading
    only what their constructor read. Returns (verts (B, V, 3), joints (B, 25, 3),
    maps (B, 1024, 1024, 9) BGR)."""
    parents = nimble_addon.JOINT_PARENTS
    joint_bone = nimble_addon.JOINT_BONE
    b = theta.shape[0]
    n_bone = pm["bone_v_sep"]
    theta_real = theta * pm["pose_pm_std"][:30] + pm["pose_pm_mean"][:30]
    pose = (pm["pose_basis"][:30].T @ theta_real.T).T + pm["pose_mean"][None]
    pose = np.concatenate([np.zeros((b, 3), np.float32), pose], axis=1).reshape(b, 20, 3)
    beta_real = beta * pm["shape_pm_std"][:20] + pm["shape_pm_mean"][:20]
    v_shaped = (pm["shape_basis"][:20].T @ beta_real.T).reshape(-1, 3, b).transpose(2, 0, 1) \
        + pm["vert"][None]
    joints = pm["jreg_bone"] @ v_shaped[:, :n_bone]
    rot = rodrigues_via_quaternion(pose.reshape(-1, 3)).reshape(b, 20, 3, 3)
    pose_map = (rot[:, 1:] - np.eye(3, dtype=np.float32)).reshape(b, -1)
    points = v_shaped + (pm["all_pbs"] @ pose_map.T).transpose(2, 0, 1)
    world = []
    for j in range(25):
        local = np.tile(np.eye(4, dtype=np.float32), (b, 1, 1))
        local[:, :3, :3] = rot[:, joint_bone[j]] if joint_bone[j] >= 0 else np.eye(3)
        local[:, :3, 3] = joints[:, j] - (joints[:, parents[j]] if parents[j] >= 0 else 0)
        world.append(local if parents[j] < 0 else world[parents[j]] @ local)
    world = np.stack(world, axis=1)  # (B, 25, 4, 4)
    skin_tf = world.copy()
    skin_tf[:, :, :3, 3] -= np.einsum("bjkl,bjl->bjk", world[:, :, :3, :3], joints)
    sw = pm["all_sw"].reshape(1, -1, 25)
    t = np.einsum("bjkl,bvj->bvkl", skin_tf, np.broadcast_to(sw, (b,) + sw.shape[1:]))
    homo = np.concatenate([points, np.ones(points.shape[:2] + (1,), np.float32)], axis=2)
    verts = np.einsum("bvkl,bvl->bvk", t, homo)[..., :3]
    maps = []
    for name in ("diffuse", "normal", "spec"):
        real = alpha * tex[name]["std"][:10][None]
        x = (tex[name]["basis"][:, :10] @ real.T).T + tex[name]["mean"][None]
        maps.append(x.reshape(b, TEX_SIZE, TEX_SIZE, 3))
    return verts, world[:, :, :3, 3], np.clip(np.concatenate(maps, axis=-1), 0, 1)


@pytest.fixture(scope="module")
def source_model():
    """A toy model without the authors' extra keys (the export has to make them), 10
    texture components, and per-corner UVs."""
    import pickle
    import tempfile
    from pathlib import Path

    folder = Path(tempfile.mkdtemp(prefix="nimble_authors_src_"))
    raw = toy_official_dict(0, quirks=False)
    with open(folder / "NIMBLE_DICT_9137.pkl", "wb") as fh:
        pickle.dump(raw, fh, protocol=4)
    with open(folder / "NIMBLE_TEX_DICT.pkl", "wb") as fh:
        pickle.dump(toy_texture_dict(0, size=16, n_comp=10), fh, protocol=4)
    model = nimble_addon.load_model(folder)
    rng = np.random.default_rng(0)
    model.skin_uv = rng.random((model.skin_f.shape[0] * 3, 2))
    model.skin_uv_f = np.arange(model.skin_f.shape[0] * 3).reshape(-1, 3)
    return model


@pytest.fixture(scope="module")
def exported(source_model, tmp_path_factory):
    return nimble_addon.save_official(source_model, tmp_path_factory.mktemp("authors_export"))


@pytest.fixture(scope="module")
def their_dicts(exported):
    pm = their_conversion(np.load(exported / "NIMBLE_DICT_9137.pkl", allow_pickle=True))
    tex = their_conversion(np.load(exported / "NIMBLE_TEX_DICT.pkl", allow_pickle=True))
    return pm, tex


def test_their_constructor_finds_every_key_with_the_shapes_it_needs(their_dicts, source_model):
    pm, tex = their_dicts
    m = source_model
    v = m.n_vertices
    squeezed = {k: np.squeeze(pm[k]) for k in SQUEEZED_KEYS}  # KeyError on a missing key
    assert isinstance(pm["bone_v_sep"], int) and isinstance(pm["skin_v_sep"], int)
    assert squeezed["vert"].shape == (v, 3)
    assert squeezed["all_pbs"].shape == (v, 3, 171) and squeezed["all_sw"].shape == (v, 25)
    assert squeezed["shape_basis"].shape[1] == 3 * v
    for key in UNSQUEEZED_FACE_KEYS:  # used as index tensors: must stay int64, (F, 3)
        assert pm[key].dtype == np.int64 and pm[key].ndim == 2 and pm[key].shape[1] == 3
    assert squeezed["face"].dtype == np.int64 and squeezed["face"].max() < v
    np.testing.assert_array_equal(squeezed["face"][-m.skin_f.shape[0]:] - int(m.skin_v_sep),
                                  m.skin_f)
    assert pm["skin_v_surface_mask"].astype(bool).sum() == m.skin_v_surface_mask.sum()
    for name in ("diffuse", "normal", "spec"):
        for key in ("basis", "mean", "std"):
            assert key in tex[name]
        assert np.squeeze(tex[name]["mean"]).shape == (TEX_SIZE * TEX_SIZE * 3,)
        assert np.squeeze(tex[name]["basis"]).shape[0] == TEX_SIZE * TEX_SIZE * 3
        assert np.squeeze(tex[name]["basis"]).shape[1] >= 10


def test_jreg_mano_regresses_the_21_keypoints_from_the_skin(their_dicts, source_model):
    pm, _ = their_dicts
    reg = np.squeeze(pm["jreg_mano"]).astype(np.float64)
    m = source_model
    skin = m.vert[int(m.skin_v_sep):]
    assert reg.shape == (21, skin.shape[0])
    np.testing.assert_allclose(reg.sum(axis=1), 1.0, atol=1e-5)
    # The "dataset21" keypoints (nimble_addon/keypoints.py), from surface vertices only: on the
    # unposed template the joint rows reproduce the keypoint joints.
    from nimble_addon.keypoints import JOINT_KEYPOINTS, dataset21_regressor

    np.testing.assert_allclose(reg, dataset21_regressor(m), atol=1e-6)
    rest = m.forward(pose_aa=np.zeros((20, 3)), dtype=np.float64)
    joints = rest.joints[0][list(KEYPOINT21_FROM_JOINT25)]
    err = np.linalg.norm((reg @ rest.skin_v[0] - joints)[list(JOINT_KEYPOINTS)], axis=1)
    assert err.max() < 5.0  # a toy of box skins (the packaged model: tests/test_keypoints.py)
    assert not np.any(reg[:, ~m.skin_v_surface_mask])


def test_skin_geodesics_feed_their_soft_weights(their_dicts, source_model):
    pm, _ = their_dicts
    m = source_model
    gd = pm["skin_v_gd"]
    ns = m.n_vertices - int(m.skin_v_sep)
    assert gd.shape == (ns, ns)
    np.testing.assert_array_equal(np.diag(gd), 0)
    finite = np.isfinite(gd)
    np.testing.assert_allclose(gd[finite], gd.T[finite], atol=1e-4)
    assert np.all(gd[finite] <= 30.0)
    skin = m.vert[int(m.skin_v_sep):]
    a, b = m.skin_f[0, 0], m.skin_f[0, 1]
    assert gd[a, b] <= np.linalg.norm(skin[a] - skin[b]) + 1e-4
    w = their_soft_weights(gd)
    assert np.all(np.isfinite(w))
    surface = m.skin_v_surface_mask
    np.testing.assert_allclose(np.linalg.norm(w[surface], axis=1), 1.0, atol=1e-4)


def test_their_forward_pass_on_the_export_matches_ours(their_dicts, exported):
    pm, tex = their_dicts
    rng = np.random.default_rng(3)
    theta = (rng.random((2, 30)) * 2 - 1).astype(np.float32)
    beta = (rng.random((2, 20)) * 2 - 1).astype(np.float32)
    alpha = (rng.random((2, 10)) - 0.5).astype(np.float32)
    verts, joints, maps = their_forward(pm, tex, theta, beta, alpha)
    ours = nimble_addon.load_model(exported)
    out = ours.forward(theta=theta, beta=beta)
    assert np.abs(verts - out.vertices).max() < 1e-3
    assert np.abs(joints - out.joints).max() < 1e-3
    mine = ours.textures(alpha)
    for k, name in enumerate(("diffuse", "normal", "spec")):
        # the files are BGR: channel 0 of their maps is our blue
        theirs = maps[..., 3 * k: 3 * k + 3][..., ::-1]
        assert mine[name].shape == (2, TEX_SIZE, TEX_SIZE, 3)
        assert np.abs(theirs - mine[name]).max() < 1e-4


def test_their_demo_writes_a_textured_obj_from_the_uv_file(exported, source_model, tmp_path):
    lines = np.load(exported / "NIMBLE_TEX_FUV.pkl", allow_pickle=True)
    m = source_model
    skin = m.vert[int(m.skin_v_sep):]
    obj = tmp_path / "hand_skin.obj"
    with open(obj, "w") as f:  # what their demo does
        f.write("mtllib hand_skin.mtl\n")
        for v in skin:
            f.writelines("v {:.5f} {:.5f} {:.5f}\n".format(v[0], v[1], v[2]))
        f.writelines(lines)
    v, vt, faces = [], [], []
    for line in obj.read_text().splitlines():
        fields = line.split()
        if fields and fields[0] == "v":
            v.append(fields[1:])
        elif fields and fields[0] == "vt":
            vt.append([float(x) for x in fields[1:3]])
        elif fields and fields[0] == "f":
            faces.append([[int(i) for i in c.split("/")[:2]] for c in fields[1:]])
    faces = np.asarray(faces) - 1
    assert len(v) == skin.shape[0]
    np.testing.assert_array_equal(faces[..., 0], m.skin_f)
    np.testing.assert_allclose(np.asarray(vt)[faces[..., 1]], m.skin_uv[m.skin_uv_f])


def test_export_loads_back_to_the_same_forward_and_textures(exported, source_model):
    back = nimble_addon.load_model(exported)
    rng = np.random.default_rng(4)
    args = dict(theta=rng.normal(size=(3, 30)), beta=rng.normal(size=(3, 20)))
    np.testing.assert_array_equal(back.forward(**args).vertices,
                                  source_model.forward(**args).vertices)
    np.testing.assert_allclose(back.skin_uv, source_model.skin_uv)
    alpha = rng.normal(size=(1, 10))
    mine = source_model.textures(alpha)
    theirs = back.textures(alpha)
    for name in mine:  # 16² toy maps resampled to 1024²: bilinear texel-centre alignment
        up = np.clip(nimble_addon.model.upsample_bilinear(
            source_model.textures_space[name].mean, TEX_SIZE, TEX_SIZE)[None]
            + nimble_addon.model.upsample_bilinear(
                np.tensordot(alpha[0] * source_model.textures_space[name].std[:10],
                             source_model.textures_space[name].basis[:10], 1).astype(np.float32),
                TEX_SIZE, TEX_SIZE)[None], 0, 1)
        assert np.abs(theirs[name] - up).max() < 1e-5, name
        assert theirs[name].shape == (1, TEX_SIZE, TEX_SIZE, 3)
