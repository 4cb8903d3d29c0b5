"""Both model formats: the authors' pickles (restricted unpickler, quirks, round trip) and the
packaged .npz."""

import io
import os
import pickle

import numpy as np
import pytest

import nimble_addon
from nimble_addon.formats.safe_pickle import UnsafePickleError, safe_load
from toy_model import toy_official_dict, toy_texture_dict, write_toy_official

GEOMETRY_FIELDS = ("vert", "bone_f", "muscle_f", "skin_f", "all_sw", "all_pbs", "jreg_bone",
                   "shape_basis", "shape_pm_mean", "shape_pm_std", "pose_basis", "pose_mean",
                   "pose_pm_mean", "pose_pm_std", "skin_v_surface_mask")


def assert_models_equal(a, b, textures_atol=0.0):
    for key in GEOMETRY_FIELDS:
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    assert (a.bone_v_sep, a.skin_v_sep) == (b.bone_v_sep, b.skin_v_sep)
    assert a.has_textures == b.has_textures
    if a.has_textures:
        alpha = np.random.default_rng(0).normal(size=(2, 10))
        ma, mb = a.textures(alpha), b.textures(alpha)
        for name in ma:
            np.testing.assert_allclose(ma[name], mb[name], atol=textures_atol, err_msg=name)


# ---------------------------------------------------------------- the restricted unpickler

class _RunsCode:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_pickle_that_would_run_code_is_refused_and_its_code_does_not_run(tmp_path):
    marker = tmp_path / "pwned"
    path = tmp_path / "NIMBLE_DICT_9137.pkl"
    with open(path, "wb") as fh:
        pickle.dump({"vert": np.zeros((3, 3)), "evil": _RunsCode(marker)}, fh)
    with pytest.raises(UnsafePickleError) as info:
        nimble_addon.load_model(tmp_path)
    message = str(info.value)
    assert "tried to load" in message and "system" in message and "not a numpy array" in message
    assert not marker.exists()
    # sanity: the same file does run code under plain pickle (so the test could fail)
    with open(path, "rb") as fh:
        pickle.load(fh)
    assert marker.exists()


def test_refuses_builtins_eval_and_arbitrary_classes(tmp_path):
    payload = b"cbuiltins\neval\n(S'1+1'\ntR."  # protocol-0 pickle calling eval('1+1')
    path = tmp_path / "x.pkl"
    path.write_bytes(payload)
    with pytest.raises(UnsafePickleError, match="builtins.eval"):
        safe_load(path)
    path.write_bytes(pickle.dumps({"a": io.BytesIO(b"x")}))
    with pytest.raises(UnsafePickleError, match="_io.BytesIO"):
        safe_load(path)


def test_allows_arrays_scalars_and_containers(tmp_path):
    obj = {
        "a": np.arange(6, dtype=np.int64).reshape(2, 3),
        "b": [np.float32(1.5), np.int64(3), (1, 2.0, "s", None, True)],
        "c": {"nested": np.ones(4, dtype=bool), "bytes": b"\x00\x01"},
        "d": np.array(["x", "y"]),
    }
    for protocol in (2, 4, 5):
        path = tmp_path / f"p{protocol}.pkl"
        path.write_bytes(pickle.dumps(obj, protocol=protocol))
        got = safe_load(path)
        np.testing.assert_array_equal(got["a"], obj["a"])
        assert got["b"][0] == 1.5 and got["b"][2] == (1, 2.0, "s", None, True)
        assert got["c"]["bytes"] == b"\x00\x01"
        np.testing.assert_array_equal(got["d"], obj["d"])


def test_reads_np_save_wrapped_dict(tmp_path):
    d = toy_official_dict(0)
    path = tmp_path / "NIMBLE_DICT_9137.pkl"
    with open(path, "wb") as fh:
        np.save(fh, d, allow_pickle=True)
    m = nimble_addon.load_model(path)
    assert m.vert.shape[0] == np.asarray(d["vert"]).shape[1]


def test_truncated_pickle_gives_clear_error(tmp_path):
    folder = write_toy_official(tmp_path / "m", textures=False)
    pkl = folder / "NIMBLE_DICT_9137.pkl"
    pkl.write_bytes(pkl.read_bytes()[:1000])
    with pytest.raises(ValueError, match="not a readable pickle"):
        nimble_addon.load_model(folder)


# ---------------------------------------------------------------- the authors' layout

