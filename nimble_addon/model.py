"""The NIMBLE model: its arrays (official key names) plus methods that call ``forward``.

A model is built by a loader (``load_model``) or by the model-building tools; everything here
is numpy only.
"""

import weakref
from dataclasses import dataclass, field

import numpy as np

from . import forward as fw
from . import handedness
from .parameters import parameter_batch as _params
from . import mano as mano_topology
from .constants import (
    BONE_NAMES,
    JOINT_NAMES,
    MUSCLE_GROUP_NAMES,
    N_APPEARANCE_PCA,
    N_BONES,
    N_JOINTS,
    N_POSE_FEATURES,
    N_POSE_PCA,
    N_SHAPE_PCA,
    TEXTURE_MAPS,
)
from .rotations import aa_to_matrix
from .upsampling import compose_upsampled, upsample_bilinear  # noqa: F401 (public here too)

#: Hands per chunk in ``NimbleModel.forward``: bounds the working memory whatever the batch.
FORWARD_CHUNK = 16
#: Hands per chunk in ``TextureSpace.evaluate``.
TEXTURE_CHUNK = 2


class TexturesUnavailableError(RuntimeError):
    """The model was loaded without an appearance (texture) space."""


@dataclass
class ForwardOutput:
    """Result of ``NimbleModel.forward``; all positions in model millimetres.

    bone_v (B, NB, 3), muscle_v (B, NM, 3), skin_v (B, NS, 3): posed vertices per tissue.
    vertices (B, V, 3): the three concatenated (bone | muscle | skin).
    joints (B, 25, 3): posed joints. rest_joints (B, 25, 3): shaped, unposed joints.
    pose_aa (B, 20, 3): the per-bone axis-angles actually used (root included).
    """

    vertices: np.ndarray
    bone_v: np.ndarray
    muscle_v: np.ndarray
    skin_v: np.ndarray
    joints: np.ndarray
    rest_joints: np.ndarray
    pose_aa: np.ndarray
    side: str = "right"
    mano_v: np.ndarray = None

    def with_root_at(self, position):
        """The same hands translated so that joint 0 (the wrist) sits at ``position``
        ((3,) or (B, 3) mm): the authors' ``root_trans`` convention. ``forward(translation=t)``
        adds t instead. Returns a new ForwardOutput (rest_joints unchanged)."""
        position = np.asarray(position, dtype=self.vertices.dtype)
        if position.shape not in ((3,), (self.vertices.shape[0], 3)):
            raise ValueError(f"position: expected (3,) or (B, 3), got {position.shape}")
        offset = (np.broadcast_to(position, (self.vertices.shape[0], 3))
                  - self.joints[:, 0])[:, None]
        verts = self.vertices + offset
        nb, nm = self.bone_v.shape[1], self.muscle_v.shape[1]
        return ForwardOutput(vertices=verts, bone_v=verts[:, :nb], muscle_v=verts[:, nb:nb + nm],
                             skin_v=verts[:, nb + nm:], joints=self.joints + offset,
                             rest_joints=self.rest_joints, pose_aa=self.pose_aa, side=self.side,
                             mano_v=None if self.mano_v is None else self.mano_v + offset)


def normalize_normal_map(encoded, min_z=0.05):
    """Tangent-space normal map encoded as 0.5 + 0.5 n, (..., 3) in [0, 1] -> the same with
    every normal unit length and z >= min_z. A linear PCA of normal maps does not keep
    unit length (far from the mean, |α| of 2-3, lengths drift by several percent); this is
    ``textures(..., normalize_normals=True)``. Blender's Normal Map node normalizes too."""
    n = np.asarray(encoded, dtype=np.float32) * 2.0 - 1.0
    n[..., 2] = np.maximum(n[..., 2], min_z)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return np.clip(0.5 + 0.5 * n, 0.0, 1.0)


