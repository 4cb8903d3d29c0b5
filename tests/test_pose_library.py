"""Pose files (core reader/writer) and the user's pose library / animation import-export."""

import json

import numpy as np
import pytest

from blender_helpers import (  # noqa: F401 - fixtures
    addon,
    addon_zip,
    clear_scene,
    requires_bpy,
    rig,
    run_fresh_blender,
    toy_packaged_file,
)
from nimble_addon import pose_files
from nimble_addon.rotations import aa_to_quat


def test_pose_file_round_trip_and_inputs(tmp_path):
    rng = np.random.default_rng(2)
    aa = rng.normal(size=(4, 20, 3)) * 0.4
    for ext in (".json", ".npz"):
        p = pose_files.write_pose_file(tmp_path / f"a{ext}", aa, frames=[1, 3, 5, 9])
        got = pose_files.read_pose_file(p)
        assert np.allclose(got.pose_aa, aa) and np.allclose(got.frames, [1, 3, 5, 9])
    # quaternions with times, and a batch annotation (θ + root rotation)
    q = aa_to_quat(aa.reshape(-1, 3)).reshape(4, 20, 4) * -1.0  # any hemisphere
    (tmp_path / "q.json").write_text(json.dumps({"quaternions": q.tolist(),
                                                 "times": [0, 0.5, 1, 1.5], "fps": 10}))
    got = pose_files.read_pose_file(tmp_path / "q.json")
    assert np.allclose(got.pose_aa, aa, atol=1e-9) and np.allclose(got.frames, [1, 6, 11, 16])
    ann = {"theta": list(rng.normal(size=30)), "beta": [0.0] * 20,
           "root": {"rotation": [0.1, 0.2, 0.3], "translation": [0, 0, 0]}}
    (tmp_path / "000001.json").write_text(json.dumps(ann))
    got = pose_files.read_pose_file(tmp_path / "000001.json")
    assert got.pose_aa is None and got.theta.shape == (1, 30)
    assert np.allclose(got.root, [[0.1, 0.2, 0.3]])


def test_one_reader_serves_the_batch_and_the_sequences(tmp_path):
    from nimble_addon.dataset import sequences
    from nimble_addon.pose_limits import load_pose_file

    rng = np.random.default_rng(4)
    aa, theta = rng.normal(size=(3, 20, 3)) * 0.3, rng.normal(size=(2, 30))
    (tmp_path / "rows.json").write_text(json.dumps(aa.reshape(3, 60).tolist()))
    (tmp_path / "theta.json").write_text(json.dumps(theta.tolist()))
    got = pose_files.read_pose_file(tmp_path / "rows.json")
    assert np.allclose(got.pose_aa, aa) and got.theta is None
    got = pose_files.read_pose_file(tmp_path / "theta.json")
    assert np.allclose(got.theta, theta) and got.pose_aa is None
    kind, poses = load_pose_file(tmp_path / "rows.json")
    assert kind == "pose_aa" and np.array_equal(poses, pose_files.read_pose_file(
        tmp_path / "rows.json").pose_aa)
    assert np.array_equal(sequences.load_pose_file(tmp_path / "rows.json"), poses)
    assert load_pose_file(tmp_path / "theta.json")[0] == "theta"
    with pytest.raises(ValueError, match="pose_file.*two poses"):
        sequences.load_pose_file(tmp_path / "theta.json")  # a sequence needs rotations


@pytest.mark.parametrize("content, match", [
    ({"pose_aa": [[0, 0, 0]] * 19}, "shape"),
    ({"nothing": 1}, "no rotations"),
    ({"pose_aa": [[[0, 0, 0]] * 20] * 2, "frames": [1]}, "frame numbers"),
    ({"pose_aa": [[[0, 0, 0]] * 20] * 2, "frames": [2, 1]}, "increase"),
    ({"theta": [float("nan")] * 30}, "NaN"),
])
def test_pose_file_refuses_bad_input(tmp_path, content, match):
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(content))
    with pytest.raises(ValueError, match=match):
        pose_files.read_pose_file(p)
    with pytest.raises(ValueError, match=".json or .npz"):
        pose_files.read_pose_file(tmp_path / "x.bvh")


