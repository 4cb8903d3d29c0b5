"""Plausible hand poses, numpy only: the anatomical joint model (degrees of freedom and their
ranges), a bone-capsule interpenetration test, and ``PoseChecker``, which tells whether a
model's pose (θ or per-bone axis-angles) keeps every DOF in range and no two bones'
soft-tissue capsules inside each other (a few milliseconds per pose).

Joint model. Each of the 19 non-root bones rotates about axes built from the rest joints, in
the model frame (the parent's rest frame, since the kinematic chain composes
``G_j = G_parent · [R_bone | J_j - J_parent]``): flexion about the bone's radial axis (positive
moves the bone towards the palm), abduction about its dorsal axis (positive moves it
radially, towards the thumb), axial twist about the bone itself. A bone's axis-angle is the
linear combination ``aa = Σ_dof radians(q_dof - rest_dof) · axis_dof``, so any axis-angle
decomposes back into joint angles by projection (``JointModel.from_aa57``). Angles ``q`` are
anatomical, in degrees: 0 = straight along the parent bone (phalanges), measured from the
template's own rest offsets; CMC angles are 0 at the template's rest, except the thumb's,
which are absolute (palmar / radial abduction of metacarpal I against the palm and
metacarpal II). The model-building tools (``nimble_addon/build/pose_space.py``) build the pose
corpus on this joint model.

DOFs: thumb CMC 2 (+ a coupled pronation), MCP 2, IP 1; finger CMC 2 (small; + a tiny twist),
MCP 2 (+ a small passive twist), PIP 1, DIP 1.
"""

import numpy as np

from .constants import BONE_HEAD_JOINT, BONE_TAIL_JOINT, N_BONES
from .forward import kinematic_chain
from .pose_files import read_pose_file
from .rotations import aa_to_matrix

FINGERS = ("index", "middle", "ring", "little")


def hand_frame(joints):
    """Hand axes from the 25 rest joints: (d distal, r radial (thumb side), n dorsal), each (3,).

    d: wrist -> middle MCP; r: little MCP -> index MCP, made orthogonal to d; n = d x r.
    """
    d = _unit(joints[11] - joints[0])
    r = joints[6] - joints[21]
    r = _unit(r - (r @ d) * d)
    n = np.cross(d, r)
    return d, r, n


# --------------------------------------------------------------------------- the DOF table
# name, bone, axis ('flex', 'abd', 'twist'), lower, upper (degrees, anatomical).
# Sources: functional/normal active ranges (AAOS; Hume et al. 1990 J. Hand Surg. 15A:240-243;
# Kapandji, The Physiology of the Joints, vol. 1), rounded. CMC ranges of fingers from the
# mobility of metacarpals IV-V (cupping of the palm; El-Shennawy et al. 2001).
_FINGER_RANGES = {
    # cmc_flex, cmc_abd, mcp_flex, mcp_abd (radial +)
    "index": ((-3, 5), (-3, 3), (-25, 90), (-15, 25)),
    "middle": ((-3, 5), (-3, 3), (-25, 95), (-20, 20)),
    "ring": ((-5, 12), (-5, 5), (-25, 95), (-20, 15)),
    "little": ((-5, 25), (-8, 8), (-25, 95), (-25, 15)),
}


def _dof_table():
    rows = [
        ("thumb_cmc_palmar_abd", 1, "pabd", -10, 60),
        ("thumb_cmc_radial_abd", 1, "rabd", 5, 60),
        ("thumb_cmc_pronation", 1, "twist", -10, 45),
        ("thumb_mcp_flex", 2, "flex", -15, 65),
        ("thumb_mcp_abd", 2, "abd", -15, 15),
        ("thumb_ip_flex", 3, "flex", -20, 85),
    ]
    for k, f in enumerate(FINGERS):
        met = 4 + 4 * k
        cf, ca, mf, ma = _FINGER_RANGES[f]
        rows += [
            (f"{f}_cmc_flex", met, "flex", *cf),
            (f"{f}_cmc_abd", met, "abd", *ca),
            (f"{f}_cmc_twist", met, "twist", -3, 3),
            (f"{f}_mcp_flex", met + 1, "flex", *mf),
            (f"{f}_mcp_abd", met + 1, "abd", *ma),
            (f"{f}_mcp_twist", met + 1, "twist", -10, 10),
            (f"{f}_pip_flex", met + 2, "flex", -5, 110),
            (f"{f}_dip_flex", met + 3, "flex", -10, 85),
        ]
    return rows