@dataclass
class TextureSpace:
    """One PCA texture map: map = clip(mean + upsample(Σ_k basis_k · std_k · α_k), 0, 1).

    mean: (H, W, 3); basis: (K, h, w, 3), possibly at a lower resolution than the mean (then
    bilinearly upsampled, see ``upsample_bilinear``); std: (K,). Values are what the authors'
    maps hold (diffuse sRGB-encoded, normal as 0.5 + 0.5 n, spec as a [0, 1] level).
    """

    mean: np.ndarray
    basis: np.ndarray
    std: np.ndarray

    def check_finite(self, where):
        """Raise ValueError if std, mean or basis holds NaN or inf (a lazily loaded space
        checks its mean and basis when it reads them)."""
        for key in ("std", "mean", "basis"):
            if not np.all(np.isfinite(getattr(self, key))):
                raise ValueError(
                    f"model key '{where}.{key}': expected finite values, got NaN or inf"
                )

    @property
    def size(self):
        """(H, W) of the full-resolution map."""
        return self.mean.shape[0], self.mean.shape[1]

    @property
    def n_components(self):
        return int(self.basis.shape[0])

    def evaluate(self, alpha):
        """alpha: (B, n) normalized coefficients, n <= K -> (B, H, W, 3) float32 in [0, 1].

        Each hand's low-resolution delta is combined first and upsampled once, in bands of
        rows (``upsampling.compose_upsampled``)."""
        alpha = np.asarray(alpha, dtype=np.float64)
        b, n = alpha.shape
        coeffs = (alpha * self.std[:n]).astype(np.float32)  # (B, n)
        basis, mean = self.basis, self.mean
        k, h, w, c = basis[:n].shape
        flat = basis[:n].reshape(n, -1)
        out = np.empty((b, mean.shape[0], mean.shape[1], c), dtype=np.float32)
        for start in range(0, b, TEXTURE_CHUNK):  # bounded working memory per call
            stop = min(start + TEXTURE_CHUNK, b)
            low = (coeffs[start:stop] @ flat).reshape(-1, h, w, c)
            compose_upsampled(low, mean, out=out[start:stop])
        return out


def _broadcast_batch(named):
    sizes = {name: a.shape[0] for name, a in named.items() if a is not None}
    batch = max(sizes.values(), default=1)
    bad = {n: s for n, s in sizes.items() if s not in (1, batch)}
    if bad:
        raise ValueError(f"batch sizes do not match: {sizes} (each must be 1 or {batch})")
    return batch


#: id(model) -> {dtype: (source ids, CompiledArrays)}, outside the dataclass so that copying
#: a model's fields never copies its cache; entries go when the model is collected.
_COMPILED_CACHE = {}

#: The model arrays ``CompiledArrays`` is derived from.
_COMPILED_FROM = ("vert", "shape_basis", "jreg_bone", "all_pbs", "all_sw", "bone_v_sep")