@requires_bpy
def test_library_and_animation_io(addon, toy_packaged_file, tmp_path):
    import bpy

    clear_scene()
    lib, params, pose = rig(addon, "pose_library"), rig(addon, "params"), rig(addon, "pose")
    assert bpy.ops.nimble.add_hand(model_path=str(toy_packaged_file)) == {"FINISHED"}
    arm = bpy.context.view_layer.objects.active
    folder = lib.library_dir()
    assert addon.__file__ and str(folder).find("extensions/user_default/nimble_hand") < 0
    params.set_hand_params(arm, theta=np.full(30, 0.4))
    saved = pose.current_pose_aa(arm)
    assert bpy.ops.nimble.pose_library(action="SAVE", name="my grip") == {"FINISHED"}
    assert "my grip" in lib.user_pose_names()
    params.reset(arm)
    assert bpy.ops.nimble.pose_library(action="APPLY", name="my grip") == {"FINISHED"}
    assert np.abs(pose.current_pose_aa(arm)[1:] - saved[1:]).max() < 1e-6
    assert bpy.ops.nimble.pose_library(action="RENAME", name="my grip",
                                       new_name="grip") == {"FINISHED"}
    assert lib.user_pose_names() == ["grip"]
    with pytest.raises(RuntimeError, match="pose name"):
        bpy.ops.nimble.pose_library(action="SAVE", name="../evil")
    out = tmp_path / "grip.json"
    assert bpy.ops.nimble.export_poses(filepath=str(out), library_pose="grip") == {"FINISHED"}
    assert bpy.ops.nimble.pose_library(action="DELETE", name="grip") == {"FINISHED"}
    assert lib.user_pose_names() == []
    assert bpy.ops.nimble.import_poses(filepath=str(out), to_library=True) == {"FINISHED"}
    assert lib.user_pose_names() == ["grip"]
    # animation out and in: the same evaluated pose on every keyed frame
    rng = np.random.default_rng(1)
    anim = rig(addon, "animation")
    for f in (1, 5):
        params.set_hand_params(arm, theta=rng.normal(size=30) * 0.5)
        anim.keyframe_pose(arm, f)
    bpy.context.scene.frame_start, bpy.context.scene.frame_end = 1, 5
    npz = tmp_path / "anim.npz"
    assert bpy.ops.nimble.export_poses(filepath=str(npz)) == {"FINISHED"}
    written = pose_files.read_pose_file(npz)
    assert written.pose_aa.shape == (5, 20, 3)
    clear_scene()
    assert bpy.ops.nimble.add_hand(model_path=str(toy_packaged_file)) == {"FINISHED"}
    arm2 = bpy.context.view_layer.objects.active
    assert bpy.ops.nimble.import_poses(filepath=str(npz)) == {"FINISHED"}
    for i, f in enumerate(range(1, 6)):
        bpy.context.scene.frame_set(f)
        aa = pose.evaluated_pose_aa(arm2, bpy.context.evaluated_depsgraph_get())
        assert np.abs(aa - written.pose_aa[i]).max() < 1e-4
    lib.delete_pose("grip")
    clear_scene()


@requires_bpy
def test_library_is_seen_by_a_new_file(addon_zip, tmp_path):
    user = tmp_path / "user"
    script = """
import bpy, numpy as np, importlib
lib = importlib.import_module(ADDON.__name__ + ".rig.pose_library")
if ARGS[0] == "save":
    bpy.ops.nimble.add_hand(tissues={"bone"})
    lib.save_pose(bpy.context.view_layer.objects.active, "kept")
else:
    bpy.ops.wm.read_homefile(use_empty=True)
emit(lib.user_pose_names())
"""
    assert run_fresh_blender(script, zip_path=addon_zip, args=["save"], user_dir=user) == [["kept"]]
    assert run_fresh_blender(script, zip_path=addon_zip, args=["load"], user_dir=user) == [["kept"]]


def test_exr_single_part_is_rewritten_as_pass_parts(tmp_path):
    """Blender 4.x's multilayer layout (one part, 'IndexMA') -> Blender 5's (a part per pass,
    'Material Index'), pixels unchanged; a file already in parts is left alone."""
    OpenEXR = pytest.importorskip("OpenEXR")
    from nimble_addon import exr_passes

    rng = np.random.default_rng(0)
    chans = {f"ViewLayer.{p}.{c}": rng.random((4, 5)).astype(np.float32)
             for p, cs in (("Combined", "RGBA"), ("Depth", "Z"), ("IndexMA", "X"),
                           ("IndexOB", "X")) for c in cs}
    pixels = dict(chans)  # (the writer wraps the arrays in Channel objects)
    path = tmp_path / "old.exr"
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, chans).write(str(path))
    assert exr_passes.to_pass_parts(path)
    with OpenEXR.File(str(path), separate_channels=True) as f:
        parts = {p.name(): p for p in f.parts}
        assert set(parts) == {"ViewLayer.Combined", "ViewLayer.Depth",
                              "ViewLayer.Material Index", "ViewLayer.Object Index"}
        got = parts["ViewLayer.Material Index"].channels["ViewLayer.Material Index.X"].pixels
        assert np.array_equal(got, pixels["ViewLayer.IndexMA.X"])
        assert np.array_equal(parts["ViewLayer.Combined"].channels["ViewLayer.Combined.G"].pixels,
                              pixels["ViewLayer.Combined.G"])
    assert not exr_passes.to_pass_parts(path)
