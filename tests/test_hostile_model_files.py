"""Model files made by a careless or hostile hand: memory bombs, malformed headers and JSON,
non-finite data. Each must give a clear ValueError (the CLI's exit 2) without allocating
what the file asks for; memory is measured with tracemalloc (numpy reports its buffers)."""

import io
import json
import pickle
import tracemalloc
import zipfile

import numpy as np
import pytest

import nimble_addon
from nimble_addon.formats.safe_pickle import UnsafePickleError, safe_load
from toy_model import toy_official_dict, toy_texture_dict, write_toy_official

MB = 2**20


def peak_bytes(fn):
    """Run fn(); return (its exception or None, the peak traced allocation in bytes)."""
    tracemalloc.start()
    try:
        try:
            fn()
            error = None
        except Exception as exc:  # noqa: BLE001 - returned to the test
            error = exc
        return error, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def write_pickle(path, obj):
    with open(path, "wb") as fh:
        pickle.dump(obj, fh, protocol=4)
    return path


class ReducesTo:
    """Pickles as ``func(*args)``: how a hand-made pickle asks for an allocation."""

    def __init__(self, func, args):
        self.func, self.args = func, args

    def __reduce__(self):
        return self.func, self.args


# ---------------------------------------------------------------- pickles (item 6)

def test_tiny_bytearray_pickle_asking_for_hundreds_of_megabytes_is_refused(tmp_path):
    path = write_pickle(tmp_path / "bomb.pkl", ReducesTo(bytearray, (300 * MB,)))
    assert path.stat().st_size < 100
    error, peak = peak_bytes(lambda: safe_load(path))
    assert isinstance(error, UnsafePickleError) and "bytes" in str(error)
    assert peak < 20 * MB


def test_array_constructor_asking_for_a_huge_mask_is_refused(tmp_path):
    path = write_pickle(tmp_path / "mask.pkl",
                        ReducesTo(np.ndarray, ((300 * MB,), np.dtype("?"))))
    error, peak = peak_bytes(lambda: safe_load(path))
    assert isinstance(error, UnsafePickleError)
    assert peak < 20 * MB


def test_shared_lists_do_not_expand_when_converted(tmp_path):
    raw = toy_official_dict(0)
    row = [0.0] * 1000
    raw["vert"] = [row] * 40_000  # 40 M floats described in a few kB
    path = write_pickle(tmp_path / "NIMBLE_DICT_9137.pkl", raw)
    error, peak = peak_bytes(lambda: nimble_addon.load_model(tmp_path))
    assert isinstance(error, ValueError) and "nested list" in str(error)
    assert peak < 60 * MB + path.stat().st_size * 4


def test_unknown_large_key_is_refused(tmp_path):
    raw = toy_official_dict(0)
    raw["something_else"] = np.zeros(5 * MB)  # 40 MB
    write_pickle(tmp_path / "NIMBLE_DICT_9137.pkl", raw)
    with pytest.raises(ValueError, match="unknown key"):
        nimble_addon.load_model(tmp_path)


def test_small_unknown_keys_are_kept(tmp_path):
    raw = toy_official_dict(0)
    raw["note"] = np.arange(5)
    write_pickle(tmp_path / "NIMBLE_DICT_9137.pkl", raw)
    m = nimble_addon.load_model(tmp_path)
    np.testing.assert_array_equal(m.official_extras["note"], np.arange(5))


def test_safe_load_reads_a_plain_npy(tmp_path):
    np.save(tmp_path / "a.npy", np.arange(12.0).reshape(3, 4))
    np.testing.assert_array_equal(safe_load(tmp_path / "a.npy"), np.arange(12.0).reshape(3, 4))


# ---------------------------------------------------------------- non-finite data (item 4)

@pytest.mark.parametrize("key", ["pose_mean", "pose_pm_mean", "shape_pm_std", "shape_pm_mean",
                                 "pose_pm_std", "vert", "all_pbs"])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_geometry_is_refused(tmp_path, key, bad):
    raw = toy_official_dict(0)
    a = np.array(raw[key], dtype=np.float64)
    a.reshape(-1)[3] = bad
    raw[key] = a
    write_pickle(tmp_path / "NIMBLE_DICT_9137.pkl", raw)
    with pytest.raises(ValueError, match=key):
        nimble_addon.load_model(tmp_path)


@pytest.mark.parametrize("part", ["mean", "std", "basis"])
def test_non_finite_texture_data_never_reaches_the_maps(tmp_path, part):
    folder = write_toy_official(tmp_path / "m")
    tex = toy_texture_dict(0)
    a = np.array(tex["spec"][part], dtype=np.float64)
    a.reshape(-1)[0] = np.nan
    tex["spec"][part] = a
    write_pickle(folder / "NIMBLE_TEX_DICT.pkl", tex)
    m = nimble_addon.load_model(folder)
    assert not m.has_textures and "NaN" in m.info["textures"]
    with pytest.raises(nimble_addon.TexturesUnavailableError, match="NaN"):
        m.textures(np.zeros(10))


