"""HDRI worlds: the shipped environment maps (``hdri/hdri.json``: the synthetic maps of
scripts/make_hdris.py and the photographed ones of scripts/convert_pmndrs_hdris.py) and the
user's own folders of ``.exr`` / ``.hdr`` files, as a Cycles world with rotation (about z),
strength and white balance.

``strength`` is relative: the world's Background strength is the map's calibrated strength
(``nimble_addon.lighting.calibrated_strength``; it exposes every map alike) times
``strength``. User maps are calibrated in memory when first used (nothing is written next to
them, and nothing into the extension's folder). White balance multiplies the map by the gains
a grey-world auto white balance would apply (``lighting.white_balance_gains``): what a camera
does to the illuminant's colour cast.
"""

import math
from pathlib import Path

import numpy as np

import bpy

from ..nimble_addon import capture, lighting
from ..nimble_addon import hdri as nimble_hdri
from ..nimble_addon.hdri import HDRI_SUFFIXES, HdriError
from ..rig.nodes import node_tree

WORLD_NAME = "NIMBLE World"


def preference_dirs():
    """The folder set in the add-on's preferences (a list of 0 or 1 paths)."""
    package = __package__.rpartition(".")[0]
    addon = bpy.context.preferences.addons.get(package)
    folder = getattr(getattr(addon, "preferences", None), "hdri_folder", "") if addon else ""
    return [bpy.path.abspath(folder)] if folder else []


# The catalogue (bpy-free, nimble_addon/hdri.py) under the names the batch and UI use.
hdri_catalogue = nimble_hdri.full_catalogue
hdri_names = nimble_hdri.all_names
hdri_kinds = nimble_hdri.kinds
user_maps = nimble_hdri.user_maps
backdrop_images = nimble_hdri.backdrop_images


_STATS = {}


def _image(path):
    path = Path(path).resolve()
    for img in bpy.data.images:
        if img.filepath and Path(bpy.path.abspath(img.filepath)).resolve() == path:
            return img
    img = bpy.data.images.load(str(path), check_existing=True)
    img.colorspace_settings.name = "Linear Rec.709"
    return img


