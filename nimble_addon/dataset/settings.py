"""The other inputs declared with the job's rules: the ``render`` command's flags
(``RenderFlags``), ``--params`` files (``SampleParams``) and render presets (``Preset``).

A flag that means what a job key means takes that key's rule (a flag sets one value where the
job gives a [min, max] range: the range's item rule), so ``--margin 1`` and a job's
``margin = [1, 1]`` fail with the same limits.
"""

import math
from dataclasses import dataclass
from pathlib import Path

from ..constants import N_APPEARANCE_PCA, N_POSE_PCA, N_SHAPE_PCA
from . import rules as R
from .jobs import MIN_FOREARM_MM, TISSUES, Job, read_table
from .rules import JobError, key

#: |coefficient| of theta, beta and alpha: the largest a job can draw (scale 10 x truncate 10).
PARAM_LIMIT = 100.0
#: |component| of a root axis-angle (radians): two full turns.
ROOT_LIMIT = 4 * math.pi


def _job(name):
    return R.rule_of(Job, name)


def _item(name):
    return R.rule_of(Job, name).item


@dataclass
class SampleParams:
    """The hand parameters of one sample, as a ``--params`` file or a batch annotation
    gives them (null = zeros / not given)."""

    theta: tuple = key(None, R.Optional(R.Vector(N_POSE_PCA, -PARAM_LIMIT, PARAM_LIMIT)),
                       doc=f"up to {N_POSE_PCA} pose PCA values")
    beta: tuple = key(None, R.Optional(R.Vector(N_SHAPE_PCA, -PARAM_LIMIT, PARAM_LIMIT)),
                      doc=f"up to {N_SHAPE_PCA} shape PCA values")
    alpha: tuple = key(None, R.Optional(R.Vector(N_APPEARANCE_PCA, -PARAM_LIMIT, PARAM_LIMIT)),
                       doc=f"up to {N_APPEARANCE_PCA} appearance PCA values")
    root_rotation: tuple = key(None, R.Optional(R.Vector(3, -ROOT_LIMIT, ROOT_LIMIT)),
                               doc="root axis-angle (model frame, radians)")
    side: str = key(None, R.Optional(R.Choice(("right", "left"))),
                    doc="right, or left (the mirror image)")


def load_params(path):
    """A ``--params`` JSON file (e.g. a batch annotation) -> SampleParams; other keys of the
    file are ignored, ``root.rotation`` stands for ``root_rotation``."""
    where = f"--params {path}"
    try:
        data = read_table(path, "parameter file")
    except JobError as exc:
        raise JobError(f"--params {exc}") from None
    picked = {k: data[k] for k in ("theta", "beta", "alpha", "root_rotation", "side")
              if k in data}
    if "root_rotation" not in picked and isinstance(data.get("root"), dict) \
            and "rotation" in data["root"]:
        picked["root_rotation"] = data["root"]["rotation"]
    return R.parse(SampleParams, picked, where=where)


def _flag(name):
    return "--" + name.replace("_", "-")


