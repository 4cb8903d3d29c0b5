"""The authors' file layout: NIMBLE_DICT_9137.pkl [+ NIMBLE_TEX_DICT.pkl, NIMBLE_TEX_FUV.pkl,
NIMBLE_MANO_VREG.pkl], read through the restricted unpickler and written back so that their
torch layer loads and runs it (``docs/FORMATS.md`` describes the layout).

Quirks of the real files that are handled here: leading batch axes of 1, int64 faces, more PCA
components than are used, a missing or unreadable texture file (a geometry-only model), an
``np.save``-wrapped dict, the UV file as the OBJ text lines their demo writes out, and texture
maps stored in BGR channel order (their demo hands them to OpenCV's ``imwrite`` unchanged).
Our own metadata (parts, tets, presets...) has no place in the authors' layout;
``save_official`` writes it to ``nimble_addon_meta.npz`` beside the pickles, which their code
never reads and ``load_official`` picks up when present.
"""

import math
import os
import pickle
from pathlib import Path

import numpy as np

from ..constants import TEXTURE_MAPS
from ..geodesics import surface_geodesics
from ..model import NimbleModel, TextureSpace
from ..upsampling import upsample_bilinear
from . import meta as meta_io
from .safe_pickle import ALLOCATION_MARGIN, count_elements, safe_load

MODEL_FILE = "NIMBLE_DICT_9137.pkl"
TEXTURE_FILE = "NIMBLE_TEX_DICT.pkl"
UV_FILE = "NIMBLE_TEX_FUV.pkl"
MANO_VREG_FILE = "NIMBLE_MANO_VREG.pkl"
META_FILE = "nimble_addon_meta.npz"

# key -> number of axes it has once leading batch axes are dropped (None: a scalar int).
_GEOMETRY_KEYS = {
    "vert": 2, "bone_v_sep": None, "skin_v_sep": None, "bone_f": 2, "muscle_f": 2,
    "skin_f": 2, "all_sw": 2, "all_pbs": 3, "jreg_bone": 2, "shape_basis": 2,
    "shape_pm_mean": 1, "shape_pm_std": 1, "pose_basis": 2, "pose_mean": 1,
    "pose_pm_mean": 1, "pose_pm_std": 1, "skin_v_surface_mask": 1,
}
_OPTIONAL_KEYS = {"skin_v_gd"}

#: Side of the square maps the authors' layer reads (it reshapes to 1024 x 1024 x 3).
AUTHORS_TEXTURE_SIZE = 1024
#: Their collision's geodesic cut-off (mm): soft weights ignore farther skin vertices.
GEODESIC_CUTOFF_MM = 30.0


#: Largest unknown ("extra") key kept from a model file, in bytes.
EXTRA_KEY_LIMIT = 16 * 2**20


def _to_numpy(value, where="", limit=None):
    """Some exports hold lists or numpy scalars; everything becomes an ndarray. Nested lists
    are counted first (bounded work) so that shared references cannot expand into more
    elements than ``limit``."""
    if isinstance(value, (list, tuple)) and limit is not None:
        n = count_elements(value, limit)
        if n > limit:
            raise ValueError(f"{where}: a nested list of more than {limit} elements, more than "
                             "the file can hold")
    try:
        return np.asarray(value)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{where}: not an array ({str(exc)[:120]})") from None


def _approx_bytes(value, limit):
    """Rough size of a loaded value (bytes), counting shared references each time they occur;
    stops counting above ``limit``."""
    if isinstance(value, np.ndarray):
        return value.nbytes
    if isinstance(value, (bytes, bytearray, str)):
        return len(value)
    if isinstance(value, dict):
        total = 0
        for v in value.values():
            total += _approx_bytes(v, limit)
            if total > limit:
                break
        return total
    if isinstance(value, (list, tuple, set, frozenset)):
        return 8 * count_elements(list(value), limit // 8 + 1)
    return 8


def _drop_batch_axes(arr, ndim, where):
    while arr.ndim > ndim and arr.shape[0] == 1:
        arr = arr[0]
    if arr.ndim != ndim:
        raise ValueError(f"{where}: expected {ndim} axes (after dropping batch axes of 1), "
                         f"got shape {arr.shape}")
    return arr


def _as_int(value, where):
    arr = np.asarray(value).reshape(-1)
    if arr.size != 1 or not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f"{where}: expected one integer, got {np.asarray(value)!r}")
    return int(arr[0])


