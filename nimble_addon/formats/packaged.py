"""The packaged model format: one compressed ``.npz`` (numpy's zip of .npy arrays).

Why: it loads without unpickling (``allow_pickle=False``), with numpy alone, in well under a
second; it is compact (float32 geometry, float16 textures, block-sparse pose correctives).

Entries (all arrays):
- ``format`` = "nimble-packaged", ``format_version`` = 1;
- the authors' geometry keys (``vert`` float32, faces int32, ``all_sw``, ``jreg_bone``,
  ``shape_basis``, ``pose_*``, ``skin_v_surface_mask``, ``bone_v_sep``, ``skin_v_sep``);
- ``all_pbs`` block-sparse: ``pbs_index`` (n, 2) int32 = (vertex, bone - 1) and ``pbs_blocks``
  (n, 3, 9) float32 = ``all_pbs[vertex, :, 9 * (bone - 1): 9 * bone]``; absent blocks are 0;
- per texture map m: ``tex_m_mean`` (H, W, 3) float16, ``tex_m_basis`` (K, h, w, 3) float16
  (h, w may be smaller than H, W: bilinearly upsampled, see ``model.upsample_bilinear``),
  ``tex_m_std`` (K,) float32;
- metadata entries ``meta_*`` (see ``formats/meta.py``).
"""

import os
import zipfile
import zlib
from pathlib import Path

import numpy as np

from ..constants import N_BONES, TEXTURE_MAPS
from ..model import NimbleModel, TextureSpace
from . import meta as meta_io

FORMAT_NAME = "nimble-packaged"
FORMAT_VERSION = 1

_FLOAT32_KEYS = ("vert", "all_sw", "jreg_bone", "shape_basis", "shape_pm_mean", "shape_pm_std",
                 "pose_basis", "pose_mean", "pose_pm_mean", "pose_pm_std")
_FACE_KEYS = ("bone_f", "muscle_f", "skin_f")


def is_packaged_file(path):
    path = Path(path)
    if not path.is_file():
        return False
    with open(path, "rb") as fh:
        return fh.read(4) == b"PK\x03\x04"


def pbs_to_blocks(all_pbs, tol=0.0):
    """Dense (V, 3, 171) -> (index (n, 2) int32 [vertex, bone-1], blocks (n, 3, 9) float32)."""
    v = all_pbs.shape[0]
    blocks = all_pbs.reshape(v, 3, N_BONES - 1, 9).transpose(0, 2, 1, 3)  # (V, 19, 3, 9)
    keep = np.abs(blocks).max(axis=(2, 3)) > tol
    index = np.argwhere(keep).astype(np.int32)
    return index, blocks[keep].astype(np.float32)


def blocks_to_pbs(index, blocks, n_vertices):
    """Inverse of ``pbs_to_blocks`` -> dense (V, 3, 171) float64."""
    # Filled in its final memory layout, so the reshape below is a view, not a 60 MB copy.
    dense = np.zeros((n_vertices, 3, N_BONES - 1, 9))
    dense[index[:, 0], :, index[:, 1], :] = blocks
    return dense.reshape(n_vertices, 3, 9 * (N_BONES - 1))


def save_packaged(model, path):
    """Write ``model`` as a packaged .npz (atomically). Returns the Path."""
    path = Path(path)
    arrays = {
        "format": np.array(FORMAT_NAME),
        "format_version": np.array(FORMAT_VERSION),
        "bone_v_sep": np.array(int(model.bone_v_sep)),
        "skin_v_sep": np.array(int(model.skin_v_sep)),
        "skin_v_surface_mask": np.asarray(model.skin_v_surface_mask, dtype=bool),
    }
    for key in _FLOAT32_KEYS:
        arrays[key] = np.asarray(getattr(model, key), dtype=np.float32)
    for key in _FACE_KEYS:
        arrays[key] = np.asarray(getattr(model, key), dtype=np.int32)
    arrays["pbs_index"], arrays["pbs_blocks"] = pbs_to_blocks(model.all_pbs)
    if model.textures_space is not None:
        for name in TEXTURE_MAPS:
            space = model.textures_space[name]
            arrays[f"tex_{name}_mean"] = np.asarray(space.mean, dtype=np.float16)
            arrays[f"tex_{name}_basis"] = np.asarray(space.basis, dtype=np.float16)
            arrays[f"tex_{name}_std"] = np.asarray(space.std, dtype=np.float32)
    arrays.update(meta_io.meta_arrays(model))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)
    return path


