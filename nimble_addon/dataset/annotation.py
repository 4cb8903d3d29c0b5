"""Per-sample annotations: the dict written as ``<id>.json``, and plain JSON types."""

import json
from pathlib import Path

import numpy as np

from ..constants import KEYPOINT21_FROM_JOINT25
from .camera import project

ANNOTATION_VERSION = 2


def to_jsonable(obj):
    """Numpy arrays and scalars, tuples and paths -> plain JSON types (recursively)."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj


def json_bytes(obj, where="<object>"):
    """``obj`` as strict JSON (UTF-8, newline-terminated). A NaN or infinity anywhere is a
    ValueError naming ``where``: nothing non-finite is ever written."""
    try:
        text = json.dumps(to_jsonable(obj), indent=1, allow_nan=False)
    except ValueError:
        raise ValueError(f"{where}: holds a non-finite number (NaN or infinity); not "
                         "written") from None
    return (text + "\n").encode()


def first_hand_keys(record):
    """The annotation's top-level keys taken from the first hand's record
    (``ground_truth.hand_record``): its side and keypoints in the record's convention, with
    ``joint_keypoints`` holding the other convention's (``keypoints_alt``)."""
    return {"side": record["side"], "keypoint_convention": record["keypoint_convention"],
            "keypoints_3d": record["keypoints_3d"], "keypoints_2d": record["keypoints_2d"],
            "keypoints_depth": record["keypoints_depth"],
            "joint_keypoints": record["keypoints_alt"]}


def annotation(sample, joints_3d, K, world_to_camera, image_size, extra=None):
    """The per-sample annotation dict (without "files", which the writer adds).

    joints_3d: (25, 3) world metres. The 21 keypoints and their pixels are derived here."""
    joints_3d = np.asarray(joints_3d, dtype=np.float64)
    kp3 = joints_3d[list(KEYPOINT21_FROM_JOINT25)]
    uv, depth = project(kp3, K, world_to_camera)
    ann = {
        "version": ANNOTATION_VERSION,
        "id": sample["id"],
        "index": sample["index"],
        "seed": sample["seed"],
        "theta": sample["theta"],
        "beta": sample["beta"],
        "alpha": sample["alpha"],
        "root": {"rotation": sample["root_rotation"], "translation": [0.0, 0.0, 0.0]},
        "joints_3d": joints_3d,
        "keypoints_3d": kp3,
        "keypoints_2d": uv,
        "keypoints_depth": depth,
        "camera": {"K": np.asarray(K), "world_to_camera": np.asarray(world_to_camera),
                   "convention": "opencv"},
        "image_size": [int(image_size[0]), int(image_size[1])],
        "pose_aa": sample.get("pose_aa"),
        "pose": sample.get("pose"),
        "hdri": {"name": sample["hdri"], "kind": sample.get("hdri_kind"),
                 "rotation_deg": sample["hdri_rotation"], "strength": sample["hdri_strength"]},
        "exposure": sample.get("exposure"),
        "capture": sample.get("capture"),
        "occluders": sample.get("occluders") or [],
        "background": sample.get("background") or {"kind": "hdri"},
        "light": sample["light"],
        "camera_params": sample["camera"],
    }
    if extra:
        ann.update(extra)
    return to_jsonable(ann)
