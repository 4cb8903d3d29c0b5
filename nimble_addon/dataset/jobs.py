"""The job format, declared once: ``Job``'s fields carry each key's rule, default and doc;
``parse_job`` validates a mapping with the generic ``rules.parse``; ``load_job`` reads a JSON
or TOML file strictly (``read_table``).

To add a job key, add one field to ``Job`` (see docs/DEVELOPING.md): the validator, the
defaults, the digest, the docs table check and the flags that share its rule follow.
"""

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

from ..constants import TISSUES_OUTSIDE_IN
from . import rules as R
from .rules import JobError, key

#: Render passes (-> <id>.exr), and "amodal": per-tissue masks of each tissue rendered alone,
#: so hidden muscles and bones are included (-> <id>.masks.exr).
PASS_NAMES = ("depth", "normal", "tissue_index", "bone_index", "amodal")
RENDER_PASSES = ("depth", "normal", "tissue_index", "bone_index")
VIEWS = ("skin", "xray", "cutaway")
TISSUES = TISSUES_OUTSIDE_IN
#: Cycles devices: "auto" (the best GPU back-end with a device, else the CPU), the CPU, or a
#: GPU back-end (rendering/devices.py).
DEVICE_CHOICES = ("auto", "cpu", "optix", "cuda", "hip", "oneapi", "metal")
#: Several hands in one image: at most MAX_HANDS, of one person or of different people.
MAX_HANDS = 4
HAND_PEOPLE = ("same", "different")

#: Sample indices stay below this (ids are f"{id_prefix}{index:06d}", at most 10 digits).
MAX_INDEX = 10 ** 10
#: Characters an id prefix may not hold: path separators and glob characters.
ID_PREFIX_FORBIDDEN = "/\\*?[]"
#: The shortest forearm a job may ask for (mm past the wrist joint).
MIN_FOREARM_MM = 20.0
#: Job, parameter and preset files are small; larger files are refused unread.
MAX_TABLE_BYTES = 1 << 20

#: The settings of the scene's tables (defaults in nimble_addon.capture and below).
EXPOSURE_RULES = {"key": R.Range(1e-4, 100), "low_key": R.Range(1e-4, 100),
                  "hand_luminance": R.Range(1e-4, 100), "low_key_fraction": R.Float(0, 1),
                  "albedo_weight": R.Float(0, 1),
                  "prepass_pixels": R.Int(8, 4096), "prepass_samples": R.Int(1, 4096)}
CAPTURE_RULES = {"dof_probability": R.Float(0, 1), "f_stop": R.Range(0.5, 128),
                 "white_balance": R.Float(0, 1), "white_balance_jitter": R.Float(0, 1),
                 "noise_probability": R.Float(0, 1), "noise": R.Range(0, 1),
                 "jpeg_probability": R.Float(0, 1), "jpeg_quality": R.Range(1, 100),
                 "motion_blur_probability": R.Float(0, 1), "motion_blur": R.Range(0, 1)}
OCCLUDER_DEFAULTS = {"probability": 0.0, "count": (1, 2)}
OCCLUDER_RULES = {"probability": R.Float(0, 1), "count": R.Range(0, 20)}
HDRI_KIND_DEFAULTS = {"synthetic": 1.0, "photo": 1.0, "user": 1.0}
#: What the camera sees behind the hand (nimble_addon.backgrounds.KIND_DEFAULTS).
BACKGROUND_KINDS = ("hdri", "photo", "user")
POSE_SOURCES = ("prior", "presets", "file")