def test_quirks_are_handled(toy_official_folder):
    m = nimble_addon.load_model(toy_official_folder)
    d = toy_official_dict(0, quirks=True)
    assert np.asarray(d["vert"]).ndim == 3  # the fixture really has a batch axis
    assert m.vert.ndim == 2 and m.all_sw.ndim == 2 and m.jreg_bone.ndim == 2
    assert m.bone_f.dtype == np.int64
    assert m.shape_basis.shape[0] == 24 and m.pose_basis.shape[0] == 32  # extra components kept
    assert m.info["source"] == "official"
    assert set(m.official_extras) == {"face", "jreg_mano"}


def test_shape_basis_stored_per_vertex_is_accepted(tmp_path):
    d = toy_official_dict(1, quirks=False)
    v = d["vert"].shape[0]
    d["shape_basis"] = d["shape_basis"].reshape(-1, v, 3)
    (tmp_path / "NIMBLE_DICT_9137.pkl").write_bytes(pickle.dumps(d))
    m = nimble_addon.load_model(tmp_path)
    assert m.shape_basis.shape == (24, 3 * v)


@pytest.mark.parametrize("key, value, words", [
    ("all_sw", np.zeros((5, 25)), ["all_sw"]),
    ("bone_f", np.full((4, 3), 10 ** 6), ["bone_f", "indices"]),
    ("shape_basis", np.zeros((10, 3)), ["shape_basis"]),
    ("pose_mean", np.zeros(56), ["pose_mean"]),
    ("vert", "nan", ["vert", "NaN"]),
])
def test_bad_model_files_name_the_key(tmp_path, key, value, words):
    d = toy_official_dict(0, quirks=False)
    if isinstance(value, str):
        d[key][5, 1] = np.nan
    else:
        d[key] = value
    (tmp_path / "NIMBLE_DICT_9137.pkl").write_bytes(pickle.dumps(d))
    with pytest.raises(ValueError) as info:
        nimble_addon.load_model(tmp_path)
    assert "NIMBLE_DICT_9137.pkl" in str(info.value)
    for w in words:
        assert w in str(info.value)


def test_missing_key_and_missing_files(tmp_path):
    d = toy_official_dict(0, quirks=False)
    del d["jreg_bone"]
    (tmp_path / "NIMBLE_DICT_9137.pkl").write_bytes(pickle.dumps(d))
    with pytest.raises(ValueError, match="jreg_bone"):
        nimble_addon.load_model(tmp_path)
    with pytest.raises(FileNotFoundError, match="NIMBLE_DICT_9137.pkl"):
        nimble_addon.load_model(tmp_path / "..")
    with pytest.raises(nimble_addon.ModelNotFoundError):
        nimble_addon.load_model(tmp_path / "nowhere")
    txt = tmp_path / "model.txt"
    txt.write_text("hello")
    with pytest.raises(ValueError, match="not a NIMBLE model"):
        nimble_addon.load_model(txt)


def test_save_official_round_trip_is_exact(toy_official_folder, tmp_path):
    a = nimble_addon.load_model(toy_official_folder)
    out = nimble_addon.save_official(a, tmp_path / "again", texture_size=None)
    b = nimble_addon.load_model(out)
    assert_models_equal(a, b)
    assert b.official_extras.keys() == a.official_extras.keys()
    # the files are plain pickles of numpy arrays, as the authors' loader expects
    with open(out / "NIMBLE_DICT_9137.pkl", "rb") as fh:
        raw = pickle.load(fh)
    assert isinstance(raw["vert"], np.ndarray) and raw["all_pbs"].shape[1:] == (3, 171)
    with open(out / "NIMBLE_TEX_DICT.pkl", "rb") as fh:
        tex = pickle.load(fh)
    assert tex["diffuse"]["basis"].shape == (16 * 16 * 3, 12)


