"""The pose space: anatomical joint model, a pose corpus (grasp taxonomy, gestures, natural
poses), its PCA, named presets, and plausibility checks.

The joint model (DOFs, ranges, axes) and the bone-capsule interpenetration test are the
core's (``nimble_addon/pose_limits.py``), so the batch checks its poses with the same code at
run time; they are re-exported here.
"""

import tomllib
from pathlib import Path

import numpy as np

from ..constants import BONE_HEAD_JOINT, BONE_NAMES, BONE_TAIL_JOINT
from ..pose_limits import (  # noqa: F401 - the joint model and the capsule test live in the core
    DIGIT_OF_BONE, DOF_INDEX, DOF_LOWER, DOF_NAMES, DOF_UPPER, DOFS, FINGERS, N_DOF, PHALANGES,
    JointModel, capsule_pairs, interpenetration, segment_distance, soft_radii)
from .shape_space import explained_at, pca


#: Sources of the joint model and the corpus (also in the build report and docs/MODEL.md).
SOURCES = (
    "Hume M.C. et al. (1990). Functional range of motion of the joints of the hand. J. Hand "
    "Surg. 15A(2):240-243 - active ranges of MCP, PIP, DIP, thumb MCP and IP.",
    "American Academy of Orthopaedic Surgeons (1965/1994). Joint Motion: Method of Measuring "
    "and Recording - normal ranges of the finger and thumb joints.",
    "Kapandji I.A. The Physiology of the Joints, vol. 1 (upper limb) - thumb CMC (trapezio-"
    "metacarpal) abduction, opposition and its coupled pronation; convergence of the flexed "
    "fingers; mobility of metacarpals IV-V.",
    "Rijpkema H. & Girard M. (1991). Computer animation of knowledge-based human grasping. "
    "SIGGRAPH '91 - DIP = 2/3 PIP coupling.",
    "Feix T., Romero J., Schmiedmayer H.-B., Dollar A.M. & Kragic D. (2016). The GRASP "
    "taxonomy of human grasp types. IEEE Trans. Human-Machine Systems 46(1):66-77 - grasp "
    "classes (power / intermediate / precision).",
)
N_POSES_TARGET = 1600


# --------------------------------------------------------------------------- poses by recipe
class PoseRecipe:
    """Builds anatomical angle vectors from readable finger / thumb settings."""

    def __init__(self, jm):
        self.jm = jm

    def base(self):
        """The template's rest (all-zero axis-angles); recipes then set what they need."""
        return self.jm.rest.copy()

    @staticmethod
    def finger(q, f, mcp, pip, dip=None, abd=0.0, cmc=None, twist=0.0):
        """Set one finger (anatomical degrees). dip None -> 2/3 pip; cmc None -> from flexion."""
        q[DOF_INDEX[f"{f}_mcp_flex"]] = mcp
        q[DOF_INDEX[f"{f}_pip_flex"]] = pip
        q[DOF_INDEX[f"{f}_dip_flex"]] = (2.0 / 3.0) * pip if dip is None else dip
        # Fingers converge towards the thenar as they flex (ring and little deviate radially).
        converge = {"index": -2.0, "middle": 0.0, "ring": 4.0, "little": 8.0}[f]
        q[DOF_INDEX[f"{f}_mcp_abd"]] = abd + converge * max(mcp, 0.0) / 90.0
        q[DOF_INDEX[f"{f}_mcp_twist"]] = twist
        if cmc is None:  # metacarpals IV and V flex with the fingers (cupping)
            cmc = {"index": 0.0, "middle": 0.0, "ring": 0.08, "little": 0.18}[f] * max(mcp, 0)
        q[DOF_INDEX[f"{f}_cmc_flex"]] = cmc
        return q

    @staticmethod
    def thumb(q, pabd, rabd, mcp, ip, pron=None, mcp_abd=0.0):
        q[DOF_INDEX["thumb_cmc_palmar_abd"]] = pabd
        q[DOF_INDEX["thumb_cmc_radial_abd"]] = rabd
        q[DOF_INDEX["thumb_cmc_pronation"]] = 0.45 * max(pabd - 20.0, 0.0) if pron is None else pron
        q[DOF_INDEX["thumb_mcp_flex"]] = mcp
        q[DOF_INDEX["thumb_mcp_abd"]] = mcp_abd
        q[DOF_INDEX["thumb_ip_flex"]] = ip
        return q


