"""Rest joints at anatomical joint centres, refined from the webxr skeleton inside the skin.

Frames: for every bone, ``a`` runs from its head joint to its tail joint (distal), ``d`` points
to the back of the hand/finger (the webxr joint frames' +y, made orthogonal to ``a``) and
``l = a × d`` is the flexion axis (towards the little finger for fingers 2-5).
"""

import numpy as np

from ...constants import BONE_HEAD_JOINT, BONE_TAIL_JOINT, JOINT_PARENTS
from . import geom

FINGER_BASE = {1: 1, 2: 5, 3: 10, 4: 15, 5: 20}  # digit -> first joint (CMC)

#: Metacarpal length ratios to the middle one (anatomical averages: 2nd ≈ 1.05, 4th ≈ 0.88,
#: 5th ≈ 0.82 of the 3rd); the thumb metacarpal ≈ 0.70 of the middle one.
METACARPAL_RATIO = {1: 0.70, 2: 1.04, 3: 1.0, 4: 0.89, 5: 0.82}

#: Dorsal soft tissue (skin + extensor apparatus) over each joint's bone head (mm).
DORSAL_TISSUE = {"cmc": 4.5, "mcp": 3.2, "pip": 2.4, "dip": 2.0, "tmcp": 3.0, "tip": 2.2}

#: Minimal distance between neighbouring finger CMC joints (metacarpal bases), mm.
CMC_SPACING = 12.5

#: Pulp between the distal phalanx tuft and the fingertip skin along the finger (mm).
PULP = 3.6


def bone_frames(joints, dorsal_hint):
    """joints (25, 3), dorsal_hint (25, 3) -> (a, d, l) each (20, 3), unit, orthonormal."""
    h = np.array(BONE_HEAD_JOINT)
    t = np.array(BONE_TAIL_JOINT)
    a = joints[t] - joints[h]
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    d = dorsal_hint[h] - np.einsum("ij,ij->i", dorsal_hint[h], a)[:, None] * a
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    lat = np.cross(a, d)
    return a, d, lat


def _ray(V, F, o, u):
    return float(geom.ray_hits(o[None], u[None], V, F)[0])


def joint_kind(j):
    if j == 0:
        return "wrist"
    digit = 1 if j < 5 else (j - 5) // 5 + 2
    k = (j - 1) % 4 if digit == 1 else (j - 5) % 5
    if digit == 1:
        return ("cmc", "tmcp", "tip_ip", "tip")[k]
    return ("cmc", "mcp", "pip", "dip", "tip")[k]


def refine_joints(V, F, src_joints, src_rot, head_height):
    """Move the webxr joints to anatomical centres inside the skin surface (V, F).

    head_height: callable(j, joints) -> dorsopalmar height (mm) of the bone head at joint j
    (the articular head the joint is the centre of).
    Returns joints (25, 3) and dorsal hints (25, 3).
    """
    J = src_joints.copy()
    dors = src_rot[:, :, 1].copy()
    # metacarpal lengths: move each CMC along its metacarpal axis
    m3 = np.linalg.norm(J[11] - J[10])
    for digit, base in FINGER_BASE.items():
        head = base + 1
        axis = J[head] - J[base]
        L = np.linalg.norm(axis)
        J[base] = J[head] - axis / L * (METACARPAL_RATIO[digit] * m3)
    # the finger metacarpal bases sit side by side (~13 mm apart): spread the webxr CMCs
    # (index 8 mm from the middle one) from the middle outwards
    for j, nb in ((5, 10), (15, 10), (20, 15)):
        u = J[j] - J[nb]
        dist = np.linalg.norm(u)
        if dist < CMC_SPACING:
            J[j] = J[nb] + u / dist * CMC_SPACING
    for _ in range(2):
        a, d, lat = bone_frames(J, dors)
        Jn = J.copy()
        for j in range(25):
            kind = joint_kind(j)
            b = _bone_at(j)
            dj, lj = d[b], lat[b]
            # lateral centring
            c = J[j]
            if kind not in ("wrist", "cmc", "mcp"):  # fingers only: palm joints keep webxr's
                tl1, tl2 = _ray(V, F, J[j], lj), _ray(V, F, J[j], -lj)
                if np.isfinite(tl1 + tl2):
                    c = J[j] + lj * 0.5 * (tl1 - tl2)
            if kind == "tip":
                continue
            td, tp = _ray(V, F, c, dj), _ray(V, F, c, -dj)
            thick = td + tp
            if kind == "wrist":
                depth = 0.45 * thick
            else:
                key = {"tip_ip": "dip"}.get(kind, kind)
                depth = DORSAL_TISSUE[key] + 0.5 * head_height(j, J)
                depth = min(depth, 0.5 * thick)
            Jn[j] = c + dj * (td - depth)
        J = Jn
        # fingertip joints: the distal phalanx tuft, PULP short of the skin along the axis
        for j in (4, 9, 14, 19, 24):
            p = JOINT_PARENTS[j]
            u = J[j] - J[p]
            u /= np.linalg.norm(u)
            t = _ray(V, F, J[p], u)
            J[j] = J[p] + u * (t - PULP)
    return J, dors


def _bone_at(j):
    """The bone whose frame describes joint j: the bone that ends at j (its head), or for the
    wrist and CMCs the bone starting at j."""
    from ...constants import BONE_NAMES, JOINT_NAMES

    if j == 0:
        return 0
    kind = joint_kind(j)
    if kind == "cmc":
        return BONE_NAMES.index(JOINT_NAMES[j])
    return BONE_NAMES.index(JOINT_NAMES[JOINT_PARENTS[j]])