def test_packaged_model_metadata_survives_save_official(tmp_path, toy_official_folder):
    m = nimble_addon.load_model(toy_official_folder)
    m.bone_part = np.repeat(np.arange(20), 8)
    m.muscle_group = np.repeat(np.arange(7), 8)
    m.pose_presets = {"fist": np.full((20, 3), 0.1), "flat": np.zeros((20, 3))}
    m.shape_semantic = {"names": ("hand_length_mm", "hand_breadth_mm"),
                        "matrix": np.ones((20, 2)), "offset": np.zeros(20)}
    m.skin_uv = np.random.default_rng(0).random((m.skin_f.shape[0] * 3, 2))
    m.skin_uv_f = np.arange(m.skin_f.shape[0] * 3).reshape(-1, 3)
    def save_official_full_size(model, folder):
        return nimble_addon.save_official(model, folder, texture_size=None)

    for saver, target in ((save_official_full_size, tmp_path / "off"),
                          (nimble_addon.save_packaged, tmp_path / "m.npz")):
        b = nimble_addon.load_model(saver(m, target))
        np.testing.assert_array_equal(b.bone_part, m.bone_part)
        np.testing.assert_array_equal(b.muscle_group, m.muscle_group)
        assert sorted(b.pose_presets) == ["fist", "flat"]
        np.testing.assert_array_equal(b.pose_presets["fist"], m.pose_presets["fist"])
        np.testing.assert_array_equal(b.shape_semantic["matrix"], m.shape_semantic["matrix"])
        assert b.shape_semantic["names"] == m.shape_semantic["names"]
        np.testing.assert_allclose(b.skin_uv, m.skin_uv, atol=1e-6)
        np.testing.assert_array_equal(b.skin_uv_f, m.skin_uv_f)


# ---------------------------------------------------------------- the packaged format

def test_packaged_round_trip(toy_official_folder, tmp_path):
    a = nimble_addon.load_model(toy_official_folder)
    path = nimble_addon.save_packaged(a, tmp_path / "toy.npz")
    b = nimble_addon.load_model(path)
    assert b.info["source"] == "packaged"
    # float32 geometry / float16 textures: equal to storage precision ...
    rng = np.random.default_rng(1)
    args = dict(
        theta=rng.normal(size=30), beta=rng.normal(size=20), root_rotation=rng.normal(size=3)
    )
    np.testing.assert_allclose(b.forward(**args).vertices, a.forward(**args).vertices, atol=1e-3)
    for name, m in b.textures(rng.normal(size=10)).items():
        assert m.shape == (1, 16, 16, 3)
    # ... and exact from then on
    c = nimble_addon.load_model(nimble_addon.save_packaged(b, tmp_path / "again.npz"))
    assert_models_equal(b, c)


def test_packaged_textures_are_read_on_first_use(toy_official_folder, tmp_path):
    a = nimble_addon.load_model(toy_official_folder)
    path = nimble_addon.save_packaged(a, tmp_path / "toy.npz")
    b = nimble_addon.load_model(path)
    assert b.has_textures and not any(t.is_loaded for t in b.textures_space.values())
    alpha = np.linspace(-1, 1, 10)
    for name, m in b.textures(alpha).items():
        np.testing.assert_allclose(m, a.textures(alpha)[name], atol=2e-3, err_msg=name)
    assert all(t.is_loaded for t in b.textures_space.values())
    # a file replaced after the load is not silently mixed with the loaded geometry
    c = nimble_addon.load_model(path)
    nimble_addon.save_packaged(a, path)
    os.utime(path, ns=(1, 1))
    with pytest.raises(ValueError, match="changed or disappeared since it was loaded"):
        c.textures(alpha)


def test_packaged_correctives_are_stored_block_sparse(tmp_path, toy_official_folder):
    m = nimble_addon.load_model(toy_official_folder)
    pbs = np.zeros_like(m.all_pbs)
    pbs[3, :, 9:18] = 1.5  # one vertex, one bone
    m.all_pbs = pbs
    path = nimble_addon.save_packaged(m, tmp_path / "sparse.npz")
    with np.load(path) as z:
        assert z["pbs_blocks"].shape == (1, 3, 9)
    np.testing.assert_array_equal(nimble_addon.load_model(path).all_pbs, pbs)


def test_packaged_file_is_read_without_pickle(tmp_path, toy_official_folder):
    m = nimble_addon.load_model(toy_official_folder)
    path = nimble_addon.save_packaged(m, tmp_path / "m.npz")
    with np.load(path, allow_pickle=False) as z:  # would raise if anything needed unpickling
        assert str(z["format"][()]) == "nimble-packaged"


def test_not_a_packaged_model(tmp_path):
    path = tmp_path / "other.npz"
    np.savez(path, x=np.zeros(3))
    with pytest.raises(ValueError, match="not a NIMBLE packaged model"):
        nimble_addon.load_model(path)


def test_default_path_gives_clear_error_or_loads():
    if nimble_addon.PACKAGED_MODEL_PATH.is_file():
        m = nimble_addon.load_model()
        assert m.info["source"] == "packaged"
    else:
        with pytest.raises(nimble_addon.ModelNotFoundError, match="not built yet"):
            nimble_addon.load_model()