class CompiledArrays:
    """What ``forward`` computes with, in one dtype, derived from a model at first use:

    vert (V, 3) and shape_dirs (20, 3V): the template and shape basis; joint_rest (25, 3)
    and joint_dirs (20, 75): the joint regressor folded into them (the rest joints of
    β_real are joint_rest + β_real · joint_dirs, without touching the vertices);
    pbs_rows (first, stop) and pbs_dense (171, 3 (stop - first)): the pose correctives of
    the vertex range that has any (bones have none); all_sw (V, 25).
    """

    def __init__(self, vert, shape_dirs, joint_rest, joint_dirs, pbs_rows, pbs_dense, all_sw):
        self.vert, self.shape_dirs = vert, shape_dirs
        self.joint_rest, self.joint_dirs = joint_rest, joint_dirs
        self.pbs_rows, self.pbs_dense, self.all_sw = pbs_rows, pbs_dense, all_sw

    @classmethod
    def build(cls, model, dtype):
        v, nb = model.n_vertices, int(model.bone_v_sep)
        shape = np.asarray(model.shape_basis[:N_SHAPE_PCA], dtype=np.float64)
        jreg = np.asarray(model.jreg_bone, dtype=np.float64)
        joint_rest = jreg @ np.asarray(model.vert[:nb], dtype=np.float64)
        joint_dirs = np.einsum("jn,knc->kjc", jreg, shape.reshape(-1, v, 3)[:, :nb])
        pbs = np.asarray(model.all_pbs)
        used = np.flatnonzero(np.any(pbs.reshape(v, -1) != 0, axis=1))
        first, stop = (int(used[0]), int(used[-1]) + 1) if used.size else (0, 0)
        dense = pbs[first:stop].reshape((stop - first) * 3, pbs.shape[2]).T.astype(dtype)
        return cls(vert=np.asarray(model.vert, dtype=dtype), shape_dirs=shape.astype(dtype),
                   joint_rest=joint_rest, joint_dirs=joint_dirs.reshape(N_SHAPE_PCA, -1),
                   pbs_rows=(first, stop), pbs_dense=np.ascontiguousarray(dense),
                   all_sw=np.asarray(model.all_sw, dtype=dtype))

    def pose(self, pose_aa, beta_real, verts, joints, rest_joints):
        """One chunk: pose_aa (c, 20, 3), beta_real (c, 20) float64 -> written into verts
        (c, V, 3), joints (c, 25, 3) and rest_joints (c, 25, 3)."""
        c = pose_aa.shape[0]
        dtype = verts.dtype
        rest = self.joint_rest[None] + (beta_real @ self.joint_dirs).reshape(c, N_JOINTS, 3)
        rotations = aa_to_matrix(pose_aa)  # (c, 20, 3, 3) float64: tiny, kept exact
        world, skin_tf = fw.kinematic_chain(rotations, rest)
        rest_joints[...] = rest
        joints[...] = world[:, :, :3, 3]
        # v_posed = template + shape offsets + correctives, built in the output buffer.
        np.matmul(beta_real.astype(dtype), self.shape_dirs, out=verts.reshape(c, -1))
        verts += self.vert
        first, stop = self.pbs_rows
        if stop > first:
            features = fw.pose_features(rotations).astype(dtype)  # (c, 171)
            verts[:, first:stop] += (features @ self.pbs_dense).reshape(c, stop - first, 3)
        verts[...] = fw.linear_blend_skinning(self.all_sw, skin_tf.astype(dtype), verts)


