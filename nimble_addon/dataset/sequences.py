"""Animated samples: a pose trajectory per hand, rendered as frames (numpy only).

A sequence sample ``<id>`` becomes the frames ``<id>_f0000``, ``<id>_f0001``, ... Each frame is
an ordinary sample on disk (PNG, masks, JSON written last), so a batch resumes per frame and
every converter reads frames like stills. Trajectories (``trajectory_pose_aa``):

- ``prior``: from the hand's drawn pose to a second pose drawn from the same prior;
- ``presets``: from one pose of the model's library to another (chosen at random);
- ``pose_file``: the per-frame poses of a pose file (``nimble_addon.pose_files``);

between two poses every bone's rotation is slerped (constant angular speed). The root
rotation stays the hand's drawn one: the camera sees the hand move, not turn away.
"""

import numpy as np

from ..constants import N_POSE_PCA
from ..pose_files import read_pose_file
from ..rotations import aa_to_quat, quat_to_aa, slerp
from .jobs import sample_id
from .rules import JobError

KINDS = ("still", "sequence")
TRAJECTORIES = ("prior", "presets")


def frame_id(sample_id, frame):
    return f"{sample_id}_f{int(frame):04d}"


def load_pose_file(path):
    """(T, 20, 3) per-frame pose axis-angles of a pose file (``pose_files.read_pose_file``,
    with ``pose_aa`` or ``quaternions``; T >= 2). JobError naming the problem."""
    try:
        poses = read_pose_file(path)
    except ValueError as exc:
        raise JobError(f"'pose_file': {exc}") from None
    if poses.pose_aa is None or len(poses) < 2:
        raise JobError(f"'pose_file': {path}: expected at least two poses as 'pose_aa' "
                       f"(T, 20, 3) or 'quaternions' (T, 20, 4)")
    return poses.pose_aa


def n_frames(job):
    """Frames per sample: 1 for stills, the pose file's length, else ``job.frames``."""
    if job.kind != "sequence":
        return 1
    return len(load_pose_file(job.pose_file)) if job.pose_file else job.frames


def unit_ids(job, indices):
    """The ids of what samples ``indices`` of ``job`` write, in order: a still's id, or each
    frame's id of a sequence sample."""
    if job.kind != "sequence":
        return [sample_id(job, i) for i in indices]
    n = n_frames(job)
    return [frame_id(sample_id(job, i), f) for i in indices for f in range(n)]


def slerp_poses(start, end, n):
    """Per-bone slerp from pose_aa ``start`` to ``end`` (20, 3) over n frames -> (n, 20, 3)."""
    t = np.linspace(0.0, 1.0, n)
    q = slerp(aa_to_quat(np.asarray(start))[None], aa_to_quat(np.asarray(end))[None],
              t[:, None])
    return quat_to_aa(q)


def trajectory_pose_aa(job, model, sample, hand_index, hand):
    """(frames, 20, 3) pose axis-angles of one hand of a sequence sample (root row = the
    hand's drawn root rotation)."""
    n = n_frames(job)
    rng = np.random.default_rng([int(sample["seed"]), 17, int(hand_index)])
    if job.pose_file:
        poses = load_pose_file(job.pose_file).copy()
    elif job.trajectory == "presets":
        names = sorted(model.pose_presets)
        if len(names) < 2:
            raise JobError("'trajectory': \"presets\" needs a model with at least two library "
                           "poses")
        a, b = rng.choice(len(names), 2, replace=False)
        poses = slerp_poses(model.pose_presets[names[a]], model.pose_presets[names[b]], n)
    else:
        start = model.theta_to_pose_aa(hand["theta"])[0]
        theta_end = np.clip(rng.standard_normal(N_POSE_PCA) * job.theta_scale,
                            -job.truncate, job.truncate)
        poses = slerp_poses(start, model.theta_to_pose_aa(theta_end)[0], n)
    poses[:, 0] = hand["root_rotation"]
    return poses