def image_stats(img):
    """lighting.map_stats of a loaded Blender image (cached per file and modification time);
    large maps are box-filtered to at most 1024 px wide first."""
    path = Path(bpy.path.abspath(img.filepath)).resolve()
    key = (str(path), path.stat().st_mtime if path.exists() else 0.0)
    if key not in _STATS:
        w, h = img.size
        if w < 2 or h < 1:
            raise HdriError(f"{path}: not a readable image")
        px = np.empty(w * h * img.channels, dtype=np.float32)
        img.pixels.foreach_get(px)
        rgb = px.reshape(h, w, img.channels)[::-1, :, :3].astype(np.float64)
        f = max(1, w // 1024)
        if f > 1:
            hh, ww = h // f * f, w // f * f
            rgb = rgb[:hh, :ww].reshape(hh // f, f, ww // f, f, 3).mean(axis=(1, 3))
        if not np.isfinite(rgb).all():
            rgb = np.nan_to_num(rgb, nan=0.0, posinf=0.0, neginf=0.0)
        try:
            _STATS[key] = lighting.map_stats(rgb)
        except ValueError as exc:
            raise HdriError(f"{path}: {exc}") from None
    return _STATS[key]


def resolve(name, dirs=()):
    """(path, info) of a map: a catalogue name (shipped, in ``dirs`` or in the preferences'
    folder) or a path to an .exr/.hdr file."""
    cat = hdri_catalogue(dirs)
    if name not in cat and "/" in str(name):
        try:
            cat = {**hdri_catalogue(preference_dirs()), **cat}
        except HdriError:
            pass
    if name in cat:
        return cat[name]["path"], cat[name]
    p = Path(str(name)).expanduser()
    if p.suffix.lower() in HDRI_SUFFIXES and p.is_file():
        return p.resolve(), {"path": p.resolve(), "kind": "user", "file": str(p)}
    raise HdriError(f"unknown HDRI {name!r}; available: {sorted(cat)} (or a path to an "
                    ".exr/.hdr)")


def hdri_path(name, dirs=()):
    """(path, calibrated strength) of a map (user maps are calibrated on first use)."""
    path, info = resolve(name, dirs)
    if "strength" in info:
        return path, float(info["strength"])
    return path, float(image_stats(_image(path))["strength"])


def _build_nodes(nt):
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputWorld")
    out.location = (800, 0)
    bg = nt.nodes.new("ShaderNodeBackground")
    bg.name = "NIMBLE Background"
    bg.location = (550, 0)
    wb = nt.nodes.new("ShaderNodeMix")
    wb.name = "NIMBLE White Balance"
    wb.data_type = "RGBA"
    wb.blend_type = "MULTIPLY"
    wb.inputs["Factor"].default_value = 1.0
    wb.location = (300, 0)
    env = nt.nodes.new("ShaderNodeTexEnvironment")
    env.name = "NIMBLE Environment"
    env.location = (50, 0)
    mapping = nt.nodes.new("ShaderNodeMapping")
    mapping.name = "NIMBLE Mapping"
    mapping.location = (-200, 0)
    coord = nt.nodes.new("ShaderNodeTexCoord")
    coord.location = (-400, 0)
    nt.links.new(coord.outputs["Generated"], mapping.inputs["Vector"])
    nt.links.new(mapping.outputs["Vector"], env.inputs["Vector"])
    nt.links.new(env.outputs["Color"], wb.inputs["A"])
    nt.links.new(wb.outputs["Result"], bg.inputs["Color"])
    # The backdrop: an image in screen space (window coordinates) for camera rays only, so the
    # hand is still lit (and reflects) the HDRI.
    mix = nt.nodes.new("ShaderNodeMixShader")
    mix.name = "NIMBLE Backdrop Mix"
    mix.location = (650, -150)
    path = nt.nodes.new("ShaderNodeLightPath")
    path.name = "NIMBLE Light Path"
    path.location = (350, 250)
    bd_coord = nt.nodes.new("ShaderNodeTexCoord")
    bd_coord.name = "NIMBLE Backdrop Coordinates"
    bd_coord.location = (-400, -300)
    bd_map = nt.nodes.new("ShaderNodeMapping")
    bd_map.name = "NIMBLE Backdrop Mapping"
    bd_map.location = (-200, -300)
    bd_img = nt.nodes.new("ShaderNodeTexImage")
    bd_img.name = "NIMBLE Backdrop"
    bd_img.extension = "EXTEND"
    bd_img.location = (50, -300)
    bd_bg = nt.nodes.new("ShaderNodeBackground")
    bd_bg.name = "NIMBLE Backdrop Background"
    bd_bg.location = (350, -300)
    nt.links.new(bd_coord.outputs["Window"], bd_map.inputs["Vector"])
    nt.links.new(bd_map.outputs["Vector"], bd_img.inputs["Vector"])
    nt.links.new(bd_img.outputs["Color"], bd_bg.inputs["Color"])
    nt.links.new(bg.outputs["Background"], mix.inputs[1])
    nt.links.new(bd_bg.outputs["Background"], mix.inputs[2])
    nt.links.new(mix.outputs["Shader"], out.inputs["Surface"])
    mix.inputs["Fac"].default_value = 0.0
    return env


BACKDROP_PIXELS = "NIMBLE Backdrop Pixels"
_LINEAR = {}


def linear_pixels(path):
    """(H, W, 3) float32 linear values of an image file, rows bottom-up (8-bit images are
    decoded from sRGB; float images are taken as linear). The last few are kept."""
    path = Path(path)
    key = (str(path), path.stat().st_mtime_ns)
    if key not in _LINEAR:
        img = bpy.data.images.load(str(path))
        try:
            w, h = img.size
            if w == 0 or h == 0:
                raise HdriError(f"background image {str(path)!r} could not be read")
            px = np.empty(w * h * img.channels, dtype=np.float32)
            img.pixels.foreach_get(px)
            rgb = px.reshape(h, w, img.channels)[..., :3]
            if img.channels < 3:
                rgb = np.repeat(px.reshape(h, w, img.channels)[..., :1], 3, axis=2)
            is_float = img.is_float
        finally:
            bpy.data.images.remove(img)
        if not is_float:
            rgb = capture.srgb_to_linear(rgb)
        while len(_LINEAR) >= 6:
            _LINEAR.pop(next(iter(_LINEAR)))
        _LINEAR[key] = np.ascontiguousarray(rgb, dtype=np.float32)
    return _LINEAR[key]


def set_backdrop(scene, rgb):
    """Show rgb (h, w, 3) linear values, rows bottom-up, pixel for pixel behind the hand
    (camera rays only, so the HDRI still lights the hand; the frame is w × h pixels), or
    with None the HDRI itself."""
    nt = scene.world.node_tree
    mix = nt.nodes["NIMBLE Backdrop Mix"]
    if rgb is None:
        for link in list(mix.inputs["Fac"].links):
            nt.links.remove(link)
        mix.inputs["Fac"].default_value = 0.0
        return
    h, w, _ = rgb.shape
    img = bpy.data.images.get(BACKDROP_PIXELS)
    if img is not None and tuple(img.size) != (w, h):
        bpy.data.images.remove(img)
        img = None
    if img is None:
        img = bpy.data.images.new(BACKDROP_PIXELS, w, h, alpha=False, float_buffer=True)
    img.colorspace_settings.name = "Linear Rec.709"
    rgba = np.ones((h, w, 4), dtype=np.float32)
    rgba[..., :3] = rgb
    img.pixels.foreach_set(rgba.ravel())
    img.update()
    tex = nt.nodes["NIMBLE Backdrop"]
    tex.image = img
    tex.interpolation = "Closest"
    m = nt.nodes["NIMBLE Backdrop Mapping"]
    m.inputs["Scale"].default_value = (1.0, 1.0, 1.0)
    m.inputs["Location"].default_value = (0.0, 0.0, 0.0)
    nt.nodes["NIMBLE Backdrop Background"].inputs["Strength"].default_value = 1.0
    nt.links.new(nt.nodes["NIMBLE Light Path"].outputs["Is Camera Ray"], mix.inputs["Fac"])


def white_balance_gains(name, dirs=(), amount=1.0):
    """(3,) gains for map ``name``: the map's grey-world gains raised to ``amount`` (0 = none,
    1 = full correction), scaled to a maximum of 1 so no channel is boosted past the map."""
    path, info = resolve(name, dirs)
    g = info.get("white_balance")
    if g is None:
        g = image_stats(_image(path))["white_balance"]
    g = np.asarray(g, dtype=np.float64) ** float(amount)
    return g / g.max()


def setup_world(scene, name="studio", rotation_deg=0.0, strength=1.0, white_balance=0.0,
                gain_error=None, dirs=()):
    """Make (or update) the scene's NIMBLE world for HDRI ``name`` (a catalogue name or a
    file path). white_balance: the amount of auto white balance (0 = the map as it is);
    gain_error (3,): the camera's white-balance error, multiplied in. Returns the world."""
    path, base = hdri_path(name, dirs)
    world = bpy.data.worlds.get(WORLD_NAME) or bpy.data.worlds.new(WORLD_NAME)
    nt = node_tree(world)
    env = nt.nodes.get("NIMBLE Environment")
    if env is None or nt.nodes.get("NIMBLE Backdrop Mix") is None:
        env = _build_nodes(nt)
    env.image = _image(path)
    env.interpolation = "Linear"
    nt.nodes["NIMBLE Mapping"].inputs["Rotation"].default_value = (0.0, 0.0,
                                                                  math.radians(rotation_deg))
    gains = white_balance_gains(name, dirs, white_balance) if white_balance else np.ones(3)
    if gain_error is not None:
        gains = gains * np.asarray(gain_error, dtype=np.float64)
        gains = gains / gains.max()
    # The gains' maximum is 1; renormalize the strength so the luminance stays calibrated.
    lum = float(gains @ lighting.LUMINANCE)
    nt.nodes["NIMBLE White Balance"].inputs["B"].default_value = (*gains.tolist(), 1.0)
    nt.nodes["NIMBLE Background"].inputs["Strength"].default_value = \
        base * float(strength) / lum
    world["nimble_hdri"] = str(name)
    world["nimble_hdri_rotation"] = float(rotation_deg)
    world["nimble_hdri_strength"] = float(strength)
    world["nimble_white_balance"] = gains.tolist()
    scene.world = world
    return world


def background_strength(scene):
    """The world's current Background strength."""
    return float(scene.world.node_tree.nodes["NIMBLE Background"].inputs["Strength"]
                 .default_value)


def set_background_strength(scene, value):
    scene.world.node_tree.nodes["NIMBLE Background"].inputs["Strength"].default_value = \
        float(value)