@dataclass
class NimbleModel:
    """NIMBLE model arrays, under the authors' key names (``docs/NIMBLE.md``, ``docs/FORMATS.md``).

    vert (V, 3) mm; bone_v_sep, skin_v_sep: ints splitting V into bone | muscle | skin;
    bone_f, muscle_f, skin_f: (F, 3) int faces, each indexing its own tissue's vertices;
    all_sw (V, 25); all_pbs (V, 3, 171); jreg_bone (25, NB); shape_basis (Ks, 3V);
    shape_pm_mean, shape_pm_std (Ks,); pose_basis (Kp, 57); pose_mean (57,);
    pose_pm_mean, pose_pm_std (Kp,); skin_v_surface_mask (NS,) bool.

    Metadata (None when a source does not have it): skin_v_gd; bone_part (NB,) 0..19;
    muscle_group (NM,) 0..6; muscle_tets (T, 4) and skin_tets (T, 4), each indexing its own
    tissue; skin_uv (N_uv, 2) with skin_uv_f (F_skin, 3) indexing it; pose_presets
    {name: (20, 3) pose_aa}; shape_semantic {"names", "matrix" (20, n), "offset" (20,)}
    mapping semantic measurements (mm) to β; muscle_attachments {"vertex" (A,), "bone" (A,)};
    textures_space {map: TextureSpace}; info: provenance strings; official_extras: keys of
    the authors' files this code does not use (written back by ``save_official``).
    """

    vert: np.ndarray
    bone_v_sep: int
    skin_v_sep: int
    bone_f: np.ndarray
    muscle_f: np.ndarray
    skin_f: np.ndarray
    all_sw: np.ndarray
    all_pbs: np.ndarray
    jreg_bone: np.ndarray
    shape_basis: np.ndarray
    shape_pm_mean: np.ndarray
    shape_pm_std: np.ndarray
    pose_basis: np.ndarray
    pose_mean: np.ndarray
    pose_pm_mean: np.ndarray
    pose_pm_std: np.ndarray
    skin_v_surface_mask: np.ndarray
    skin_v_gd: np.ndarray = None
    bone_part: np.ndarray = None
    muscle_group: np.ndarray = None
    muscle_tets: np.ndarray = None
    skin_tets: np.ndarray = None
    skin_uv: np.ndarray = None
    skin_uv_f: np.ndarray = None
    pose_presets: dict = field(default_factory=dict)
    shape_semantic: dict = None
    muscle_attachments: dict = None
    textures_space: dict = None
    joint_names: tuple = JOINT_NAMES
    bone_names: tuple = BONE_NAMES
    muscle_group_names: tuple = MUSCLE_GROUP_NAMES
    info: dict = field(default_factory=dict)
    official_extras: dict = field(default_factory=dict)

    def __post_init__(self):
        self.validate()

    # ------------------------------------------------------------------ structure
    def validate(self):
        """Check shapes and index ranges; raises ValueError naming the offending key."""
        v = self.vert.shape[0]
        nb, ns_start = int(self.bone_v_sep), int(self.skin_v_sep)

        def need(cond, key, expected, got):
            if not cond:
                raise ValueError(f"model key '{key}': expected {expected}, got {got}")

        need(self.vert.ndim == 2 and self.vert.shape[1] == 3, "vert", "(V, 3)", self.vert.shape)
        need(0 < nb < ns_start < v, "bone_v_sep/skin_v_sep",
             f"0 < bone_v_sep < skin_v_sep < V={v}", (nb, ns_start))
        counts = {"bone_f": nb, "muscle_f": ns_start - nb, "skin_f": v - ns_start}
        for key, n in counts.items():
            f = getattr(self, key)
            need(f.ndim == 2 and f.shape[1] == 3, key, "(F, 3)", f.shape)
            need(f.size == 0 or (f.min() >= 0 and f.max() < n), key,
                 f"indices in [0, {n})", (int(f.min()), int(f.max())) if f.size else "empty")
        need(self.all_sw.shape == (v, N_JOINTS), "all_sw", (v, N_JOINTS), self.all_sw.shape)
        need(self.all_pbs.shape == (v, 3, N_POSE_FEATURES), "all_pbs", (v, 3, N_POSE_FEATURES),
             self.all_pbs.shape)
        need(self.jreg_bone.shape == (N_JOINTS, nb), "jreg_bone", (N_JOINTS, nb),
             self.jreg_bone.shape)
        ks = self.shape_basis.shape[0]
        need(self.shape_basis.ndim == 2 and self.shape_basis.shape[1] == 3 * v
             and ks >= N_SHAPE_PCA, "shape_basis", f"(>={N_SHAPE_PCA}, {3 * v})",
             self.shape_basis.shape)
        for key in ("shape_pm_mean", "shape_pm_std"):
            a = getattr(self, key)
            need(a.ndim == 1 and a.shape[0] >= N_SHAPE_PCA, key, f"(>={N_SHAPE_PCA},)", a.shape)
        need(self.pose_basis.ndim == 2 and self.pose_basis.shape[1] == 3 * (N_BONES - 1)
             and self.pose_basis.shape[0] >= N_POSE_PCA, "pose_basis",
             f"(>={N_POSE_PCA}, 57)", self.pose_basis.shape)
        need(self.pose_mean.shape == (57,), "pose_mean", (57,), self.pose_mean.shape)
        for key in ("pose_pm_mean", "pose_pm_std"):
            a = getattr(self, key)
            need(a.ndim == 1 and a.shape[0] >= N_POSE_PCA, key, f"(>={N_POSE_PCA},)", a.shape)
        need(self.skin_v_surface_mask.shape == (v - ns_start,), "skin_v_surface_mask",
             (v - ns_start,), self.skin_v_surface_mask.shape)
        if self.textures_space is not None:
            for name in TEXTURE_MAPS:
                need(name in self.textures_space, "textures", f"maps {TEXTURE_MAPS}",
                     sorted(self.textures_space))
                t = self.textures_space[name]
                need(t.n_components >= N_APPEARANCE_PCA and t.std.shape[0] >= N_APPEARANCE_PCA,
                     f"textures.{name}", f">= {N_APPEARANCE_PCA} components",
                     (t.n_components, t.std.shape))
        for key in ("vert", "all_sw", "all_pbs", "jreg_bone", "shape_basis", "shape_pm_mean",
                    "shape_pm_std", "pose_basis", "pose_mean", "pose_pm_mean", "pose_pm_std"):
            need(np.all(np.isfinite(getattr(self, key))), key, "finite values", "NaN or inf")
        if self.skin_v_gd is not None:  # +inf is allowed: "farther than the cut-off"
            gd = np.asarray(self.skin_v_gd)
            need(not np.isnan(gd).any() and not (gd < 0).any(), "skin_v_gd",
                 "non-negative distances", "NaN or negative values")
        if self.textures_space is not None:
            for name in TEXTURE_MAPS:
                self.textures_space[name].check_finite(f"textures.{name}")

    @property
    def n_vertices(self):
        return self.vert.shape[0]

    @property
    def tissue_slices(self):
        """{"bone", "muscle", "skin"} -> slice into the concatenated vertices."""
        nb, ns = int(self.bone_v_sep), int(self.skin_v_sep)
        return {"bone": slice(0, nb), "muscle": slice(nb, ns), "skin": slice(ns, self.n_vertices)}

    def faces(self, tissue):
        """Faces of one tissue ('bone', 'muscle' or 'skin'), indexing that tissue's vertices."""
        try:
            return {"bone": self.bone_f, "muscle": self.muscle_f, "skin": self.skin_f}[tissue]
        except KeyError:
            raise ValueError(
                f"tissue: expected 'bone', 'muscle' or 'skin', got {tissue!r}"
            ) from None

    @property
    def has_textures(self):
        return self.textures_space is not None

    def counts(self):
        """Per-tissue vertex, face and tet counts (tets None when unknown)."""
        sl = self.tissue_slices
        tets = {"bone": None, "muscle": self.muscle_tets, "skin": self.skin_tets}
        return {
            t: {
                "vertices": sl[t].stop - sl[t].start,
                "faces": int(self.faces(t).shape[0]),
                "tets": None if tets[t] is None else int(tets[t].shape[0]),
            }
            for t in sl
        }

    # ------------------------------------------------------------------ parameters
    def beta_real(self, beta):
        """beta: (B, 20) normalized -> (B, 20) de-normalized."""
        return beta * self.shape_pm_std[:N_SHAPE_PCA] + self.shape_pm_mean[:N_SHAPE_PCA]

    def theta_to_pose_aa(self, theta, root_rotation=None):
        """theta: (30,) or (B, 30) normalized pose PCA; root_rotation: (3,) or (B, 3)
        -> pose_aa (B, 20, 3) (root row from root_rotation, zeros if None)."""
        theta = _params("theta", theta, N_POSE_PCA)
        root = _params("root_rotation", root_rotation, 3)
        b = _broadcast_batch({"theta": theta, "root_rotation": root})
        theta_real = theta * self.pose_pm_std[:N_POSE_PCA] + self.pose_pm_mean[:N_POSE_PCA]
        aa19 = fw.pose_pca_to_aa(theta_real, self.pose_basis[:N_POSE_PCA], self.pose_mean)
        out = np.zeros((b, N_BONES, 3))
        out[:, 1:] = aa19
        if root is not None:
            out[:, 0] = root
        return out

    def theta_from_pose_aa(self, pose_aa):
        """The normalized θ (30,) whose PCA pose is closest (least squares) to the bones 1..19
        of ``pose_aa`` (20, 3); the root row is ignored."""
        target = np.asarray(pose_aa, dtype=np.float64)[1:].reshape(-1) - self.pose_mean
        basis = np.asarray(self.pose_basis[:N_POSE_PCA], dtype=np.float64)  # (30, 57)
        theta_real = np.linalg.lstsq(basis.T, target, rcond=None)[0]
        return (theta_real - self.pose_pm_mean[:N_POSE_PCA]) / self.pose_pm_std[:N_POSE_PCA]

    def semantic_names(self):
        """Names of the hand measurements (millimetres) the shape space regresses, () if none."""
        return tuple(self.shape_semantic["names"]) if self.shape_semantic else ()

    def beta_from_semantic(self, values):
        """Measurements (n,) mm, the first n of ``semantic_names`` -> normalized β (20,):
        ``matrix[:, :n] @ values + offset``."""
        m = np.asarray(self.shape_semantic["matrix"], dtype=np.float64)
        values = np.asarray(values, dtype=np.float64).reshape(-1)
        return m[:, : len(values)] @ values + np.asarray(self.shape_semantic["offset"], np.float64)

    def semantic_from_beta(self, beta, n=None):
        """Normalized β (20,) -> the first ``n`` (default all) measurements (n,) mm that best
        reproduce it (least squares through the regressor of ``beta_from_semantic``)."""
        m = np.asarray(self.shape_semantic["matrix"], dtype=np.float64)
        n = len(self.semantic_names()) if n is None else n
        off = np.asarray(self.shape_semantic["offset"], dtype=np.float64)
        rhs = np.asarray(beta, dtype=np.float64).reshape(-1) - off
        return np.linalg.lstsq(m[:, :n], rhs, rcond=None)[0]

    def rest_joints(self, beta=None):
        """Shaped rest joints (B, 25, 3) for normalized beta (20,) or (B, 20)."""
        beta = _params("beta", beta, N_SHAPE_PCA)
        if beta is None:
            beta = np.zeros((1, N_SHAPE_PCA))
        v_shaped = fw.shape_blend(self.vert, self.shape_basis[:N_SHAPE_PCA], self.beta_real(beta))
        return fw.regress_joints(self.jreg_bone, v_shaped[:, : int(self.bone_v_sep)])

    # ------------------------------------------------------------------ forward pass
    def compiled(self, dtype=np.float32):
        """The arrays ``forward`` computes with, derived once per dtype and cached
        (``CompiledArrays``). Rebuilt when one of the model's arrays is replaced; call
        ``clear_compiled()`` after changing one in place."""
        dtype = np.dtype(dtype)
        key = tuple(id(getattr(self, k)) for k in _COMPILED_FROM)
        cache = _COMPILED_CACHE.get(id(self))
        if cache is None:
            cache = _COMPILED_CACHE[id(self)] = {}
            weakref.finalize(self, _COMPILED_CACHE.pop, id(self), None)
        if cache.get(dtype.str, (None,))[0] != key:
            cache[dtype.str] = (key, CompiledArrays.build(self, dtype))
        return cache[dtype.str][1]

    def clear_compiled(self):
        _COMPILED_CACHE.get(id(self), {}).clear()

    def forward(self, theta=None, beta=None, root_rotation=None, translation=None,
                pose_aa=None, handle_collision=False, dtype=np.float32, chunk=FORWARD_CHUNK,
                side="right", mano=False, **unknown):
        """Posed, shaped hand (linear blend skinning with pose correctives).

        theta: (30,) | (B, 30) normalized pose PCA; beta: (20,) | (B, 20) normalized shape
        PCA; root_rotation: (3,) | (B, 3) axis-angle of bone 0; translation: (3,) | (B, 3) mm,
        added to every output point (``ForwardOutput.with_root_at`` puts joint 0 at a point
        instead); pose_aa: (20, 3) | (B, 20, 3) per-bone axis-angles that bypass the pose PCA
        (row 0 is the root, replaced by root_rotation when that is given). Missing inputs are
        zeros; batch sizes of 1 broadcast. handle_collision: push skin surface vertices that
        end up inside a muscle to 2 mm outside it, blended over their neighbours (see
        ``nimble_addon/collision.py``; needs ``muscle_tets``). side: "right" or "left", the
        mirror image with the same anatomical pose (``nimble_addon/handedness.py``). mano: also
        return the skin in MANO's topology (``nimble_addon/mano.py``).

        dtype: float32 (default; within 1e-4 mm of float64 on the packaged model) or float64.
        chunk: hands computed at a time; the working memory is about 27 MB per chunk of 16
        hands plus the (B, V, 3) output. Returns a ForwardOutput of that dtype.
        """
        if unknown:
            raise ValueError(
                f"unknown argument(s) {sorted(unknown)}; expected theta, beta, root_rotation, "
                "translation, pose_aa, handle_collision, dtype, chunk, side, mano"
            )
        if handedness.check_side(side) == "left":
            return handedness.forward_side(self, "left", mano=mano, theta=theta, beta=beta,
                                           root_rotation=root_rotation, translation=translation,
                                           pose_aa=pose_aa, handle_collision=handle_collision,
                                           dtype=dtype, chunk=chunk)
        try:
            dtype = np.dtype(dtype)
        except TypeError:
            raise ValueError(f"dtype: expected float32 or float64, got {dtype!r}") from None
        if dtype not in (np.dtype(np.float32), np.dtype(np.float64)):
            raise ValueError(f"dtype: expected float32 or float64, got {dtype}")
        if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
            raise ValueError(f"chunk: expected a positive integer, got {chunk!r}")
        theta = _params("theta", theta, N_POSE_PCA)
        beta = _params("beta", beta, N_SHAPE_PCA)
        root = _params("root_rotation", root_rotation, 3)
        trans = _params("translation", translation, 3)
        aa = _params("pose_aa", pose_aa, (N_BONES, 3))
        if aa is not None and theta is not None:
            raise ValueError("theta and pose_aa: give one or the other, not both")
        b = _broadcast_batch(
            {"theta": theta, "beta": beta, "root_rotation": root, "translation": trans,
             "pose_aa": aa}
        )
        if aa is None:
            aa = self.theta_to_pose_aa(
                np.zeros((1, N_POSE_PCA)) if theta is None else theta, root
            )
        else:
            aa = aa.copy()
            if root is not None:
                aa = np.broadcast_to(aa, (max(aa.shape[0], root.shape[0]),) + aa.shape[1:]).copy()
                aa[:, 0] = root
        aa = np.broadcast_to(aa, (b, N_BONES, 3))
        beta = np.zeros((1, N_SHAPE_PCA)) if beta is None else beta
        beta_real = np.broadcast_to(self.beta_real(beta), (b, N_SHAPE_PCA))
        arrays = self.compiled(dtype)
        verts = np.empty((b, self.n_vertices, 3), dtype=dtype)
        joints = np.empty((b, N_JOINTS, 3), dtype=dtype)
        rest_joints = np.empty((b, N_JOINTS, 3), dtype=dtype)
        for start in range(0, b, int(chunk)):
            stop = min(start + int(chunk), b)
            arrays.pose(aa[start:stop], beta_real[start:stop], verts[start:stop],
                        joints[start:stop], rest_joints[start:stop])
        sl = self.tissue_slices
        if handle_collision:
            from .collision import handle_collision_batch

            verts[:, sl["skin"]] = handle_collision_batch(verts[:, sl["skin"]],
                                                          verts[:, sl["muscle"]], self)
        if trans is not None:
            t = trans.astype(dtype)[:, None]
            verts += t
            joints += t
        out = ForwardOutput(
            vertices=verts,
            bone_v=verts[:, sl["bone"]],
            muscle_v=verts[:, sl["muscle"]],
            skin_v=verts[:, sl["skin"]],
            joints=joints,
            rest_joints=rest_joints,
            pose_aa=np.array(aa),
        )
        if mano:
            out.mano_v = mano_topology.skin_to_mano(self, out.skin_v)
        return out

    def keypoints(self, skin_v):
        """The 21 dataset keypoints ("dataset21") of posed skins (B, NS, 3) -> (B, 21, 3);
        see ``nimble_addon/keypoints.py``."""
        from .keypoints import dataset21

        return dataset21(self, skin_v)

    # ------------------------------------------------------------------ appearance
    def textures(self, alpha=None, normalize_normals=False):
        """PCA texture maps for normalized appearance coefficients alpha: (10,) | (B, 10).

        Returns {"diffuse", "normal", "spec"}: (B, H, W, 3) float32 in [0, 1], the plain PCA
        of the formulation. ``normalize_normals``: renormalize the normal map's normals to
        unit length (``normalize_normal_map``; useful far from the mean, |α| > 2).
        """
        if self.textures_space is None:
            reason = (self.info or {}).get("textures", "")
            raise TexturesUnavailableError(
                "this model has no appearance space: it was loaded without NIMBLE_TEX_DICT.pkl "
                "(geometry only). Put a readable texture file next to NIMBLE_DICT_9137.pkl to "
                "use model.textures()." + (f" Textures: {reason}" if reason else "")
            )
        alpha = _params("alpha", alpha, N_APPEARANCE_PCA)
        if alpha is None:
            alpha = np.zeros((1, N_APPEARANCE_PCA))
        maps = {name: self.textures_space[name].evaluate(alpha) for name in TEXTURE_MAPS}
        if normalize_normals:
            maps["normal"] = normalize_normal_map(maps["normal"])
        return maps
