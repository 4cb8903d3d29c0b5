"""The maths of the Blender rig, without Blender (numpy only): bone weights and parts of a
tissue, which pose features get corrective shape keys, the corrective drivers' quadratic forms,
the names of the rig's keys and data paths, and ``RigData`` (what the rig derives from a model,
in Blender metres). See docs/RIG.md.

Frames: the core's bone rotation R_b is a model-frame rotation. With C the model->Blender
rotation and O_b a bone's rest orientation in armature space (``bone.matrix_local``), the
pose-bone quaternion is Q_b = N_b^T R_b N_b, and back R_b = N_b M(Q_b) N_b^T, with
N_b = C^T O_b.
"""

import numpy as np

from .constants import (
    BONE_HEAD_JOINT,
    BONE_NAMES,
    BONE_TAIL_JOINT,
    JOINT_BONE,
    JOINT_PARENTS,
    MM_TO_BLENDER,
    MODEL_TO_BLENDER_ROTATION,
    N_BONES,
    N_JOINTS,
    N_SHAPE_PCA,
    model_to_blender,
)
from .mesh import connected_components, outward_faces
from .rotations import aa_to_matrix, matrix_to_quat, quat_to_matrix

C = MODEL_TO_BLENDER_ROTATION
SCALE = MM_TO_BLENDER

#: Corrective keys are skipped while the worst-case error they could add at any vertex stays
#: below this (mm); each skipped key saves a full pass over the mesh per update.
CORRECTIVE_TOLERANCE_MM = 1e-3
#: Bounds of the pose features |p_k|: entries of R - I, so a diagonal entry lies in [-2, 0] and
#: an off-diagonal one in [-1, 1] (k = 9 (b - 1) + 3 a + c).
FEATURE_BOUND = np.array([2.0 if a == c else 1.0 for _ in range(19) for a in range(3)
                          for c in range(3)])


def mean_shape(model, tissue):
    """(n, 3) model mm: the tissue's vertices at β = 0 (the mean shape)."""
    sl = model.tissue_slices[tissue]
    basis = np.asarray(model.shape_basis[:N_SHAPE_PCA], dtype=np.float64)
    mean = np.asarray(model.shape_pm_mean[:N_SHAPE_PCA], dtype=np.float64)
    return np.asarray(model.vert, dtype=np.float64)[sl] + (mean @ basis).reshape(-1, 3)[sl]


def corner_uv(model, flipped):
    """(F, 3, 2) the skin's UVs per face corner, reversed with the faces ``flipped`` (F,) bool;
    None when the model has no UVs for these faces."""
    if model.skin_uv is None or model.skin_uv_f is None or len(model.skin_uv_f) != len(flipped):
        return None
    uv_f = np.asarray(model.skin_uv_f, dtype=np.int64).copy()
    uv_f[flipped] = uv_f[flipped][:, ::-1]
    return np.asarray(model.skin_uv, dtype=np.float32)[uv_f]


def skin_faces(model, axes=None):
    """The skin's faces as the rig builds them for the side ``axes`` (model -> Blender
    rotation): (faces (F, 3) wound outward at the mean shape, corner UVs (F, 3, 2) or None)."""
    co = model_to_blender(mean_shape(model, "skin"), axes=axes)
    faces, flipped = outward_faces(co, model.faces("skin"))
    return faces, corner_uv(model, flipped)


def merged_weights(all_sw):
    """(n, 25) joint weights -> (n, 20) bone weights; each fingertip (``_end``) joint's column
    is added to its distal bone (G'_tip = G'_dis, see docs/RIG.md)."""
    w = np.zeros((all_sw.shape[0], N_BONES))
    for j in range(N_JOINTS):
        b = JOINT_BONE[j] if JOINT_BONE[j] >= 0 else JOINT_BONE[JOINT_PARENTS[j]]
        w[:, b] += all_sw[:, j]
    return w


def corrective_columns(pbs, tolerance_mm=CORRECTIVE_TOLERANCE_MM):
    """Indices of the pose features (of 171) that get a shape key for one tissue's ``all_pbs``
    (n, 3, 171) in mm: all but the zero columns and, smallest first, those whose skipping keeps
    the worst-case error at every vertex, max_i sum_skipped |p_k|max * |column_k(i)|, within
    ``tolerance_mm`` (``FEATURE_BOUND``). The bound is per vertex, so small columns of different
    bones (which move different vertices) are skipped independently."""
    pbs = np.asarray(pbs, dtype=np.float64)
    n_features = pbs.shape[-1]
    if len(pbs) == 0:
        return []
    effect = np.sqrt((pbs ** 2).sum(axis=1)).T * FEATURE_BOUND[:n_features, None]  # (171, n)
    peak = effect.max(axis=1)
    total = np.zeros(effect.shape[1])
    skipped = set(np.flatnonzero(peak == 0).tolist())
    for k in np.argsort(peak, kind="stable"):
        if peak[k] == 0:
            continue
        trial = total + effect[k]
        if trial.max() <= tolerance_mm:
            total = trial
            skipped.add(int(k))
    return [k for k in range(n_features) if k not in skipped]