DOFS = _dof_table()
DOF_NAMES = tuple(r[0] for r in DOFS)
DOF_INDEX = {name: i for i, name in enumerate(DOF_NAMES)}
N_DOF = len(DOFS)
DOF_LOWER = np.array([r[3] for r in DOFS], dtype=np.float64)
DOF_UPPER = np.array([r[4] for r in DOFS], dtype=np.float64)


def _unit(v):
    return v / np.linalg.norm(v)


def _perp(v, a):
    return _unit(v - (v @ a) * a)


def _signed_angle(a_from, a_to, axis):
    """Degrees rotating a_from to a_to about axis (both projected to the plane normal to it)."""
    u, w = _perp(a_from, axis), _perp(a_to, axis)
    return np.degrees(np.arctan2(np.cross(u, w) @ axis, u @ w))


class JointModel:
    """The anatomical joint axes and rest offsets of a hand, from its 25 rest joints (mm).

    Attributes: joints (25, 3); axes (N_DOF, 3) unit rotation axis of each DOF (model frame);
    dof_bone (N_DOF,); rest (N_DOF,) anatomical angle of the template's rest pose (degrees);
    lower, upper (N_DOF,) ranges (widened to include the rest where the template sits outside);
    W (57, N_DOF) radians-per-degree map from (q - rest) to the 19 bones' axis-angles;
    bone_axis, bone_radial, bone_dorsal, bone_pulp (20, 3) rest directions per bone.
    """

    def __init__(self, joints):
        joints = np.asarray(joints, dtype=np.float64)
        self.joints = joints
        d, r, n = hand_frame(joints)
        self.hand = (d, r, n)
        a = np.array([_unit(joints[BONE_TAIL_JOINT[b]] - joints[BONE_HEAD_JOINT[b]])
                      for b in range(N_BONES)])
        radial = np.array([_perp(r, a[b]) for b in range(N_BONES)])
        dorsal = np.cross(a, radial)
        pulp = -dorsal.copy()
        # Thumb: it flexes towards the base of the little finger, palmar of the palm.
        target = joints[21] - 15.0 * n
        for b in (2, 3):
            pulp[b] = _perp(target - joints[BONE_HEAD_JOINT[b]], a[b])
            dorsal[b] = -pulp[b]
            radial[b] = np.cross(dorsal[b], a[b])
        self.bone_axis, self.bone_radial, self.bone_dorsal, self.bone_pulp = a, radial, dorsal, pulp

        axes = np.zeros((N_DOF, 3))
        rest = np.zeros(N_DOF)
        # Thumb CMC.
        a1 = a[1]
        p1 = _perp(-n, a1)                       # palmar, normal to metacarpal I
        rho = _perp(r - (r @ p1) * p1, a1)       # radial, normal to both
        axes[DOF_INDEX["thumb_cmc_palmar_abd"]] = np.cross(a1, p1)
        axes[DOF_INDEX["thumb_cmc_radial_abd"]] = np.cross(a1, rho)
        # Pronation: the sign that turns the thumb's pulp towards the palm (-n).
        tw = a1 if np.cross(a1, pulp[2]) @ (-n) > 0 else -a1
        axes[DOF_INDEX["thumb_cmc_pronation"]] = tw
        rest[DOF_INDEX["thumb_cmc_palmar_abd"]] = np.degrees(np.arcsin(np.clip(a1 @ -n, -1, 1)))
        a1p, a2p = _perp(a1, n), _perp(a[4], n)
        ang = np.degrees(np.arccos(np.clip(a1p @ a2p, -1, 1)))
        rest[DOF_INDEX["thumb_cmc_radial_abd"]] = ang if (a1p - a2p) @ r >= 0 else -ang
        # Thumb MCP / IP.
        axes[DOF_INDEX["thumb_mcp_flex"]] = np.cross(a[2], pulp[2])
        axes[DOF_INDEX["thumb_mcp_abd"]] = pulp[2]
        axes[DOF_INDEX["thumb_ip_flex"]] = np.cross(a[3], pulp[3])
        rest[DOF_INDEX["thumb_mcp_flex"]] = _signed_angle(a[1], a[2],
                                                          axes[DOF_INDEX["thumb_mcp_flex"]])
        rest[DOF_INDEX["thumb_mcp_abd"]] = _signed_angle(a[1], a[2],
                                                         axes[DOF_INDEX["thumb_mcp_abd"]])
        rest[DOF_INDEX["thumb_ip_flex"]] = _signed_angle(a[2], a[3],
                                                         axes[DOF_INDEX["thumb_ip_flex"]])
        # Fingers: flexion about the radial axis (moves towards the palm), abduction about the
        # dorsal axis (moves radially), twist about the bone.
        for k, f in enumerate(FINGERS):
            met = 4 + 4 * k
            for name, b, kind in ((f"{f}_cmc_flex", met, "flex"), (f"{f}_cmc_abd", met, "abd"),
                                  (f"{f}_cmc_twist", met, "twist"),
                                  (f"{f}_mcp_flex", met + 1, "flex"),
                                  (f"{f}_mcp_abd", met + 1, "abd"),
                                  (f"{f}_mcp_twist", met + 1, "twist"),
                                  (f"{f}_pip_flex", met + 2, "flex"),
                                  (f"{f}_dip_flex", met + 3, "flex")):
                axis = {"flex": radial[b], "abd": dorsal[b], "twist": a[b]}[kind]
                axes[DOF_INDEX[name]] = axis
                if kind == "flex" and b != met:  # phalanx flexion: offset against the parent
                    rest[DOF_INDEX[name]] = _signed_angle(a[b - 1], a[b], axis)
        self.axes = axes
        self.rest = rest
        self.dof_bone = np.array([row[1] for row in DOFS])
        self.lower = np.minimum(DOF_LOWER, rest - 1.0)
        self.upper = np.maximum(DOF_UPPER, rest + 1.0)
        W = np.zeros((57, N_DOF))
        for i, b in enumerate(self.dof_bone):
            W[3 * (b - 1): 3 * b, i] = np.radians(1.0) * axes[i]
        self.W = W
        self._W_pinv = np.linalg.pinv(W)

    # ------------------------------------------------------------------ conversions
    def to_aa57(self, q):
        """q (..., N_DOF) anatomical degrees -> (..., 57) axis-angles of bones 1..19."""
        return (np.asarray(q) - self.rest) @ self.W.T

    def to_pose_aa(self, q):
        """q (..., N_DOF) -> pose_aa (..., 20, 3) with a zero root."""
        aa = self.to_aa57(q)
        out = np.zeros(aa.shape[:-1] + (20, 3))
        out[..., 1:, :] = aa.reshape(aa.shape[:-1] + (19, 3))
        return out

    def from_aa57(self, aa57):
        """(..., 57) -> (q (..., N_DOF) degrees, off-DOF residual (...) radians)."""
        aa57 = np.asarray(aa57)
        rel = aa57 @ self._W_pinv.T
        resid = np.linalg.norm(aa57 - rel @ self.W.T, axis=-1)
        return self.rest + rel, resid

    def clip(self, q):
        return np.clip(q, self.lower, self.upper)

    def within(self, q, tol=0.0):
        """(..., N_DOF) bool: inside the ranges (tol degrees of slack)."""
        return (q >= self.lower - tol) & (q <= self.upper + tol)

    # ------------------------------------------------------------------ kinematics
    def posed(self, q):
        """q (B, N_DOF) -> world transforms (B, 25, 4, 4) of the joints at the rest joints."""
        pose_aa = self.to_pose_aa(np.atleast_2d(q))
        rot = aa_to_matrix(pose_aa)
        b = rot.shape[0]
        world, _ = kinematic_chain(rot, np.broadcast_to(self.joints, (b, 25, 3)).copy())
        return world


