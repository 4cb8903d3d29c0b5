"""Per-sample randomness and sharding: every sample draws all its parameters from its own
seed (``sample_seed(job_seed, index)``), so any sample can be redrawn alone, on any shard."""

import math

import numpy as np

from ..constants import N_APPEARANCE_PCA, N_POSE_PCA, N_SHAPE_PCA
from ..backgrounds import draw_background
from ..distributed import shards as _shards
from .jobs import sample_id
from .rules import JobError


def sample_seed(job_seed, index):
    """The seed of sample ``index`` of a job with seed ``job_seed``: independent streams per
    sample (numpy SeedSequence), so any sample can be redrawn alone, on any shard."""
    return int(np.random.SeedSequence([int(job_seed), int(index)]).generate_state(1, np.uint64)[0]
               >> np.uint64(1))


def _truncated_normal(rng, n, scale, truncate):
    x = rng.standard_normal(n)
    bad = np.abs(x) > truncate
    while bad.any():
        x[bad] = rng.standard_normal(int(bad.sum()))
        bad = np.abs(x) > truncate
    return x * scale


def _uniform(rng, lo_hi):
    lo, hi = lo_hi
    return float(lo if lo == hi else rng.uniform(lo, hi))


def _angle_cdf_scaled(x):
    """(x - sin x) / x**3, accurate for every x >= 0 (a series below 0.5 avoids the
    cancellation of x - sin x; the ratio of two of these never underflows)."""
    if x >= 0.5:
        return (x - math.sin(x)) / x ** 3
    x2, term, total = x * x, 1.0 / 6.0, 0.0
    for k in range(1, 9):  # sum_k (-1)^(k+1) x^(2k-2) / (2k+1)!
        total += term
        term *= -x2 / ((2 * k + 2) * (2 * k + 3))
    return total


def rotation_angle_quantile(u, max_angle):
    """The angle a (radians, 0 <= a <= max_angle) whose probability of not being exceeded is
    ``u`` for a uniform rotation restricted to angles <= ``max_angle``. The angle density of a
    uniform rotation is (1 - cos a) / pi, its CDF (a - sin a) / pi: this solves
    (a - sin a) = u (A - sin A) for a = t A by bisection on t (monotone; 60 halvings)."""
    if max_angle <= 0.0 or u <= 0.0:
        return 0.0
    ref = _angle_cdf_scaled(max_angle)
    lo, hi = 0.0, 1.0
    for _ in range(60):
        t = 0.5 * (lo + hi)
        if t ** 3 * _angle_cdf_scaled(t * max_angle) / ref < u:
            lo = t
        else:
            hi = t
    return 0.5 * (lo + hi) * max_angle


def random_rotation_aa(rng, max_angle_deg):
    """Axis-angle (3,) of a uniform rotation restricted to angles <= ``max_angle_deg``: a
    uniform axis and the angle from the inverted angle distribution. Two draws from ``rng``
    (three normals, one uniform), so bounded time for any range."""
    axis = rng.standard_normal(3)
    u = float(rng.uniform())
    n = np.linalg.norm(axis)
    axis = axis / n if n > 0 else np.array([1.0, 0.0, 0.0])
    return axis * rotation_angle_quantile(u, math.radians(max_angle_deg))


#: The background's stream: default_rng([sample seed, BACKGROUND_STREAM]).
BACKGROUND_STREAM = 3


def background_stream(job, index):
    """The random stream of sample ``index``'s background."""
    return np.random.default_rng([sample_seed(job.seed, index), BACKGROUND_STREAM])


