"""Pose and animation files (numpy only): one reader for ``.json`` and ``.npz`` (used by the
pose library, the batch's ``pose_source: file`` and sequences' ``pose_file``), one writer.

A file holds one pose or an animation of F frames, as any one of

- ``pose_aa``: (20, 3) or (F, 20, 3) per-bone model-frame axis-angles (row 0 the root);
- ``quaternions``: (20, 4) or (F, 20, 4) the same rotations as unit quaternions (w, x, y, z);
- ``theta``: (30,) or (F, 30) normalized pose PCA coefficients, with an optional ``root``
  (3,) / (F, 3) axis-angle (converted by the caller's model: ``theta_to_pose_aa``);

plus optional ``frames`` (F,) frame numbers (or ``times`` (F,) seconds, with ``fps``) and
``beta`` (20,); ``pose_aa`` may also be flattened to (F, 60). A JSON file may instead be a
plain list of rows (30 numbers: θ; 20 x 3 or 60: axis-angles). A batch annotation file (the
dataset's per-image ``.json``: ``theta``, ``beta``, ``root.rotation``) reads as a one-frame θ
pose. The writer stores ``pose_aa``, ``frames`` and ``theta`` when given.
"""

import json
import re
from pathlib import Path

import numpy as np

from .constants import N_BONES, N_POSE_PCA
from .rotations import quat_to_matrix, matrix_to_aa

FORMAT = "nimble_pose"


_POSE_NAME = re.compile(r"^[\w][\w .\-]{0,62}$")


def check_pose_name(name):
    """A pose library name, stripped; ValueError unless it is 1-63 letters, digits, spaces,
    '.', '-' or '_' (starting with a letter, digit or '_'), so it is a safe file name."""
    name = str(name).strip()
    if not _POSE_NAME.match(name):
        raise ValueError(f"pose name {name!r}: use letters, digits, spaces, '.', '-' or '_' "
                         "(at most 63 characters)")
    return name


class PoseFile:
    """What a pose file holds: ``pose_aa`` (F, 20, 3) or None, ``theta`` (F, 30) or None,
    ``root`` (F, 3) or None, ``frames`` (F,) float, ``beta`` (20,) or None, ``name``."""

    def __init__(self, frames, pose_aa=None, theta=None, root=None, beta=None, name=""):
        self.frames, self.pose_aa, self.theta, self.root = frames, pose_aa, theta, root
        self.beta, self.name = beta, name

    def __len__(self):
        return len(self.frames)

    def resolve(self, model):
        """(F, 20, 3) axis-angles, converting θ through ``model``."""
        if self.pose_aa is not None:
            return self.pose_aa
        return model.theta_to_pose_aa(self.theta, self.root)


