"""Exposure metered on the hand: a small, cheap pre-pass render measures the hand's mean
linear luminance and its mean albedo (Cycles' Diffuse Color pass), and the scene's light
(world strength and the extra light's power) is scaled so that the final render's hand
luminance equals ``nimble_addon.capture.exposure_target`` (the key a meter reads off an 18 %
grey card, times the hand's albedo, inside the job's range). ``read_hand_luminance`` measures
the final render the same way.
"""

import math
from pathlib import Path

import numpy as np

import bpy

from ..nimble_addon import capture as cap
from ..nimble_addon import dataset as ds
from ..nimble_addon import exr_passes
from ..nimble_addon.pass_index import skin_mask
from . import world as rworld


def read_layers(path):
    """{"combined" (H, W, 3), "albedo" (H, W, 3) or None, "index" (H, W)} from a multilayer
    EXR that Blender wrote (top row first)."""
    import OpenEXR  # deferred: only EXR passes need it (not in a stock Blender)

    if bpy.app.version < (5, 0, 0):  # Blender 4.x writes one part: rewrite it as 5.x does
        exr_passes.to_pass_parts(path)
    out = {"combined": None, "albedo": None, "index": None}
    with OpenEXR.File(str(path), separate_channels=True) as f:
        for part in f.parts:
            ch = part.channels
            for name, c in ch.items():
                px = np.asarray(c.pixels, dtype=np.float64)
                if name.endswith(".Combined.R"):
                    out["combined"] = np.stack([px] + [np.asarray(ch[name[:-1] + k].pixels)
                                                       for k in "GB"], -1)
                elif name.endswith(".Diffuse Color.R"):
                    out["albedo"] = np.stack([px] + [np.asarray(ch[name[:-1] + k].pixels)
                                                     for k in "GB"], -1)
                elif name.endswith(".Object Index.X"):
                    out["index"] = np.rint(px).astype(np.int64)
    return out


def _settings(scene):
    c, r, vl = scene.cycles, scene.render, scene.view_layers[0]
    return ({k: getattr(c, k) for k in ("samples", "use_denoising", "use_adaptive_sampling")},
            {k: getattr(r, k) for k in ("resolution_percentage", "filepath",
                                        "use_file_extension")},
            {k: getattr(vl, k) for k in ("use_pass_object_index", "use_pass_diffuse_color")})


def _restore(scene, saved):
    for target, values in zip((scene.cycles, scene.render, scene.view_layers[0]), saved):
        for k, v in values.items():
            setattr(target, k, v)


def use_multilayer_exr(scene):
    """Render output: 32-bit multilayer EXR, ZIP (``media_type`` exists from Blender 5.0)."""
    s = scene.render.image_settings
    if hasattr(s, "media_type"):
        s.media_type = "MULTI_LAYER_IMAGE"
    s.file_format = "OPEN_EXR_MULTILAYER"
    s.color_depth = "32"
    s.exr_codec = "ZIP"


def prepass(scene, out_path, pixels=64, samples=8):
    """Render the scene small and fast into a temporary of ``out_path`` (named after the
    sample, so clean-up after a crash finds it); -> (hand mean luminance, hand mean albedo,
    hand pixel count). The scene's settings are restored."""
    saved = _settings(scene)
    r = scene.render
    tmp = ds.temp_path(Path(out_path))
    try:
        scene.cycles.samples = int(samples)
        scene.cycles.use_denoising = False
        scene.cycles.use_adaptive_sampling = False
        r.resolution_percentage = max(1, min(100, math.ceil(
            100 * pixels / max(r.resolution_x, r.resolution_y))))
        vl = scene.view_layers[0]
        vl.use_pass_object_index = True
        vl.use_pass_diffuse_color = True
        use_multilayer_exr(scene)
        r.filepath = str(tmp)
        r.use_file_extension = False
        bpy.ops.render.render(write_still=True)
        layers = read_layers(tmp)
    finally:
        tmp.unlink(missing_ok=True)
        _restore(scene, saved)
    mask = skin_mask(layers["index"])
    lum = cap.mean_luminance(layers["combined"], mask)
    albedo = cap.mean_luminance(layers["albedo"], mask) if layers["albedo"] is not None \
        else float("nan")
    return lum, albedo, int(mask.sum())


def scale_light(scene, factor, light_name):
    """Multiply the world's Background strength and the extra light's power by ``factor``."""
    rworld.set_background_strength(scene, rworld.background_strength(scene) * factor)
    obj = scene.objects.get(light_name)
    if obj is not None and not obj.hide_render:
        obj.data.energy *= factor


#: Occluders may hide at most this share of the hand's pixels (the rest are removed).
MAX_OCCLUDED = 0.5


def meter(scene, out_path, draw, spec, light_name, occluders=()):
    """Meter the hand and scale the light so its luminance meets the target. ``draw``:
    capture.draw_exposure's dict; ``spec``: the job's exposure table; ``occluders``: their
    objects, removed last first while they hide more than MAX_OCCLUDED of the hand.
    ``out_path``: the pre-pass renders into temporaries of it (e.g. ``<id>.exposure.exr``).
    Returns the annotation's ``exposure`` dict (without the final measurement) and the
    occluders kept."""
    occluders = list(occluders)
    px, n_spp = spec["prepass_pixels"], spec["prepass_samples"]
    lum, albedo, n = prepass(scene, out_path, px, n_spp)
    if occluders:
        for o in occluders:
            o.hide_render = True
        _, _, n_free = prepass(scene, out_path, px, 1)
        for o in occluders:
            o.hide_render = False
        while occluders and n < (1.0 - MAX_OCCLUDED) * n_free:
            occluders.pop().hide_render = True
            lum, albedo, n = prepass(scene, out_path, px, n_spp)
    out, kept = _meter_result(scene, draw, spec, light_name, lum, albedo, n), occluders
    return out, kept


def _meter_result(scene, draw, spec, light_name, lum, albedo, n):
    if not (n > 0 and math.isfinite(lum) and lum > 0):
        return dict(draw, metered=False, scale=1.0, prepass_pixels=n)
    if not (math.isfinite(albedo) and albedo > 0):
        albedo = 0.3
    target = cap.exposure_target(draw["key"], albedo, spec["hand_luminance"],
                                 spec["albedo_weight"])
    factor = target / lum
    scale_light(scene, factor, light_name)
    return dict(draw, metered=True, prepass_luminance=round(lum, 6),
                hand_albedo=round(albedo, 6), target=round(target, 6),
                scale=round(factor, 6), prepass_pixels=n,
                hand_luminance_range=list(spec["hand_luminance"]))


def read_hand_luminance(exr_path):
    """(mean linear luminance of the skin's pixels, pixel count) of a rendered EXR that holds
    the Combined and Object Index layers."""
    layers = read_layers(exr_path)
    if layers["index"] is None or layers["combined"] is None:
        return float("nan"), 0
    mask = skin_mask(layers["index"])
    return cap.mean_luminance(layers["combined"], mask), int(mask.sum())
