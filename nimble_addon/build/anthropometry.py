"""Hand anthropometry: the synthetic population the shape space is built from, and the
measurements (hand length, hand breadth, palm thickness, digit lengths) taken on a mesh.

Build time only (numpy). Sources and definitions: ``docs/MODEL.md``, section "Shape space".

Population: for each sex, the anthropometric variables below are drawn from a multivariate
normal with the listed means, standard deviations and within-sex correlations. Absolute sizes
(hand length, breadth, thickness) are in millimetres; digit proportions are dimensionless and
are applied *relative to the template's own proportions* (the template's proportions are taken
as the population mean, the published spreads and sex differences as the variation).
"""

import numpy as np

from ..pose_limits import hand_frame

#: Where the numbers come from (also written into the build report and docs/MODEL.md).
SOURCES = (
    "Gordon C.C. et al. (2014). 2012 Anthropometric Survey of U.S. Army Personnel (ANSUR II): "
    "Methods and Summary Statistics. NATICK/TR-15/007 - hand length, hand breadth by sex.",
    "Greiner T.M. (1991). Hand Anthropometry of U.S. Army Personnel. NATICK/TR-92/011 - hand "
    "thickness at metacarpale III, digit lengths, their correlations with hand length.",
    "Manning J.T. et al. (1998). The ratio of 2nd to 4th digit length: a predictor of sperm "
    "numbers and concentrations of testosterone, luteinizing hormone and oestrogen. Human "
    "Reproduction 13(11):3000-3004; Hoenekopp J. & Watson S. (2010). Meta-analysis of digit "
    "ratio 2D:4D shows greater sex difference in the right hand. Am. J. Hum. Biol. 22:619-630 - "
    "2D:4D by sex.",
    "Buryanov A. & Kotiuk V. (2010). Proportions of hand segments. Int. J. Morphol. "
    "28(3):755-758 - phalanx proportions and their spread.",
)

#: The sampled variables, in order.
VARIABLES = (
    "hand_length_mm",       # wrist crease (stylion line) to the middle fingertip
    "hand_breadth_mm",      # across the metacarpal heads II-V
    "hand_thickness_mm",    # dorsal-palmar at metacarpale III
    "middle_finger_frac",   # middle finger length / hand length
    "digit_ratio_2d4d",     # index / ring finger length (Manning's 2D:4D)
    "index_middle_ratio",   # 2D / 3D
    "little_ring_ratio",    # 5D / 4D
    "thumb_frac",           # thumb length / hand length
    "fleshiness",           # soft-tissue girth factor about the bones (1 = template)
)

#: Per-sex means and SDs. Values rounded from the sources above (see docs/MODEL.md for the
#: caveat on how they were entered). Proportions: mean values matter only relative to the pooled
#: mean (they are applied relative to the template); their SDs and sex differences are what the
#: population inherits.
MEANS = {
    "male": np.array([194.0, 90.0, 29.0, 0.445, 0.965, 0.920, 0.800, 0.310, 1.00]),
    "female": np.array([177.0, 79.0, 25.5, 0.440, 0.980, 0.925, 0.805, 0.305, 1.00]),
}
SDS = {
    "male": np.array([9.2, 4.3, 1.9, 0.013, 0.032, 0.025, 0.030, 0.014, 0.035]),
    "female": np.array([9.0, 3.9, 1.7, 0.013, 0.032, 0.025, 0.030, 0.014, 0.035]),
}

#: Within-sex correlations (same for both sexes), order as VARIABLES. Size variables correlate
#: moderately (Greiner 1991, ANSUR II); the proportions are nearly independent of size;
#: fleshiness goes with thickness and breadth.
CORRELATION = np.array([
    # HL    HB    HT    mf    2d4d  i/m   l/r   th    fl
    [1.00, 0.60, 0.35, 0.10, 0.00, 0.00, 0.00, 0.10, 0.10],   # hand length
    [0.60, 1.00, 0.50, -0.05, 0.00, 0.00, 0.00, 0.05, 0.40],  # hand breadth
    [0.35, 0.50, 1.00, -0.05, 0.00, 0.00, 0.00, 0.00, 0.55],  # hand thickness
    [0.10, -0.05, -0.05, 1.00, 0.05, 0.10, 0.05, 0.20, 0.00],  # middle finger fraction
    [0.00, 0.00, 0.00, 0.05, 1.00, 0.30, -0.20, 0.00, 0.00],  # 2D:4D
    [0.00, 0.00, 0.00, 0.10, 0.30, 1.00, 0.00, 0.05, 0.00],   # 2D:3D
    [0.00, 0.00, 0.00, 0.05, -0.20, 0.00, 1.00, 0.00, 0.00],  # 5D:4D
    [0.10, 0.05, 0.00, 0.20, 0.00, 0.05, 0.00, 1.00, 0.00],   # thumb fraction
    [0.10, 0.40, 0.55, 0.00, 0.00, 0.00, 0.00, 0.00, 1.00],   # fleshiness
])