def resolve_official_folder(path):
    """A folder holding NIMBLE_DICT_9137.pkl, or the path of that .pkl -> (folder, pkl path)."""
    path = Path(path)
    if path.is_dir():
        pkl = path / MODEL_FILE
        if not pkl.is_file():
            raise FileNotFoundError(
                f"{path}: no {MODEL_FILE} in this folder (the authors' NIMBLE model file)"
            )
        return path, pkl
    if path.is_file():
        return path.parent, path
    raise FileNotFoundError(f"{path}: no such file or folder")


def _read_geometry(pkl):
    data = safe_load(pkl)
    if not isinstance(data, dict):
        raise ValueError(f"{pkl}: expected a dict of arrays, got {type(data).__name__}")
    missing = [k for k in _GEOMETRY_KEYS if k not in data]
    if missing:
        raise ValueError(f"{pkl}: missing key(s) {missing}")
    fields, extras = {}, {}
    limit = (pkl.stat().st_size + ALLOCATION_MARGIN) // 8  # elements a list may expand to
    for key, value in data.items():
        where = f"{pkl.name}['{key}']"
        if not isinstance(key, str):
            raise ValueError(f"{pkl}: key {key!r} is not a string")
        if key == "shape_basis":
            arr = _to_numpy(value, where, limit)
            while arr.ndim > 2 and arr.shape[0] == 1:
                arr = arr[0]
            if arr.ndim == 3:  # some exports store (K, V, 3)
                arr = arr.reshape(arr.shape[0], -1)
            fields[key] = _drop_batch_axes(arr, 2, where)
        elif key in _GEOMETRY_KEYS:
            ndim = _GEOMETRY_KEYS[key]
            if ndim is None:
                fields[key] = _as_int(_to_numpy(value, where, limit), where)
            else:
                fields[key] = _drop_batch_axes(_to_numpy(value, where, limit), ndim, where)
        elif key in _OPTIONAL_KEYS:
            gd = _to_numpy(value, where, limit)
            if not np.issubdtype(gd.dtype, np.number):
                raise ValueError(f"{where}: expected numbers, got {gd.dtype}")
            fields[key] = _drop_batch_axes(gd, 2, where)
        else:
            # e.g. 'face', 'jreg_mano': kept and written back as they are, unless large
            size = _approx_bytes(value, EXTRA_KEY_LIMIT)
            if size > EXTRA_KEY_LIMIT:
                raise ValueError(f"{where}: an unknown key holding more than "
                                 f"{EXTRA_KEY_LIMIT // 2**20} MiB; refusing it")
            extras[key] = value
    for key in ("bone_f", "muscle_f", "skin_f"):
        f = fields[key]
        if not np.issubdtype(f.dtype, np.integer):
            if np.any(f != np.round(f)):
                raise ValueError(f"{pkl.name}['{key}']: faces must be integers")
        fields[key] = f.astype(np.int64)
    float_keys = ("vert", "all_sw", "all_pbs", "jreg_bone", "shape_basis", "shape_pm_mean",
                  "shape_pm_std", "pose_basis", "pose_mean", "pose_pm_mean", "pose_pm_std")
    for key in float_keys:
        if not np.issubdtype(fields[key].dtype, np.number) or fields[key].dtype.kind == "c":
            raise ValueError(f"{pkl.name}['{key}']: expected real numbers, got "
                             f"{fields[key].dtype}")
        fields[key] = np.asarray(fields[key], dtype=np.float64)
    fields["skin_v_surface_mask"] = np.asarray(fields["skin_v_surface_mask"]).astype(bool)
    return fields, extras


