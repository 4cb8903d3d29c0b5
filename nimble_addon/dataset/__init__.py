"""Synthetic-dataset helpers, numpy only (no bpy). The Blender side (``rendering/batch.py``)
renders what these functions describe; a researcher can call them from plain Python to
re-project annotations or to re-draw any sample's parameters without Blender.

Modules, by concern:

- ``camera``: Blender camera <-> OpenCV intrinsics/extrinsics, projection, framing;
- ``rules``: declared validation (``key``, the rule types, the one validator ``parse``);
- ``jobs``: the job format (``Job``, declared once), strict JSON/TOML reading;
- ``settings``: the ``render`` command's flags, ``--params`` files and render presets, declared
  with the job's rules;
- ``sampling``: per-sample seeds and parameters, sharding;
- ``annotation``: the per-sample annotation, plain JSON types;
- ``folder``: atomic writes, sample completeness, temporaries, output-folder checks;
- ``selection``: the samples a run renders (shard or ``--only``, not yet complete).

The names below are the package's public interface (``from nimble_addon import dataset as
ds; ds.load_job(...)``).
"""

from ..constants import KEYPOINT21_FROM_JOINT25
from .annotation import (ANNOTATION_VERSION, annotation, first_hand_keys, json_bytes,
                         to_jsonable)
from .camera import (BLENDER_TO_OPENCV_CAMERA, clear_of_forearm, direction_from_angles,
                     frame_points, intrinsics, look_at, project, world_to_camera_opencv)
from .folder import (FATAL_WRITE_ERRNOS, OutputError, atomic_write_bytes, atomic_write_json,
                     atomic_write_with, check_manifest_compatible, check_output_dir,
                     file_record, finish_temp, format_eta, is_fatal_write_error, is_temp_of,
                     manifest_name, probe_writable, remove_stale_temps, temp_names,
                     sample_complete, sample_state, temp_path)
from .jobs import (DEVICE_CHOICES, JOB_DEFAULTS, PASS_NAMES, RENDER_PASSES, TISSUES, VIEWS, Job,
                   canonical_model, load_job, parse_job, read_table, sample_id)
from .rules import JobError, RuleError, key, parse
from .settings import (Preset, RenderFlags, SampleParams, load_params, parse_preset,
                       parse_render_flags)
from .sampling import (draw_sample, parse_shard, random_rotation_aa, rotation_angle_quantile,
                       sample_seed, shard_indices)

__all__ = [
    "FATAL_WRITE_ERRNOS", "OutputError", "is_fatal_write_error", "is_temp_of", "json_bytes",
    "probe_writable", "temp_names", "sample_state", "rotation_angle_quantile",
    "ANNOTATION_VERSION", "BLENDER_TO_OPENCV_CAMERA", "DEVICE_CHOICES",
    "JOB_DEFAULTS", "Job", "JobError",
    "KEYPOINT21_FROM_JOINT25", "PASS_NAMES", "RENDER_PASSES", "RuleError", "TISSUES", "VIEWS",
    "annotation", "atomic_write_bytes", "atomic_write_json", "atomic_write_with",
    "canonical_model", "check_manifest_compatible", "check_output_dir", "clear_of_forearm",
    "direction_from_angles", "draw_sample", "file_record", "finish_temp", "first_hand_keys",
    "format_eta",
    "frame_points", "intrinsics", "key", "load_job", "look_at", "manifest_name", "parse",
    "parse_job", "parse_preset", "parse_render_flags", "parse_shard", "Preset",
    "RenderFlags", "SampleParams", "load_params", "project", "random_rotation_aa", "read_table",
    "remove_stale_temps", "sample_complete", "sample_id", "sample_seed", "shard_indices",
    "temp_path", "to_jsonable", "world_to_camera_opencv",
]
