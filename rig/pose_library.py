"""The user's own pose library: one ``<name>.json`` pose file per pose (``nimble_addon.
pose_files``) in the extension's user data folder (``bpy.utils.extension_path_user``), so
every .blend file sees it and the extension's own folder is never written. Also pose /
animation import and export for a hand."""

from pathlib import Path

import numpy as np

import bpy

from ..nimble_addon import pose_files
from ..nimble_addon.pose_files import check_pose_name
from . import pose as pose_mod
from .animation import keyframe_pose
from .export import animation_frames, sample_animation
from .models import get_model
from .util import tag_hand

_ADDON_PACKAGE = __package__.rpartition(".")[0]


def library_dir(create=True):
    return Path(bpy.utils.extension_path_user(_ADDON_PACKAGE, path="poses", create=create))


def pose_path(name):
    return library_dir() / f"{check_pose_name(name)}.json"


def user_pose_names():
    d = library_dir()
    return sorted(p.stem for p in d.glob("*.json"))


def save_pose(arm, name, overwrite=True):
    """Store the hand's current bone pose (and θ) under ``name``; returns the file."""
    path = pose_path(name)
    if path.exists() and not overwrite:
        raise ValueError(f"a pose named {name!r} exists already")
    return pose_files.write_pose_file(path, pose_mod.current_pose_aa(arm),
                                      theta=np.array(arm.nimble.theta)[None], name=name)


def delete_pose(name):
    path = pose_path(name)
    if not path.exists():
        raise ValueError(f"no saved pose named {name!r}")
    path.unlink()


def rename_pose(old, new):
    src, dst = pose_path(old), pose_path(new)
    if not src.exists():
        raise ValueError(f"no saved pose named {old!r}")
    if dst.exists():
        raise ValueError(f"a pose named {new!r} exists already")
    src.rename(dst)
    return dst


def apply_user_pose(arm, name, update=True):
    """Pose the hand as saved pose ``name`` (the wrist keeps the hand's root rotation)."""
    path = pose_path(name)
    if not path.exists():
        raise ValueError(f"no saved pose named {name!r}")
    aa = pose_files.read_pose_file(path).resolve(get_model(arm.nimble.model_path))[0].copy()
    aa[0] = np.array(arm.nimble.root_rotation)
    pose_mod.set_pose_aa(arm, aa)
    tag_hand(arm)
    if update:
        bpy.context.view_layer.update()


def import_to_library(path, name=None):
    """Copy a pose file's first pose into the library (``name``: the file name by default)."""
    data = pose_files.read_pose_file(path)
    name = check_pose_name(name or Path(path).stem)
    if data.pose_aa is None:
        raise ValueError(f"{path}: library poses need bone rotations (pose_aa or quaternions)")
    return pose_files.write_pose_file(pose_path(name), data.pose_aa[0], name=name)


# --------------------------------------------------------------------------- animation files
def import_animation(arm, path, frame_offset=0.0):
    """Key the hand from a pose / animation file (one key per pose at its frame); returns the
    number of frames keyed. Nothing changes if the file is invalid."""
    data = pose_files.read_pose_file(path)
    aa = data.resolve(get_model(arm.nimble.model_path))
    if len(aa) == 1 and data.theta is None:
        aa = aa.copy()
    for f, pose_aa in zip(data.frames + frame_offset, aa):
        pose_mod.set_pose_aa(arm, pose_aa)
        keyframe_pose(arm, float(f))
    scene = bpy.context.scene
    last = int(np.ceil(data.frames[-1] + frame_offset))
    if len(aa) > 1 and scene.frame_end < last:
        scene.frame_end = last
    bpy.context.view_layer.update()
    return len(aa)


def export_animation(arm, path, frames=None):
    """Write the hand's evaluated pose on ``frames`` (default: the scene range) to a file."""
    frames = animation_frames(arm) if frames is None else np.asarray(frames, dtype=np.float64)
    aas, _ = sample_animation(arm, frames)
    return pose_files.write_pose_file(path, aas, frames, name=arm.name)