def _read_textures(path):
    data = safe_load(path)
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a dict of texture maps, got {type(data).__name__}")
    spaces = {}
    for name in TEXTURE_MAPS:
        if name not in data or not isinstance(data[name], dict):
            raise ValueError(f"{path}: missing map '{name}' (expected keys {TEXTURE_MAPS})")
        entry = data[name]
        for key in ("basis", "mean", "std"):
            if key not in entry:
                raise ValueError(f"{path}['{name}']: missing '{key}'")
        limit = (path.stat().st_size + ALLOCATION_MARGIN) // 4
        for key in ("basis", "mean", "std"):
            entry[key] = _to_numpy(entry[key], f"{path.name}['{name}']['{key}']", limit)
            if not np.issubdtype(entry[key].dtype, np.number) or entry[key].dtype.kind == "c":
                raise ValueError(f"{path.name}['{name}']['{key}']: expected real numbers")
        mean = np.asarray(entry["mean"], dtype=np.float32)
        while mean.ndim > 1 and mean.shape[0] == 1:
            mean = mean[0]
        mean = mean.reshape(-1)
        n = mean.shape[0]
        side = int(round(math.sqrt(n / 3)))
        if side * side * 3 != n:
            raise ValueError(f"{path}['{name}']['mean']: {n} values is not a square H*W*3 map")
        basis = _drop_batch_axes(np.asarray(entry["basis"], dtype=np.float32), 2,
                                 f"{path}['{name}']['basis']")
        if basis.shape[0] != n and basis.shape[1] == n:
            basis = basis.T
        if basis.shape[0] != n:
            raise ValueError(f"{path}['{name}']['basis']: expected ({n}, K), got {basis.shape}")
        std = _drop_batch_axes(np.asarray(entry["std"], dtype=np.float64), 1,
                               f"{path}['{name}']['std']")
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(basis))
                and np.all(np.isfinite(std))):
            raise ValueError(f"{path}['{name}']: NaN or infinite values")
        # The files hold BGR texels; the model keeps RGB.
        spaces[name] = TextureSpace(
            mean=np.ascontiguousarray(mean.reshape(side, side, 3)[..., ::-1]),
            basis=np.ascontiguousarray(
                np.ascontiguousarray(basis.T).reshape(-1, side, side, 3)[..., ::-1]),
            std=std,
        )
    return spaces


def _parse_obj_uv_lines(lines, where):
    """OBJ text lines ('vt u v', 'f v/vt[/vn] ...') -> (uv (N, 2), uv_f (F, 3)) 0-based."""
    uv, uv_f = [], []
    for raw in lines:
        line = raw.decode("latin1") if isinstance(raw, bytes) else raw
        if not isinstance(line, str):
            raise ValueError(f"{where}: expected OBJ text lines, got a {type(raw).__name__}")
        for part in line.splitlines():
            fields = part.split()
            if not fields:
                continue
            try:
                if fields[0] == "vt":
                    uv.append((float(fields[1]), float(fields[2])))
                elif fields[0] == "f":
                    corners = [c.split("/") for c in fields[1:]]
                    if len(corners) != 3 or any(len(c) < 2 or not c[1] for c in corners):
                        raise ValueError("expected a triangle with v/vt indices")
                    uv_f.append(tuple(int(c[1]) - 1 for c in corners))
            except (IndexError, ValueError) as exc:
                raise ValueError(f"{where}: bad OBJ line {part[:60]!r} ({exc})") from None
    if not uv or not uv_f:
        raise ValueError(f"{where}: the OBJ lines hold no 'vt' or no 'f' entries")
    uv_f = np.asarray(uv_f, dtype=np.int64)
    if uv_f.min() < 0 or uv_f.max() >= len(uv):
        raise ValueError(f"{where}: a face refers to a 'vt' entry that is not there")
    return np.asarray(uv, dtype=np.float64), uv_f


def _read_uv(path, n_skin_faces):
    """The UV file in either form: the OBJ text lines of the authors' file (a list of str),
    or a dict / list of arrays (the first (N, 2) float array is the UVs, an (F_skin, 3) int
    array the UV faces)."""
    data = safe_load(path)
    if isinstance(data, (str, bytes)):
        data = [data]
    items = list(data.values()) if isinstance(data, dict) else list(data)
    if items and all(isinstance(a, (str, bytes)) for a in items):
        uv, uv_f = _parse_obj_uv_lines(items, str(path))
        if uv_f.shape[0] != n_skin_faces:
            raise ValueError(f"{path}: {uv_f.shape[0]} UV faces for {n_skin_faces} skin faces")
        return uv, uv_f
    uv = uv_f = None
    for a in items:
        a = np.asarray(a)
        while a.ndim > 2 and a.shape[0] == 1:
            a = a[0]
        if a.ndim == 2 and a.shape[1] == 2 and np.issubdtype(a.dtype, np.floating) and uv is None:
            uv = a.astype(np.float64)
        elif a.ndim == 2 and a.shape == (n_skin_faces, 3) and uv_f is None:
            uv_f = a.astype(np.int64)
    if uv is None or uv_f is None:
        raise ValueError(f"{path}: could not find UV coordinates and UV faces in it")
    if uv_f.size and (uv_f.min() < 0 or uv_f.max() >= uv.shape[0]):
        raise ValueError(f"{path}: UV faces index outside the UV coordinates")
    return uv, uv_f