THUMB_DOFS = tuple(DOF_INDEX[n] for n in ("thumb_cmc_palmar_abd", "thumb_cmc_radial_abd",
                                           "thumb_cmc_pronation", "thumb_mcp_flex",
                                           "thumb_mcp_abd", "thumb_ip_flex"))


class ThumbIK:
    """Places the thumb's pulp on a target surface point of another bone (least squares over the
    6 thumb DOFs within their ranges, regularized towards the recipe's thumb)."""

    def __init__(self, jm, radii):
        self.jm = jm
        self.radii = np.asarray(radii, dtype=np.float64)  # (20,) mm

    def _points(self, world, bone, frac, side):
        """Surface point of a bone: axis point at frac along it + radius along a rest direction
        ('pulp', 'dorsal', 'radial', 'ulnar'), posed."""
        h, t = BONE_HEAD_JOINT[bone], BONE_TAIL_JOINT[bone]
        p = world[:, h, :3, 3] * (1 - frac) + world[:, t, :3, 3] * frac
        d = {"pulp": self.jm.bone_pulp, "dorsal": self.jm.bone_dorsal,
             "radial": self.jm.bone_radial, "ulnar": -self.jm.bone_radial}[side][bone]
        return p + self.radii[bone] * (world[:, h, :3, :3] @ d)

    _THUMB_PAIRS = None

    def _penalty(self, world, exclude=(), weight=1.0, shrink=0.85, shrink_contact=0.75):
        """Residuals pushing the thumb's phalanges out of the other digits' phalanges (out of
        shrink x the radii sum; for the thumb tip against the bones it touches, ``exclude``,
        out of shrink_contact x the radii sum, so contacts stay surface to surface)."""
        if self._THUMB_PAIRS is None:
            others = [b for b in PHALANGES if DIGIT_OF_BONE[b] != 0]
            self._THUMB_PAIRS = np.array([(t, o) for t in (2, 3) for o in others])
        pairs = self._THUMB_PAIRS
        heads, tails = np.asarray(BONE_HEAD_JOINT), np.asarray(BONE_TAIL_JOINT)
        jp = world[0, :, :3, 3]
        dist = segment_distance(jp[heads[pairs[:, 0]]], jp[tails[pairs[:, 0]]],
                                jp[heads[pairs[:, 1]]], jp[tails[pairs[:, 1]]])
        factor = np.full(len(pairs), shrink)
        if exclude:
            factor[np.isin(pairs[:, 1], exclude) & (pairs[:, 0] == 3)] = shrink_contact
        limit = factor * (self.radii[pairs[:, 0]] + self.radii[pairs[:, 1]])
        return weight * np.maximum(limit - dist, 0.0)

    def solve(self, q, bone, frac=0.7, side="pulp", gap=0.0, thumb_frac=0.7, reg=0.03):
        """Move the thumb so its pulp touches bone's surface point (gap mm apart along the
        target's surface normal). q (N_DOF,) -> new q (N_DOF,)."""
        from scipy.optimize import least_squares

        idx = np.array(THUMB_DOFS)
        q0 = q.copy()
        lo, hi = self.jm.lower[idx], self.jm.upper[idx]
        x0 = np.clip(q0[idx], lo + 1e-6, hi - 1e-6)
        side_dir = {"pulp": self.jm.bone_pulp, "dorsal": self.jm.bone_dorsal,
                    "radial": self.jm.bone_radial, "ulnar": -self.jm.bone_radial}[side][bone]
        h = BONE_HEAD_JOINT[bone]

        def residual(x):
            qq = q0.copy()
            qq[idx] = x
            world = self.jm.posed(qq[None])
            target = self._points(world, bone, frac, side)[0]
            normal = world[0, h, :3, :3] @ side_dir
            thumb = self._points(world, 3, thumb_frac, "pulp")[0]
            return np.concatenate([thumb - (target + gap * normal), reg * (x - x0),
                                   self._penalty(world, exclude=(bone,))])

        sol = least_squares(residual, x0, bounds=(lo, hi), xtol=1e-4, ftol=1e-4, max_nfev=200)
        out = q0.copy()
        out[idx] = sol.x
        return out

    def solve_to_point(self, q, point_fn, reg=0.03, thumb_frac=0.7):
        """Thumb pulp to point_fn(world) (3,) — for multi-finger targets."""
        from scipy.optimize import least_squares

        idx = np.array(THUMB_DOFS)
        q0 = q.copy()
        lo, hi = self.jm.lower[idx], self.jm.upper[idx]
        x0 = np.clip(q0[idx], lo + 1e-6, hi - 1e-6)

        def residual(x):
            qq = q0.copy()
            qq[idx] = x
            world = self.jm.posed(qq[None])
            thumb = self._points(world, 3, thumb_frac, "pulp")[0]
            return np.concatenate([thumb - point_fn(world), reg * (x - x0),
                                   self._penalty(world, exclude=(7, 11, 15, 19))])

        sol = least_squares(residual, x0, bounds=(lo, hi), xtol=1e-4, ftol=1e-4, max_nfev=200)
        out = q0.copy()
        out[idx] = sol.x
        return out