@dataclass
class Job:
    """A validated job. ``source`` is where it was read from."""

    samples: int = key(rule=R.Int(1, 10_000_000), digest=False,
                       doc="number of samples (required)")
    seed: int = key(0, R.Int(0, 2 ** 63 - 1),
                    doc="job seed; sample i draws everything from sample_seed(seed, i)")
    preset: str = key("dataset", R.Name("presets", "preset"), doc="render preset")
    resolution: tuple = key(None, R.Optional(R.Size(8, 16384)),
                            doc="[W, H]; null = the preset's")
    cycles_samples: int = key(None, R.Optional(R.Int(1, 1 << 20)),
                              doc="Cycles samples; null = the preset's")
    model: str = key("", R.Text(4096, what="a model path"),
                     doc='model path ("" = the packaged model)')
    id_prefix: str = key("", R.Text(100, forbid=ID_PREFIX_FORBIDDEN, no_leading_dot=True),
                         doc='sample ids are f"{id_prefix}{index:06d}"')
    start_index: int = key(0, R.Int(0, MAX_INDEX - 1), doc="first sample index")
    theta_scale: float = key(1.0, R.Float(0, 10),
                             doc="pose prior: N(0, scale^2) on the normalized PCA coefficients")
    beta_scale: float = key(1.0, R.Float(0, 10), doc="shape prior scale")
    alpha_scale: float = key(1.0, R.Float(0, 10), doc="appearance prior scale")
    truncate: float = key(2.5, R.Float(0.1, 10), doc="the priors are truncated at +-truncate")
    root_rotation_deg: float = key(180.0, R.Float(0, 180),
                                   doc="root rotation: uniform axis, angle <= this")
    hdris: tuple = key("all", R.NamesOrAll("hdris", "HDRI"), doc='HDRI names, or "all"')
    hdri_strength: tuple = key((0.7, 1.4), R.Range(0, 1000),
                               doc="multiplier of the map's calibrated strength")
    light_probability: float = key(0.5, R.Float(0, 1), doc="chance of an extra area light")
    light_power: tuple = key((2.0, 20.0), R.Range(0, 1e6), doc="its power (W)")
    camera_elevation: tuple = key((-30.0, 80.0), R.Range(-90, 90), doc="degrees")
    camera_azimuth: tuple = key((0.0, 360.0), R.Range(-720, 720), doc="degrees")
    camera_roll: tuple = key((-30.0, 30.0), R.Range(-180, 180), doc="degrees")
    focal_mm: tuple = key((35.0, 85.0), R.Range(1, 5000), doc="lens (36 mm sensor)")
    margin: tuple = key((0.1, 0.3), R.Range(0, 0.9),
                        doc="free border, fraction of the half image")
    forearm_clearance_deg: float = key(60.0, R.Float(0, 90),
                                       doc="no camera within this angle of the forearm axis")
    forearm_mm: float = key(240.0, R.Float(0, 1000),
                            doc="forearm reach past the wrist joint, mm (0 = none, else >= 20)")
    passes: tuple = key(
        (), R.Subset(PASS_NAMES, label="pass"), doc="extra outputs (<id>.exr, <id>.masks.exr)"
    )
    view: str = key("skin", R.Choice(VIEWS), doc="skin, xray or cutaway")
    tissues: tuple = key(None, R.Optional(R.Subset(TISSUES, nonempty=True, label="tissue")),
                         doc="tissues to build; null = what the view and passes need")
    collision: bool = key(False, R.Bool(), doc="push skin out of the muscles")
    wrinkles: bool = key(False, R.Bool(), doc="cloth wrinkles on the skin (rig builder)")
    hair: bool = key(False, R.Bool(), doc="fine hair on the dorsum and proximal phalanges")
    device: str = key("auto", R.Choice(DEVICE_CHOICES), digest=False,
                      doc="Cycles device (where, not what: not in the digest)")
    left_probability: float = key(0.5, R.Float(0, 1), doc="chance that a hand is a left hand")
    hands: int = key(1, R.Int(1, MAX_HANDS), doc="hands per image")
    hand_people: str = key("same", R.Choice(HAND_PEOPLE),
                           doc="several hands: one person's two hands, or different people's")
    kind: str = key("still", R.Choice(("still", "sequence")),
                    doc="still images, or animated samples rendered as frames")
    frames: int = key(16, R.Int(2, 10000), doc="frames per sequence sample")
    trajectory: str = key("prior", R.Choice(("prior", "presets")),
                          doc="sequence poses: prior draw to prior draw, or library pose to pose")
    pose_file: str = key("", R.Text(4096, what="a pose file path"),
                         doc="sequence poses from a file (pose_aa (T, 20, 3)); sets the frames; "
                             "or, with pose_source file, still poses (.json/.npz of theta or "
                             "pose_aa rows)")
    hdri_dirs: tuple = key((), R.Folders(),
                           doc="folders of your own .exr/.hdr maps, added to the shipped ones")
    hdri_kinds: dict = key(None, R.Optional(R.Settings({k: R.Float(0, 1e6)
                                                        for k in HDRI_KIND_DEFAULTS})),
                           doc="weights of the map kinds synthetic, photo, user (default 1 each)")
    exposure: dict = key(None, R.Optional(R.Settings(EXPOSURE_RULES, allow_off=True)),
                         doc="metering on the hand (nimble_addon.capture.EXPOSURE_DEFAULTS); "
                             "false = off")
    capture: dict = key(None, R.Optional(R.Settings(CAPTURE_RULES)),
                        doc="camera effects (capture.CAPTURE_DEFAULTS), over the preset's")
    occluders: dict = key(None, R.Optional(R.Settings(OCCLUDER_RULES)),
                          doc="{probability, count}: objects partly hiding the hand (default "
                              "probability 0)")
    pose_source: str = key("prior", R.Choice(POSE_SOURCES),
                           doc="prior (checked θ), presets (with noise) or file")
    pose_noise: float = key(1.0, R.Float(0, 10),
                            doc="joint noise of the presets source, × pose_limits.DOF_NOISE_SD")
    pose_check: bool = key(True, R.Bool(),
                           doc="redraw poses with a DOF out of range or interpenetrating bones")
    backgrounds: tuple = key((), R.Folders(),
                             doc="folders of images shown behind the hand (camera rays only)")
    background_kinds: dict = key(None, R.Optional(R.Settings({k: R.Float(0, 1e6)
                                                              for k in BACKGROUND_KINDS})),
                                 doc="weights of what is behind the hand: hdri (the map "
                                     "itself), photo (a shipped photo), user (an image of "
                                     "'backgrounds'); default 0.2, 0.8, 0.8")
    source: str = field(default="<dict>", compare=False)

    def check(self):
        """Relations between keys (RuleError)."""
        if self.start_index + self.samples > MAX_INDEX:
            raise R.RuleError(f"'start_index' + 'samples': the last index must stay below "
                              f"{MAX_INDEX:.0e}")
        if 0 < self.forearm_mm < MIN_FOREARM_MM:
            raise R.RuleError(f"'forearm_mm': expected 0 (none) or at least {MIN_FOREARM_MM}, "
                              f"got {self.forearm_mm}")
        if self.pose_file and self.kind != "sequence" and self.pose_source != "file":
            raise R.RuleError("'pose_file': only for \"kind\": \"sequence\" or "
                              "\"pose_source\": \"file\"")
        if self.hands > 2 and self.hand_people == "same":
            raise R.RuleError(f"'hands': {self.hands} hands cannot be one person's; set "
                              "'hand_people' to \"different\"")
        if self.tissues is not None:
            if "skin" not in self.tissues and self.view == "skin":
                raise R.RuleError("'tissues': the 'skin' view needs the skin")
            if self.wrinkles and not set(TISSUES) <= set(self.tissues):
                raise R.RuleError(f"'wrinkles': needs the tissues skin, muscle and bone (the "
                                  f"cloth collides with them), got {list(self.tissues)}")

        o = self.occluder_settings()
        if o["count"][0] != int(o["count"][0]) or o["count"][1] != int(o["count"][1]):
            raise R.RuleError(f"'occluders': count: expected integers, got {list(o['count'])}")
        if not any(self.hdri_kind_weights().values()):
            raise R.RuleError("'hdri_kinds': every weight is 0")
        if self.pose_source == "file":
            from ..pose_limits import load_pose_file

            try:
                load_pose_file(self.pose_file)
            except ValueError as exc:
                raise R.RuleError(f"'pose_file': {exc}") from None

    def exposure_settings(self):
        """The exposure table over its defaults, or None when metering is off."""
        from ..capture import EXPOSURE_DEFAULTS

        if self.exposure is False:
            return None
        return {**EXPOSURE_DEFAULTS, **(self.exposure or {})}

    def capture_settings(self, preset_capture=None):
        """The camera effects: defaults < the preset's ``capture`` < the job's."""
        from ..capture import CAPTURE_DEFAULTS

        return {**CAPTURE_DEFAULTS, **(preset_capture or {}), **(self.capture or {})}

    def occluder_settings(self):
        return {**OCCLUDER_DEFAULTS, **(self.occluders or {})}

    def hdri_kind_weights(self):
        return {**HDRI_KIND_DEFAULTS, **(self.hdri_kinds or {})}

    def background_kind_weights(self):
        from ..backgrounds import KIND_DEFAULTS

        return {**KIND_DEFAULTS, **(self.background_kinds or {})}

    def to_dict(self):
        return {f.name: _plain(getattr(self, f.name)) for f in R.declared(Job)}

    def digest(self):
        """A short hash of everything that changes the samples: the declared keys with
        ``digest=True`` that differ from their defaults, with the model path made canonical
        (so a job can be extended, and new keys with defaults keep old digests)."""
        d = {}
        for f in R.declared(Job):
            value = getattr(self, f.name)
            if not f.metadata["digest"] or value == f.default:
                continue
            d[f.name] = _plain(value)
        if "model" in d:
            d["model"] = canonical_model(self.model)
            if not d["model"]:
                del d["model"]
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]

    def sample_ids(self):
        return [sample_id(self, i) for i in self.indices()]

    def indices(self):
        return list(range(self.start_index, self.start_index + self.samples))

    def exr_passes(self):
        """The passes Blender writes into each sample's ``<id>.exr`` (all but "amodal")."""
        return [p for p in self.passes if p in RENDER_PASSES]

    def needed_tissues(self):
        if self.tissues is not None:
            return tuple(self.tissues)
        if self.wrinkles:  # the cloth collides with the muscles and bones
            return TISSUES
        if self.view != "skin" or set(self.passes) & {"bone_index", "tissue_index", "amodal"}:
            return TISSUES
        return ("skin",)