def load_official(path):
    """Load the authors' files from a folder (or the NIMBLE_DICT_9137.pkl path)."""
    folder, pkl = resolve_official_folder(path)
    fields, extras = _read_geometry(pkl)
    tex_path = folder / TEXTURE_FILE
    textures, reason = None, f"none (geometry only): no {TEXTURE_FILE} beside {MODEL_FILE}"
    if tex_path.is_file():
        try:
            textures = _read_textures(tex_path)
            reason = str(tex_path)
        except (ValueError, OSError, MemoryError) as exc:
            reason = f"none (geometry only): {TEXTURE_FILE} could not be read: {exc}"
    info = {"source": "official", "path": str(pkl), "textures": reason}
    uv_path = folder / UV_FILE
    if uv_path.is_file():
        try:
            fields["skin_uv"], fields["skin_uv_f"] = _read_uv(uv_path, fields["skin_f"].shape[0])
        except (ValueError, OSError, MemoryError) as exc:
            info["uv"] = f"none: {UV_FILE} could not be read: {exc}"
    vreg_path = folder / MANO_VREG_FILE
    if vreg_path.is_file():
        extras["__mano_vreg__"] = safe_load(vreg_path)
    meta_path = folder / META_FILE
    meta = meta_io.read_meta(meta_path) if meta_path.is_file() else {}
    fields.update({k: v for k, v in meta.items() if k != "info"})
    info.update(meta.get("info", {}))
    try:
        return NimbleModel(**fields, textures_space=textures, info=info, official_extras=extras)
    except ValueError as exc:
        raise ValueError(f"{pkl}: {exc}") from None


def _atomic_pickle(obj, path):
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        pickle.dump(obj, fh, protocol=4)
    os.replace(tmp, path)


def skin_keypoint_regressor(model):
    """(21, NS) regressor of the 21 dataset keypoints from the skin vertices, written as
    ``jreg_mano``: the "dataset21" convention (``nimble_addon/keypoints.py``; wrist at the
    distal wrist crease, joints at their centres, tips on the skin)."""
    from ..keypoints import dataset21_regressor

    return np.array(dataset21_regressor(model))


def all_faces(model):
    """(F, 3) int64: the bone, muscle and skin faces indexing the concatenated vertices
    (written as ``face``)."""
    nb, ns = int(model.bone_v_sep), int(model.skin_v_sep)
    return np.concatenate([np.asarray(model.bone_f), np.asarray(model.muscle_f) + nb,
                           np.asarray(model.skin_f) + ns]).astype(np.int64)


def _resample_square(images, size):
    """(..., H, W, C) -> (..., size, size, C): a box filter when H and W are multiples of
    size, bilinear otherwise."""
    h, w = images.shape[-3], images.shape[-2]
    if (h, w) == (size, size):
        return images
    if h % size == 0 and w % size == 0 and h >= size and w >= size:
        fy, fx = h // size, w // size
        shaped = images.reshape(images.shape[:-3] + (size, fy, size, fx, images.shape[-1]))
        return shaped.mean(axis=(-4, -2), dtype=np.float64).astype(np.float32)
    return upsample_bilinear(images, size, size)


def _texture_entry(space, size):
    """One map in the authors' form: basis (S*S*3, K), mean (S*S*3,) float32, BGR texels;
    components are brought to the map's resolution one at a time (bounded memory)."""
    h, w = space.size
    side = h if size is None else int(size)
    if size is None and h != w:
        raise ValueError(f"texture maps must be square for the authors' layout, got {h}x{w}")
    mean = _resample_square(np.asarray(space.mean, dtype=np.float32), side)
    basis = np.empty((side * side * 3, space.n_components), dtype=np.float32)
    for k in range(space.n_components):
        full = upsample_bilinear(np.asarray(space.basis[k], dtype=np.float32), h, w)
        basis[:, k] = _resample_square(full, side)[..., ::-1].reshape(-1)
    return {"basis": basis, "mean": np.ascontiguousarray(mean[..., ::-1]).reshape(-1),
            "std": np.asarray(space.std, dtype=np.float64)}


