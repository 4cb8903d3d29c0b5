"""A .blend with a hand, opened while the extension is disabled and evaluated (the β drivers
fail and are marked invalid, the α maps come back blank), then the extension is enabled: the
open file's hands are repaired (drivers re-armed, geometry equal to the core's, α maps
regenerated) without reopening the file."""

import pytest

from blender_helpers import addon_zip, requires_bpy, run_fresh_blender  # noqa: F401 - fixtures

pytestmark = requires_bpy

SCRIPT = """
import importlib
import numpy as np
import nimble_addon
params = importlib.import_module(ADDON.__name__ + ".rig.params")
util = importlib.import_module(ADDON.__name__ + ".rig.util")
material = importlib.import_module(ADDON.__name__ + ".rendering.material")
M = np.asarray(nimble_addon.MODEL_TO_BLENDER)
official, blend = ARGS

def drivers(arm):
    return [d for o in util.hand_meshes(arm).values()
            for d in o.data.shape_keys.animation_data.drivers]

def alpha_pixels(arm):
    mat = material.find_skin_material(util.hand_meshes(arm)["skin"])
    images = material.skin_delta_images(mat)
    rgb = {k: np.asarray(img.pixels[:]).reshape(-1, img.channels)[:, :3]
           for k, img in images.items()}
    return {k: float(np.abs(v).sum()) for k, v in rgb.items()}

def errors(arm, ref):
    out = {}
    for tissue, (idx, co) in params.evaluated_vertices(arm).items():
        mm = (co - M[:3, 3]) @ np.linalg.inv(M[:3, :3]).T
        out[tissue] = float(np.abs(mm - ref[idx]).max())
    return max(out.values())

rng = np.random.default_rng(3)
th, be, al = rng.normal(size=30), rng.normal(size=20) * 1.5, rng.normal(size=10) * 2
assert bpy.ops.nimble.add_hand(model_path=official) == {"FINISHED"}
arm = bpy.context.view_layer.objects.active
params.set_hand_params(arm, theta=th, beta=be, alpha=al)
bpy.context.view_layer.update()
name = arm.name
saved_alpha = alpha_pixels(arm)
bpy.ops.wm.save_as_mainfile(filepath=blend)

bpy.ops.preferences.addon_disable(module=ADDON.__name__)
bpy.ops.wm.open_mainfile(filepath=blend)
bpy.context.view_layer.update()
arm = bpy.data.objects[name]
invalid_before = sum(not d.driver.is_valid for d in drivers(arm))
alpha_before = alpha_pixels(arm)

bpy.ops.preferences.addon_enable(module=ADDON.__name__)
bpy.context.view_layer.update()
arm = bpy.data.objects[name]
ref = nimble_addon.load_model(official).forward(theta=th, beta=be).vertices[0]
emit({"n_drivers": len(drivers(arm)), "invalid_before": invalid_before,
      "invalid_after": sum(not d.driver.is_valid for d in drivers(arm)),
      "error_mm": errors(arm, ref), "saved_alpha": saved_alpha, "alpha_before": alpha_before,
      "alpha_after": alpha_pixels(arm)})
"""


def test_enabling_the_extension_repairs_an_open_files_hands(addon_zip, toy_official_folder,
                                                            tmp_path):
    (res,) = run_fresh_blender(SCRIPT, zip_path=addon_zip,
                               args=[str(toy_official_folder), str(tmp_path / "hand.blend")])
    # The situation is reproduced: β drivers invalid, α maps blank ...
    assert res["invalid_before"] > 0, res
    assert res["saved_alpha"] and all(v > 0 for v in res["saved_alpha"].values()), res
    assert all(v == 0 for v in res["alpha_before"].values()), res
    # ... and repaired by enabling.
    assert res["invalid_after"] == 0, res
    assert res["error_mm"] < 0.01, res
    for k, v in res["saved_alpha"].items():
        assert res["alpha_after"][k] == pytest.approx(v, rel=1e-3), res