# ---------------------------------------------------------------- the authors' real form

def _authors_form_folder(folder, uv_lines):
    write_toy_official(folder)
    with open(folder / "NIMBLE_TEX_FUV.pkl", "wb") as fh:
        pickle.dump(uv_lines, fh, protocol=4)
    return folder


def test_uv_file_as_obj_lines_loads_with_textures(tmp_path):
    raw = toy_official_dict(0)
    n_faces = raw["skin_f"].shape[0]
    rng = np.random.default_rng(5)
    uv = rng.random((n_faces * 3, 2))
    uv_f = rng.permutation(n_faces * 3).reshape(-1, 3)
    lines = [f"vt {u} {v}\n" for u, v in uv]
    # corner forms the OBJ format allows: v/vt and v/vt/vn
    lines += [f"f {a + 1}/{t[0] + 1} {b + 1}/{t[1] + 1}/7 {c + 1}/{t[2] + 1}\n"
              for (a, b, c), t in zip(raw["skin_f"], uv_f)]
    m = nimble_addon.load_model(_authors_form_folder(tmp_path / "a", lines))
    assert m.has_textures and "face" in m.official_extras and "jreg_mano" in m.official_extras
    np.testing.assert_allclose(m.skin_uv, uv)
    np.testing.assert_array_equal(m.skin_uv_f, uv_f)
    # extras are written back as they were
    back = safe_load(nimble_addon.save_official(m, tmp_path / "b", texture_size=None,
                                                geodesics=False) / "NIMBLE_DICT_9137.pkl")
    np.testing.assert_array_equal(back["jreg_mano"], raw["jreg_mano"])
    np.testing.assert_array_equal(back["face"], raw["face"])


def test_texture_files_are_bgr(tmp_path):
    """The authors' maps are BGR (their demo writes them with OpenCV unchanged): the blue
    channel of a file is channel 2 of the model's maps, and it is written back the same way."""
    folder = write_toy_official(tmp_path / "a")
    tex = toy_texture_dict(0)
    m = nimble_addon.load_model(folder)
    file_mean = tex["diffuse"]["mean"].reshape(16, 16, 3)
    np.testing.assert_array_equal(m.textures_space["diffuse"].mean, file_mean[..., ::-1])
    out = nimble_addon.save_official(m, tmp_path / "b", texture_size=None, geodesics=False)
    with open(out / "NIMBLE_TEX_DICT.pkl", "rb") as fh:
        again = pickle.load(fh)
    np.testing.assert_array_equal(again["diffuse"]["mean"], tex["diffuse"]["mean"].reshape(-1))
    np.testing.assert_array_equal(again["diffuse"]["basis"], tex["diffuse"]["basis"])


@pytest.mark.parametrize("content", [b"not a pickle at all", b"\x80\x04N."])
def test_unreadable_texture_file_leaves_a_geometry_only_model(tmp_path, content):
    folder = write_toy_official(tmp_path / "a")
    (folder / "NIMBLE_TEX_DICT.pkl").write_bytes(content)
    m = nimble_addon.load_model(folder)
    assert not m.has_textures
    assert "NIMBLE_TEX_DICT.pkl could not be read" in m.info["textures"]
    assert m.forward(theta=np.zeros(30)).skin_v.shape[0] == 1
    with pytest.raises(nimble_addon.TexturesUnavailableError):
        m.textures(np.zeros(10))


def test_missing_texture_file_names_the_reason(tmp_path):
    m = nimble_addon.load_model(write_toy_official(tmp_path / "a", textures=False))
    assert "no NIMBLE_TEX_DICT.pkl" in m.info["textures"]


def test_with_root_at_puts_joint_zero_at_the_point(toy_official_folder):
    m = nimble_addon.load_model(toy_official_folder)
    out = m.forward(theta=np.full((2, 30), 0.3), root_rotation=[0.2, 0.1, -0.3])
    t = np.array([[10.0, -5.0, 3.0], [0.0, 1.0, 2.0]])
    moved = out.with_root_at(t)
    np.testing.assert_allclose(moved.joints[:, 0], t, atol=1e-4)
    np.testing.assert_allclose(moved.skin_v - out.skin_v,
                               np.broadcast_to((t - out.joints[:, 0])[:, None], out.skin_v.shape),
                               atol=1e-4)