def file_stamp(path):
    """(size, modification time ns) of a file or folder, None when it does not exist."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_size, st.st_mtime_ns


class LazyTextureSpace(TextureSpace):
    """A packaged texture map whose mean and basis are decompressed on first use, so a model
    loads in a fraction of a second and geometry-only users never pay for the ~20 MB of maps.
    ``std`` (K,) is read at load time; mean (H, W, 3) and basis (K, h, w, 3) become float32."""

    def __init__(self, path, name, std, stamp):
        self.path, self.name, self._stamp = Path(path), name, stamp
        self.std = np.asarray(std, dtype=np.float64)
        self._arrays = None

    def _load(self):
        if self._arrays is None:
            stamp = file_stamp(self.path)
            if stamp is None or stamp != self._stamp:
                raise ValueError(f"{self.path}: the packaged model changed or disappeared since "
                                 f"it was loaded; load it again to read its '{self.name}' "
                                 "texture map")
            with np.load(self.path, allow_pickle=False) as z:
                arrays = (z[f"tex_{self.name}_mean"].astype(np.float32),
                          z[f"tex_{self.name}_basis"].astype(np.float32))
            for key, a in zip(("mean", "basis"), arrays):
                if not np.all(np.isfinite(a)):
                    raise ValueError(f"{self.path}: texture map '{self.name}' {key} holds NaN "
                                     "or inf values")
            self._arrays = arrays
        return self._arrays

    def check_finite(self, where):
        """At load only std is checked; mean and basis are checked when first read."""
        if not np.all(np.isfinite(self.std)):
            raise ValueError(f"model key '{where}.std': expected finite values, got NaN or inf")

    @property
    def mean(self):
        return self._load()[0]

    @property
    def basis(self):
        return self._load()[1]

    @property
    def n_components(self):
        return int(self.std.shape[0])  # the packaged file stores one std per component

    @property
    def is_loaded(self):
        return self._arrays is not None

    def __repr__(self):
        state = "loaded" if self.is_loaded else "not loaded yet"
        return (
            f"LazyTextureSpace({self.path.name}:{self.name}, {len(self.std)} components, {state})"
        )


#: Axes each known entry has (entries not listed: metadata, checked by ``meta_fields``).
_ENTRY_NDIM = {
    "format": 0, "format_version": 0, "bone_v_sep": 0, "skin_v_sep": 0,
    "skin_v_surface_mask": 1, "vert": 2, "all_sw": 2, "jreg_bone": 2, "shape_basis": 2,
    "shape_pm_mean": 1, "shape_pm_std": 1, "pose_basis": 2, "pose_mean": 1, "pose_pm_mean": 1,
    "pose_pm_std": 1, "bone_f": 2, "muscle_f": 2, "skin_f": 2, "pbs_index": 2, "pbs_blocks": 3,
}
#: Largest entry not in the layout, in bytes.
UNKNOWN_ENTRY_LIMIT = 16 * 2**20


def check_npz_headers(path):
    """Read every member's .npy header (not its data) and refuse, before anything is
    decompressed, entries whose header is malformed, holds objects, has more axes than the
    layout, or claims more bytes than the member holds (the zip directory's size): a few-byte
    header can otherwise make numpy allocate gigabytes."""
    import zipfile

    where = str(path)
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError, ValueError) as exc:
        raise ValueError(f"{where}: not a readable packaged model ({exc})") from None
    with zf:
        for info in zf.infolist():
            name = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
            try:
                with zf.open(info) as fh:
                    version = np.lib.format.read_magic(fh)
                    shape, _, dtype = np.lib.format._read_array_header(fh, version)
            except Exception as exc:  # noqa: BLE001 - corrupt member, bad header, bad compression
                raise ValueError(f"{where}: entry '{name}' is unreadable "
                                 f"({type(exc).__name__}: {str(exc)[:120]})") from None
            if dtype.hasobject:
                raise ValueError(f"{where}: entry '{name}' holds Python objects")
            expected = _ENTRY_NDIM.get(name, 0 if name == "meta_json" else 4)
            if len(shape) > expected:
                raise ValueError(f"{where}: entry '{name}' has {len(shape)} axes, expected "
                                 f"at most {expected}")
            nbytes = int(np.prod(shape, dtype=object)) * dtype.itemsize
            if nbytes > info.file_size:
                raise ValueError(f"{where}: entry '{name}' claims {shape} x {dtype} "
                                 f"({nbytes} bytes) but holds {info.file_size} bytes")
            known = (name in _ENTRY_NDIM or name.startswith(("tex_", "meta_")))
            if not known and nbytes > UNKNOWN_ENTRY_LIMIT:
                raise ValueError(f"{where}: unknown entry '{name}' of {nbytes} bytes; refusing")


def load_packaged(path):
    """Read a packaged .npz into a NimbleModel (float64 geometry; float32 textures, read from
    the file on first use, see ``LazyTextureSpace``)."""
    path = Path(path)
    where = str(path)
    check_npz_headers(path)
    try:
        z = np.load(path, allow_pickle=False)
    except Exception as exc:  # noqa: BLE001 - any failure to open is "not a packaged model"
        raise ValueError(f"{where}: not a readable packaged model ({exc})") from None
    try:
        with z:
            fields, textures = _read_packaged(z, path, where)
    except ValueError:
        raise
    except (KeyError, IndexError, TypeError, EOFError, OSError, MemoryError, RecursionError,
            zlib.error, zipfile.BadZipFile) as exc:
        raise ValueError(f"{where}: not a readable packaged model "
                         f"({type(exc).__name__}: {str(exc)[:160]})") from None
    info = fields.pop("info", {})
    info = {**info, "source": "packaged", "path": where}
    try:
        return NimbleModel(**fields, textures_space=textures, info=info)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


def _read_packaged(z, path, where):
    """The fields of an open packaged npz -> (NimbleModel keyword arguments, textures)."""
    if "format" not in z.files or str(z["format"][()]) != FORMAT_NAME:
        raise ValueError(f"{where}: not a NIMBLE packaged model (no format='{FORMAT_NAME}')")
    if "format_version" not in z.files:
        raise ValueError(f"{where}: no 'format_version' entry")
    version = z["format_version"]
    if version.shape != () or version.dtype.kind not in "iu":
        raise ValueError(f"{where}: 'format_version' is not an integer")
    version = int(version[()])
    if version > FORMAT_VERSION:
        raise ValueError(f"{where}: format version {version} is newer than this add-on "
                         f"reads ({FORMAT_VERSION}); update the add-on")
    try:
        fields = {key: z[key].astype(np.float64) for key in _FLOAT32_KEYS}
        for key in _FACE_KEYS:
            fields[key] = z[key].astype(np.int64)
        fields["bone_v_sep"] = int(z["bone_v_sep"][()])
        fields["skin_v_sep"] = int(z["skin_v_sep"][()])
        fields["skin_v_surface_mask"] = z["skin_v_surface_mask"].astype(bool)
        index, blocks = z["pbs_index"], z["pbs_blocks"]
        n_vertices = fields["vert"].shape[0]
        if (index.ndim != 2 or index.shape[1] != 2 or index.dtype.kind not in "iu"
                or blocks.shape != (index.shape[0], 3, 9)):
            raise ValueError(f"{where}: 'pbs_index' {index.shape} / 'pbs_blocks' "
                             f"{blocks.shape}: expected (n, 2) integers and (n, 3, 9)")
        if index.size and (index.min() < 0 or index[:, 0].max() >= n_vertices
                           or index[:, 1].max() >= N_BONES - 1):
            raise ValueError(f"{where}: 'pbs_index' refers to vertices or bones that do "
                             f"not exist ({n_vertices} vertices, {N_BONES - 1} bones)")
        fields["all_pbs"] = blocks_to_pbs(index, blocks, n_vertices)
    except KeyError as exc:
        raise ValueError(f"{where}: missing entry {exc}") from None
    textures = None
    if f"tex_{TEXTURE_MAPS[0]}_mean" in z.files:
        stamp = file_stamp(path)
        textures = {name: LazyTextureSpace(path, name, z[f"tex_{name}_std"], stamp)
                    for name in TEXTURE_MAPS}
    fields.update(meta_io.meta_fields(z, where))
    return fields, textures