def _plain(value):
    return list(value) if isinstance(value, tuple) else value


def job_defaults():
    """{key: default} of every declared job key (None for the required ``samples``)."""
    return {f.name: R.default_of(Job, f.name) for f in R.declared(Job)}


#: {key: default} of the job keys (derived from ``Job``).
JOB_DEFAULTS = job_defaults()


def canonical_model(path):
    """The model path as it identifies a model: "" for the packaged model (named "" or by
    its path), else the resolved absolute path."""
    from ..loading import PACKAGED_MODEL_PATH

    if not path:
        return ""
    p = Path(path).expanduser()
    try:
        p = p.resolve()
    except (OSError, RuntimeError):
        p = p.absolute()
    try:
        if p == PACKAGED_MODEL_PATH.resolve():
            return ""
    except OSError:
        pass
    return str(p)


def sample_id(job, index):
    return f"{job.id_prefix}{int(index):06d}"


def parse_job(data, source="<dict>", presets=None, hdris=None):
    """Validate a job mapping -> Job. Raises JobError naming the key and the problem.

    presets / hdris: the names available (checked when given)."""
    context = {"presets": presets, "hdris": hdris}
    return R.parse(Job, data, where=source, context=context, source=str(source))


def _refuse_constant(name):
    raise ValueError(f"{name} is not a JSON number")


