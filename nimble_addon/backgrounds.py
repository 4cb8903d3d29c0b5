"""Background photographs behind the hand, without Blender: the shipped photos
(``backgrounds/*.jpg`` made by scripts/convert_background_photos.py, catalogue
``backgrounds/backgrounds.json`` with each photo's source, author and licence), the draw of a
sample's background, and the image processing that makes the photo part of the same picture
as the rendered hand: crop and resample to the frame, a defocus consistent with the camera
(the hand is in focus, the background farther away), the camera's white-balance error, and an
exposure matched to the metered hand.

Images here are (H, W, 3) float arrays of linear values, rows bottom-up (Blender's order).
"""

import json
import math
from pathlib import Path

import numpy as np

from .capture import LUMINANCE

#: The shipped photos and their catalogue, at the extension root.
BACKGROUND_DIR = Path(__file__).resolve().parents[1] / "backgrounds"
#: What the camera can see behind the hand: the HDRI itself, a shipped photo, an image from
#: the job's ``backgrounds`` folders.
KINDS = ("hdri", "photo", "user")
KIND_DEFAULTS = {"hdri": 0.2, "photo": 0.8, "user": 0.8}
#: The background's mean linear luminance over the hand's metered one: log-uniform.
LUMINANCE_RATIO = (0.4, 2.5)
#: The background's distance over the focus distance (the hand's): log-uniform.
DISTANCE_RATIO = (2.0, 12.0)
#: Samples without depth of field are defocused as by this f-stop (a small-sensor camera's
#: deep, but not infinite, depth of field).
NO_DOF_F_STOP = 16.0
#: The hand's linear luminance assumed when exposure metering is off.
REFERENCE_LUMINANCE = 0.1
#: The crop: 1/zoom of the image's fitting extent.
ZOOM = (1.0, 2.0)


def catalogue():
    """{name: info} from backgrounds/backgrounds.json (file, description, author, licence,
    source, mean_luminance)."""
    p = BACKGROUND_DIR / "backgrounds.json"
    if not p.is_file():
        return {}
    return json.loads(p.read_text(encoding="utf-8"))


def shipped():
    """[(name, path)] of the catalogued photos that are installed, by name."""
    return [(n, BACKGROUND_DIR / info["file"]) for n, info in sorted(catalogue().items())
            if (BACKGROUND_DIR / info["file"]).is_file()]


def _log_uniform(rng, r):
    lo, hi = float(r[0]), float(r[1])
    return lo if lo == hi else float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def draw_background(rng, weights, n_photo, n_user):
    """A sample's background: None (the HDRI itself) or {"kind", "image" (index among that
    kind), "zoom", "centre" (2,), "luminance_ratio", "distance_ratio"}. The kind is drawn by
    ``weights`` ({kind: weight}) among the kinds present (photo: ``n_photo`` > 0, user:
    ``n_user`` > 0); all weights 0 among them -> the HDRI."""
    present = [("hdri", 1), ("photo", n_photo), ("user", n_user)]
    kinds = [k for k, n in present if n > 0]
    w = np.array([max(float(weights.get(k, 0.0)), 0.0) for k in kinds])
    u = float(rng.uniform())
    if w.sum() <= 0:
        return None
    cdf = np.cumsum(w) / w.sum()
    kind = kinds[min(int(np.searchsorted(cdf, u, side="right")), len(kinds) - 1)]
    if kind == "hdri":
        return None
    n = dict(present)[kind]
    return {"kind": kind, "image": int(rng.integers(n)),
            "zoom": float(rng.uniform(*ZOOM)),
            "centre": [float(x) for x in rng.uniform(0, 1, 2)],
            "luminance_ratio": _log_uniform(rng, LUMINANCE_RATIO),
            "distance_ratio": _log_uniform(rng, DISTANCE_RATIO)}


def defocus_sigma_px(focal_mm, f_stop, focus_m, distance_ratio, sensor_mm, width_px):
    """Gaussian sd (pixels) of the blur of a plane ``distance_ratio`` × ``focus_m`` away when
    a thin lens of ``focal_mm`` at ``f_stop`` focuses at ``focus_m``: the circle of
    confusion ``c = f² / (N (d - f)) · (1 - 1/ratio)`` on a sensor ``sensor_mm`` wide
    spanning ``width_px``, as the sd of a uniform disc of diameter c (c / (2√2))."""
    f = float(focal_mm) / 1000.0
    d = max(float(focus_m), 1.01 * f)
    c = f * f / (float(f_stop) * (d - f)) * (1.0 - 1.0 / max(float(distance_ratio), 1.0))
    return float(c * 1000.0 / float(sensor_mm) * float(width_px) / (2.0 * math.sqrt(2.0)))


def _box_blur_axis(img, r, axis):
    """Mean over a window of 2r + 1 along ``axis`` (edges extended)."""
    if r <= 0:
        return img
    pad = [(0, 0)] * img.ndim
    pad[axis] = (r + 1, r)
    c = np.cumsum(np.pad(img, pad, mode="edge"), axis=axis)
    n = img.shape[axis]
    hi = np.take(c, np.arange(2 * r + 1, 2 * r + 1 + n), axis=axis)
    lo = np.take(c, np.arange(0, n), axis=axis)
    return (hi - lo) / (2 * r + 1)