def _pads_point(ik, world, bones, offset):
    """Mean pulp surface point of several distal bones, pushed `offset` mm along their pulp."""
    pts, normals = [], []
    for b in bones:
        pts.append(ik._points(world, b, 0.65, "pulp")[0])
        normals.append(world[0, BONE_HEAD_JOINT[b], :3, :3] @ ik.jm.bone_pulp[b])
    n = np.mean(normals, axis=0)
    n /= np.linalg.norm(n)
    return np.mean(pts, axis=0) + offset * n


#: The pose recipes, as data (see the file's header for the step and value forms).
RECIPES_PATH = Path(__file__).with_name("pose_recipes.toml")
_FINGER_ARGS = ("mcp", "pip", "dip", "abd", "cmc", "twist")
_THUMB_ARGS = ("pron", "mcp_abd")
_IK_ARGS = ("frac", "side", "gap", "thumb_frac", "reg")


def load_recipes(path=RECIPES_PATH):
    """[{name, kind, steps}, ...] of the recipe file."""
    with open(path, "rb") as fh:
        return tomllib.load(fh)["pose"]


def make_poses(jm, ik, rng, jitter=1.0, recipes=None):
    """All recipes (``pose_recipes.toml``): {name: (kind, q)} with kind 'gesture', 'power',
    'intermediate', 'precision'. jitter scales the random variation of the recipes (0 -> the
    canonical pose, used for the presets)."""
    R = PoseRecipe(jm)

    def u(lo, hi):
        """Uniform in [lo, hi] when jittering, the middle otherwise."""
        return lo + (hi - lo) * (rng.random() if jitter > 0 else 0.5)

    def value(v):
        if isinstance(v, list):
            return u(*v)
        if isinstance(v, dict):
            draw = u(*v["uniform"])
            return v.get("add", 0) + v.get("scale", 1) * draw
        return v

    def wrap(q, k, thumb_over=None, index_ext=False):
        """Cylinder wrap, k in [0, 1]: 0 large diameter, 1 small diameter."""
        for f in FINGERS:
            m = 25 + 50 * k + u(-5, 5)
            p = 35 + 60 * k + u(-5, 5)
            R.finger(q, f, m, p, 0.6 * p + u(-5, 5))
        if index_ext:
            R.finger(q, "index", u(15, 30), u(5, 20), u(0, 10))
        R.thumb(q, 45 - 15 * k, 30 - 15 * k, 10 + 30 * k, 10 + 25 * k, pron=15 + 10 * k)
        if thumb_over is not None:
            q = ik.solve(q, thumb_over, frac=0.5, side="dorsal", reg=0.05)
        return q

    def apply(q, step):
        if "finger" in step:
            kw = {a: value(step[a]) for a in _FINGER_ARGS if a in step}
            R.finger(q, step["finger"], kw.pop("mcp"), kw.pop("pip"), **kw)
        elif "fist" in step:
            for f in step["fist"]:
                R.finger(q, f, u(80, 90) * 1.0, u(95, 105) * 1.0, u(55, 65) * 1.0)
        elif "thumb" in step:
            angles = [value(v) for v in step["thumb"]]
            R.thumb(q, *angles, **{a: value(step[a]) for a in _THUMB_ARGS if a in step})
        elif "ik" in step:
            q = ik.solve(q, step["ik"], **{a: step[a] for a in _IK_ARGS if a in step})
        elif "ik_pads" in step:
            bones, offset = tuple(step["ik_pads"]), value(step["offset"])
            q = ik.solve_to_point(q, lambda world: _pads_point(ik, world, bones, offset))
        elif "wrap" in step:
            q = wrap(q, value(step["wrap"]), thumb_over=step.get("thumb_over"),
                     index_ext=step.get("index_ext", False))
        else:
            raise ValueError(f"pose recipe step {step}: unknown kind")
        return q

    out = {}
    for recipe in load_recipes() if recipes is None else recipes:
        q = R.base()
        for step in recipe["steps"]:
            q = apply(q, step)
        out[recipe["name"]] = (recipe["kind"], q)
    return out