# --------------------------------------------------------------------------- capsules
#: Bones tested for interpenetration: the digits' phalanges, and the palm (metacarpals).
PHALANGES = (2, 3) + tuple(b for k in range(4) for b in (5 + 4 * k, 6 + 4 * k, 7 + 4 * k))
DIGIT_OF_BONE = {1: 0, 2: 0, 3: 0, **{b: 1 + (b - 4) // 4 for b in range(4, 20)}}


def capsule_pairs():
    """(P, 2) bone pairs whose capsules must not interpenetrate: phalanges of different digits,
    and distal/middle phalanges (and the thumb's) against the finger metacarpals (the palm)."""
    pairs = []
    for i, a in enumerate(PHALANGES):
        for b in PHALANGES[i + 1:]:
            if DIGIT_OF_BONE[a] != DIGIT_OF_BONE[b]:
                pairs.append((a, b))
    tips = (3,) + tuple(b for k in range(4) for b in (6 + 4 * k, 7 + 4 * k))
    for a in tips:
        for m in (4, 8, 12, 16):
            pairs.append((a, m))
    return np.array(pairs)


def segment_distance(p1, q1, p2, q2):
    """Closest distance between segments [p1, q1] and [p2, q2]; arrays (..., 3) -> (...)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.sum(d1 * d1, -1)
    e = np.sum(d2 * d2, -1)
    f = np.sum(d2 * r, -1)
    c = np.sum(d1 * r, -1)
    b = np.sum(d1 * d2, -1)
    denom = np.maximum(a * e - b * b, 1e-12)
    s = np.clip((b * f - c * e) / denom, 0, 1)
    t = (b * s + f) / np.maximum(e, 1e-12)
    t_c = np.clip(t, 0, 1)
    s = np.where(t != t_c, np.clip((b * t_c - c) / np.maximum(a, 1e-12), 0, 1), s)
    t = t_c
    diff = (p1 + d1 * s[..., None]) - (p2 + d2 * t[..., None])
    return np.linalg.norm(diff, axis=-1)


def interpenetration(jm, radii, q, shrink=0.6, batch=256):
    """Which poses have two non-adjacent bone capsules interpenetrating.

    radii (20,) mm (soft-tissue radius about each bone axis); a pair collides when its axis
    distance is below shrink × (r_a + r_b) (shrink < 1 allows the soft tissue to compress, so
    touching fingers are not collisions). q (N, N_DOF). Returns (N,) bool and (P,) per-pair
    collision counts.
    """
    pairs = capsule_pairs()
    radii = np.asarray(radii)
    limit = shrink * (radii[pairs[:, 0]] + radii[pairs[:, 1]])
    heads, tails = np.asarray(BONE_HEAD_JOINT), np.asarray(BONE_TAIL_JOINT)
    hit = np.zeros(len(q), dtype=bool)
    per_pair = np.zeros(len(pairs), dtype=np.int64)
    for s in range(0, len(q), batch):
        world = jm.posed(q[s: s + batch])
        jp = world[:, :, :3, 3]
        p1, q1 = jp[:, heads[pairs[:, 0]]], jp[:, tails[pairs[:, 0]]]
        p2, q2 = jp[:, heads[pairs[:, 1]]], jp[:, tails[pairs[:, 1]]]
        dist = segment_distance(p1, q1, p2, q2)
        coll = dist < limit
        hit[s: s + batch] = coll.any(axis=1)
        per_pair += coll.sum(axis=0)
    return hit, per_pair


def soft_radii(joints, skin_v, skin_w, surface=None):
    """Median distance of each bone's skin (by its main skinning joint) from the bone axis
    segment: (20,) mm. Bones with no skin of their own get their neighbours' median."""
    skin_v = np.asarray(skin_v)
    if surface is not None:
        skin_v, skin_w = skin_v[surface], skin_w[surface]
    main = np.argmax(skin_w, axis=1)
    radii = np.full(20, np.nan)
    for b in range(20):
        h, t = BONE_HEAD_JOINT[b], BONE_TAIL_JOINT[b]
        sel = main == h
        if sel.sum() < 3:
            continue
        p, q = joints[h], joints[t]
        d = q - p
        s = np.clip((skin_v[sel] - p) @ d / (d @ d), 0, 1)
        radii[b] = np.median(np.linalg.norm(skin_v[sel] - (p + s[:, None] * d), axis=1))
    fill = np.nanmedian(radii) if np.isfinite(radii).any() else 8.0
    return np.where(np.isfinite(radii), radii, fill)

# --------------------------------------------------------------------------- run-time check
#: Capsules may overlap by this fraction of their radii sum (soft tissue compresses, so
#: touching fingers are no collision); the same value the pose corpus is built with.
CAPSULE_SHRINK = 0.6
#: Slack on the DOF ranges (degrees): the presets are clipped to the ranges and stored in
#: float32, so they sit on a bound within round-off.
RANGE_TOLERANCE_DEG = 0.5


class PoseChecker:
    """Plausibility of a model's poses: every DOF within its range, no interpenetrating bone
    capsules. Built once per model (about 50 ms); ``check`` takes a few milliseconds.

    The joint model and the capsule radii come from the model's mean shape (the radii are the
    skin's median distance from each bone axis, ``soft_radii``); a shaped hand's capsules are
    tested on its own rest joints with the radii scaled by its hand length.
    """

    def __init__(self, model, tol_deg=RANGE_TOLERANCE_DEG, shrink=CAPSULE_SHRINK):
        self.model = model
        self.tol_deg = float(tol_deg)
        self.shrink = float(shrink)
        joints = np.asarray(model.rest_joints()[0], dtype=np.float64)
        self.joint_model = JointModel(joints)
        skin = model.tissue_slices["skin"]
        vert = np.asarray(model.vert, dtype=np.float64)[skin]
        weights = np.asarray(model.all_sw, dtype=np.float64)[skin]
        mask = model.skin_v_surface_mask
        surface = None if mask is None else np.asarray(mask, dtype=bool)
        self.radii = soft_radii(joints, vert, weights, surface)
        self._pairs = capsule_pairs()
        self._limit = self.shrink * (self.radii[self._pairs[:, 0]] + self.radii[self._pairs[:, 1]])
        self._length = _hand_length(joints)

    def pose_aa(self, theta=None, pose_aa=None):
        """(20, 3) per-bone axis-angles of θ (30,) or of a given pose_aa (20, 3)."""
        if pose_aa is not None:
            return np.asarray(pose_aa, dtype=np.float64).reshape(20, 3)
        return np.asarray(self.model.theta_to_pose_aa(np.asarray(theta, np.float64)[None])[0])

    def dof_angles(self, theta=None, pose_aa=None):
        """Anatomical joint angles (N_DOF,) degrees of a pose (θ or pose_aa)."""
        aa = self.pose_aa(theta, pose_aa)
        q, _ = self.joint_model.from_aa57(aa[1:].reshape(57))
        return q

    def check(self, theta=None, pose_aa=None, beta=None):
        """-> dict: ``ok`` (bool), ``dofs_out_of_range`` (names), ``colliding_pairs`` ((a, b)
        bone index pairs) for one pose (θ (30,) or pose_aa (20, 3); root ignored) of the hand
        with shape β (mean shape if None)."""
        aa = self.pose_aa(theta, pose_aa).copy()
        aa[0] = 0.0
        q, _ = self.joint_model.from_aa57(aa[1:].reshape(57))
        inside = self.joint_model.within(q, tol=self.tol_deg)
        if beta is None:
            joints = self.joint_model.joints
            scale = 1.0
        else:
            joints = np.asarray(self.model.rest_joints(np.asarray(beta, np.float64)[None])[0])
            scale = _hand_length(joints) / self._length
        world, _ = kinematic_chain(aa_to_matrix(aa[None]), joints[None].copy())
        jp = world[0, :, :3, 3]
        heads, tails = np.asarray(BONE_HEAD_JOINT), np.asarray(BONE_TAIL_JOINT)
        p = self._pairs
        dist = segment_distance(jp[heads[p[:, 0]]], jp[tails[p[:, 0]]],
                                jp[heads[p[:, 1]]], jp[tails[p[:, 1]]])
        hit = dist < self._limit * scale
        return {
            "ok": bool(inside.all() and not hit.any()),
            "dofs_out_of_range": [DOF_NAMES[i] for i in np.flatnonzero(~inside)],
            "colliding_pairs": [tuple(int(x) for x in pr) for pr in p[hit]],
        }

    def plausible(self, theta=None, pose_aa=None, beta=None):
        return self.check(theta, pose_aa, beta)["ok"]


def _hand_length(joints):
    """Wrist (joint 0) to the middle fingertip along the chain (mm)."""
    chain = [0, 10, 11, 12, 13, 14]
    return float(sum(np.linalg.norm(joints[b] - joints[a]) for a, b in zip(chain, chain[1:])))


# --------------------------------------------------------------------------- pose sources
POSE_SOURCES = ("prior", "presets", "file")
#: Joint noise (degrees, sd) of the ``presets`` source per unit of ``pose_noise``.
DOF_NOISE_SD = {"flex": 4.0, "abd": 3.0, "twist": 2.0, "pabd": 4.0, "rabd": 4.0}
#: Redraws before a pose source gives up (at the prior's ~45 % rejection rate, never reached).
MAX_POSE_DRAWS = 1000


def load_pose_file(path):
    """Poses of a pose file (``pose_files.read_pose_file``: ``.json`` or ``.npz``) as the batch
    uses them -> ("theta", (N, 30)) or ("pose_aa", (N, 20, 3)). Raises ValueError naming the
    problem."""
    poses = read_pose_file(path)
    return ("theta", poses.theta) if poses.pose_aa is None else ("pose_aa", poses.pose_aa)


class PoseSource:
    """The batch's pose source. ``prior``: θ from the job's prior, redrawn until
    ``PoseChecker`` accepts it; ``presets``: one of the model's pose presets with joint noise
    (``noise`` × DOF_NOISE_SD degrees, clipped to the ranges), redrawn until accepted;
    ``file``: pose ``index mod N`` of a pose file (not checked: the user's poses are kept).
    ``check=False`` turns the rejection off (prior and presets). A model whose own mean pose
    (θ = 0) fails the check (a skeleton the joint model does not fit, such as a toy model) is
    not checked either: ``unchecked_reason`` says why."""

    def __init__(self, model, source="prior", noise=1.0, file=None, check=True):
        if source not in POSE_SOURCES:
            raise ValueError(f"pose_source: expected one of {list(POSE_SOURCES)}, got {source!r}")
        self.source, self.noise, self.check = source, float(noise), bool(check)
        self.checker = PoseChecker(model) if (check or source == "presets") else None
        self.presets = dict(getattr(model, "pose_presets", {}) or {})
        if source == "presets" and not self.presets:
            raise ValueError("pose_source 'presets': the model has no pose presets")
        self.file_kind, self.file_poses = (load_pose_file(file) if source == "file"
                                           else (None, None))
        self.draws = 0
        self.accepted = 0
        self.unchecked_reason = None
        if self.check:
            mean = self.checker.check(theta=np.zeros(30))
            if not mean["ok"]:
                self.check = False
                self.unchecked_reason = (
                    f"the model's mean pose fails the plausibility check (DOFs out of range: "
                    f"{mean['dofs_out_of_range']}, colliding bone pairs: "
                    f"{len(mean['colliding_pairs'])}); poses are not checked")

    @property
    def rejection_rate(self):
        return 1.0 - self.accepted / self.draws if self.draws else 0.0

    def draw(self, index, first_theta, redraw_theta, rng, beta=None):
        """One pose -> {"theta": (30,) or None, "pose_aa": (20, 3) or None, "pose": info}.

        first_theta: the sample's θ from its main stream (used when accepted);
        redraw_theta(): a further θ from the prior; rng: the sample's extra stream."""
        if self.source == "file":
            pose = self.file_poses[int(index) % len(self.file_poses)]
            info = {"source": "file", "row": int(index) % len(self.file_poses), "draws": 1}
            if self.file_kind == "theta":
                return {"theta": pose.copy(), "pose_aa": None, "pose": info}
            return {"theta": None, "pose_aa": pose.copy(), "pose": info}
        names = sorted(self.presets)
        sd = np.array([DOF_NOISE_SD[r[2]] for r in DOFS]) * self.noise
        for k in range(1, MAX_POSE_DRAWS + 1):
            if self.source == "prior":
                theta = first_theta if k == 1 else redraw_theta()
                cand = {"theta": np.asarray(theta, dtype=np.float64), "pose_aa": None}
                info = {"source": "prior"}
            else:
                name = names[int(rng.integers(len(names)))]
                jm = self.checker.joint_model
                q = self.checker.dof_angles(pose_aa=self.presets[name])
                q = jm.clip(q + sd * rng.standard_normal(q.shape))
                cand = {"theta": None, "pose_aa": jm.to_pose_aa(q)}
                info = {"source": "presets", "preset": name, "noise": self.noise}
            self.draws += 1
            if not self.check or self.checker.plausible(cand["theta"], cand["pose_aa"], beta):
                self.accepted += 1
                info.update(draws=k, checked=self.check)
                return dict(cand, pose=info)
        raise RuntimeError(f"no plausible pose in {MAX_POSE_DRAWS} draws (pose_source "
                           f"{self.source!r})")
