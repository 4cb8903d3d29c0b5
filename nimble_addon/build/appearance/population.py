"""The synthetic texture population: who the hands are, and their three maps.

Population design (``sample_population``): Fitzpatrick types I-VI in equal numbers, sexes
alternating, ages stratified over 18-85 within each type. Each hand's parameters (melanin,
eumelanin share, palm/knuckle melanin ratios, blood, oxygenation, vein prominence, freckles,
age spots, crease/wrinkle depths, oiliness ...) are drawn from ranges conditioned on type, sex
and age; see ``_individual``.

Maps (``HandMapper.maps``): per texel, chromophore fields are built from the anatomical region
masks and fixed noise/spot layouts, then turned into colour through a per-hand lookup table of
the spectral model (``spectral.reflectance`` over melanin × blood × oxygenation for three
epidermis kinds: dorsal, palmar (thick stratum corneum, carotene), nail plate); relief is a
weighted sum of the fixed height layers (``relief``); specular level from regions and oiliness.
"""

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from . import relief as rf
from . import spectral as sp

#: Dorsal melanin and eumelanin share per type, and the palm's melanin relative to the dorsum's,
#: chosen so that each type's hand falls in its ITA° class (Chardon et al. 1991; Del Bino et al.
#: 2006: > 55° I, 41-55 II, 28-41 III, 10-28 IV, -30-10 V, < -30 VI) measured as the dataset
#: benchmark does (the median colour over the skin's vertices, palm included), with L* of that
#: median from ~74 (type I) down to ~31 (type VI) and the dorsum of type VI at L* ~25-30. The
#: types are spaced so that the population's first diffuse component is close to evenly
#: filled: α ~ N(0, 1) then meets every type in roughly its population share. The eumelanin
#: share is a fitting parameter of this two-layer model (with the published absorption spectra
#: alone, dark skin would come out grey, a* < 6), not a measured pheomelanin content.
FITZPATRICK_MELANIN = ((0.008, 0.015), (0.02, 0.036), (0.042, 0.065), (0.075, 0.11),
                       (0.16, 0.26), (0.38, 0.56))
EUMELANIN_RATIO = ((0.45, 0.6), (0.5, 0.65), (0.55, 0.7), (0.6, 0.72), (0.55, 0.68),
                   (0.45, 0.6))
PALM_RATIO = ((0.6, 0.8), (0.55, 0.7), (0.4, 0.55), (0.3, 0.4), (0.22, 0.32), (0.28, 0.38))


def _individual(rng, ftype, sex, age):
    k = ftype - 1
    a01 = (age - 18.0) / 67.0
    lu = lambda lo, hi: float(np.exp(rng.uniform(np.log(lo), np.log(hi))))  # noqa: E731
    un = lambda lo, hi: float(rng.uniform(lo, hi))  # noqa: E731
    male = sex == "M"
    mel = lu(*FITZPATRICK_MELANIN[k]) * (1.08 if male else 1.0)
    return {
        "fitzpatrick": ftype,
        "sex": sex,
        "age": float(age),
        "age01": float(a01),
        "melanin": mel,
        "eumelanin_ratio": un(*EUMELANIN_RATIO[k]),
        "palm_ratio": un(*PALM_RATIO[k]),
        "knuckle_ratio": 1.04 + 0.045 * k + un(-0.02, 0.06),
        "crease_melanin": 0.25 * max(k - 1, 0) / 4 + un(0, 0.04),
        "blood": lu(0.025, 0.05) * (1.1 if male else 0.95) * (1 - 0.2 * a01),
        "oxygenation": un(0.65, 0.85),
        "epi_mm": 0.095 - 0.025 * a01 + un(-0.008, 0.008),
        "carotene": un(2.0, 8.0),
        "dorsal_carotene": un(1.0, 3.0),
        "vein": float(
            np.clip(un(0.3, 1.0) * (0.55 + 0.9 * a01) * (1.15 if male else 0.85), 0, 1.3)
        ),
        "freckles": un(0.3, 1.0) if k <= 1 else (un(0.0, 0.3) if k == 2 else 0.0),
        "freckle_mix": rng.dirichlet(np.ones(3)).tolist(),
        "age_spots": float(np.clip((age - 50) / 30, 0, 1)) * un(0.5, 1.0) if k <= 2 else 0.0,
        "age_spot_mix": rng.dirichlet(np.ones(2)).tolist(),
        "mottle": un(0.015, 0.04),
        "redness": un(-0.15, 0.25),
        "relief": _relief_weights(rng, a01, male),
        "oil": un(0.25, 0.42) * (1 - 0.35 * a01) * (1.1 if male else 1.0),
        "palm_oil": un(0.3, 0.9),
        "tip_oil": un(0.2, 0.8),
        "knuckle_dry": un(0.25, 0.6) * (0.8 + 0.4 * a01),
        "nail_gloss": un(0.85, 1.0),
        "dorsal_dry": un(0.0, 0.3),
        "oil_pattern": [un(-0.25, 0.25), un(-0.25, 0.25), un(-0.25, 0.25)],
    }


