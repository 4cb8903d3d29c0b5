"""Joint regressor and skinning weights."""

import numpy as np

from ...constants import BONE_HEAD_JOINT, JOINT_BONE, JOINT_PARENTS


def min_norm_affine_weights(P, target):
    """Weights w (n,) closest to uniform with sum(w) = 1 and w @ P = target exactly."""
    n = len(P)
    A = np.vstack([P.T, np.ones((1, n))])  # (4, n)
    b = np.concatenate([target, [1.0]])
    w0 = np.full(n, 1.0 / n)
    r = b - A @ w0
    return w0 + A.T @ np.linalg.solve(A @ A.T, r)


def joint_regressor(joints, bone_meshes, masks, offsets, n_bone_v, frames):
    """jreg (25, n_bone_v): each joint an affine combination of the articular vertices of the
    bones meeting at it (the distal head of the parent bone and the proximal cup of the child
    bone; fingertip joints: the tuft of the distal phalanx; the wrist: the proximal part of the
    carpal block; CMC joints: the metacarpal base cup and the carpal vertices facing it),
    closest to the plain average, reproducing ``joints`` exactly."""
    A = frames[0]
    jreg = np.zeros((25, n_bone_v))
    for j in range(25):
        idx = []
        child = JOINT_BONE[j]
        parent = JOINT_BONE[JOINT_PARENTS[j]] if JOINT_PARENTS[j] >= 0 else -1
        if j == 0:
            V = bone_meshes[0][0]
            s = (V - joints[0]) @ A[0]
            sel = np.where(s < np.quantile(s, 0.25))[0]
            idx.append(sel + offsets[0])
        elif child >= 0 and parent == 0:  # CMC: metacarpal base + facing carpal vertices
            idx.append(np.where(masks[child]["cup"])[0] + offsets[child])
            V = bone_meshes[0][0]
            d = np.linalg.norm(V - joints[j], axis=1)
            idx.append(np.argsort(d)[:12] + offsets[0])
        elif child >= 0:
            idx.append(np.where(masks[child]["cup"])[0] + offsets[child])
            idx.append(np.where(masks[parent]["cap"])[0] + offsets[parent])
        else:  # fingertip: the tuft of the distal phalanx
            V = bone_meshes[parent][0]
            d = np.linalg.norm(V - joints[j], axis=1)
            idx.append(np.argsort(d)[:13] + offsets[parent])
        idx = np.concatenate(idx)
        # gather positions
        P = np.concatenate([m[0] for m in bone_meshes])[idx]
        jreg[j, idx] = min_norm_affine_weights(P, joints[j])
    return jreg


def bone_weights(bone_part):
    out = np.zeros((len(bone_part), 25))
    out[np.arange(len(bone_part)), np.array(BONE_HEAD_JOINT)[bone_part]] = 1.0
    return out


def sparsify(W, k=4):
    """Keep the k largest weights per row minus the (k+1)-th (continuous where the set of the k
    largest changes), non-negative, rows summing to 1."""
    order = np.argsort(-W, 1)
    kth = np.take_along_axis(W, order[:, k:k + 1], 1)
    out = np.maximum(W - kth, 0)
    np.put_along_axis(out, order[:, k:], 0.0, 1)
    out[out < 1e-4] = 0
    return out / out.sum(1, keepdims=True)


def harmonic_extension(V, T, n_surface, W_surface):
    """Weights for the interior tet nodes: the graph-harmonic extension of the surface weights."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import spsolve

    n = len(V)
    E = np.concatenate([T[:, [a, b]] for a in range(4) for b in range(a + 1, 4)])
    E = np.unique(np.sort(E, 1), axis=0)
    w = 1.0 / np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    A = sp.coo_matrix(
        (np.r_[w, w], (np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]])), shape=(n, n)
    ).tocsr()
    L = sp.diags(np.asarray(A.sum(1)).ravel()) - A
    W = np.zeros((n, W_surface.shape[1]))
    W[:n_surface] = W_surface
    if n > n_surface:
        Lii = L[n_surface:, n_surface:].tocsc()
        Lib = L[n_surface:, :n_surface]
        W[n_surface:] = np.asarray(spsolve(Lii, -(Lib @ W_surface))).reshape(n - n_surface, -1)
    W = np.maximum(W, 0)
    return W / W.sum(1, keepdims=True)


def interpolate_in_tets(P, V, T, W, k=40):
    """Barycentric interpolation of per-node values W at points P inside the tet mesh (V, T)."""
    from scipy.spatial import cKDTree

    cen = V[T].mean(1)
    tree = cKDTree(cen)
    _, cand = tree.query(P, k=min(k, len(T)))
    out = np.zeros((len(P), W.shape[1]))
    for i, p in enumerate(P):
        best, best_bc = None, None
        for t in cand[i]:
            a, b, c, d = V[T[t]]
            M = np.stack([b - a, c - a, d - a], 1)
            x = np.linalg.solve(M, p - a)
            bc = np.array([1 - x.sum(), *x])
            if best is None or bc.min() > best_bc.min():
                best, best_bc = t, bc
            if bc.min() >= -1e-9:
                break
        bc = np.clip(best_bc, 0, None)
        bc /= bc.sum()
        out[i] = bc @ W[T[best]]
    return out


def smooth_surface_weights(F, W, iters=10):
    """Diffuse per-vertex weights along the surface mesh (lazy random walk over edges)."""
    import scipy.sparse as sp

    n = len(W)
    E = np.unique(np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), 1), axis=0)
    A = sp.coo_matrix((np.ones(2 * len(E)), (np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]])),
                      shape=(n, n)).tocsr()
    D = sp.diags(1.0 / np.asarray(A.sum(1)).ravel()) @ A
    for _ in range(iters):
        W = 0.5 * W + 0.5 * (D @ W)
    return W / W.sum(1, keepdims=True)
