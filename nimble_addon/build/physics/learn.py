"""Learning the pose correctives ``all_pbs`` from equilibrium shapes (local ridge regression).

Correctives are added *before* skinning: ``x = A_i(p) (v_i + P_i p) + t_i`` with
``[A_i | t_i] = Σ_j w_ij G'_j`` the blended transform of vertex i. So the physics residual is
un-skinned into the rest frame, ``r_i = A_i⁻¹ (x_phys_i − t_i) − v_i``, and for each vertex

    P_i = argmin Σ_poses ‖P_i p_S − r_i‖² + λ ‖P_i‖²_F,

where p_S are the pose features (R_b − I, 9 per bone) of the vertex's bone set S only:
bones whose joints carry non-zero skinning weight on it, plus their parent bones (the root
bone 0 has no feature). Vertices with the same bone set share one factorization. Bones get
no correctives (rigid). The block-sparse file stores one (3, 9) block per (vertex, bone in S).
"""

import numpy as np

from ...constants import BONE_PARENTS, JOINT_BONE, JOINT_PARENTS, N_POSE_FEATURES
from ... import forward as fw
from ...rotations import aa_to_matrix


def blended_transforms(model, pose_aa):
    """pose_aa (B, 20, 3) -> per-vertex blended (B, V, 3, 4) transforms (β = 0)."""
    rot = aa_to_matrix(np.asarray(pose_aa, float))
    _, skin_tf = fw.kinematic_chain(rot, np.broadcast_to(model.rest_joints(),
                                                          (rot.shape[0], 25, 3)))
    b = rot.shape[0]
    return (model.all_sw @ skin_tf[:, :, :3, :].reshape(b, 25, 12)).reshape(b, -1, 3, 4)


def pose_features(pose_aa):
    return fw.pose_features(aa_to_matrix(np.asarray(pose_aa, float)))


def unskin(model, pose_aa, x, vertex_ids):
    """Rest-frame residuals (B, n, 3) of posed positions x (B, n, 3) of vertices vertex_ids."""
    A = blended_transforms(model, pose_aa)[:, vertex_ids]
    local = x - A[..., 3]
    sol = np.linalg.solve(A[..., :3], local[..., None])[..., 0]
    return sol - model.vert[vertex_ids][None]


def bone_sets(model, vertex_ids, tol=1e-6):
    """Per vertex, the sorted tuple of non-root bones (1..19) it depends on."""
    jb = np.asarray(JOINT_BONE)
    jp = np.asarray(JOINT_PARENTS)
    # a fingertip joint carries no bone: it moves with its parent joint's bone
    joint_bone = np.where(jb >= 0, jb, jb[np.maximum(jp, 0)])
    parents = np.asarray(BONE_PARENTS)
    out = []
    W = model.all_sw[vertex_ids] > tol
    for row in W:
        bones = set(joint_bone[np.flatnonzero(row)].tolist())
        bones |= {int(parents[b]) for b in bones if parents[b] >= 0}
        out.append(tuple(sorted(b for b in bones if b >= 1)))
    return out


def fit(features, residuals, sets, lam):
    """features (N, 171); residuals (N, n, 3); sets: n tuples of bones -> blocks dict
    {vertex k: (bones tuple, W (3, 9|S|))}."""
    groups = {}
    for k, s in enumerate(sets):
        groups.setdefault(s, []).append(k)
    out = {}
    for s, ks in groups.items():
        if not s:
            continue
        cols = np.concatenate([np.arange(9 * (b - 1), 9 * b) for b in s])
        X = features[:, cols]  # (N, f)
        G = X.T @ X + lam * np.eye(len(cols))
        Y = residuals[:, ks].reshape(len(features), -1)  # (N, |ks| * 3)
        W = np.linalg.solve(G, X.T @ Y)  # (f, |ks| * 3)
        W = W.reshape(len(cols), len(ks), 3).transpose(1, 2, 0)  # (|ks|, 3, f)
        for j, k in enumerate(ks):
            out[k] = (s, W[j])
    return out


def to_dense(blocks, vertex_ids, n_vertices):
    """blocks from ``fit`` (keys index vertex_ids) -> all_pbs (V, 3, 171)."""
    pbs = np.zeros((n_vertices, 3, N_POSE_FEATURES))
    for k, (s, W) in blocks.items():
        cols = np.concatenate([np.arange(9 * (b - 1), 9 * b) for b in s])
        pbs[vertex_ids[k], :, cols] = W.T
    return pbs


def predict(features, blocks, n):
    """(N, 171) -> (N, n, 3) rest-frame offsets for the fitted vertices."""
    out = np.zeros((features.shape[0], n, 3))
    for k, (s, W) in blocks.items():
        cols = np.concatenate([np.arange(9 * (b - 1), 9 * b) for b in s])
        out[:, k] = features[:, cols] @ W.T
    return out


def learn(model, pose_aa, x_phys, vertex_ids, lam):
    """Fit all_pbs (V, 3, 171) from poses (N, 20, 3) and physics positions (N, n, 3) of
    vertex_ids. Returns (all_pbs, blocks, residuals)."""
    res = unskin(model, pose_aa, x_phys, vertex_ids)
    feats = pose_features(pose_aa)
    blocks = fit(feats, res, bone_sets(model, vertex_ids), lam)
    return to_dense(blocks, vertex_ids, model.n_vertices), blocks, res


def n_blocks(blocks):
    return int(sum(len(s) for s, _ in blocks.values()))
