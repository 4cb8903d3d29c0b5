"""A slow, loop-per-vertex implementation of DESIGN.md's forward pass, written independently of
``nimble_addon.forward`` (own Rodrigues, own chain, own skinning), for one hand at a time."""

import math

import numpy as np

PARENTS = (-1, 0, 1, 2, 3, 0, 5, 6, 7, 8, 0, 10, 11, 12, 13, 0, 15, 16, 17, 18,
           0, 20, 21, 22, 23)
BONE_OF_JOINT = (0, 1, 2, 3, -1, 4, 5, 6, 7, -1, 8, 9, 10, 11, -1, 12, 13, 14, 15, -1,
                 16, 17, 18, 19, -1)


def squeeze(d):
    """Drop leading batch axes of 1 the way a careful reader of the real files would."""
    expected = {"vert": 2, "all_sw": 2, "all_pbs": 3, "jreg_bone": 2, "shape_basis": 2,
                "shape_pm_mean": 1, "shape_pm_std": 1, "pose_basis": 2, "pose_mean": 1,
                "pose_pm_mean": 1, "pose_pm_std": 1}
    out = dict(d)
    for k, nd in expected.items():
        a = np.asarray(d[k], dtype=np.float64)
        while a.ndim > nd:
            a = a[0]
        out[k] = a
    out["bone_v_sep"] = int(np.asarray(d["bone_v_sep"]).reshape(-1)[0])
    out["skin_v_sep"] = int(np.asarray(d["skin_v_sep"]).reshape(-1)[0])
    return out


def rodrigues(aa):
    angle = math.sqrt(sum(float(x) ** 2 for x in aa))
    if angle < 1e-12:
        return np.eye(3)
    kx, ky, kz = (float(x) / angle for x in aa)
    c, s, t = math.cos(angle), math.sin(angle), 1 - math.cos(angle)
    return np.array([
        [t * kx * kx + c, t * kx * ky - s * kz, t * kx * kz + s * ky],
        [t * kx * ky + s * kz, t * ky * ky + c, t * ky * kz - s * kx],
        [t * kx * kz - s * ky, t * ky * kz + s * kx, t * kz * kz + c],
    ])


def reference_forward(d, theta=None, beta=None, root=None, trans=None, pose_aa=None):
    """One hand. Returns (vertices (V, 3), joints (25, 3))."""
    d = squeeze(d)
    V = d["vert"].shape[0]
    beta = np.zeros(20) if beta is None else np.asarray(beta, float)
    beta_real = beta * d["shape_pm_std"][:20] + d["shape_pm_mean"][:20]
    offs = np.zeros(3 * V)
    for k in range(20):
        offs += d["shape_basis"][k] * beta_real[k]
    v_shaped = d["vert"] + offs.reshape(V, 3)
    nb = d["bone_v_sep"]
    J = np.zeros((25, 3))
    for j in range(25):
        for n in range(nb):
            J[j] += d["jreg_bone"][j, n] * v_shaped[n]
    if pose_aa is None:
        theta = np.zeros(30) if theta is None else np.asarray(theta, float)
        theta_real = theta * d["pose_pm_std"][:30] + d["pose_pm_mean"][:30]
        aa57 = d["pose_mean"].copy()
        for k in range(30):
            aa57 += d["pose_basis"][k] * theta_real[k]
        aa = np.vstack([np.zeros(3), aa57.reshape(19, 3)])
    else:
        aa = np.array(pose_aa, dtype=float).reshape(20, 3)
    if root is not None:
        aa[0] = root
    R = [rodrigues(a) for a in aa]
    p = np.concatenate([(R[b] - np.eye(3)).reshape(-1) for b in range(1, 20)])
    v_posed = v_shaped.copy()
    for i in range(V):
        v_posed[i] += d["all_pbs"][i] @ p
    G = [None] * 25
    for j in range(25):
        rot = R[BONE_OF_JOINT[j]] if BONE_OF_JOINT[j] >= 0 else np.eye(3)
        local = np.eye(4)
        local[:3, :3] = rot
        local[:3, 3] = J[j] if PARENTS[j] < 0 else J[j] - J[PARENTS[j]]
        G[j] = local if PARENTS[j] < 0 else G[PARENTS[j]] @ local
    Gs = []
    for j in range(25):
        t = np.eye(4)
        t[:3, 3] = -J[j]
        Gs.append(G[j] @ t)
    out = np.zeros((V, 3))
    for i in range(V):
        acc = np.zeros((4, 4))
        for j in range(25):
            w = d["all_sw"][i, j]
            if w != 0.0:
                acc += w * Gs[j]
        out[i] = (acc @ np.append(v_posed[i], 1.0))[:3]
    joints = np.array([g[:3, 3] for g in G])
    if trans is not None:
        out += trans
        joints += trans
    return out, joints


def reference_textures(tex, alpha):
    """One hand: {map: (H, W, 3) RGB} from the authors' texture dict layout (whose texels
    are BGR)."""
    out = {}
    for name, e in tex.items():
        mean = np.asarray(e["mean"], dtype=np.float64).reshape(-1)
        basis = np.asarray(e["basis"], dtype=np.float64)
        std = np.asarray(e["std"], dtype=np.float64)
        m = mean + basis[:, :10] @ (np.asarray(alpha) * std[:10])
        side = int(round(math.sqrt(mean.size / 3)))
        out[name] = np.clip(m, 0, 1).reshape(side, side, 3)[..., ::-1]
    return out