def _relief_weights(rng, a01, male):
    """Per-layer relief weights: the age trend times independent per-hand factors."""
    un = lambda lo, hi: float(rng.uniform(lo, hi))  # noqa: E731
    crease = (0.7 + 0.8 * a01) * un(0.85, 1.15)  # a hand's overall crease depth
    knuck = (0.45 + 1.4 * a01) * un(0.8, 1.2)
    w = {}
    for name in ("crease_distal_transverse", "crease_proximal_transverse", "crease_thenar",
                 "crease_wrist", "flexion_mcp", "flexion_pip", "flexion_dip"):
        w[name] = crease * un(0.6, 1.4)
    for name in ("knuckle_mcp", "knuckle_pip", "knuckle_dip"):
        w[name] = knuck * un(0.6, 1.4)
    w.update({
        "fine": (0.35 + 1.5 * a01) * un(0.8, 1.2),
        "pores": un(0.7, 1.1) * (1.2 if male else 1.0),
        "prints": (1.1 - 0.4 * a01) * un(0.9, 1.1),
        "nail": un(0.6, 1.4),
        "nail_ridges": 0.3 + 1.2 * a01,
    })
    return w


def sample_population(n=42, seed=0):
    """n hands (multiple of 6 recommended) -> list of parameter dicts."""
    rng = np.random.default_rng(seed)
    per_type = int(np.ceil(n / 6))
    out = []
    for i in range(n):
        ftype = 1 + i % 6
        slot = i // 6
        age = 18 + (slot + rng.uniform(0.1, 0.9)) * 67.0 / per_type
        sex = "F" if (i // 6 + i) % 2 == 0 else "M"
        out.append(_individual(rng, ftype, sex, min(age, 85.0)))
    return out


# ---------------------------------------------------------------------------- colour LUT
LUT_MEL = np.geomspace(0.002, 0.8, 30)
LUT_BLOOD = np.geomspace(0.001, 0.25, 16)
LUT_SO2 = np.linspace(0.15, 0.95, 5)


def colour_lut(ind, kind):
    """Linear sRGB LUT (30, 16, 5, 3) over (melanin, blood, SO2) for one hand and one
    epidermis kind ('dorsal', 'palmar', 'nail')."""
    m, b, s = np.meshgrid(LUT_MEL, LUT_BLOOD, LUT_SO2, indexing="ij")
    base = dict(melanin=m, blood=b, oxygenation=s, eumelanin_ratio=ind["eumelanin_ratio"])
    if kind == "dorsal":
        p = sp.SkinParams(epi_mm=ind["epi_mm"], epi_scatter=1.5, carotene=ind["dorsal_carotene"],
                          **base)
    elif kind == "palmar":
        p = sp.SkinParams(epi_mm=0.22, epi_scatter=0.8, carotene=ind["carotene"], **base)
    elif kind == "vein":  # dorsal skin over a vein ~0.7 mm deep
        p = sp.SkinParams(epi_mm=ind["epi_mm"], epi_scatter=1.5, vein_mm=0.7 - 0.25 * ind["age01"],
                          carotene=ind["dorsal_carotene"], **base)
    else:  # nail plate over the nail bed: thick, weakly scattering keratin, little melanin
        p = sp.SkinParams(epi_mm=0.5, epi_scatter=0.35, carotene=1.0, dermis_scatter=0.8, **base)
    return sp.skin_rgb(p)


def _lut_lookup(lut, mel, blood, so2):
    ci = np.interp(np.log(mel), np.log(LUT_MEL), np.arange(len(LUT_MEL)))
    cj = np.interp(np.log(blood), np.log(LUT_BLOOD), np.arange(len(LUT_BLOOD)))
    ck = np.interp(so2, LUT_SO2, np.arange(len(LUT_SO2)))
    coords = np.stack([ci, cj, ck])
    return np.stack([ndimage.map_coordinates(lut[..., c], coords, order=1, mode="nearest")
                     for c in range(3)], -1)


# ---------------------------------------------------------------------------- maps
#: Linear sRGB albedo of the nail keratin itself: the lunula's pale matrix (sRGB ~ (0.78,
#: 0.71, 0.69)) and the free edge's ivory (sRGB ~ (0.85, 0.82, 0.76)), for type I.
LUNULA_RGB = np.array([0.57, 0.46, 0.43])
FREE_EDGE_RGB = np.array([0.70, 0.64, 0.54])
#: Per Fitzpatrick type (I..VI): the keratin's own brightness (the plate of dark skin carries a
#: little melanin, so its free edge is greyish ivory rather than white) and how much of the
#: skin beneath shows through the free edge (it is translucent, not paint).
KERATIN_BRIGHTNESS = (1.0, 0.95, 0.86, 0.74, 0.6, 0.5)
FREE_EDGE_TRANSLUCENCY = 0.35
#: How far the lunula's colour replaces the nail bed's (it is a faint crescent, mostly hidden
#: under the proximal fold on the long fingers).
LUNULA_OPACITY = 0.35
#: Melanin of the nail bed relative to the skin's, and its rise towards the plate's lateral and
#: proximal borders on dark skin (the pinkish-brown bed darkens at its edges).
NAIL_BED_MELANIN = 0.12
NAIL_RIM_MELANIN = (0.0, 0.0, 0.4, 1.0, 1.8, 2.6)


def nail_keratin_rgb(ftype):
    """Linear sRGB (3,) of the lunula and of the free edge's keratin for a Fitzpatrick type."""
    f = KERATIN_BRIGHTNESS[ftype - 1]
    grey = np.array([1.0, 0.99, 0.97])  # the pigmented keratin loses a little of its warmth
    return LUNULA_RGB * f, FREE_EDGE_RGB * f * (grey if ftype >= 4 else 1.0)


def _spots(shape, texel_mm, mask, rng, density_per_mm2, radius_mm):
    """Blob layout: Gaussian spots of the given mm radius on mask texels, peak ~1."""
    tm = float(np.median(texel_mm[mask]))
    p = density_per_mm2 * tm * tm
    imp = (rng.random(shape) < p) & mask
    imp = imp * rng.uniform(0.5, 1.0, shape)
    sig = radius_mm / tm
    out = ndimage.gaussian_filter(imp.astype(np.float64), sig) * (2 * np.pi * sig * sig)
    return np.clip(out, 0, 1.2)


def vein_curves(an):
    """Dorsal venous network in palm-frame coordinates (palm lengths): list of (n, 2)."""
    q = an.frame.coords(an.joints)[:, :2]
    mcp = [q[6], q[11], q[16], q[21]]
    arch_y = 0.45
    curves = []
    for a, b in zip(mcp[:-1], mcp[1:]):
        web = 0.5 * (a + b)
        curves.append([(web[0], web[1] - 0.06), (web[0] * 0.9, 0.7), (web[0] * 0.8, arch_y)])
    curves.append([(mcp[3][0] - 0.02, arch_y - 0.1), (-0.1, arch_y + 0.02), (0.15, arch_y + 0.02),
                   (q[2][0] - 0.12, arch_y + 0.05)])
    curves.append([(q[2][0] - 0.12, arch_y + 0.05), (0.2, 0.2), (0.18, -0.05), (0.16, -0.3)])
    curves.append([(mcp[3][0] - 0.02, arch_y - 0.1), (-0.33, 0.15), (-0.3, -0.1), (-0.28, -0.3)])
    return [rf._catmull_rom(c) for c in curves]


def vein_layer(an, mask):
    from scipy.spatial import cKDTree

    wobble = rf.sine_noise(an._pos, 15.0, seed=41) * 0.015
    w = (1 - an.palmar) * (an.q[..., 1] < 0.95)
    idx = np.nonzero(mask & (w > 0.05))
    pts = an.q[..., :2][idx] + wobble[idx][:, None]
    v = np.zeros(an.bone.shape)
    for i, c in enumerate(vein_curves(an)):
        dist, _ = cKDTree(c).query(pts)
        sigma = (1.6 if i >= 4 else 1.1) / an.frame.length
        v[idx] = np.maximum(v[idx], np.exp(-0.5 * (dist / sigma) ** 2))
    return v * w


def nail_rim(nail, texel_mm):
    """Weight (H, W) of the nail plate's outer ~1 mm (lateral and proximal borders)."""
    tm = float(np.median(texel_mm))
    inner = ndimage.gaussian_filter(nail, 0.8 / tm)
    return nail * (1 - np.clip((inner - 0.55) / 0.35, 0, 1))


@dataclass
class Context:
    """Everything fixed across hands, at the map resolution."""

    raster: object
    anatomy: object
    regions: dict
    layers: dict
    grads: dict
    fields: dict


def build_context(raster, an, regions, seed=0):
    rng = np.random.default_rng(seed + 1000)
    layers = rf.build_layers(raster, an, regions)
    grads = {k: rf.tangent_gradients(raster, v) for k, v in layers.items()}
    mask = raster.mask
    dors = (1 - an.palmar) > 0.5
    fields = {
        "mottle1": rf.sine_noise(an._pos, 9.0, seed=31),
        "mottle2": rf.sine_noise(an._pos, 14.0, seed=32),
        "vein": vein_layer(an, mask),
        "freckles": [
            _spots(mask.shape, an.texel_mm, mask & dors, rng, 0.02, 0.45) for _ in range(3)
        ],
        "age_spots": [
            _spots(mask.shape, an.texel_mm, mask & dors, rng, 0.0015, 1.6) for _ in range(2)
        ],
        "crease": np.clip(-sum(layers[k] for k in rf.CREASE_LAYERS) / 0.22, 0, 1),
        "oil": [rf.sine_noise(an._pos, 30.0, n_terms=8, seed=50 + i) for i in range(3)],
        "pores": np.clip(-layers["pores"] / 0.028, 0, 1),
        "nail_rim": nail_rim(regions["nail"], an.texel_mm[mask]),
    }
    fields = {k: ([raster.dilate(x).astype(np.float32) for x in v] if isinstance(v, list)
                  else raster.dilate(v).astype(np.float32)) for k, v in fields.items()}
    return Context(raster, an, regions, layers, grads, fields)


def hand_maps(ctx, ind):
    """One hand's maps: {"diffuse", "normal", "spec"}: (H, W, 3) float32 in [0, 1]."""
    r, reg, fl = ctx.regions, ctx.regions, ctx.fields
    mask = ctx.raster.mask
    palm = reg["palm"]
    nail = reg["nail"]
    kn = np.clip(reg["knuckle"][0] * 0.5 + reg["knuckle"][1] + reg["knuckle"][2] * 0.7, 0, 1)
    freck = sum(w * f for w, f in zip(ind["freckle_mix"], fl["freckles"]))
    spots = sum(w * f for w, f in zip(ind["age_spot_mix"], fl["age_spots"]))
    fold = reg["nail_fold"]
    # a crease is a fold of the same skin: at most ~+30 % melanin (pigmented palmar creases of
    # dark skin), never a drawn line
    log_m = (np.log(ind["melanin"]) + palm * np.log(ind["palm_ratio"])
             + kn * np.log(ind["knuckle_ratio"]) + ind["mottle"] * fl["mottle1"]
             + ind["freckles"] * freck * np.log(3.0) + ind["age_spots"] * spots * np.log(2.6)
             + fl["crease"] * palm * np.log(1 + ind["crease_melanin"])
             + fold * np.log(1.15) + nail * np.log(NAIL_BED_MELANIN)
             + fl["nail_rim"] * (1 - reg["free_edge"])
             * np.log1p(NAIL_RIM_MELANIN[ind["fitzpatrick"] - 1]))
    # redness: knuckles, fingertips, palm, the nail folds
    log_b = (np.log(ind["blood"]) + r["pad"] * np.log(1.7) + palm * np.log(1.8)
             + r["fingertip"] * (1 - nail) * np.log(1.35) + fold * np.log(1.5)
             + nail * np.log(3.0) + kn * np.log(1.6)
             + 0.1 * fl["mottle2"] + ind["redness"] * palm)
    so2 = np.clip(ind["oxygenation"] + 0.08 * r["pad"] + 0.05 * nail, 0.15, 0.95)
    m, b, s = np.exp(log_m[mask]), np.exp(log_b[mask]), so2[mask]
    w_nail = nail[mask][:, None]
    w_palm = (palm[mask] * (1 - nail[mask]))[:, None]
    w_vein = np.clip(ind["vein"] * fl["vein"][mask], 0, 1)[:, None] * (1 - w_nail - w_palm)
    rgb = ((1 - w_nail - w_palm - w_vein) * _lut_lookup(colour_lut(ind, "dorsal"), m, b, s)
           + w_vein * _lut_lookup(colour_lut(ind, "vein"), m, b, s)
           + w_palm * _lut_lookup(colour_lut(ind, "palmar"), m, b, s)
           + w_nail * _lut_lookup(colour_lut(ind, "nail"), m, b, s))
    # the lunula (pale, where the matrix shows through) and the free edge (opaque, slightly
    # translucent keratin: ivory over the skin beneath it, greyer on dark skin) replace the
    # nail bed's colour
    lunula_rgb, keratin_rgb = nail_keratin_rgb(ind["fitzpatrick"])
    beneath = _lut_lookup(colour_lut(ind, "dorsal"), np.exp(np.log(m) - np.log(NAIL_BED_MELANIN)
                                                            * nail[mask]), b, s)
    free_rgb = (1 - FREE_EDGE_TRANSLUCENCY) * keratin_rgb + FREE_EDGE_TRANSLUCENCY * beneath
    w_lun = (LUNULA_OPACITY * reg["lunula"][mask])[:, None]
    w_free = (0.9 * reg["free_edge"][mask])[:, None]
    rgb = (1 - w_lun - w_free) * rgb + w_lun * lunula_rgb + w_free * free_rgb
    rgb *= (1 - 0.05 * fl["crease"][mask])[:, None]  # cavities read a little darker
    lin = np.zeros(mask.shape + (3,))
    lin[mask] = rgb
    diffuse = sp.srgb_encode(ctx.raster.dilate(lin))

    grad = sum(ind["relief"][k] * ctx.grads[k] for k in rf.LAYERS)
    normal = rf.normal_map(grad)

    fingertip = reg["fingertip"]
    level = (
        ind["oil"]
        * (1 + ind["palm_oil"] * palm + ind["tip_oil"] * fingertip + 0.25 * reg["pad"])
        * (1 - ind["knuckle_dry"] * kn)
        * (1 - 0.35 * fl["crease"])
        * (1 - 0.1 * fl["pores"])
    )
    level = level * (1 - ind["dorsal_dry"] * reg["dorsum"]) * np.exp(
        sum(c * f for c, f in zip(ind["oil_pattern"], fl["oil"])))
    level = level * (1 - 0.4 * reg["nail_fold"])  # cuticles are dry
    gloss = ind["nail_gloss"] * (1 - 0.35 * reg["free_edge"])
    level = (1 - nail) * level + nail * gloss
    spec = np.repeat(np.clip(level, 0, 1)[..., None], 3, -1)
    return {"diffuse": diffuse.astype(np.float32), "normal": normal.astype(np.float32),
            "spec": spec.astype(np.float32)}
