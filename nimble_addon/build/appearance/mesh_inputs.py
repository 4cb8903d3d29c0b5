"""The skin surface the appearance model is built on: an adapter over the two possible sources.

``SkinMesh`` holds explicit arrays; ``from_template`` reads the build template dict (see
``nimble_addon.build.template``), ``from_glb`` reads the MIT-licensed WebXR generic hand
(``@webxr-input-profiles/assets`` ``dist/profiles/generic-hand/right.glb``), the mesh the template
is remeshed from (same UV layout, same 25-joint order). ``load_skin_mesh`` prefers the template.
"""

import struct
import tarfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

CACHE = Path(__file__).resolve().parents[2] / "data" / "build_cache"
GLB_TGZ = "webxr-input-profiles-assets-1.0.20.tgz"
GLB_MEMBER = "package/dist/profiles/generic-hand/right.glb"


@dataclass
class SkinMesh:
    """verts (N, 3) mm, y-up; faces (F, 3) into verts; uv (M, 2) in [0, 1] (v up);
    uv_f (F, 3) per-corner indices into uv; joints (25, 3) mm (NIMBLE order); source: str."""

    verts: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    uv_f: np.ndarray
    joints: np.ndarray
    source: str = ""

    def __post_init__(self):
        self.verts = np.asarray(self.verts, dtype=np.float64)
        self.faces = np.asarray(self.faces, dtype=np.int64)
        self.uv = np.asarray(self.uv, dtype=np.float64)
        self.uv_f = np.asarray(self.uv_f, dtype=np.int64)
        self.joints = np.asarray(self.joints, dtype=np.float64)
        if self.faces.shape != self.uv_f.shape or self.faces.shape[1:] != (3,):
            raise ValueError(
                f"faces {self.faces.shape} and uv_f {self.uv_f.shape} must both be (F, 3)"
            )
        if self.joints.shape != (25, 3):
            raise ValueError(f"joints: expected (25, 3), got {self.joints.shape}")


def from_template(template):
    """Template dict (vert, skin_v_sep, skin_f, skin_uv, skin_uv_f, joints) -> SkinMesh."""
    sep = int(np.asarray(template["skin_v_sep"]))
    return SkinMesh(
        verts=np.asarray(template["vert"])[sep:],
        faces=template["skin_f"],
        uv=template["skin_uv"],
        uv_f=template["skin_uv_f"],
        joints=template["joints"],
        source="template",
    )


def _glb_bytes(path=None):
    if path is not None:
        return Path(path).read_bytes()
    tgz = CACHE / GLB_TGZ
    if not tgz.is_file():
        raise FileNotFoundError(
            f"{tgz} is missing: run `npm pack @webxr-input-profiles/assets@1.0.20` in {CACHE}")
    with tarfile.open(tgz) as tf:
        return tf.extractfile(GLB_MEMBER).read()


def _parse_glb(data):
    """Minimal glTF 2.0 binary reader -> (json dict, bin chunk bytes)."""
    import json

    magic, _version, _length = struct.unpack_from("<4sII", data, 0)
    if magic != b"glTF":
        raise ValueError("not a .glb file")
    off, doc, binary = 12, None, b""
    while off < len(data):
        clen, ctype = struct.unpack_from("<II", data, off)
        chunk = data[off + 8: off + 8 + clen]
        if ctype == 0x4E4F534A:
            doc = json.loads(chunk)
        elif ctype == 0x004E4942:
            binary = chunk
        off += 8 + clen
    return doc, binary


def _accessor(doc, binary, index):
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    dtype = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32,
             5126: np.float32}[acc["componentType"]]
    ncomp = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}[acc["type"]]
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    itemsize = np.dtype(dtype).itemsize * ncomp
    stride = view.get("byteStride", itemsize)
    raw = np.frombuffer(binary, dtype=np.uint8, count=stride * (acc["count"] - 1) + itemsize,
                        offset=start)
    rows = np.lib.stride_tricks.as_strided(raw, (acc["count"], itemsize), (stride, 1))
    return np.ascontiguousarray(rows).view(dtype).reshape(acc["count"], ncomp)


def from_glb(path=None, weld_tol_mm=1e-3):
    """The WebXR generic right hand -> SkinMesh (mm, y-up; the glTF frame is y-up metres).

    glTF splits vertices at UV seams: positions are welded (within ``weld_tol_mm``) into
    ``verts`` while ``uv``/``uv_f`` keep the split UV vertices. Joints are the bind-pose joint
    positions, from the inverse bind matrices, in the mesh's frame.
    """
    doc, binary = _parse_glb(_glb_bytes(path))
    prim = doc["meshes"][0]["primitives"][0]
    pos = _accessor(doc, binary, prim["attributes"]["POSITION"]).astype(np.float64) * 1000.0
    uv = _accessor(doc, binary, prim["attributes"]["TEXCOORD_0"]).astype(np.float64)
    idx = _accessor(doc, binary, prim["indices"]).reshape(-1, 3).astype(np.int64)
    uv[:, 1] = 1.0 - uv[:, 1]  # glTF's v points down the image; ours (Blender's) points up
    key = np.round(pos / weld_tol_mm).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    verts = pos[first]
    faces = inverse.reshape(-1)[idx]
    skin = doc["skins"][0]
    ibm = _accessor(doc, binary, skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
    bind = np.linalg.inv(ibm.astype(np.float64))
    joints = bind[:, :3, 3] * 1000.0
    names = [doc["nodes"][j]["name"] for j in skin["joints"]]
    if len(joints) != 25 or not names[0].startswith("wrist"):
        raise ValueError(f"unexpected skeleton in the glb: {names}")
    return SkinMesh(verts=verts, faces=faces, uv=uv, uv_f=idx, joints=joints, source="webxr-glb")


def from_packaged(path=None):
    """The skin of a packaged model at rest -> SkinMesh (its UV layout is the one the packaged
    texture maps are laid out in; joints from the bone joint regressor)."""
    from ...formats.packaged import load_packaged
    from ...loading import PACKAGED_MODEL_PATH

    model = load_packaged(path or PACKAGED_MODEL_PATH)
    if model.skin_uv is None:
        raise ValueError(f"{path or PACKAGED_MODEL_PATH}: the packaged model has no skin UVs")
    from ...forward import regress_joints

    sl = model.tissue_slices
    joints = regress_joints(model.jreg_bone, model.vert[None, sl["bone"]])[0]
    return SkinMesh(verts=model.vert[sl["skin"]], faces=model.skin_f, uv=model.skin_uv,
                    uv_f=model.skin_uv_f, joints=joints, source="packaged")


def template_cache_path():
    return CACHE / "template.npz"


def load_skin_mesh(template=None, prefer_template=True):
    """A SkinMesh from ``template`` (dict) if given; else the cached template if present
    (``build_cache/template.npz``); else the packaged model's skin (same mesh and UV layout
    as the template it was assembled from); else the glb."""
    if template is not None:
        return from_template(template)
    if prefer_template and template_cache_path().is_file():
        with np.load(template_cache_path(), allow_pickle=False) as z:
            return from_template({k: z[k] for k in z.files})
    try:
        return from_packaged()
    except (FileNotFoundError, ValueError):
        return from_glb()