def draw_sample(job, index, hdri_names, hdri_kinds=None, poses=None, capture=None,
                backgrounds=(0, 0)):
    """Everything random about sample ``index``, drawn from its own seed: a dict of plain
    values (theta (30,) or None, pose_aa (20, 3) or None, pose, beta (20,), alpha (10,),
    root_rotation (3,), hdri, hdri_kind, hdri_rotation, hdri_strength, light, camera,
    exposure, capture, occluders, background, hands).

    hdri_names: the available HDRIs; hdri_kinds: {name: kind} (for the job's ``hdri_kinds``
    weights; None = one kind); poses: a ``pose_limits.PoseSource`` (None = θ from the prior,
    unchecked); capture: the effective capture table (``Job.capture_settings``; None = off);
    backgrounds: (shipped photos, images in the job's ``backgrounds`` folders) available;
    the background is drawn by the job's ``background_kinds`` among them and the HDRI itself
    (``nimble_addon.backgrounds.draw_background``; None = the HDRI).
    The main stream draws θ, β, α, root, HDRI, light and camera in that order; the pose
    redraws, exposure, capture and occluders come from a second stream of the same seed, the
    background from a third (``background_stream``), so switching them on or off leaves the
    rest of a sample as it was."""
    from .. import capture as cap

    seed = sample_seed(job.seed, index)
    rng = np.random.default_rng(seed)
    extra = np.random.default_rng([seed, 1])
    names = sorted(hdri_names) if job.hdris == "all" else list(job.hdris)
    if not names:
        raise JobError("no HDRI is available")
    theta = _truncated_normal(rng, N_POSE_PCA, job.theta_scale, job.truncate)
    beta = _truncated_normal(rng, N_SHAPE_PCA, job.beta_scale, job.truncate)
    s = {
        "index": int(index),
        "id": sample_id(job, index),
        "seed": seed,
        "theta": theta,
        "pose_aa": None,
        "pose": {"source": "prior", "draws": 1, "checked": False},
        "beta": beta,
        "alpha": _truncated_normal(rng, N_APPEARANCE_PCA, job.alpha_scale, job.truncate),
        "root_rotation": random_rotation_aa(rng, job.root_rotation_deg),
    }
    # One 31-bit draw picks the map (a kind by the job's weights, then a map of that kind).
    u = int(rng.integers(2 ** 31)) / 2 ** 31
    s["hdri"], s["hdri_kind"] = _pick_hdri(names, hdri_kinds, job.hdri_kind_weights(), u,
                                           extra)
    s["hdri_rotation"] = float(rng.uniform(0.0, 360.0))
    s["hdri_strength"] = _uniform(rng, job.hdri_strength)
    light_on = bool(rng.uniform() < job.light_probability)
    light = {
        "power": _uniform(rng, job.light_power),
        "azimuth": float(rng.uniform(0, 360)),
        "elevation": float(rng.uniform(10, 80)),
        "distance": float(rng.uniform(0.4, 1.0)),
        "size": float(rng.uniform(0.05, 0.4)),
        "temperature_k": float(rng.uniform(2700, 6500)),
    }
    s["light"] = light if light_on else None
    s["camera"] = {
        "azimuth": _uniform(rng, job.camera_azimuth),
        "elevation": _uniform(rng, job.camera_elevation),
        "roll": _uniform(rng, job.camera_roll),
        "focal_mm": _uniform(rng, job.focal_mm),
        "margin": _uniform(rng, job.margin),
    }
    if poses is not None:
        pose_rng = np.random.default_rng([seed, 2])
        got = poses.draw(index, theta,
                         lambda: _truncated_normal(pose_rng, N_POSE_PCA, job.theta_scale,
                                                   job.truncate), pose_rng, beta)
        s["theta"], s["pose_aa"], s["pose"] = got["theta"], got["pose_aa"], got["pose"]
    exposure = job.exposure_settings()
    s["exposure"] = cap.draw_exposure(extra, exposure) if exposure else None
    s["capture"] = cap.draw_capture(extra, capture) if capture else None
    occ = job.occluder_settings()
    n_occ = 0
    if occ["probability"] > 0 and extra.uniform() < occ["probability"]:
        n_occ = int(extra.integers(int(occ["count"][0]), int(occ["count"][1]) + 1))
    s["occluders"] = [draw_occluder(extra) for _ in range(n_occ)]
    s["background"] = draw_background(background_stream(job, index),
                                      job.background_kind_weights(), *backgrounds)
    s["hands"] = draw_hands(job, s, poses)
    return s


def _pick_hdri(names, kinds, weights, u, rng):
    """(name, kind): with ``kinds`` ({name: kind}), a kind by ``weights`` among the kinds
    present (u in [0, 1)), then a map of that kind uniformly; else a map uniformly by u."""
    if not kinds:
        return names[min(int(u * len(names)), len(names) - 1)], None
    present = sorted({kinds.get(n, "synthetic") for n in names})
    w = np.array([weights.get(k, 0.0) for k in present])
    if w.sum() <= 0:
        w = np.ones(len(present))
    cdf = np.cumsum(w) / w.sum()
    kind = present[min(int(np.searchsorted(cdf, u, side="right")), len(present) - 1)]
    pool = [n for n in names if kinds.get(n, "synthetic") == kind]
    return pool[int(rng.integers(len(pool)))], kind


def _polar(rng, r_lo, r_hi):
    a = rng.uniform(0, 2 * math.pi)
    r = rng.uniform(r_lo, r_hi)
    return r * math.cos(a), r * math.sin(a)