#: Spread of the individual phalanx proportions (coefficient of variation of each phalanx's
#: share of its digit's length), our choice, of the order reported by Buryanov & Kotiuk (2010).
PHALANX_CV = 0.035
#: Spread of the individual metacarpal lengths relative to the palm (coefficient of variation).
METACARPAL_CV = 0.02
#: Spread of individual finger girth relative to the hand's (coefficient of variation).
FINGER_GIRTH_CV = 0.03


def covariance(sex):
    """(9, 9) covariance of VARIABLES for 'male' or 'female'."""
    s = SDS[sex]
    return CORRELATION * np.outer(s, s)


def pooled_mean():
    """(9,) mean of VARIABLES over a population with equal numbers of both sexes."""
    return 0.5 * (MEANS["male"] + MEANS["female"])


def sample_population(n_subjects, seed):
    """Draw n_subjects hands (half male, half female; first the males).

    Returns dict: 'sex' (n,) str; one (n,) array per name in VARIABLES; 'phalanx_noise' (n, 5, 3)
    multiplicative noise of each digit's phalanx lengths (thumb, index..little; proximal,
    middle/intermediate, distal; the thumb's middle entry scales its metacarpal);
    'metacarpal_noise' (n, 5); 'girth_noise' (n, 5).
    """
    rng = np.random.default_rng(seed)
    n_male = n_subjects // 2 + n_subjects % 2
    sexes = ["male"] * n_male + ["female"] * (n_subjects - n_male)
    rows = []
    for sex in ("male", "female"):
        k = sexes.count(sex)
        if k:
            rows.append(rng.multivariate_normal(MEANS[sex], covariance(sex), size=k))
    x = np.concatenate(rows)
    out = {"sex": np.array(sexes)}
    for i, name in enumerate(VARIABLES):
        out[name] = x[:, i]
    out["phalanx_noise"] = 1.0 + PHALANX_CV * rng.standard_normal((n_subjects, 5, 3))
    out["metacarpal_noise"] = 1.0 + METACARPAL_CV * rng.standard_normal((n_subjects, 5))
    out["girth_noise"] = 1.0 + FINGER_GIRTH_CV * rng.standard_normal((n_subjects, 5))
    return out


# --------------------------------------------------------------------------- measurements
#: Joint indices of the digits: (MCP-level joint, first phalanx bone head, tip joint).
DIGIT_TIPS = (4, 9, 14, 19, 24)
DIGIT_BASE_JOINT = (2, 6, 11, 16, 21)  # thumb MCP, finger MCPs: where digit length starts


def _unit(v):
    return v / np.linalg.norm(v)