def _array(data, key, tail, path):
    try:
        a = np.asarray(data[key], dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{path}: '{key}' is not a numeric array") from None
    if a.shape == tail:
        a = a[None]
    if key == "pose_aa" and a.ndim in (1, 2) and a.shape[-1] == N_BONES * 3:
        a = a.reshape(-1, N_BONES, 3)  # flattened rows (N, 60)
    if a.ndim != len(tail) + 1 or a.shape[1:] != tail or len(a) == 0:
        raise ValueError(f"{path}: '{key}' must have shape {tail} or (N, "
                         f"{', '.join(map(str, tail))}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{path}: '{key}' has NaN or infinite values")
    return a


def _read_mapping(path):
    """The file's contents as {key: value}. A JSON list of rows is θ (30 numbers a row) or
    per-bone axis-angles (20 x 3 or 60 numbers); a batch annotation's ``root`` is its
    rotation."""
    ext = path.suffix.lower()
    if ext not in (".json", ".npz"):
        raise ValueError(f"{path}: expected a .json or .npz pose file")
    if not path.is_file():
        raise ValueError(f"{path}: pose file not found")
    if ext == ".json":
        try:
            data = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ValueError(f"{path}: not a readable JSON file ({exc})") from None
        if isinstance(data, list):
            try:
                rows = np.asarray(data, dtype=np.float64)
            except (TypeError, ValueError):
                raise ValueError(f"{path}: the poses are not a numeric array") from None
            width = rows.reshape(len(rows), -1).shape[1] if rows.ndim > 1 else rows.size
            return {"theta" if width == N_POSE_PCA else "pose_aa": rows}
        if not isinstance(data, dict):
            raise ValueError(f"{path}: expected a JSON object or a list of poses")
        if isinstance(data.get("root"), dict):  # a batch annotation
            data = dict(data, root=data["root"].get("rotation"))
        return data
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: not a readable .npz file ({exc})") from None


def _rotations(data, path):
    """(pose_aa (F, 20, 3) or None, theta (F, 30) or None, root (F, 3) or None)."""
    if "pose_aa" in data:
        return _array(data, "pose_aa", (N_BONES, 3), path), None, None
    if "quaternions" in data:
        q = _array(data, "quaternions", (N_BONES, 4), path)
        norm = np.linalg.norm(q, axis=-1, keepdims=True)
        if np.any(norm < 1e-8):
            raise ValueError(f"{path}: 'quaternions' has zero-length quaternions")
        aa = matrix_to_aa(quat_to_matrix((q / norm).reshape(-1, 4))).reshape(-1, N_BONES, 3)
        return aa, None, None
    if "theta" in data:
        theta = _array(data, "theta", (N_POSE_PCA,), path)
        n, root = len(theta), None
        if data.get("root") is not None:
            root = _array(data, "root", (3,), path)
            if len(root) == 1 and n > 1:
                root = np.repeat(root, n, axis=0)
            if len(root) != n:
                raise ValueError(f"{path}: 'root' has {len(root)} frames, 'theta' {n}")
        return None, theta, root
    raise ValueError(f"{path}: no rotations (expected exactly one of 'pose_aa', 'quaternions' "
                     f"or 'theta', got keys {sorted(data)})")


def _frame_numbers(data, n, path):
    """(n,) increasing frame numbers: ``frames``, or 1 + ``times`` x ``fps``, or 1..n."""
    if "frames" in data:
        frames = np.asarray(data["frames"], dtype=np.float64).reshape(-1)
    elif "times" in data:
        fps = float(np.asarray(data.get("fps", 24.0)))
        if not fps > 0:
            raise ValueError(f"{path}: 'fps' must be positive")
        frames = 1.0 + np.asarray(data["times"], dtype=np.float64).reshape(-1) * fps
    else:
        frames = np.arange(1.0, n + 1.0)
    if len(frames) != n or not np.all(np.isfinite(frames)):
        raise ValueError(f"{path}: {len(frames)} frame numbers for {n} poses")
    if n > 1 and np.any(np.diff(frames) <= 0):
        raise ValueError(f"{path}: frame numbers must increase")
    return frames


def read_pose_file(path):
    """Read a ``.json`` / ``.npz`` pose or animation file -> PoseFile. Raises ValueError naming
    the problem (missing file, unknown extension, no rotations, bad shapes, frame count
    mismatch)."""
    path = Path(path).expanduser()
    data = _read_mapping(path)
    pose_aa, theta, root = _rotations(data, path)
    frames = _frame_numbers(data, len(pose_aa if pose_aa is not None else theta), path)
    beta = None
    if data.get("beta") is not None:
        beta = np.asarray(data["beta"], dtype=np.float64).reshape(-1)
    name = str(np.asarray(data.get("name", path.stem)))
    return PoseFile(frames, pose_aa, theta, root, beta, name)


def write_pose_file(path, pose_aa, frames=None, theta=None, name=""):
    """Write pose_aa (20, 3) or (F, 20, 3) [+ frames (F,), theta (F, 30)] as .json or .npz."""
    path = Path(path)
    aa = np.asarray(pose_aa, dtype=np.float64)
    if aa.shape == (N_BONES, 3):
        aa = aa[None]
    if aa.ndim != 3 or aa.shape[1:] != (N_BONES, 3) or not np.all(np.isfinite(aa)):
        raise ValueError(f"pose_aa: expected finite (frames, 20, 3), got {aa.shape}")
    frames = np.arange(1.0, len(aa) + 1.0) if frames is None else \
        np.asarray(frames, dtype=np.float64).reshape(-1)
    if len(frames) != len(aa):
        raise ValueError(f"frames: {len(frames)} numbers for {len(aa)} poses")
    out = {"format": FORMAT, "name": name, "frames": frames, "pose_aa": aa}
    if theta is not None:
        out["theta"] = np.asarray(theta, dtype=np.float64).reshape(len(aa), -1)
    ext = path.suffix.lower()
    if ext == ".json":
        path.write_text(json.dumps({k: v.tolist() if isinstance(v, np.ndarray) else v
                                    for k, v in out.items()}))
    elif ext == ".npz":
        np.savez_compressed(path, **{k: np.asarray(v) for k, v in out.items()})
    else:
        raise ValueError(f"{path}: expected a .json or .npz pose file")
    return path
