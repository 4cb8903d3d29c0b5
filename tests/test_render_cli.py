"""The three forms of the headless command line share ``cli_main``: the registered
``blender -c nimble_render`` command, the ``-P script -- args`` form and plain Python; and
``render`` writes one image (with annotations) from θ/β/α flags or a JSON file."""

import json

import numpy as np

from nimble_addon import dataset as ds
import pytest

from render_support import ROOT, RUN_CLI, run_blender, run_cli

FORMS_CODE = r"""
import runpy
calls = []
real = bpy.utils.register_cli_command
def spy(name, fn):
    calls.append(name)
    spy.fn = fn
    return real(name, fn)
bpy.utils.register_cli_command = spy
ext.register()
rc_c = spy.fn(["list"])                       # what `blender -b -c nimble_render list` calls
sys.argv = ["blender", "-b", "-P", RUN_CLI, "--", "list"]
import run_cli
rc_p = run_cli.main(list(sys.argv))           # the -P form's argument handling
rc_bad = spy.fn(["render"])                   # missing --out: usage error
# the N-panel's operators on a rig-built hand
from nimble_hand.rig.hand import add_hand
arm = add_hand(bpy.context, model_path=MODEL)
bpy.context.view_layer.objects.active = arm
s = bpy.context.scene.nimble_render
s.preset, s.hdri, s.view_mode = "final", "outdoor", "xray"
ops = [bpy.ops.nimble.render_setup(), bpy.ops.nimble.frame_hand(direction="RANDOM"),
       bpy.ops.nimble.apply_render_preset(preset="dataset"), bpy.ops.nimble.set_hdri(),
       bpy.ops.nimble.set_view_mode()]
scene = bpy.context.scene
state = {"ops": [sorted(o) for o in ops], "panel": hasattr(bpy.types, "VIEW3D_PT_nimble_render"),
         "samples": scene.cycles.samples, "world": scene.world["nimble_hdri"],
         "camera": scene.camera is not None,
         "xray": [m for m in arm.children if m.get("nimble_tissue") == "skin"][0]
                 .data.materials[0].node_tree.nodes["xray"].outputs[0].default_value}
ext.unregister()
print(json.dumps({"calls": calls, "rc_c": rc_c, "rc_p": rc_p, "rc_bad": rc_bad, "state": state}))
"""


def test_cli_forms_share_cli_main_and_panel_operators_work(toy_official_folder):
    res, data = run_blender(f"RUN_CLI = {str(RUN_CLI)!r}\nMODEL = {str(toy_official_folder)!r}\n"
                            + FORMS_CODE)
    assert data is not None, res.stdout[-2000:] + res.stderr[-2000:]
    assert data["calls"] == ["nimble_render"]
    assert data["rc_c"] == 0 and data["rc_p"] == 0 and data["rc_bad"] == 2
    assert res.stdout.count("presets:") == 2 and "studio" in res.stdout
    assert "--out" in res.stderr
    st = data["state"]
    assert st["ops"] == [["FINISHED"]] * 5 and st["panel"] and st["camera"]
    assert st["samples"] == 32 and st["world"] == "outdoor" and st["xray"] > 0


def test_render_one_image_from_params_file(tmp_path, toy_official_folder):
    params = {"theta": [0.5] * 30, "beta": [0.2] * 20, "alpha": [1.0] * 10,
              "root": {"rotation": [0.1, 0.2, 0.3]}, "side": "left"}
    (tmp_path / "p.json").write_text(json.dumps(params))
    out = tmp_path / "img" / "hand.png"
    res = run_cli("render", "--model", toy_official_folder, "--params", tmp_path / "p.json",
                  "--beta", "0.5", "--out", out, "--resolution", "48", "40", "--samples", "2",
                  "--builder", "mesh", "--annotate", "--seed", "3")
    assert res.returncode == 0, res.stderr[-2000:]
    assert out.read_bytes()[:4] == b"\x89PNG"
    ann = json.loads(out.with_suffix(".json").read_text())
    assert ann["theta"] == [0.5] * 30
    assert ann["beta"] == [0.5] + [0.0] * 19  # flags override the file; short vectors pad
    assert ann["root"]["rotation"] == [0.1, 0.2, 0.3] and ann["image_size"] == [48, 40]
    assert ann["side"] == ann["hands"][0]["side"] == "left"  # a batch sample's side re-renders
    uv, _ = ds.project(np.array(ann["keypoints_3d"]), np.array(ann["camera"]["K"]),
                       np.array(ann["camera"]["world_to_camera"]))
    assert np.all((uv > -0.5) & (uv < [47.5, 39.5]))


PACKAGED = ROOT / "nimble_addon" / "data" / "nimble_model.npz"


@pytest.mark.skipif(not PACKAGED.is_file(), reason="the packaged model is not built")
def test_render_pose_preset_with_the_packaged_model(tmp_path):
    out = tmp_path / "rest.png"
    res = run_cli("render", "--pose", "rest", "--out", out, "--resolution", "40", "40",
                  "--samples", "1", "--builder", "mesh", "--annotate")
    assert res.returncode == 0, res.stderr[-2000:]
    ann = json.loads(out.with_suffix(".json").read_text())
    assert ann["pose_preset"] == "rest" and ann["theta"] is None
    assert np.array(ann["pose_aa"]).shape == (20, 3)


