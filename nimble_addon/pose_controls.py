"""Semantic pose controls: per-finger curl and spread, thumb opposition / flexion / abduction,
wrist flexion / deviation, as bone axis-angle offsets (numpy only).

The controls are rotations about anatomical axes computed from a hand's rest joints (model
frame, mm): the palm frame (distal ``v``, radial ``u``, palmar ``n``) and each bone's rest
direction ``a``. Flexion of a finger bone turns it about ``a × n`` (its tip moves palmar),
spread about ``±n`` (the tip moves radially or ulnarly), so every control is linear in
axis-angle, like the pose space itself::

    pose_aa[b] = base_pose_aa[b] + Σ_c value_c · radians(degrees_c,b) · axis_c,b

except the wrist row, which composes the wrist rotation after the root rotation. A value of 1
is the control's full range (a fist-like curl, a wide spread, ...); 0 adds nothing.
"""

import numpy as np

from .constants import BONE_HEAD_JOINT, BONE_NAMES, BONE_TAIL_JOINT, JOINT_NAMES, N_BONES
from .rotations import aa_to_matrix, matrix_to_aa

FINGERS = ("index", "middle", "ring", "little")
_FINGER_DIGIT = {"index": "2", "middle": "3", "ring": "4", "little": "5"}

#: Curl: degrees at MCP (proximal phalanx), PIP (middle) and DIP (distal) for a value of 1.
#: The DIP follows the PIP at the anatomical 2/3 ratio (Landsmeer's tendon coupling).
CURL_MCP_DEG = 85.0
CURL_PIP_DEG = 100.0
CURL_DIP_DEG = CURL_PIP_DEG * 2.0 / 3.0
#: Spread: degrees of MCP abduction per finger for a value of 1 (+ radial, - ulnar).
SPREAD_DEG = {"index": 15.0, "middle": 3.0, "ring": -10.0, "little": -20.0}

#: Control name -> (label, soft range, description).
CONTROLS = (
    ("index_curl", "Index Curl", "Index finger MCP, PIP and DIP flexion together (DIP = 2/3 PIP)"),
    ("middle_curl", "Middle Curl", "Middle finger MCP, PIP and DIP flexion together"),
    ("ring_curl", "Ring Curl", "Ring finger MCP, PIP and DIP flexion together"),
    ("little_curl", "Little Curl", "Little finger MCP, PIP and DIP flexion together"),
    ("index_spread", "Index Spread", "Index finger MCP abduction (towards the thumb)"),
    ("middle_spread", "Middle Spread", "Middle finger MCP abduction"),
    ("ring_spread", "Ring Spread", "Ring finger MCP abduction (away from the middle finger)"),
    ("little_spread", "Little Spread", "Little finger MCP abduction (away from the ring finger)"),
    ("thumb_opposition", "Thumb Opposition",
     "Thumb CMC palmar abduction with MCP flexion, towards the little finger"),
    ("thumb_flexion", "Thumb Flexion", "Thumb MCP and IP flexion"),
    ("thumb_abduction", "Thumb Abduction", "Thumb CMC radial abduction (in the palm plane)"),
    ("wrist_flexion", "Wrist Flexion", "Wrist flexion (+, palmar) and extension (-)"),
    ("wrist_deviation", "Wrist Deviation", "Wrist radial (+) and ulnar (-) deviation"),
)
CONTROL_NAMES = tuple(c[0] for c in CONTROLS)
N_CONTROLS = len(CONTROLS)
#: Values are clamped to this range (1 = the control's full anatomical range).
VALUE_MIN, VALUE_MAX = -1.0, 1.0

_THUMB_OPPOSITION_DEG = {"met1": 45.0, "pro1": 20.0}
_THUMB_FLEXION_DEG = {"pro1": 55.0, "dis1": 75.0}
_THUMB_ABDUCTION_DEG = 35.0
_WRIST_FLEXION_DEG = 70.0
_WRIST_DEVIATION_DEG = 25.0


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def palm_frame(joints):
    """(distal v, radial u, palmar n) unit vectors (3,) each from rest joints (25, 3).

    v: carpal -> middle MCP; u: little MCP -> index MCP, made orthogonal to v; n = u × v or
    v × u, whichever points to the side the thumb tip lies on when rotated into the palm (the
    thumb's metacarpal sits palmar of the finger metacarpals' plane in the template)."""
    j = np.asarray(joints, dtype=np.float64)
    idx = {name: i for i, name in enumerate(JOINT_NAMES)}
    v = _unit(j[idx["pro3"]] - j[idx["carpal"]])
    u = j[idx["pro2"]] - j[idx["pro5"]]
    u = _unit(u - (u @ v) * v)
    n = np.cross(u, v)
    # the finger MCPs arch dorsally (the palm is concave): their centroid lies dorsal of the
    # line through the index and little MCPs, so the palmar side is away from it
    mid = (j[idx["pro3"]] + j[idx["pro4"]]) / 2 - (j[idx["pro2"]] + j[idx["pro5"]]) / 2
    if mid @ n > 0:
        n = -n
    return v, u, n