def natural_pose(jm, rng):
    """A random natural pose: finger flexions correlated (enslaving), spread shrinking with
    flexion, DIP coupled to PIP, thumb anywhere in most of its range."""
    R = PoseRecipe(jm)
    q = R.base()
    shared = rng.random()
    for f in FINGERS:
        c = np.clip(0.6 * shared + 0.4 * rng.random() + 0.1 * rng.standard_normal(), 0, 1)
        m = -15 + 105 * c * rng.uniform(0.6, 1.05)
        p = 110 * c * rng.uniform(0.6, 1.0)
        lo, hi = jm.lower[DOF_INDEX[f"{f}_mcp_abd"]], jm.upper[DOF_INDEX[f"{f}_mcp_abd"]]
        a = rng.uniform(lo, hi) * 0.7 * (1.0 - 0.8 * c)
        R.finger(q, f, m, p, None, a)
    for i in THUMB_DOFS:
        span = jm.upper[i] - jm.lower[i]
        q[i] = jm.lower[i] + span * rng.uniform(0.1, 0.9)
    q[DOF_INDEX["thumb_cmc_pronation"]] = (0.45 * max(q[DOF_INDEX["thumb_cmc_palmar_abd"]] - 20, 0)
                                           + rng.normal(0, 5))
    return q


NOISE_SD = {"flex": 4.0, "abd": 3.0, "twist": 2.0, "pabd": 4.0, "rabd": 4.0}


def add_noise(jm, q, rng, scale=1.0):
    """Gaussian joint noise; DIP keeps following PIP (2/3) with its own small noise."""
    sd = np.array([NOISE_SD[r[2]] for r in DOFS])
    sd[[DOF_INDEX[f"{f}_cmc_twist"] for f in FINGERS]] = 0.7
    sd[[DOF_INDEX[f"{f}_cmc_flex"] for f in FINGERS]] = 1.5
    sd[[DOF_INDEX[f"{f}_cmc_abd"] for f in FINGERS]] = 1.0
    q = q + scale * sd * rng.standard_normal(q.shape)
    return q