def test_render_with_wrinkles_bakes_the_cloth_first(tmp_path):
    from blender_helpers import packaged_model_available

    if not packaged_model_available():
        pytest.skip("the packaged model nimble_addon/data/nimble_model.npz is not built yet")
    out, blend = tmp_path / "w.png", tmp_path / "w.blend"
    args = ("render", "--pose", "thumb_adduction", "--out", out, "--resolution", "32", "32",
            "--samples", "1", "--blend", blend)
    bad = run_cli(*args, "--wrinkles", "--builder", "mesh")
    assert bad.returncode == 2 and "--wrinkles needs the rig" in bad.stderr and not out.exists()
    res = run_cli(*args, "--wrinkles")
    assert res.returncode == 0, res.stderr[-2000:]
    assert "simulated the wrinkles of 1 hand(s)" in res.stdout
    assert out.read_bytes()[:4] == b"\x89PNG"
    code = f"""
ext.register()
bpy.ops.wm.open_mainfile(filepath={str(blend)!r})
skin = [o for o in bpy.data.objects if o.get("nimble_tissue") == "skin"][0]
arm = skin.parent
print(json.dumps({{"mods": [m.type for m in skin.modifiers],
                   "wrinkles": bool(arm.nimble.use_wrinkles),
                   "colliders": sorted(o["nimble_tissue"] for o in bpy.data.objects
                                       if any(m.type == "COLLISION" for m in o.modifiers))}}))
"""
    res, data = run_blender(code)
    assert data is not None, res.stdout[-2000:] + res.stderr[-2000:]
    assert data["wrinkles"] and "CLOTH" in data["mods"]
    assert data["colliders"] == ["bone", "muscle"]


@pytest.mark.parametrize("builder", ["mesh", "rig"])
def test_render_grows_a_forearm_with_either_builder(tmp_path, builder):
    out, blend = tmp_path / "arm.png", tmp_path / "arm.blend"
    args = ("render", "--pose", "rest", "--out", out, "--resolution", "40", "40", "--samples", "1")
    res = run_cli(*args, "--forearm-mm", "5", "--builder", builder)
    assert res.returncode == 2 and "--forearm-mm" in res.stderr, res.stderr[-2000:]
    assert not out.exists()
    res = run_cli(*args, "--builder", builder, "--forearm-mm", "150", "--blend", blend)
    assert res.returncode == 0, res.stderr[-2000:]
    assert out.is_file()
    _, data = run_blender(f"""
        import numpy as np
        bpy.ops.wm.open_mainfile(filepath={str(blend)!r})
        arms = [o for o in bpy.data.objects if o.name.endswith(" forearm")]
        co = np.array([arms[0].matrix_world @ v.co for v in arms[0].data.vertices]
                      if arms else [[0.0, 0.0, 0.0]])
        print(json.dumps({{"forearms": len(arms),
                          "extent_mm": float(np.ptp(co, axis=0).max() * 1000)}}))
    """)
    assert data is not None and data["forearms"] == 1, data
    assert data["extent_mm"] > 140, data  # the exact reach is tests/test_forearm.py's


def test_render_applies_the_capture_flags_like_the_batch(tmp_path, toy_official_folder):
    from nimble_addon.png_io import read_png

    common = ["--model", toy_official_folder, "--resolution", "48", "48", "--samples", "2",
              "--builder", "mesh", "--annotate", "--seed", "5", "--hdri", "studio"]
    plain, shot = tmp_path / "plain.png", tmp_path / "shot.png"
    res = run_cli("render", "--out", plain, *common)
    assert res.returncode == 0, res.stderr[-2000:]
    table = {"dof_probability": 1, "f_stop": [2.8, 2.8], "noise_probability": 1,
             "noise": [0.03, 0.03], "jpeg_probability": 1, "jpeg_quality": [60, 60],
             "motion_blur_probability": 1}
    res = run_cli("render", "--out", shot, "--capture", json.dumps(table), *common)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "capture f/2.8, noise 0.0300, JPEG q60, motion blur" in res.stdout
    a = json.loads(plain.with_suffix(".json").read_text())
    b = json.loads(shot.with_suffix(".json").read_text())
    assert a["capture"] is None
    c = b["capture"]
    assert c["dof"]["f_stop"] == pytest.approx(2.8) and c["jpeg_quality"] == 60
    assert c["noise"]["read"] == pytest.approx(0.03) and c["motion_blur"]["travel"] > 0
    assert c["white_balance"] == 0.75 and len(c["white_balance_error"]) == 3
    # the same hand and camera: the effects change the pixels, not the ground truth
    assert a["keypoints_2d"] == b["keypoints_2d"]
    pa = read_png(plain).astype(float)
    pb = read_png(shot).astype(float)
    assert pa.shape == pb.shape
    # the noise: neighbouring pixels differ more than in the plain render
    assert np.abs(np.diff(pb, axis=1)).mean() > 1.5 * np.abs(np.diff(pa, axis=1)).mean()
    res = run_cli("render", "--out", tmp_path / "bad.png", "--capture", '{"jpeg": 1}', *common)
    assert res.returncode == 2 and "unknown setting 'jpeg'" in res.stderr
    assert not (tmp_path / "bad.png").exists()