def _uv_obj_lines(uv, uv_f, skin_f):
    """The UV file's content as the authors' demo uses it: OBJ lines appended after the
    skin's 'v' lines: 'vt u v', then 'f a/ta b/tb c/tc' (1-based; a, b, c index the skin
    vertices, ta, tb, tc the UVs). Coordinates are written exactly (``repr``)."""
    lines = ["usemtl material_0\n"]
    lines += [f"vt {u!r} {v!r}\n" for u, v in np.asarray(uv, dtype=np.float64).tolist()]
    faces = np.stack([np.asarray(skin_f, np.int64), np.asarray(uv_f, np.int64)], axis=-1) + 1
    lines += ["f " + " ".join(f"{a}/{t}" for a, t in tri) + "\n" for tri in faces.tolist()]
    return lines


def save_official(model, folder, texture_size=AUTHORS_TEXTURE_SIZE, geodesics=True):
    """Write ``model`` in the authors' layout into ``folder`` (created if needed), so that
    their ``NIMBLELayer`` loads and runs it.

    Writes NIMBLE_DICT_9137.pkl (every key their layer reads: the geometry, ``face``,
    ``jreg_mano`` (``skin_keypoint_regressor``) and ``skin_v_gd`` (``surface_geodesics`` with
    their 30 mm cut-off, (NS, NS) float32, about 156 MB for the packaged model; a few
    seconds), unless the model already carries them), NIMBLE_TEX_DICT.pkl if the model has
    textures (maps in BGR order at ``texture_size``² texels, 1024 by default as their layer
    requires; ``texture_size=None`` keeps the model's full resolution, which their layer
    cannot load), NIMBLE_TEX_FUV.pkl if it has UVs (OBJ text lines) and our metadata in
    nimble_addon_meta.npz. ``geodesics=False`` leaves ``skin_v_gd`` out (their layer then
    fails). Returns the folder as a Path.
    """
    if texture_size is not None and (isinstance(texture_size, bool)
                                     or not isinstance(texture_size, (int, np.integer))
                                     or not 8 <= texture_size <= 16384):
        raise ValueError(f"texture_size: expected an integer in 8..16384 or None, "
                         f"got {texture_size!r}")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    geometry = {
        "vert": np.asarray(model.vert),
        "bone_v_sep": int(model.bone_v_sep),
        "skin_v_sep": int(model.skin_v_sep),
    }
    for key in ("all_sw", "all_pbs", "jreg_bone", "shape_basis", "shape_pm_mean",
                "shape_pm_std", "pose_basis", "pose_mean", "pose_pm_mean", "pose_pm_std"):
        geometry[key] = np.asarray(getattr(model, key))
    for key in ("bone_f", "muscle_f", "skin_f"):  # their loader keeps only int64 as integers
        geometry[key] = np.asarray(getattr(model, key), dtype=np.int64)
    geometry["skin_v_surface_mask"] = np.asarray(model.skin_v_surface_mask, dtype=bool)
    extras = dict(getattr(model, "official_extras", {}) or {})
    vreg = extras.pop("__mano_vreg__", None)
    geometry.update(extras)
    geometry.setdefault("face", all_faces(model))
    geometry.setdefault("jreg_mano", skin_keypoint_regressor(model))
    if model.skin_v_gd is not None:
        geometry["skin_v_gd"] = np.asarray(model.skin_v_gd, dtype=np.float32)
    elif geodesics:
        ns = int(model.skin_v_sep)
        geometry["skin_v_gd"] = surface_geodesics(np.asarray(model.vert[ns:]), model.skin_f,
                                                  cutoff=GEODESIC_CUTOFF_MM)
    _atomic_pickle(geometry, folder / MODEL_FILE)
    if model.textures_space is not None:
        tex = {name: _texture_entry(model.textures_space[name], texture_size)
               for name in TEXTURE_MAPS}
        _atomic_pickle(tex, folder / TEXTURE_FILE)
    if model.skin_uv is not None and model.skin_uv_f is not None:
        _atomic_pickle(_uv_obj_lines(model.skin_uv, model.skin_uv_f, model.skin_f),
                       folder / UV_FILE)
    if vreg is not None:
        _atomic_pickle(vreg, folder / MANO_VREG_FILE)
    meta_io.write_meta(model, folder / META_FILE, official=True)
    return folder