def tissue_parts(model, tissue, weights):
    """Per-vertex part (bone: 0..19) or group (muscle: 0..6) indices, or None for the skin."""
    if tissue == "bone":
        if model.bone_part is not None:
            return np.asarray(model.bone_part, dtype=np.int64)
        return np.argmax(weights, axis=1)
    if tissue == "muscle":
        if model.muscle_group is not None:
            return np.asarray(model.muscle_group, dtype=np.int64)
        comp = connected_components(weights.shape[0], model.muscle_f)
        return comp if comp.max() < len(model.muscle_group_names) else np.zeros_like(comp)
    return None


def part_labels(model, tissue):
    """Per-vertex bone part (0..19) / muscle group (0..6) of a tissue, as the rig assigns
    them (the model's labels, else skinning weights / connected components); None for skin."""
    if tissue == "skin":
        return None
    w = merged_weights(np.asarray(model.all_sw[model.tissue_slices[tissue]], np.float64))
    return np.asarray(tissue_parts(model, tissue, w), dtype=np.int64)


# --------------------------------------------------------------------------- pose and drivers
#: Quadratic monomials of a quaternion (w, x, y, z), in the order used below.
MONOMIALS = ("ww", "xx", "yy", "zz", "wx", "wy", "wz", "xy", "xz", "yz")


def _rotation_monomials():
    """(3, 3, 10): coefficients of M(q)_ij over MONOMIALS (homogeneous form, exact for
    unit quaternions)."""
    m = np.zeros((3, 3, 10))
    idx = {name: i for i, name in enumerate(MONOMIALS)}

    def put(i, j, **terms):
        for name, c in terms.items():
            m[i, j, idx[name]] += c

    put(0, 0, ww=1, xx=1, yy=-1, zz=-1)
    put(0, 1, xy=2, wz=-2)
    put(0, 2, xz=2, wy=2)
    put(1, 0, xy=2, wz=2)
    put(1, 1, ww=1, xx=-1, yy=1, zz=-1)
    put(1, 2, yz=2, wx=-2)
    put(2, 0, xz=2, wy=-2)
    put(2, 1, yz=2, wx=2)
    put(2, 2, ww=1, xx=-1, yy=-1, zz=1)
    return m


_M_MONO = _rotation_monomials()
_IDENTITY_MONO = np.array([1, 1, 1, 1, 0, 0, 0, 0, 0, 0], dtype=np.float64)


def model_to_bone_quats(orient, rotations, axes=C):
    """orient (20, 3, 3), rotations R_b (20, 3, 3) model frame -> quaternions (20, 4).
    axes: the model -> Blender map of the hand's side (``rig.side.axes``)."""
    n = axes.T @ np.asarray(orient)  # N_b = C^T O_b; Q_b = N_b^T R_b N_b (plain matmuls: the
    return matrix_to_quat(np.swapaxes(n, 1, 2) @ rotations @ n)  # 5-operand einsum was ~1 ms)


def bone_quats_to_model(orient, quats, axes=C):
    """orient (20, 3, 3), quaternions (20, 4) -> model-frame rotations R_b (20, 3, 3)."""
    n = np.einsum("ji,bjk->bik", axes, orient)  # N_b = C^T O_b
    return np.einsum("bij,bjk,blk->bil", n, quat_to_matrix(quats), n)


def feature_coefficients(orient, axes=C):
    """(19, 9, 10): feature k = 9 (b - 1) + 3 a + c, i.e. (R_b - I)[a, c], as a quadratic form
    over MONOMIALS of bone b's quaternion (bones 1..19); axes: ``rig.side.axes`` of the hand."""
    n = np.einsum("ji,bjk->bik", axes, orient[1:])  # (19, 3, 3)
    coef = np.einsum("bai,bcj,ijm->bacm", n, n, _M_MONO)
    coef -= np.eye(3)[None, :, :, None] * _IDENTITY_MONO
    return coef.reshape(N_BONES - 1, 9, 10)


def feature_expression(coef, tol=1e-10):
    """A simple-expression string (variables w, x, y, z) for one feature's 10 coefficients."""
    terms = []
    for c, name in zip(coef, MONOMIALS):
        if abs(c) <= tol:
            continue
        body = f"{abs(c):.12f}*{name[0]}*{name[1]}"
        terms.append(("-" if c < 0 else "+", body))
    if not terms:
        return "0.0"
    sign, body = terms[0]
    out = ("-" if sign == "-" else "") + body
    for sign, body in terms[1:]:
        out += f" {sign} {body}"
    return out


