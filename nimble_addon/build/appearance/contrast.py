"""Feature contrast of diffuse maps: how much darker a crease is than the palm beside it, and
how the nail plate stands out from the skin around it (linear luminance ratios).

``contrast_masks`` picks the texels from the geometry (crease cores and the palm skin 1.5-4 mm
beside them; the nail plate without lunula and free edge, and the dorsal skin of the distal
phalanx around it); ``feature_contrast`` measures one diffuse map with them.
"""

import numpy as np
from scipy import ndimage

from . import relief as rf
from . import spectral as sp
from .anatomy import DISTAL_BONES, in_bones


def crease_field(an, mask):
    """Crease strength (H, W) in [0, 1] of the palm and flexion creases (1 = the fold's core)."""
    sel = np.ones(mask.shape, bool)
    h = sum(rf.layer_palm_creases(an, mask).values()) + rf.layer_flexion(an, sel).sum(0)
    return np.clip(-h / 0.22, 0, 1)


def contrast_masks(an, regions, mask):
    """{"crease", "crease_skin", "nail", "nail_skin"}: (H, W) bool texel sets."""
    tm = float(np.median(an.texel_mm[mask]))
    crease = crease_field(an, mask)
    palm = (regions["palm"] > 0.8) & mask
    near = ndimage.gaussian_filter((crease > 0.5).astype(float), 2.5 / tm) > 0.02
    nail = regions["nail"]
    nail_core = (nail > 0.9) & (regions["lunula"] < 0.1) & (regions["free_edge"] < 0.1) & mask
    around = ndimage.binary_dilation(nail > 0.5, iterations=max(1, int(round(2.5 / tm))))
    nail_skin = (around & (nail < 0.05) & (regions["nail_fold"] < 0.3) & in_bones(an, DISTAL_BONES)
                 & (regions["dorsum"] > 0.8) & mask)
    return {
        "crease": (crease > 0.6) & palm,
        "crease_skin": near & (crease < 0.03) & palm,
        "nail": nail_core,
        "nail_skin": nail_skin,
    }


def feature_contrast(diffuse_srgb, masks):
    """Diffuse map (H, W, 3) sRGB-encoded -> {"crease": Y(crease) / Y(palm beside it),
    "nail": Y(nail plate) / Y(skin around it)} (mean linear luminances)."""
    y = sp.luminance(sp.srgb_decode(np.asarray(diffuse_srgb, dtype=np.float64)))

    def mean(m):
        return float(y[m].mean())

    return {"crease": mean(masks["crease"]) / mean(masks["crease_skin"]),
            "nail": mean(masks["nail"]) / mean(masks["nail_skin"])}