OCCLUDER_SHAPES = ("cube", "sphere", "cylinder", "torus", "cone")


def draw_occluder(rng):
    """One occluder: a primitive between the camera and the hand (``place`` = fraction of
    the way from the hand to the camera, ``target`` = a keypoint it covers) or under the
    hand, with a random PBR material."""
    return {
        "shape": OCCLUDER_SHAPES[int(rng.integers(len(OCCLUDER_SHAPES)))],
        "where": "front" if rng.uniform() < 0.75 else "under",
        "place": float(rng.uniform(0.15, 0.5)),
        "target": int(rng.integers(21)),
        "size": float(rng.uniform(0.25, 0.6)),   # of the hand's size (the box diagonal)
        # sideways from the keypoint's ray, in units of its own size: it covers part of the hand
        "offset": [float(x) for x in _polar(rng, 0.2, 0.7)],
        "rotation": [float(x) for x in rng.uniform(0, 360, 3)],
        "material": {
            "base_color": [float(x) for x in rng.uniform(0.03, 0.9, 3)],
            "roughness": float(rng.uniform(0.1, 0.9)),
            "metallic": float(rng.uniform() < 0.2),
            "noise_scale": float(rng.uniform(2, 40)),
            "noise_strength": float(rng.uniform(0, 0.5)),
        },
    }


#: Hand k >= 1 sits this far from hand 0 (metres, world), in a random direction that leans
#: horizontal; hands of different people may come closer or further than one person's.
HAND_SPACING_M = (0.13, 0.22)


def draw_hands(job, s, poses=None):
    """The hands of sample ``s``: a list of ``job.hands`` dicts (side, theta, pose_aa, pose,
    beta, alpha, root_rotation, offset (3,) world metres, person). Hand 0 takes the sample's
    parameters; sides and the other hands come from a stream of their own, so a job's
    existing draws do not change with these keys. With ``poses`` (a
    ``pose_limits.PoseSource``) every other hand's pose comes from it too, so it is checked
    like the first one's (redraws from a stream per hand)."""
    rng = np.random.default_rng([int(s["seed"]), 13])
    side0 = "left" if rng.uniform() < job.left_probability else "right"
    hands = [{"side": side0, "theta": s["theta"], "pose_aa": s.get("pose_aa"),
              "pose": s.get("pose"), "beta": s["beta"], "alpha": s["alpha"],
              "root_rotation": s["root_rotation"], "offset": np.zeros(3), "person": 0}]
    for k in range(1, job.hands):
        same = job.hand_people == "same"
        if same:
            side = "right" if side0 == "left" else "left"
        else:
            side = "left" if rng.uniform() < job.left_probability else "right"
        direction = rng.standard_normal(3) * [1.0, 1.0, 0.4]
        direction /= np.linalg.norm(direction)
        h = {
            "side": side,
            "theta": _truncated_normal(rng, N_POSE_PCA, job.theta_scale, job.truncate),
            "beta": s["beta"] if same else _truncated_normal(rng, N_SHAPE_PCA, job.beta_scale,
                                                             job.truncate),
            "alpha": s["alpha"] if same else _truncated_normal(rng, N_APPEARANCE_PCA,
                                                               job.alpha_scale, job.truncate),
            "pose_aa": None,
            "pose": {"source": "prior", "draws": 1, "checked": False},
            "root_rotation": random_rotation_aa(rng, job.root_rotation_deg),
            "offset": direction * _uniform(rng, HAND_SPACING_M),
            "person": 0 if same else k,
        }
        if poses is not None:
            pose_rng = np.random.default_rng([int(s["seed"]), 2, k])
            # a pose file's row for this hand: another row than hand 0's
            row = int(s["index"]) + k * max(len(poses.file_poses or ()) // job.hands, 1)
            got = poses.draw(row, h["theta"],
                             lambda r=pose_rng: _truncated_normal(r, N_POSE_PCA,
                                                                  job.theta_scale,
                                                                  job.truncate),
                             pose_rng, h["beta"])
            h["theta"], h["pose_aa"], h["pose"] = got["theta"], got["pose_aa"], got["pose"]
        hands.append(h)
    return hands


def parse_shard(text, env=None):
    """"i/N" (0 <= i < N) or "auto" (a Slurm or Kubernetes array task's index, from
    ``env``, default the environment) -> (i, N). Raises JobError."""
    try:
        return _shards.parse_shard(text, env=env)
    except _shards.ShardError as exc:
        raise JobError(str(exc)) from None


#: The indices of one shard (i, N): every N-th from the i-th.
shard_indices = _shards.shard_indices