def find_landmarks(skin_v, skin_surface, joints, skin_weights):
    """Pick the skin vertices the measurements use, on the template (fixed indices after).

    skin_v (NS, 3); skin_surface (NS,) bool; joints (25, 3); skin_weights (NS, 25).
    Returns dict of skin-vertex indices: 'tips' (5,) the most distal surface vertex of each
    digit; 'breadth' (2,) radial-most at metacarpale II and ulnar-most at metacarpale V;
    'thickness' (2,) dorsal-most and palmar-most at metacarpale III.
    """
    d, r, n = hand_frame(joints)
    surf = np.flatnonzero(skin_surface)
    pts = skin_v[surf]
    tips = []
    for tip, bone_head in zip(DIGIT_TIPS, (3, 8, 13, 18, 23)):
        axis = joints[tip] - joints[bone_head]
        axis /= np.linalg.norm(axis)
        near = skin_weights[surf][:, [bone_head, tip]].sum(axis=1) > 0.5
        cand = surf[near] if near.any() else surf
        tips.append(cand[np.argmax((skin_v[cand] - joints[tip]) @ axis)])
    # Hand length's end (dactylion): farthest along the wrist -> middle fingertip joint line.
    u = _unit(joints[14] - joints[0])
    tips[2] = surf[np.argmax((pts - joints[0]) @ u)]
    # Metacarpal heads: a slab across the palm at the level of the MCP joints 6 and 21 (the
    # slabs widen until they hold vertices, for coarse meshes).
    def pick(select, score, width=6.0):
        for _ in range(8):
            cand = select(width)
            if cand.any():
                return surf[cand][np.argmax(score[cand])]
            width *= 2.0
        return surf[np.argmax(score)]

    # Breadth: the skin points nearest the metacarpal-head line (within a slab about the plane
    # through joints 6 and 21 normal to the hand axis), off the thumb web; the two extremes along
    # the line index MCP -> little MCP.
    a = _unit(joints[21] - joints[6])
    hand_axis = _unit(joints[10] - joints[0])
    dorsal = _unit(np.cross(a, hand_axis))
    along = _unit(hand_axis - (hand_axis @ a) * a)
    rel = pts - joints[6]
    lat = rel @ a
    off_thumb = ~((lat < -8.0) & ((rel @ dorsal) < -12.0))
    radial = pick(lambda w: (np.abs(rel @ along) < w / 2) & off_thumb, -lat)
    ulnar = pick(lambda w: (np.abs(rel @ along) < w / 2) & off_thumb, lat)
    # Thickness at metacarpale III: dorsal-most and palmar-most near the middle ray, 12 mm
    # proximal to the MCP joint.
    centre = joints[11] - 12.0 * d
    along = np.abs((pts - centre) @ d)
    lateral = np.abs((pts - centre) @ r)
    dorsal = pick(lambda w: (along < w) & (lateral < w), pts @ n, 5.0)
    palmar = pick(lambda w: (along < w) & (lateral < w), -(pts @ n), 5.0)
    return {"tips": np.array(tips), "breadth": np.array([radial, ulnar]),
            "thickness": np.array([dorsal, palmar])}


def measure(skin_v, joints, landmarks):
    """Measurements of a (rest-pose) hand. skin_v (..., NS, 3), joints (..., 25, 3).

    Returns dict of (...) arrays, mm: 'hand_length_mm' wrist joint to the middle fingertip
    landmark, along the direction wrist joint -> middle fingertip joint; 'hand_breadth_mm'
    between the two breadth landmarks along the line index MCP -> little MCP (joints 6, 21);
    'hand_thickness_mm' between the thickness landmarks along the dorsal axis; 'digit_mm' (..., 5)
    from each digit's MCP joint to its tip landmark.
    """
    skin_v = np.asarray(skin_v)
    joints = np.asarray(joints)

    def unit(v):
        return v / np.linalg.norm(v, axis=-1, keepdims=True)

    tips = skin_v[..., landmarks["tips"], :]
    u = unit(joints[..., 14, :] - joints[..., 0, :])
    hl = np.sum((tips[..., 2, :] - joints[..., 0, :]) * u, axis=-1)
    a = unit(joints[..., 21, :] - joints[..., 6, :])
    b = skin_v[..., landmarks["breadth"], :]
    hb = np.abs(np.sum((b[..., 1, :] - b[..., 0, :]) * a, axis=-1))
    d = unit(joints[..., 11, :] - joints[..., 0, :])
    r = joints[..., 6, :] - joints[..., 21, :]
    r = unit(r - np.sum(r * d, axis=-1, keepdims=True) * d)
    n = np.cross(d, r)
    t = skin_v[..., landmarks["thickness"], :]
    ht = np.abs(np.sum((t[..., 0, :] - t[..., 1, :]) * n, axis=-1))
    digits = np.linalg.norm(tips - joints[..., list(DIGIT_BASE_JOINT), :], axis=-1)
    return {"hand_length_mm": hl, "hand_breadth_mm": hb, "hand_thickness_mm": ht,
            "digit_mm": digits}
