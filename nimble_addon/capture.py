"""Camera effects of a dataset sample, numpy only: exposure metering targets, white-balance
error, sensor noise, and the parameters of depth of field and JPEG compression. The Blender
side (``rendering/exposure.py``, ``rendering/batch.py``) applies them; every drawn value is
recorded under ``capture`` / ``exposure`` in the sample's annotation.

Images here are (H, W, 3) float arrays: display-referred sRGB in [0, 1] for the post-step
(noise is added in linear light and re-encoded, as a sensor's noise precedes the camera's tone
curve only approximately).
"""

import math

import numpy as np

LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
#: the reflectance a meter's "key" refers to (an 18 % grey card)
GREY_CARD = 0.18
TARGET_MARGIN = 1.2

#: Defaults of the job's ``exposure`` table.
EXPOSURE_DEFAULTS = {
    "key": [0.09, 0.18],          # linear radiance of an 18 % grey card at the hand
    "albedo_weight": 0.5,         # 1: the hand as a grey-card meter sees it; 0: as bright as
                                  # a subject-metering camera makes any hand
    "low_key_fraction": 0.1,      # share of samples metered low-key (dim or backlit)
    "low_key": [0.03, 0.07],      # their key
    "hand_luminance": [0.02, 0.5],  # the hand's mean linear luminance is kept in this range
    "prepass_pixels": 64,         # longer side of the metering pre-pass (pixels)
    "prepass_samples": 8,
}

#: Defaults of the job's ``capture`` table (each effect with its probability).
CAPTURE_DEFAULTS = {
    "dof_probability": 0.5,       # depth of field, focused on the hand's centre
    "f_stop": [2.8, 11.0],        # log-uniform
    "white_balance": 0.75,        # amount of auto white balance (0 = the light's colour)
    "white_balance_jitter": 0.03,  # sd of the log gains of red and blue (camera AWB error)
    "noise_probability": 0.15,
    "noise": [0.001, 0.005],      # read-noise sd (linear), shot noise scales with it
    "jpeg_probability": 0.5,
    "jpeg_quality": [70, 95],
    "motion_blur_probability": 0.0,  # the hand moves while the shutter is open
    "motion_blur": [0.005, 0.03], # how far: fraction of the hand's size during the shutter
}


def _uniform(rng, r):
    lo, hi = float(r[0]), float(r[1])
    return lo if lo == hi else float(rng.uniform(lo, hi))


def draw_exposure(rng, spec):
    """{"low_key": bool, "key": float} from an exposure table (EXPOSURE_DEFAULTS keys)."""
    low = bool(rng.uniform() < spec["low_key_fraction"])
    key = _uniform(rng, spec["low_key"] if low else spec["key"])
    return {"low_key": low, "key": key}


def exposure_target(key, albedo, hand_range, albedo_weight=1.0):
    """The hand's mean linear luminance for a meter set to ``key``: ``key · (albedo /
    0.18)^albedo_weight`` for a hand of mean albedo ``albedo`` (weight 1: a grey-card
    reading, so a dark hand is as much darker as its albedo; 0: every hand at the key, as a
    camera metering on the hand alone makes it; in between: a camera metering the hand within
    its scene), kept inside ``hand_range`` with a margin of ``TARGET_MARGIN`` (the final
    render differs from the metering pre-pass by its noise and denoising, a few percent)."""
    lo, hi = float(hand_range[0]), float(hand_range[1])
    t = key * (max(float(albedo), 1e-4) / GREY_CARD) ** float(albedo_weight)
    return float(np.clip(t, lo * TARGET_MARGIN, hi / TARGET_MARGIN))


def draw_capture(rng, spec):
    """The camera effects of one sample from a capture table (CAPTURE_DEFAULTS keys)."""
    out = {"dof": None, "noise": None, "jpeg_quality": None, "motion_blur": None}
    if rng.uniform() < spec["dof_probability"]:
        lo, hi = spec["f_stop"]
        out["dof"] = {"f_stop": float(math.exp(rng.uniform(math.log(lo), math.log(hi))))}
    j = float(spec["white_balance_jitter"])
    out["white_balance"] = float(spec["white_balance"])
    out["white_balance_error"] = [float(math.exp(rng.normal(0, j))) if j else 1.0, 1.0,
                                  float(math.exp(rng.normal(0, j))) if j else 1.0]
    if rng.uniform() < spec["noise_probability"]:
        out["noise"] = {"read": _uniform(rng, spec["noise"]), "seed": int(rng.integers(2 ** 31))}
    if rng.uniform() < spec["jpeg_probability"]:
        out["jpeg_quality"] = int(round(_uniform(rng, spec["jpeg_quality"])))
    if spec["motion_blur_probability"] > 0 and rng.uniform() < spec["motion_blur_probability"]:
        d = rng.standard_normal(3)
        out["motion_blur"] = {"travel": _uniform(rng, spec["motion_blur"]),
                              "direction": (d / np.linalg.norm(d)).tolist()}
    return out


def capture_summary(c):
    """One line naming the effects of a drawn capture (``draw_capture``)."""
    return ", ".join([
        f"f/{c['dof']['f_stop']:.1f}" if c.get("dof") else "no depth of field",
        f"noise {c['noise']['read']:.4f}" if c.get("noise") else "no noise",
        f"JPEG q{c['jpeg_quality']}" if c.get("jpeg_quality") else "no JPEG",
        "motion blur" if c.get("motion_blur") else "no motion blur"])


def srgb_to_linear(x):
    x = np.asarray(x, dtype=np.float64)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(x):
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


def add_sensor_noise(rgb, read, seed):
    """Poisson-Gaussian sensor noise: variance = read² + gain · linear value, with the gain
    tied to the read noise (``gain = 40 · read²``, a sensor of ~1/(40 read²) electrons at
    white). rgb (H, W, 3) display sRGB [0, 1] -> same shape."""
    rng = np.random.default_rng(seed)
    lin = srgb_to_linear(rgb)
    sd = np.sqrt(read ** 2 + 40.0 * read ** 2 * lin)
    return linear_to_srgb(lin + sd * rng.standard_normal(lin.shape))


def mean_luminance(rgb_linear, mask):
    """Mean linear luminance of rgb (H, W, 3) over mask (H, W) bool (nan when empty)."""
    m = np.asarray(mask, dtype=bool)
    if not m.any():
        return float("nan")
    return float((np.asarray(rgb_linear, dtype=np.float64)[m] @ LUMINANCE).mean())