# --------------------------------------------------------------------------- the space
PRESET_NAMES = ("rest", "flat", "fist", "point", "pinch", "ok", "grasp", "thumb_adduction",
                "spread", "peace", "thumbs_up", "claw", "three", "four", "gun", "horns", "shaka",
                "tripod", "lateral_pinch", "hook", "power_sphere", "precision_sphere")


#: rounds of natural-pose draws before the corpus gives up (each draws the missing poses)
MAX_NATURAL_ROUNDS = 200


def build_corpus(jm, ik, n_target=N_POSES_TARGET, seed=0, radii=None, retries=6,
                 n_recipes=None):
    """The pose corpus: the recipes (about 65 %, each with random variation and joint noise)
    and natural random poses (the rest). Every pose is clipped to the joint ranges, and a
    noisy pose whose bone capsules interpenetrate (see ``interpenetration``) is redrawn (up to
    ``retries`` times, then dropped). Returns (q (N, N_DOF), labels (N,), kinds (N,),
    stats dict)."""
    rng = np.random.default_rng(seed)
    radii = ik.radii if radii is None else radii
    qs, labels, kinds = [], [], []
    stats = {"redrawn": 0, "dropped": 0}

    def clean(batch):
        hit, _ = interpenetration(jm, radii, jm.clip(np.asarray(batch)))
        return ~hit

    if n_recipes is None:
        n_recipes = len(make_poses(jm, ik, np.random.default_rng(0), jitter=0.0))
    reps = max(1, int(0.65 * n_target) // n_recipes)
    for _ in range(reps):
        recipes = list(make_poses(jm, ik, rng).items())
        base = np.array([q for _, (_, q) in recipes])
        cand = jm.clip(add_noise(jm, base, rng))
        ok = clean(cand)
        for _ in range(retries):
            if ok.all():
                break
            bad = np.flatnonzero(~ok)
            stats["redrawn"] += len(bad)
            cand[bad] = jm.clip(add_noise(jm, base[bad], rng))
            ok[bad] = clean(cand[bad])
        stats["dropped"] += int((~ok).sum())
        for (name, (kind, _)), q, good in zip(recipes, cand, ok):
            if good:
                qs.append(q)
                labels.append(name)
                kinds.append(kind)
    stats["natural_rejected"] = 0
    rounds = 0
    while len(qs) < n_target:
        rounds += 1
        if rounds > MAX_NATURAL_ROUNDS:
            raise RuntimeError(
                f"pose corpus: {len(qs)} of {n_target} poses after {MAX_NATURAL_ROUNDS} rounds "
                f"of natural poses, which keep interpenetrating: the soft-tissue radii "
                f"({np.round(radii, 1).tolist()} mm) are too large for this skeleton")
        k = n_target - len(qs)
        cand = jm.clip(np.array([add_noise(jm, natural_pose(jm, rng), rng, 0.5)
                                 for _ in range(k)]))
        good = clean(cand)
        stats["natural_rejected"] += int((~good).sum())
        for q in cand[good]:
            qs.append(q)
            labels.append("natural")
            kinds.append("natural")
    return np.array(qs), np.array(labels), np.array(kinds), stats


def build_pose_space(joints, radii=None, seed=0, n_target=N_POSES_TARGET, n_check=2000):
    """Corpus + PCA + presets + checks.

    joints (25, 3) the model's rest joints; radii (20,) soft-tissue radii (mm) for the thumb IK
    and the capsule test (default 8 mm).
    Returns dict: pose_basis (K, 57) unit rows (K >= 30: the components with variance),
    pose_mean (57,), pose_pm_mean (K,) zeros, pose_pm_std (K,), pose_presets {name: (20, 3)},
    joint_model, corpus_q, report.
    """
    jm = JointModel(joints)
    radii = np.full(20, 8.0) if radii is None else np.asarray(radii, dtype=np.float64)
    ik = ThumbIK(jm, radii)
    canonical = make_poses(jm, ik, np.random.default_rng(seed), jitter=0.0)
    q, labels, kinds, corpus_stats = build_corpus(jm, ik, n_target, seed,
                                                  n_recipes=len(canonical))
    aa = jm.to_aa57(q)
    res = pca(aa)
    std_all = np.sqrt(np.maximum(res["eigenvalues"], 0.0))
    # Keep the components with variance (the corpus spans the 38 anatomical DOFs; the rest of
    # the 57 directions have none), and at least 30.
    keep = max(30, int((std_all > 1e-6 * std_all[0]).sum()))
    basis = res["components"][:keep]
    std = std_all[:keep]
    presets_q = {name: jm.clip(canonical[name][1]) for name in PRESET_NAMES}
    presets = {name: jm.to_pose_aa(qq) for name, qq in presets_q.items()}

    # θ ~ N(0, 1) over the first 30 components.
    rng = np.random.default_rng(seed + 7)
    theta = rng.standard_normal((n_check, 30))
    aa_s = theta * std[:30] @ basis[:30] + res["mean"]
    q_s, resid = jm.from_aa57(aa_s)
    within = jm.within(q_s)
    within5 = jm.within(q_s, tol=5.0)
    hit_s, pairs_s = interpenetration(jm, radii, q_s)
    hit_c, _ = interpenetration(jm, radii, q)
    pq = np.array([presets_q[n] for n in PRESET_NAMES])
    hit_p, _ = interpenetration(jm, radii, pq)
    worst_dof = np.argsort(within.mean(axis=0))[:5]
    report = {
        "poses": int(len(q)),
        "seed": int(seed),
        "dofs": int(N_DOF),
        "corpus_by_kind": {k: int((kinds == k).sum()) for k in np.unique(kinds)},
        "corpus_interpenetration_redraws": corpus_stats,
        "recipes": sorted(set(labels.tolist()) - {"natural"}),
        "explained_variance": explained_at(res["explained"]),
        "theta_samples": int(n_check),
        "theta_dof_fraction_within_ranges": float(within.mean()),
        "theta_hand_fraction_all_within_ranges": float(within.all(axis=1).mean()),
        "theta_hand_fraction_all_within_ranges_5deg": float(within5.all(axis=1).mean()),
        "theta_least_within_dofs": {DOF_NAMES[i]: float(within[:, i].mean()) for i in worst_dof},
        "theta_off_dof_residual_max_rad": float(resid.max()),
        "theta_fraction_interpenetrating": float(hit_s.mean()),
        "theta_most_colliding_pairs": {
            f"{BONE_NAMES[a]}-{BONE_NAMES[b]}": int(c) for (a, b), c in
            sorted(zip(capsule_pairs().tolist(), pairs_s.tolist()), key=lambda t: -t[1])[:5]},
        "corpus_fraction_interpenetrating": float(hit_c.mean()),
        "capsule_test": {"shrink": 0.6, "radii_mm": [round(float(r), 2) for r in radii]},
        "presets": list(PRESET_NAMES),
        "presets_interpenetrating": [n for n, h in zip(PRESET_NAMES, hit_p) if h],
        "ranges_deg": {n: [float(lo), float(hi)] for n, lo, hi in
                       zip(DOF_NAMES, jm.lower, jm.upper)},
        "rest_offsets_deg": {n: round(float(r), 2) for n, r in zip(DOF_NAMES, jm.rest)},
    }
    return {
        "pose_basis": basis,
        "pose_mean": res["mean"],
        "pose_pm_mean": np.zeros(basis.shape[0]),
        "pose_pm_std": std,
        "pose_presets": presets,
        "presets_q": presets_q,
        "joint_model": jm,
        "radii": radii,
        "corpus_q": q,
        "corpus_labels": labels,
        "report": report,
    }