def corrective_name(k):
    b, rest = divmod(k, 9)
    a, c = divmod(rest, 3)
    return f"pose_{BONE_NAMES[b + 1]}_{a}{c}"


def corrective_features(pose_aa):
    """(20, 3) model axis-angles -> (171,) features (R_b - I)[a, c], k = 9 (b - 1) + 3 a + c."""
    rot = aa_to_matrix(np.asarray(pose_aa, dtype=np.float64)[1:])
    return (rot - np.eye(3)).reshape(-1)


def split_feature_weights(values, k):
    """Shape-key weights in [0, 1] for feature k's values (F,): [(sign, name suffix, weights)]
    with the key holding sign * FEATURE_BOUND[k] * offset, so weight = max(sign p, 0) / bound.
    Diagonal features (R - I)[a, a] are never positive and get only the negative key. Engines
    and importers clamp or reject weights outside [0, 1] (Blender's glTF importer sets the
    slider range from the first frame)."""
    b, rest = divmod(k, 9)
    diagonal = rest // 3 == rest % 3
    out = [(-1.0, "_neg", np.maximum(-values, 0.0) / FEATURE_BOUND[k])]
    if not diagonal:
        out.insert(0, (1.0, "_pos", np.maximum(values, 0.0) / FEATURE_BOUND[k]))
    return out


def corrective_index(key_name):
    """``pose_<bone>_<a><c>`` (``corrective_name(k)``) -> k, or None for any other name."""
    if not key_name.startswith("pose_"):
        return None
    bone, _, ac = key_name[5:].rpartition("_")
    if bone not in BONE_NAMES or len(ac) != 2 or not ac.isdigit():
        return None
    return 9 * (BONE_NAMES.index(bone) - 1) + 3 * int(ac[0]) + int(ac[1])


def beta_key_name(i):
    """Name of the shape key of β component ``i``."""
    return f"beta_{i:02d}"


def bone_quaternion_path(bone_name):
    """Data path of a pose bone's quaternion channel on the armature object."""
    return f'pose.bones["{bone_name}"].rotation_quaternion'


# --------------------------------------------------------------------------- rig data
class RigData:
    """A model plus what the rig derives from it (all in Blender metres / frame).

    rest_joints0 (25, 3): template joints at β = 0 in Blender coordinates;
    joint_basis (20, 25, 3): d joints / d β_i (normalized β) in Blender coordinates;
    bone_dirs (20, 3): unit template head->tail directions (fixed: bone rest orientations do
    not depend on β).
    """

    def __init__(self, model):
        self.model = model
        nb = int(model.bone_v_sep)
        jreg = np.asarray(model.jreg_bone, dtype=np.float64)
        std = np.asarray(model.shape_pm_std[:N_SHAPE_PCA], dtype=np.float64)
        basis = np.asarray(model.shape_basis[:N_SHAPE_PCA], dtype=np.float64)
        # d joints / d beta_i = jreg @ (basis_i * std_i) over bone vertices.
        bone_basis = basis[:, : 3 * nb].reshape(N_SHAPE_PCA, nb, 3) * std[:, None, None]
        jb = np.einsum("jn,knc->kjc", jreg, bone_basis)
        self.joint_basis = jb @ C.T * SCALE
        j0 = model.rest_joints(np.zeros(N_SHAPE_PCA))[0]
        self.rest_joints0 = j0 @ C.T * SCALE
        d = self.rest_joints0[list(BONE_TAIL_JOINT)] - self.rest_joints0[list(BONE_HEAD_JOINT)]
        self.bone_lengths0 = np.linalg.norm(d, axis=1)
        safe = np.where(self.bone_lengths0 > 1e-9, self.bone_lengths0, 1.0)
        self.bone_dirs = d / safe[:, None]
        # Degenerate bones (head == tail) point along +Z with a small length.
        bad = self.bone_lengths0 <= 1e-9
        self.bone_dirs[bad] = (0.0, 0.0, 1.0)
        self.bone_lengths0[bad] = 0.001

    def rest_joints(self, beta):
        """(20,) normalized β -> (25, 3) rest joints in Blender metres."""
        beta = np.asarray(beta, dtype=np.float64)
        return self.rest_joints0 + np.einsum("k,kjc->jc", beta, self.joint_basis)

    def bone_head_tail(self, beta):
        """Rest heads and tails (20, 3) each for β: heads at the joints, tails along the
        fixed template directions with the current head-to-child-joint length."""
        j = self.rest_joints(beta)
        heads = j[list(BONE_HEAD_JOINT)]
        lengths = np.linalg.norm(j[list(BONE_TAIL_JOINT)] - heads, axis=1)
        lengths = np.where(lengths > 1e-6, lengths, self.bone_lengths0)
        return heads, heads + self.bone_dirs * lengths[:, None]
