"""The NIMBLE forward pass as pure functions on explicit arrays (``docs/NIMBLE.md``).

Shapes: B batch, V all vertices (bone | muscle | skin), NB bone vertices, K components.
Every function is vectorized over the batch and keeps the floating dtype of its inputs
(``NimbleModel.forward`` runs the heavy steps in float32 by default, float64 on request).
"""

import numpy as np

from .constants import JOINT_BONE, JOINT_PARENTS, N_BONES, N_JOINTS


def _joint_levels():
    """The joints grouped by depth in the tree: (indices of a level, their parents)."""
    depth = [0] * N_JOINTS
    for j in range(1, N_JOINTS):  # parents precede children in the joint order
        depth[j] = depth[JOINT_PARENTS[j]] + 1
    levels = []
    for d in range(1, max(depth) + 1):
        joints = np.array([j for j in range(N_JOINTS) if depth[j] == d])
        levels.append((joints, np.asarray(JOINT_PARENTS)[joints]))
    return tuple(levels)


#: Joint tree levels below the root: ((joints, parents), ...), 5 levels for the hand.
JOINT_LEVELS = _joint_levels()


def shape_blend(vert, shape_basis, beta_real):
    """Shaped template vertices.

    vert: (V, 3); shape_basis: (K, 3V) rows vertex-major xyz; beta_real: (B, K) de-normalized
    -> (B, V, 3).
    """
    offsets = beta_real @ shape_basis  # (B, 3V)
    return vert[None] + offsets.reshape(beta_real.shape[0], -1, 3)


def regress_joints(jreg_bone, bone_vertices):
    """Rest joints from the bone vertices. jreg_bone: (25, NB); bone_vertices: (B, NB, 3)
    -> (B, 25, 3)."""
    return np.einsum("jn,bnc->bjc", jreg_bone, bone_vertices)


def pose_pca_to_aa(theta_real, pose_basis, pose_mean):
    """Axis-angles of the 19 non-root bones from de-normalized pose-PCA coefficients.

    theta_real: (B, K); pose_basis: (K, 57); pose_mean: (57,) -> (B, 19, 3).
    """
    aa = theta_real @ pose_basis + pose_mean
    return aa.reshape(theta_real.shape[0], N_BONES - 1, 3)


def pose_features(rotations):
    """Pose-corrective features: concat over bones 1..19 of (R_b - I), row-major.

    rotations: (B, 20, 3, 3) -> (B, 171).
    """
    b = rotations.shape[0]
    return (rotations[:, 1:] - np.eye(3, dtype=rotations.dtype)).reshape(b, -1)


def corrective_offsets(all_pbs, features):
    """all_pbs: (V, 3, 171); features: (B, 171) -> (B, V, 3)."""
    v = all_pbs.shape[0]
    flat = all_pbs.reshape(v * 3, -1)
    return (features @ flat.T).reshape(features.shape[0], v, 3)


def kinematic_chain(rotations, joints):
    """World transforms of the 25 joints, computed one tree level at a time.

    rotations: (B, 20, 3, 3) per-bone local rotations; joints: (B, 25, 3) rest joints.
    Returns (G, G_skin): G (B, 25, 4, 4) with the posed joints in G[..., :3, 3], and
    G_skin = G · T(-J) (B, 25, 4, 4), the transforms that skinning applies to rest points.
    Fingertip joints carry no bone and use the identity rotation.
    """
    b = rotations.shape[0]
    dtype = np.result_type(rotations.dtype, joints.dtype)
    bone_of_joint = np.asarray(JOINT_BONE)
    has_bone = bone_of_joint >= 0
    local_r = np.empty((b, N_JOINTS, 3, 3), dtype=dtype)
    local_r[:, has_bone] = rotations[:, bone_of_joint[has_bone]]
    local_r[:, ~has_bone] = np.eye(3, dtype=dtype)
    parents = np.asarray(JOINT_PARENTS)
    offsets = np.array(joints, dtype=dtype)
    offsets[:, 1:] -= joints[:, parents[1:]]
    world_r = np.empty_like(local_r)
    world_t = np.empty((b, N_JOINTS, 3), dtype=dtype)
    world_r[:, 0] = local_r[:, 0]
    world_t[:, 0] = offsets[:, 0]
    for level, par in JOINT_LEVELS:  # 5 levels, each one batched product
        pr = world_r[:, par]
        world_r[:, level] = pr @ local_r[:, level]
        world_t[:, level] = (pr @ offsets[:, level, :, None])[..., 0] + world_t[:, par]
    world = np.zeros((b, N_JOINTS, 4, 4), dtype=dtype)
    world[:, :, :3, :3] = world_r
    world[:, :, :3, 3] = world_t
    world[:, :, 3, 3] = 1.0
    skin = world.copy()
    skin[:, :, :3, 3] -= (world_r @ joints[..., None].astype(dtype))[..., 0]
    return world, skin


def linear_blend_skinning(weights, skin_transforms, points):
    """weights: (V, 25); skin_transforms: (B, 25, 4, 4); points: (B, V, 3) -> (B, V, 3)."""
    b = skin_transforms.shape[0]
    # (B, 25, 4, 3): the transposed top rows, so the blend below yields columns to scale.
    tf = np.ascontiguousarray(skin_transforms[:, :, :3, :].transpose(0, 1, 3, 2))
    blended = (weights @ tf.reshape(b, N_JOINTS, 12)).reshape(b, -1, 4, 3)
    out = np.einsum("bvkl,bvk->bvl", blended[:, :, :3], points)
    out += blended[:, :, 3]
    return out