def read_table(path, what="job file"):
    """Read a JSON or TOML file (by suffix) into a dict, strictly: UTF-8 (a byte-order mark
    is allowed), no NaN/Infinity, at most MAX_TABLE_BYTES. JobError on any problem."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".json", ".toml"):
        raise JobError(f"{path}: {what}s must end in .json or .toml")
    if not path.is_file():
        raise JobError(f"{path}: {what} not found")
    try:
        if path.stat().st_size > MAX_TABLE_BYTES:
            raise JobError(f"{path}: larger than {MAX_TABLE_BYTES} bytes; not a {what}")
        raw = path.read_bytes()
    except OSError as exc:
        raise JobError(f"{path}: cannot read the {what} ({exc.strerror})") from None
    kind = "TOML" if suffix == ".toml" else "JSON"
    try:
        text = raw.decode("utf-8-sig")
        if suffix == ".toml":
            import tomllib

            data = tomllib.loads(text)
        else:
            data = json.loads(text, parse_constant=_refuse_constant)
    except RecursionError:
        raise JobError(f"{path}: not valid {kind} (nested too deeply)") from None
    except (ValueError, UnicodeDecodeError) as exc:  # decoding errors, digit limits
        raise JobError(f"{path}: not valid {kind} ({exc})") from None
    if not isinstance(data, dict):
        raise JobError(f"{path}: expected a table/object of keys, got {type(data).__name__}")
    return data


def load_job(path, presets=None, hdris=None):
    """Read and validate a JSON or TOML job file -> Job (JobError on any problem)."""
    return parse_job(read_table(path, "job file"), source=path, presets=presets, hdris=hdris)
