"""Render presets (``render_presets/<name>.json``): Cycles samples, OIDN denoising,
resolution, light paths and colour management, applied to a scene.

A preset file holds ``resolution`` [W, H] and tables named after the scene structs they set:
``render`` (scene.render), ``cycles`` (scene.cycles), ``view_settings``, ``display_settings``;
and optionally ``capture``, the camera effects of a batch (``nimble_addon.capture``; a job's
``capture`` table overrides them key by key).
Reading checks the file with ``nimble_addon.dataset.Preset`` (the job's rules for the
resolution, samples and capture) and needs no bpy; ``apply_preset`` does.
"""

from pathlib import Path

from ..nimble_addon import dataset as ds

PRESET_DIR = Path(__file__).resolve().parents[1] / "render_presets"
_SECTIONS = ("render", "cycles", "view_settings", "display_settings")


class PresetError(ds.JobError):
    pass


def preset_names():
    """Names of the shipped presets (sorted)."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.json"))


def load_preset(name_or_path):
    """A preset by name (shipped) or by the path of a .json file -> dict."""
    p = Path(str(name_or_path))
    if p.suffix.lower() != ".json":
        p = PRESET_DIR / f"{name_or_path}.json"
        if not p.is_file():
            raise PresetError(f"unknown render preset {name_or_path!r}; available: "
                              f"{preset_names()}")
    elif not p.is_file():
        raise PresetError(f"{p}: preset file not found")
    try:
        data = ds.read_table(p, "preset file")
        ds.parse_preset(data, where=p)
    except ds.JobError as exc:
        raise PresetError(str(exc)) from None
    data.setdefault("name", p.stem)
    return data


def apply_preset(scene, preset, resolution=None, samples=None):
    """Apply a preset (name, path or dict) to ``scene``; sets the engine to Cycles.

    resolution (W, H) and samples override the preset's. Returns the preset dict.
    Raises PresetError naming the setting Blender refused."""
    data = load_preset(preset) if not isinstance(preset, dict) else preset
    scene.render.engine = "CYCLES"
    # view_transform before look: the looks available depend on the view.
    order = {"view_transform": 0, "look": 1}
    for section in _SECTIONS:
        target = getattr(scene, section)
        items = sorted(data.get(section, {}).items(), key=lambda kv: order.get(kv[0], 2))
        for key, value in items:
            if not hasattr(target, key):
                raise PresetError(f"preset {data['name']!r}: {section}.{key}: no such setting "
                                  "in this Blender")
            try:
                setattr(target, key, value)
            except (TypeError, ValueError, AttributeError) as exc:
                raise PresetError(f"preset {data['name']!r}: {section}.{key} = {value!r}: "
                                  f"{exc}") from None
    res = resolution or data.get("resolution")
    if res:
        scene.render.resolution_x, scene.render.resolution_y = int(res[0]), int(res[1])
    if samples:
        scene.cycles.samples = int(samples)
    scene["nimble_render_preset"] = data["name"]
    return data
