"""Fixed facts of the NIMBLE hand: joint and bone names, the kinematic tree, keypoint order.

The formulation and frames are in ``docs/NIMBLE.md``. Indices are 0-based.
"""

import numpy as np

_FINGERS = ("2", "3", "4", "5")  # index, middle, ring, little

#: The 25 joints, in model order (parents always come before their children).
JOINT_NAMES = (
    "carpal",
    "met1", "pro1", "dis1", "dis1_end",
) + tuple(
    name
    for f in _FINGERS
    for name in (f"met{f}", f"pro{f}", f"int{f}", f"dis{f}", f"dis{f}_end")
)

#: Parent joint of each joint (-1 for the wrist/carpal root).
JOINT_PARENTS = (
    -1,
    0, 1, 2, 3,
    0, 5, 6, 7, 8,
    0, 10, 11, 12, 13,
    0, 15, 16, 17, 18,
    0, 20, 21, 22, 23,
)

#: The 20 bones: each bone starts at the joint of the same name.
BONE_NAMES = tuple(name for name in JOINT_NAMES if not name.endswith("_end"))

#: Joint -> index of the bone that starts at it, or -1 for the five fingertip (``_end``) joints.
JOINT_BONE = tuple(
    BONE_NAMES.index(name) if name in BONE_NAMES else -1 for name in JOINT_NAMES
)

#: Bone -> the joint at its head.
BONE_HEAD_JOINT = tuple(JOINT_NAMES.index(name) for name in BONE_NAMES)

#: Bone -> the joint at its tail (the first child joint; the carpal's tail is the middle
#: metacarpal base, joint 10, so the wrist bone points along the hand).
BONE_TAIL_JOINT = tuple(
    10 if j == 0 else JOINT_PARENTS.index(j) for j in BONE_HEAD_JOINT
)

#: Bone -> parent bone (-1 for the carpal).
BONE_PARENTS = tuple(
    -1 if JOINT_PARENTS[j] < 0 else JOINT_BONE[JOINT_PARENTS[j]] for j in BONE_HEAD_JOINT
)

#: The common 21-keypoint order (wrist; thumb CMC, MCP, IP, tip; then each finger's MCP, PIP,
#: DIP, tip) as indices into the 25 joints. It drops the finger metacarpal bases 5, 10, 15, 20.
KEYPOINT21_FROM_JOINT25 = (0, 1, 2, 3, 4) + tuple(
    base + k for base in (5, 10, 15, 20) for k in (1, 2, 3, 4)
)

KEYPOINT21_NAMES = (
    "wrist", "thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip",
) + tuple(
    f"{finger}_{part}"
    for finger in ("index", "middle", "ring", "little")
    for part in ("mcp", "pip", "dip", "tip")
)

#: The seven muscle groups of the packaged model (see docs/MODEL.md for the anatomy).
MUSCLE_GROUP_NAMES = (
    "thenar",
    "adductor_pollicis",
    "first_dorsal_interosseous",
    "dorsal_interossei",
    "palmar_interossei",
    "lumbricals",
    "hypothenar",
)

#: The tissues in the model's vertex order (bone | muscle | skin).
TISSUES = ("bone", "muscle", "skin")
#: The same, outermost first: the order the UI, jobs and hand building list them.
TISSUES_OUTSIDE_IN = ("skin", "muscle", "bone")

N_JOINTS = 25
N_BONES = 20
N_POSE_PCA = 30
N_SHAPE_PCA = 20
N_APPEARANCE_PCA = 10
N_POSE_FEATURES = 9 * (N_BONES - 1)  # (R_b - I) for the 19 non-root bones
TEXTURE_MAPS = ("diffuse", "normal", "spec")

#: Model millimetres -> Blender metres, as a 4x4 matrix acting on column vectors.
#: The model frame is y-up, like glTF (the packaged template's source); Blender is z-up, so
#: model (x, y, z) maps to Blender (x, -z, y), and 1 mm becomes 0.001 m. The same map is
#: used for the authors' files. It is a rotation times a uniform scale, so it keeps handedness.
MODEL_TO_BLENDER = np.array(
    [
        [0.001, 0.0, 0.0, 0.0],
        [0.0, 0.0, -0.001, 0.0],
        [0.0, 0.001, 0.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
MODEL_TO_BLENDER.setflags(write=False)
#: The scale of MODEL_TO_BLENDER (Blender metres per model millimetre) and its rotation part.
MM_TO_BLENDER = float(np.linalg.norm(MODEL_TO_BLENDER[:3, 0]))
MODEL_TO_BLENDER_ROTATION = MODEL_TO_BLENDER[:3, :3] / MM_TO_BLENDER
MODEL_TO_BLENDER_ROTATION.setflags(write=False)


def model_to_blender(points_mm, matrix_world=None, translate=True, axes=None):
    """Points (..., 3) in model millimetres -> (..., 3) in Blender metres (MODEL_TO_BLENDER,
    then ``matrix_world`` (4, 4) when given). ``translate=False`` maps displacements: the
    linear part only. ``axes`` (3, 3) replaces the rotation part (a left hand's mirrored map,
    ``rig.side.axes``)."""
    m = np.array(MODEL_TO_BLENDER, dtype=np.float64)
    if axes is not None:
        m[:3, :3] = np.asarray(axes, dtype=np.float64) * MM_TO_BLENDER
    if matrix_world is not None:
        m = np.asarray(matrix_world, dtype=np.float64) @ m
    p = np.asarray(points_mm, dtype=np.float64) @ m[:3, :3].T
    return p + m[:3, 3] if translate else p


def blender_to_model(points_m, axes=None):
    """Points (..., 3) in Blender metres -> model millimetres (the inverse of
    ``model_to_blender`` without a world matrix). ``axes`` (3, 3): the side's rotation part, as
    in ``model_to_blender``; a left hand's points come back to the right hand it mirrors."""
    rotation = MODEL_TO_BLENDER_ROTATION if axes is None else np.asarray(axes, dtype=np.float64)
    # the rotation is orthogonal: its inverse is its transpose
    return np.asarray(points_m, dtype=np.float64) @ rotation / MM_TO_BLENDER


def keypoints21(joints):
    """Select the 21 common keypoints from the 25 NIMBLE joints.

    joints: (..., 25, D) -> (..., 21, D).
    """
    joints = np.asarray(joints)
    if joints.ndim < 2 or joints.shape[-2] != N_JOINTS:
        raise ValueError(f"joints: expected shape (..., 25, D), got {joints.shape}")
    return joints[..., KEYPOINT21_FROM_JOINT25, :]