def _gauss_axis(img, sigma, axis):
    r = int(math.ceil(3.0 * sigma))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    pad = [(0, 0)] * img.ndim
    pad[axis] = (r, r)
    p = np.pad(img, pad, mode="edge")
    n = img.shape[axis]
    out = np.zeros_like(img)
    for i, w in enumerate(k):
        out += w * np.take(p, np.arange(i, i + n), axis=axis)
    return out


def gaussian_blur(img, sigma):
    """Gaussian blur of sd ``sigma`` pixels (edges extended): an exact kernel up to
    sigma 4, three box passes per axis above. img (H, W, C) -> same shape."""
    img = np.asarray(img, dtype=np.float64)
    if sigma < 0.2:
        return img
    if sigma <= 4.0:
        return _gauss_axis(_gauss_axis(img, sigma, 0), sigma, 1)
    # three boxes of width w = 2 r + 1 have variance (w² - 1) / 4
    r = int(round((math.sqrt(4.0 * sigma * sigma + 1.0) - 1.0) / 2.0))
    out = img
    for axis in (0, 1):
        for _ in range(3):
            out = _box_blur_axis(out, r, axis)
    return out


def crop_box(image_size, frame_size, zoom, centre):
    """(x0, y0, x1, y1) in image pixels: the crop with the frame's aspect, 1/zoom of the
    image's fitting extent, placed at ``centre`` (fractions of the free range)."""
    iw, ih = image_size
    fw, fh = frame_size
    fa, ia = fw / fh, iw / ih
    cw, ch = (ih * fa, ih) if ia > fa else (iw, iw / fa)
    cw, ch = cw / float(zoom), ch / float(zoom)
    x0 = (iw - cw) * float(centre[0])
    y0 = (ih - ch) * float(centre[1])
    return (x0, y0, x0 + cw, y0 + ch)


def resample(img, box, size, sigma_px=0.0):
    """The crop ``box`` of img (H, W, C) at ``size`` (w, h) pixels, blurred by ``sigma_px``
    frame pixels (plus what keeps a reduction from aliasing), bilinear. Returns (h, w, C)."""
    w, h = int(size[0]), int(size[1])
    x0, y0, x1, y1 = box
    scale = (x1 - x0) / w  # image pixels per frame pixel
    anti_alias = 0.5 * scale if scale > 1 else 0.0
    sigma = math.hypot(sigma_px * scale, anti_alias)
    # only the crop and the margin its blur reads
    m = int(math.ceil(3.0 * sigma)) + 2
    H, W = img.shape[:2]
    cx0, cy0 = max(int(x0) - m, 0), max(int(y0) - m, 0)
    cx1, cy1 = min(int(math.ceil(x1)) + m, W), min(int(math.ceil(y1)) + m, H)
    blurred = gaussian_blur(img[cy0:cy1, cx0:cx1], sigma)
    xs = x0 - cx0 + (np.arange(w) + 0.5) * (x1 - x0) / w - 0.5
    ys = y0 - cy0 + (np.arange(h) + 0.5) * (y1 - y0) / h - 0.5
    H, W = blurred.shape[:2]
    xs, ys = np.clip(xs, 0, W - 1), np.clip(ys, 0, H - 1)
    xi, yi = np.minimum(xs.astype(int), W - 2 if W > 1 else 0), \
        np.minimum(ys.astype(int), H - 2 if H > 1 else 0)
    fx, fy = (xs - xi)[None, :, None], (ys - yi)[:, None, None]
    x1i, y1i = np.minimum(xi + 1, W - 1), np.minimum(yi + 1, H - 1)
    a = blurred[yi][:, xi] * (1 - fx) + blurred[yi][:, x1i] * fx
    b = blurred[y1i][:, xi] * (1 - fx) + blurred[y1i][:, x1i] * fx
    return a * (1 - fy) + b * fy


def compose(img, frame_size, draw, reference_luminance, sigma_px, gain_error=None):
    """The background of a sample at ``frame_size`` (w, h): crop + defocus ``sigma_px`` +
    white-balance error (3,) (luminance kept) + gain so its mean linear luminance is
    ``draw["luminance_ratio"]`` × ``reference_luminance`` (the hand's metered luminance).
    img (H, W, 3) linear -> ((h, w, 3) linear, info for the annotation)."""
    box = crop_box((img.shape[1], img.shape[0]), frame_size, draw["zoom"], draw["centre"])
    out = resample(img, box, frame_size, sigma_px)
    g = np.ones(3) if gain_error is None else np.asarray(gain_error, dtype=np.float64)
    g = g / float(g @ LUMINANCE)
    out = out * g
    mean = float((out @ LUMINANCE).mean())
    target = float(draw["luminance_ratio"]) * float(reference_luminance)
    gain = target / mean if mean > 1e-6 else 1.0
    out = out * gain
    return out, {"crop_px": [round(float(v), 2) for v in box],
                 "blur_px": round(float(sigma_px), 3), "gain": round(gain, 5),
                 "mean_luminance": round(float((out @ LUMINANCE).mean()), 6),
                 "reference_luminance": round(float(reference_luminance), 6),
                 "white_balance_error": [round(float(x), 5) for x in g]}