def test_non_finite_packaged_texture_is_refused_when_read(tmp_path, toy_official_folder):
    m = nimble_addon.load_model(toy_official_folder)
    m.textures_space["normal"].basis[0, 0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="normal"):
        m.validate()


# ---------------------------------------------------------------- packaged files (items 6, 7)

@pytest.fixture(scope="module")
def packaged_members(toy_official_folder, tmp_path_factory):
    path = nimble_addon.save_packaged(nimble_addon.load_model(toy_official_folder),
                                      tmp_path_factory.mktemp("pk") / "toy.npz")
    with zipfile.ZipFile(path) as zf:
        return {name: zf.read(name) for name in zf.namelist()}


def rewrite(members, path, replace=(), drop=(), compress=zipfile.ZIP_DEFLATED):
    replace = dict(replace)
    with zipfile.ZipFile(path, "w", compression=compress) as zf:
        for name, data in members.items():
            if name in drop:
                continue
            zf.writestr(name, replace.pop(name, data))
        for name, data in replace.items():  # entries the file did not have
            zf.writestr(name, data)
    return path


def npy_bytes(array):
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=False)
    return buf.getvalue()


def npy_header_only(shape, dtype="<f4"):
    header = {"descr": dtype, "fortran_order": False, "shape": tuple(shape)}
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, header)
    return buf.getvalue()  # magic and header, no data


def test_packaged_header_claiming_a_trillion_elements_is_refused(packaged_members, tmp_path):
    path = rewrite(packaged_members, tmp_path / "m.npz",
                   {"vert.npy": npy_header_only((10**12, 3)) + b"\0" * 64})
    error, peak = peak_bytes(lambda: nimble_addon.load_model(path))
    assert isinstance(error, ValueError) and "vert" in str(error) and "claims" in str(error)
    assert peak < 50 * MB


def test_packaged_entry_with_thousands_of_axes_is_refused(packaged_members, tmp_path):
    path = rewrite(packaged_members, tmp_path / "m.npz",
                   {"pose_mean.npy": npy_header_only((0,) * 3000)})
    error, peak = peak_bytes(lambda: nimble_addon.load_model(path))
    assert isinstance(error, ValueError) and "axes" in str(error)
    assert peak < 50 * MB


def test_packaged_unknown_large_entry_is_refused(packaged_members, tmp_path):
    path = rewrite(packaged_members, tmp_path / "m.npz",
                   {"extra.npy": npy_bytes(np.zeros(3 * MB, np.float64))})
    with pytest.raises(ValueError, match="unknown entry 'extra'"):
        nimble_addon.load_model(path)


def test_packaged_missing_format_version(packaged_members, tmp_path):
    path = rewrite(packaged_members, tmp_path / "m.npz", drop={"format_version.npy"})
    with pytest.raises(ValueError, match="format_version"):
        nimble_addon.load_model(path)


def test_packaged_bad_pbs_index(packaged_members, tmp_path):
    index = np.load(io.BytesIO(packaged_members["pbs_index.npy"]))
    index[0, 0] = 10**6
    path = rewrite(packaged_members, tmp_path / "m.npz", {"pbs_index.npy": npy_bytes(index)})
    with pytest.raises(ValueError, match="pbs_index"):
        nimble_addon.load_model(path)


def test_packaged_corrupted_member(packaged_members, tmp_path):
    path = rewrite(packaged_members, tmp_path / "m.npz")
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo("all_sw.npy")
    start = info.header_offset + 30 + len(info.filename) + len(info.extra)
    for k in range(start + 40, start + min(info.compress_size, 400)):
        data[k] ^= 0x5A
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="all_sw|not a readable"):
        nimble_addon.load_model(path)


@pytest.mark.parametrize("text, words", [
    (json.dumps(["a", "list"]), "JSON object"),
    ("[" * 100_000 + "]" * 100_000, "not valid JSON"),
    ('{"info": {"n": ' + "9" * 5000 + "}}", "not valid JSON"),
    ('{"joint_names": 5}', "joint_names"),
])
def test_packaged_bad_meta_json(packaged_members, tmp_path, text, words):
    path = rewrite(packaged_members, tmp_path / "m.npz",
                   {"meta_json.npy": npy_bytes(np.array(text))})
    with pytest.raises(ValueError, match=words):
        nimble_addon.load_model(path)


# ---------------------------------------------------------------- forward inputs (item 12)

@pytest.mark.parametrize("value, words", [
    (np.ones(30, dtype=bool), "booleans"),
    (np.ones(30) * 1j, "complex"),
    (["0.5"] * 30, "strings"),
    ([True] * 30, "booleans"),
])
def test_forward_refuses_non_real_inputs(toy_official_folder, value, words):
    m = nimble_addon.load_model(toy_official_folder)
    with pytest.raises(ValueError, match=words):
        m.forward(theta=value)