def control_axes(joints):
    """{control: {bone index: (3,) axis × radians}} for rest joints (25, 3), model frame.
    The wrist controls are on bone 0 (the root)."""
    j = np.asarray(joints, dtype=np.float64)
    v, u, n = palm_frame(j)
    bone = {name: i for i, name in enumerate(BONE_NAMES)}

    def direction(b):
        return _unit(j[BONE_TAIL_JOINT[b]] - j[BONE_HEAD_JOINT[b]]) if BONE_TAIL_JOINT[b] != \
            BONE_HEAD_JOINT[b] else v

    def flex_axis(b, palmar=n):
        a = direction(b)
        return _unit(np.cross(a, palmar))

    def side_axis(b, towards):
        # about the palm normal, signed so the bone's tip moves towards ``towards``
        a = direction(b)
        return n if np.cross(n, a) @ towards > 0 else -n

    out = {}
    for f in FINGERS:
        d = _FINGER_DIGIT[f]
        pro, mid, dis = bone[f"pro{d}"], bone[f"int{d}"], bone[f"dis{d}"]
        out[f"{f}_curl"] = {
            pro: flex_axis(pro) * np.radians(CURL_MCP_DEG),
            mid: flex_axis(mid) * np.radians(CURL_PIP_DEG),
            dis: flex_axis(dis) * np.radians(CURL_DIP_DEG),
        }
        deg = SPREAD_DEG[f]
        out[f"{f}_spread"] = {pro: side_axis(pro, u) * np.radians(deg)}
    met1, pro1, dis1 = bone["met1"], bone["pro1"], bone["dis1"]
    # the thumb flexes towards the little finger's base, palmar of the palm
    thumb_palmar = _unit(n - u)
    out["thumb_opposition"] = {
        met1: flex_axis(met1) * np.radians(_THUMB_OPPOSITION_DEG["met1"]),
        pro1: flex_axis(pro1, thumb_palmar) * np.radians(_THUMB_OPPOSITION_DEG["pro1"]),
    }
    out["thumb_flexion"] = {b: flex_axis(b, thumb_palmar) * np.radians(deg)
                            for b, deg in ((pro1, _THUMB_FLEXION_DEG["pro1"]),
                                           (dis1, _THUMB_FLEXION_DEG["dis1"]))}
    out["thumb_abduction"] = {met1: side_axis(met1, u) * np.radians(_THUMB_ABDUCTION_DEG)}
    out["wrist_flexion"] = {0: _unit(np.cross(v, n)) * np.radians(_WRIST_FLEXION_DEG)}
    out["wrist_deviation"] = {0: (n if np.cross(n, v) @ u > 0 else -n)
                              * np.radians(_WRIST_DEVIATION_DEG)}
    return out


def control_matrix(joints):
    """(N_CONTROLS, 20, 3): axis-angle offset per unit value of each control."""
    axes = control_axes(joints)
    m = np.zeros((N_CONTROLS, N_BONES, 3))
    for c, name in enumerate(CONTROL_NAMES):
        for b, vec in axes[name].items():
            m[c, b] = vec
    return m


def check_values(values):
    """(N_CONTROLS,) finite floats, else ValueError naming the problem."""
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    if arr.shape != (N_CONTROLS,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"pose controls: expected {N_CONTROLS} finite numbers "
                         f"({', '.join(CONTROL_NAMES)}), got shape {arr.shape}")
    return np.clip(arr, VALUE_MIN, VALUE_MAX)


def apply_controls(base_pose_aa, values, matrix):
    """base_pose_aa (20, 3) + control values (N_CONTROLS,) -> pose_aa (20, 3).

    matrix: ``control_matrix(rest joints)``. Finger and thumb rows add the offsets; the root
    row composes the wrist rotation after the base root rotation (R_0 = R_root · R_wrist)."""
    values = check_values(values)
    base = np.asarray(base_pose_aa, dtype=np.float64).reshape(N_BONES, 3)
    offsets = np.einsum("c,cbk->bk", values, matrix)
    out = base + offsets
    out[0] = matrix_to_aa(aa_to_matrix(base[0]) @ aa_to_matrix(offsets[0]))
    return out


def bones_of(control):
    """Indices of the bones a control rotates (for tests and UI)."""
    name_to_bones = {
        **{f"{f}_curl": (f"pro{d}", f"int{d}", f"dis{d}") for f, d in _FINGER_DIGIT.items()},
        **{f"{f}_spread": (f"pro{d}",) for f, d in _FINGER_DIGIT.items()},
        "thumb_opposition": ("met1", "pro1"),
        "thumb_flexion": ("pro1", "dis1"),
        "thumb_abduction": ("met1",),
        "wrist_flexion": ("carpal",),
        "wrist_deviation": ("carpal",),
    }
    if control not in name_to_bones:
        raise ValueError(f"unknown pose control {control!r}; known: {', '.join(CONTROL_NAMES)}")
    return tuple(BONE_NAMES.index(b) for b in name_to_bones[control])
