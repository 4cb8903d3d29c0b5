"""Fresh Blender processes: the extension installed from its built zip builds hands from the
authors' layout and the packaged format; a saved .blend reopened in another fresh process
keeps working drivers and sliders (without auto-run scripts)."""

import pytest

from blender_helpers import (  # noqa: F401 - fixtures
    addon_zip,
    packaged_model_available,
    requires_bpy,
    run_fresh_blender,
    toy_packaged_file,
)

pytestmark = requires_bpy

COMMON = """
import importlib
import numpy as np
import nimble_addon
params = importlib.import_module(ADDON.__name__ + ".rig.params")
pose = importlib.import_module(ADDON.__name__ + ".rig.pose")
hand = importlib.import_module(ADDON.__name__ + ".rig.hand")
util = importlib.import_module(ADDON.__name__ + ".rig.util")
M = np.asarray(nimble_addon.MODEL_TO_BLENDER)

def errors(arm, ref):
    out = {}
    for tissue, (idx, co) in params.evaluated_vertices(arm).items():
        mm = (co - M[:3, 3]) @ np.linalg.inv(M[:3, :3]).T
        out[tissue] = float(np.abs(mm - ref[idx]).max())
    return out

def random_check(arm, model, seed):
    rng = np.random.default_rng(seed)
    th, be, ro = rng.normal(size=30), rng.normal(size=20), rng.normal(size=3) * 0.7
    params.set_hand_params(arm, theta=th, beta=be, root_rotation=ro)
    e1 = errors(arm, model.forward(theta=th, beta=be, root_rotation=ro).vertices[0])
    q = rng.normal(size=(20, 4))
    q[:, 0] = np.abs(q[:, 0]) + 1
    q /= np.linalg.norm(q, axis=1)[:, None]
    pose.set_bone_quats(arm, q, keep_hemisphere=False)
    arm.update_tag(); bpy.context.view_layer.update()
    e2 = errors(arm, model.forward(pose_aa=pose.current_pose_aa(arm), beta=be).vertices[0])
    return max(max(e1.values()), max(e2.values())), sorted(e1)
"""

BUILD = COMMON + """
import sys
sys.path.insert(0, ARGS[3])
assert not bpy.context.preferences.filepaths.use_scripts_auto_execute
official, packaged, blend = ARGS[0], ARGS[1], ARGS[2]
paths = [official, packaged] + ([""] if ARGS[4] == "1" else [])
for path in paths:
    assert bpy.ops.nimble.add_hand(model_path=path) == {"FINISHED"}
    arm = bpy.context.view_layer.objects.active
    err, tissues = random_check(arm, nimble_addon.load_model(path or None), 0)
    emit({"path": path, "err": err, "tissues": tissues, "name": arm.name})
arm = bpy.data.objects["NIMBLE Hand.001"]  # the packaged-format toy gets keys
bpy.context.view_layer.objects.active = arm
params.set_hand_params(arm, theta=np.full(30, 0.2), beta=np.full(20, 0.3))
bpy.ops.nimble.keyframe_pose()
bpy.ops.wm.save_as_mainfile(filepath=blend)
emit({"saved": blend, "hands": [a.name for a in util.find_hands(bpy.context.scene)]})
"""

REOPEN = COMMON + """
blend, packaged = ARGS[0], ARGS[1]
assert not bpy.context.preferences.filepaths.use_scripts_auto_execute
bpy.ops.wm.open_mainfile(filepath=blend)
hands = util.find_hands(bpy.context.scene)
drivers_ok = all(d.driver.is_valid for a in hands for o in util.hand_meshes(a).values()
                 for d in o.data.shape_keys.animation_data.drivers)
results = {"hands": [a.name for a in hands], "drivers_ok": drivers_ok}
bpy.context.view_layer.update()
for arm in hands:
    model = nimble_addon.load_model(arm.nimble.model_path or None)
    if arm.animation_data is not None and arm.animation_data.action is not None:
        # the keyed hand shows its saved, keyed pose; then drop the keys to move sliders
        ref = model.forward(theta=np.full(30, 0.2), beta=np.full(20, 0.3),
                            root_rotation=np.array(arm.nimble.root_rotation)).vertices[0]
        results[arm.name + " keyed"] = max(errors(arm, ref).values())
        arm.animation_data_clear()
    err, _ = random_check(arm, model, 5)
    results[arm.name] = err
# the add-on disables and enables cleanly (menu entry, property group, classes)
bpy.ops.preferences.addon_disable(module=ADDON.__name__)
def op_registered():
    try:
        bpy.ops.nimble.add_hand.get_rna_type()
        return True
    except (KeyError, AttributeError, RuntimeError):
        return False
results["disabled_clean"] = not hasattr(bpy.types.Object, "nimble") and not op_registered()
bpy.ops.preferences.addon_enable(module=ADDON.__name__)
results["reenabled"] = hasattr(bpy.types.Object, "nimble") and op_registered() and \
    all(a.nimble.is_hand for a in hands)
emit(results)
"""


@pytest.fixture(scope="module")
def saved_blend(addon_zip, toy_official_folder, toy_packaged_file, tmp_path_factory):
    from pathlib import Path

    blend = tmp_path_factory.mktemp("blend") / "hands.blend"
    out = run_fresh_blender(BUILD, zip_path=addon_zip, args=[
        str(toy_official_folder), str(toy_packaged_file), str(blend),
        str(Path(__file__).resolve().parent), "1" if packaged_model_available() else "0"])
    return out, blend


def test_fresh_install_builds_from_both_layouts(saved_blend):
    out, _ = saved_blend
    builds = [o for o in out if "err" in o]
    assert len(builds) == (3 if packaged_model_available() else 2)
    for b in builds:
        assert b["tissues"] == ["bone", "muscle", "skin"]
        assert b["err"] < 0.01, b
    assert len(out[-1]["hands"]) == len(builds)


def test_reopened_file_keeps_drivers_and_sliders(saved_blend, addon_zip, toy_packaged_file):
    _, blend = saved_blend
    (res,) = run_fresh_blender(
        REOPEN, zip_path=addon_zip, args=[str(blend), str(toy_packaged_file)]
    )
    assert len(res["hands"]) == (3 if packaged_model_available() else 2) and res["drivers_ok"]
    for name in res["hands"]:
        assert res[name] < 0.01, res
    assert res["NIMBLE Hand.001 keyed"] < 0.01, res
    assert res["disabled_clean"] and res["reenabled"], res
