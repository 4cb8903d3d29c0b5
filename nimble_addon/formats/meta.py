"""Our model metadata (parts, groups, tets, UVs, presets, semantic shape map, attachments, names,
provenance) as npz entries. Used inside the packaged file and beside the authors' pickles.

Only arrays and one JSON string are stored, so reading never unpickles (``allow_pickle=False``).
"""

import json
import os
from pathlib import Path

import numpy as np

_ARRAY_FIELDS = ("bone_part", "muscle_group", "muscle_tets", "skin_tets", "skin_uv", "skin_uv_f",
                 "skin_v_gd")
#: Longest metadata JSON string accepted (characters).
META_JSON_LIMIT = 1_000_000
_INT_FIELDS = {"bone_part", "muscle_group", "muscle_tets", "skin_tets", "skin_uv_f"}


def meta_arrays(model, official=False):
    """model -> {npz key: array} for its metadata. Keys are prefixed 'meta_'.

    official=True leaves out what the authors' pickles already hold (UVs, skin_v_gd)."""
    out = {}
    doc = {
        "joint_names": list(model.joint_names),
        "bone_names": list(model.bone_names),
        "muscle_group_names": list(model.muscle_group_names),
        "info": {str(k): str(v) for k, v in (model.info or {}).items()},
        "pose_presets": sorted(model.pose_presets or {}),
    }
    for name in _ARRAY_FIELDS:
        if official and name in ("skin_uv", "skin_uv_f", "skin_v_gd"):
            continue
        value = getattr(model, name)
        if value is not None:
            dtype = np.int32 if name in _INT_FIELDS else np.float32
            out[f"meta_{name}"] = np.asarray(value, dtype=dtype)
    if model.pose_presets:
        out["meta_pose_presets"] = np.stack(
            [np.asarray(model.pose_presets[n], dtype=np.float64) for n in doc["pose_presets"]]
        )
    if model.shape_semantic is not None:
        doc["shape_semantic_names"] = list(model.shape_semantic["names"])
        out["meta_shape_semantic_matrix"] = np.asarray(model.shape_semantic["matrix"], np.float64)
        out["meta_shape_semantic_offset"] = np.asarray(model.shape_semantic["offset"], np.float64)
    if model.muscle_attachments is not None:
        out["meta_attach_vertex"] = np.asarray(model.muscle_attachments["vertex"], np.int32)
        out["meta_attach_bone"] = np.asarray(model.muscle_attachments["bone"], np.int32)
    out["meta_json"] = np.array(json.dumps(doc))
    return out


def meta_fields(arrays, where):
    """npz arrays (a mapping) -> NimbleModel keyword arguments for the metadata."""
    if "meta_json" not in arrays:
        raise ValueError(f"{where}: no 'meta_json' entry")
    text = arrays["meta_json"]
    if text.shape != () or text.dtype.kind != "U":
        raise ValueError(f"{where}: 'meta_json' is not one string")
    text = str(text[()])
    if len(text) > META_JSON_LIMIT:
        raise ValueError(f"{where}: 'meta_json' is longer than {META_JSON_LIMIT} characters")
    try:
        doc = json.loads(text)
    except (ValueError, RecursionError) as exc:  # bad JSON, too deep, a huge integer
        raise ValueError(f"{where}: 'meta_json' is not valid JSON "
                         f"({type(exc).__name__}: {str(exc)[:120]})") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{where}: 'meta_json' must be a JSON object, got {type(doc).__name__}")
    for key in ("joint_names", "bone_names", "muscle_group_names", "pose_presets",
                "shape_semantic_names"):
        value = doc.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise ValueError(f"{where}: 'meta_json' {key} must be a list of strings")
    if not isinstance(doc.get("info", {}), dict):
        raise ValueError(f"{where}: 'meta_json' info must be an object")
    fields = {
        "joint_names": tuple(doc.get("joint_names", ())),
        "bone_names": tuple(doc.get("bone_names", ())),
        "muscle_group_names": tuple(doc.get("muscle_group_names", ())),
        "info": dict(doc.get("info", {})),
    }
    for key in ("joint_names", "bone_names", "muscle_group_names"):
        if not fields[key]:
            del fields[key]
    for name in _ARRAY_FIELDS:
        key = f"meta_{name}"
        if key in arrays:
            a = np.asarray(arrays[key])
            fields[name] = a.astype(np.int64) if name in _INT_FIELDS else a.astype(np.float64)
    names = doc.get("pose_presets", [])
    if names:
        poses = np.asarray(arrays["meta_pose_presets"], dtype=np.float64)
        if poses.shape != (len(names), 20, 3):
            raise ValueError(f"{where}: pose presets have shape {poses.shape}, expected "
                             f"({len(names)}, 20, 3)")
        fields["pose_presets"] = {n: poses[i] for i, n in enumerate(names)}
    if "meta_shape_semantic_matrix" in arrays:
        fields["shape_semantic"] = {
            "names": tuple(doc.get("shape_semantic_names", ())),
            "matrix": np.asarray(arrays["meta_shape_semantic_matrix"], dtype=np.float64),
            "offset": np.asarray(arrays["meta_shape_semantic_offset"], dtype=np.float64),
        }
    if "meta_attach_vertex" in arrays:
        fields["muscle_attachments"] = {
            "vertex": np.asarray(arrays["meta_attach_vertex"], dtype=np.int64),
            "bone": np.asarray(arrays["meta_attach_bone"], dtype=np.int64),
        }
    return fields


def write_meta(model, path, official=False):
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, **meta_arrays(model, official=official))
    os.replace(tmp, path)


def read_meta(path):
    with np.load(path, allow_pickle=False) as z:
        return meta_fields(z, str(path))