@dataclass
class RenderFlags:
    """The ``render`` command's flags (field = flag without ``--``, ``-`` as ``_``)."""

    out: str = key(rule=R.Text(4096, what="a .png path"), doc="output .png")
    model: str = key("", _job("model"), doc="model path ('' = the packaged model)")
    builder: str = key(None, R.Optional(R.Choice(("auto", "rig", "mesh"))),
                       doc="build the hand with the rig or as plain meshes")
    params: str = key(None, R.Optional(R.Text(4096, what="a path")),
                      doc="JSON with theta/beta/alpha/root_rotation/side")
    side: str = key(None, R.rule_of(SampleParams, "side"), doc="right or left hand")
    theta: tuple = key(None, R.rule_of(SampleParams, "theta"), doc="pose PCA values")
    beta: tuple = key(None, R.rule_of(SampleParams, "beta"), doc="shape PCA values")
    alpha: tuple = key(None, R.rule_of(SampleParams, "alpha"), doc="appearance PCA values")
    root_rotation: tuple = key(None, R.rule_of(SampleParams, "root_rotation"),
                               doc="root axis-angle")
    pose: str = key(None, R.Optional(R.Text(200, what="a pose preset name")),
                    doc="a pose preset of the model")
    preset: str = key("preview", _job("preset"), doc="render preset")
    resolution: tuple = key(None, _job("resolution"), doc="[W, H]")
    samples: int = key(None, _job("cycles_samples"), doc="Cycles samples")
    hdri: str = key("studio", R.Name("hdris", "HDRI"), doc="HDRI name")
    hdri_rotation: float = key(0.0, R.Float(-720, 720), doc="degrees about z")
    hdri_strength: float = key(1.0, _item("hdri_strength"), doc="multiplier")
    azimuth: float = key(None, R.Optional(_item("camera_azimuth")), doc="camera azimuth")
    elevation: float = key(None, R.Optional(_item("camera_elevation")),
                           doc="camera elevation")
    roll: float = key(0.0, _item("camera_roll"), doc="camera roll")
    focal_mm: float = key(50.0, _item("focal_mm"), doc="lens")
    margin: float = key(0.08, _item("margin"), doc="free border")
    seed: int = key(None, R.Optional(_job("seed")), doc="random camera direction seed")
    view: str = key("skin", _job("view"), doc="skin, xray or cutaway")
    tissues: tuple = key(None, _job("tissues"), doc="tissues to build")
    annotate: bool = key(False, R.Bool(), doc="also write <out>.json")
    wrinkles: bool = key(False, _job("wrinkles"), doc="cloth wrinkles")
    blend: str = key(None, R.Optional(R.Text(4096, what="a .blend path")),
                     doc="also save the scene as this .blend")
    device: str = key("auto", _job("device"), doc="Cycles device")
    forearm_mm: float = key(0.0, _job("forearm_mm"),
                            doc="forearm grown from the wrist (mm), 0 = none")
    capture: dict = key(None, _job("capture"),
                        doc="camera effects as a job's capture table (JSON), over the "
                            "preset's; drawn from --seed; none without it")

    def check(self):
        if Path(self.out).suffix.lower() != ".png":
            raise R.RuleError(f"--out: expected a .png path, got {self.out!r}")
        if self.blend is not None and Path(self.blend).suffix.lower() != ".blend":
            raise R.RuleError(f"--blend: expected a .blend path, got {self.blend!r}")
        if self.pose is not None and self.theta is not None:
            raise R.RuleError("--pose and --theta: give one or the other")
        if self.wrinkles and self.builder == "mesh":
            raise R.RuleError("--wrinkles needs the rig builder (the cloth runs on the rigged "
                              "skin); drop --builder mesh")
        if 0 < self.forearm_mm < MIN_FOREARM_MM:
            raise R.RuleError(f"--forearm-mm: expected 0 (none) or at least {MIN_FOREARM_MM}, "
                              f"got {self.forearm_mm}")
        if self.wrinkles and self.tissues and not set(TISSUES) <= set(self.tissues):
            raise R.RuleError("--wrinkles: needs --tissues skin muscle bone (the cloth "
                              "collides with the muscles and bones)")


def parse_render_flags(values, presets=None, hdris=None):
    """argparse's values of ``render`` (a dict, None = not given) -> RenderFlags."""
    given = {k: v for k, v in values.items() if v is not None}
    return R.parse(RenderFlags, given, where="render", text=True, spell=_flag,
                   context={"presets": presets, "hdris": hdris})


_COUNT = R.Int(0, 1 << 20)
_BOUNCES = R.Int(0, 1024)


@dataclass
class Preset:
    """A render preset file (``render_presets/<name>.json``): tables named after the scene
    structs they set; the settings with limits are checked here, the rest by Blender when
    the preset is applied."""

    name: str = key(None, R.Optional(R.Text(200, what="a name")), doc="preset name")
    description: str = key("", R.Text(4000, what="a description"), doc="one line")
    resolution: tuple = key(None, _job("resolution"), doc="[W, H]")
    render: dict = key(None, R.Optional(R.Table({"resolution_percentage": R.Int(1, 100)})),
                       doc="scene.render settings")
    cycles: dict = key(None, R.Optional(R.Table({
        "samples": _job("cycles_samples").rule, "adaptive_min_samples": _COUNT,
        "max_bounces": _BOUNCES, "diffuse_bounces": _BOUNCES, "glossy_bounces": _BOUNCES,
        "transmission_bounces": _BOUNCES, "transparent_max_bounces": _BOUNCES,
        "volume_bounces": _BOUNCES, "adaptive_threshold": R.Float(0, 1),
        "sample_clamp_indirect": R.Float(0, 1e6), "sample_clamp_direct": R.Float(0, 1e6)})),
        doc="scene.cycles settings")
    view_settings: dict = key(None, R.Optional(R.Table({"exposure": R.Float(-32, 32),
                                                        "gamma": R.Float(0.01, 10)})),
                              doc="scene.view_settings")
    display_settings: dict = key(None, R.Optional(R.Table()), doc="scene.display_settings")
    capture: dict = key(None, _job("capture"),
                        doc="camera effects of batches (a job's capture overrides them)")


def parse_preset(data, where):
    """A preset mapping -> Preset (JobError naming the setting)."""
    return R.parse(Preset, data, where=where)
