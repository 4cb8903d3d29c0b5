"""The rig's forearm (rig/forearm.py) against the core (nimble_addon.forearm): the property, the
evaluated forearm vs ``forearm_from_forward`` for random θ / β / root rotations and hand-posed
bones, the seam, reach, no inverted triangle over the wrist's range, removal and rebuild, its
own pass index outside the hand's mask, left hands, and a saved file reopened in a fresh
process."""

import importlib

import numpy as np
import pytest

from nimble_addon import forearm as fa_core

from blender_helpers import (  # noqa: F401 - fixtures
    addon,
    addon_zip,
    bpy_clean,
    model_from_blender,
    requires_bpy,
    requires_packaged,
    rig,
    run_fresh_blender,
)

pytestmark = [requires_bpy, requires_packaged]
TOL_MM = 0.01


@pytest.fixture(scope="module")
def model():
    import nimble_addon

    return nimble_addon.load_model()


def _evaluated(bpy, obj):
    """(n, 3) evaluated vertices of ``obj`` in model mm (world space; the hands here sit at the
    origin, so that is their armature's space)."""
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    me = ev.to_mesh()
    try:
        co = np.empty(3 * len(me.vertices), np.float32)
        me.vertices.foreach_get("co", co)
        mw = np.array(ev.matrix_world)
    finally:
        ev.to_mesh_clear()
    return model_from_blender(co.reshape(-1, 3).astype(np.float64) @ mw[:3, :3].T + mw[:3, 3])


def _faces(obj):
    loops = np.empty(len(obj.data.loops), np.int32)
    obj.data.loops.foreach_get("vertex_index", loops)
    return loops.reshape(-1, 3)


def _core(model, layout, side="right", **kw):
    from nimble_addon import forearm as fa
    from nimble_addon.handedness import forward_side

    out = model.forward(**kw) if side == "right" else forward_side(model, side, **kw)
    return fa.forearm_from_forward(model, layout, out, kw.get("beta"))[0], out


def _new_hand(bpy, addon, **kw):
    return rig(addon, "hand").add_hand(bpy.context, **kw)


def test_new_hands_have_a_forearm_outside_the_hand_mask(bpy_clean, addon, model):
    bpy = bpy_clean
    arm = _new_hand(bpy, addon)
    forearm = rig(addon, "forearm")
    assert arm.nimble.forearm_mm == rig(addon, "hand").DEFAULT_FOREARM_MM > 0
    obj = forearm.forearm_of(arm)
    assert obj is not None and obj.parent == arm and obj["nimble_tissue"] == "forearm"
    assert "forearm" not in rig(addon, "util").hand_meshes(arm)
    skin = rig(addon, "util").hand_meshes(arm)["skin"]
    # own object index and own material index (the skin's mask is material index 200)
    assert obj.pass_index == 4 and obj.pass_index != skin.pass_index
    mat = obj.data.materials[0]
    assert mat.pass_index == 210 and mat.get("nimble_forearm")
    skin_mat = skin.data.materials[0]
    assert skin_mat.pass_index == 200 and mat != skin_mat

    def images(m):
        return sorted(n.image.name for n in m.node_tree.nodes if n.type == "TEX_IMAGE" and n.image)

    assert images(mat) == images(skin_mat)  # α updates of the skin's images reach it
    assert forearm.stump_hidden(skin.data, model)
    # the renders' subsurface scattering fades out at the seam on both sides (see the core)
    for m in (mat, skin_mat):
        assert m.node_tree.nodes.get("seam subsurface") is not None
    n = len(fa_core.cached_layout(rig(addon, "models").get_model(""), 240.0)[0].loop)
    for o in (obj, skin):
        d = np.empty(len(o.data.vertices), np.float32)
        o.data.attributes[forearm.SUBSURFACE_ATTR].data.foreach_get("value", d)
        assert d.max() == 1.0 and d.min() == 0.0
    d = np.empty(len(obj.data.vertices), np.float32)
    obj.data.attributes[forearm.SUBSURFACE_ATTR].data.foreach_get("value", d)
    assert np.all(d[:n] == 1.0)
    # the render set-up rebuilds the skin material: the fade comes back with it
    bpy.context.view_layer.objects.active = arm
    assert bpy.ops.nimble.render_setup() == {"FINISHED"}
    assert skin.data.materials[0].node_tree.nodes.get("seam subsurface") is not None


def test_rig_forearm_matches_the_core(bpy_clean, addon, model):
    bpy = bpy_clean
    params, forearm, pose = rig(addon, "params"), rig(addon, "forearm"), rig(addon, "pose")
    arm = _new_hand(bpy, addon)
    obj = forearm.forearm_of(arm)
    layout = fa_core.cached_layout(model, arm.nimble.forearm_mm)[0]
    skin = rig(addon, "util").hand_meshes(arm)["skin"]
    rng = np.random.default_rng(11)
    worst, seam = 0.0, 0.0
    for _ in range(3):
        th, be, ro = rng.normal(size=30), rng.normal(size=20), rng.normal(size=3)
        params.set_hand_params(arm, theta=th, beta=be, root_rotation=ro)
        ref, _ = _core(model, layout, theta=th, beta=be, root_rotation=ro)
        got = _evaluated(bpy, obj)
        worst = max(worst, float(np.abs(got - ref).max()))
        seam = max(seam, float(np.abs(got[: len(layout.loop)]
                                      - _evaluated(bpy, skin)[layout.loop]).max()))
    # bones posed by hand: the corrective drivers read the bones, not θ
    q = rng.normal(size=(20, 4))
    q[:, 0] = np.abs(q[:, 0]) + 1.5
    q /= np.linalg.norm(q, axis=1)[:, None]
    pose.set_bone_quats(arm, q, keep_hemisphere=False)
    arm.update_tag()
    bpy.context.view_layer.update()
    ref, _ = _core(model, layout, pose_aa=pose.current_pose_aa(arm), beta=be)
    worst = max(worst, float(np.abs(_evaluated(bpy, obj) - ref).max()))
    print(f"rig forearm vs core: max {worst:.5f} mm; seam vs skin loop {seam:.5f} mm")
    assert worst < TOL_MM
    assert seam < TOL_MM


def test_reach_and_removal_keep_the_hand(bpy_clean, addon, model):
    bpy = bpy_clean
    params, forearm = rig(addon, "params"), rig(addon, "forearm")
    arm = _new_hand(bpy, addon)
    be = np.random.default_rng(2).normal(size=20)
    params.set_hand_params(arm, beta=be)
    skin = rig(addon, "util").hand_meshes(arm)["skin"]
    arm.nimble.forearm_mm = 0.0
    bpy.context.view_layer.update()
    assert forearm.forearm_of(arm) is None
    assert not forearm.stump_hidden(skin.data, model)
    assert forearm.SUBSURFACE_ATTR not in skin.data.attributes
    assert not any(o.name.endswith("forearm") for o in bpy.data.objects)
    ev = skin.evaluated_get(bpy.context.evaluated_depsgraph_get())
    assert len(ev.data.polygons) == len(model.skin_f)  # the stump is back
    for length in (150.0, 120.0):
        arm.nimble.forearm_mm = length
        bpy.context.view_layer.update()
        obj = forearm.forearm_of(arm)
        layout = fa_core.cached_layout(model, length)[0]
        ref, out = _core(model, layout, beta=be)
        assert np.abs(_evaluated(bpy, obj) - ref).max() < TOL_MM  # β kept
    # the packaged hand at rest (mean shape and pose) reaches the length past the wrist joint
    # (other shapes scale it with the hand's length)
    params.set_hand_params(arm, beta=np.zeros(20))
    ref, out = _core(model, layout)
    reach = float(((_evaluated(bpy, obj) - out.joints[0, 0]) @ layout.axis).max())
    print(f"forearm_mm {length}: reach {reach:.2f} mm past the wrist joint")
    assert reach >= length


def _skin_state(bpy, skin):
    """What a skin mesh is made of: faces, edges, corner UVs, the shading, the attributes'
    names and the values of the user-facing ones, the shape keys, the modifiers."""
    me = skin.data
    edges = np.empty(2 * len(me.edges), np.int32)
    me.edges.foreach_get("vertices", edges)
    uv = np.empty(2 * len(me.loops), np.float32)
    me.uv_layers["UVMap"].data.foreach_get("uv", uv)
    smooth = np.empty(len(me.polygons), bool)
    me.polygons.foreach_get("use_smooth", smooth)
    mat = np.empty(len(me.polygons), np.int32)
    me.polygons.foreach_get("material_index", mat)
    keys = []
    for kb in me.shape_keys.key_blocks:
        co = np.empty(3 * len(me.vertices), np.float32)
        kb.data.foreach_get("co", co)
        keys.append(co)
    attrs = {}
    for a in me.attributes:
        if a.name.startswith(".") or a.domain != "POINT" or a.data_type not in ("INT", "BOOLEAN"):
            continue
        values = np.empty(len(a.data), bool if a.data_type == "BOOLEAN" else np.int32)
        a.data.foreach_get("value", values)
        attrs[a.name] = values
    return {"faces": _faces(skin), "edges": edges.reshape(-1, 2), "uv": uv, "smooth": smooth,
            "material": mat, "keys": np.stack(keys),
            "key names": [kb.name for kb in me.shape_keys.key_blocks],
            "attributes": sorted((a.name, a.domain, a.data_type) for a in me.attributes
                                 if not a.name.startswith(".")),
            "attribute values": attrs, "groups": [g.name for g in skin.vertex_groups],
            "modifiers": [(m.name, m.type) for m in skin.modifiers]}


def _same(a, b):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray):
        return a.shape == b.shape and np.array_equal(a, b)
    return a == b


def test_stump_faces_leave_the_skin_mesh_and_come_back(bpy_clean, addon, model):
    """The stump's faces are out of the skin's mesh data while the hand has a forearm (no
    modifier does it: the evaluated skin is the mesh), every vertex and key stays, and at
    forearm_mm = 0 the skin is again exactly a new hand's without a forearm."""
    bpy = bpy_clean
    forearm, util = rig(addon, "forearm"), rig(addon, "util")
    plain = _skin_state(bpy, util.hand_meshes(_new_hand(bpy, addon, forearm_mm=0.0))["skin"])
    arm = _new_hand(bpy, addon)
    skin = util.hand_meshes(arm)["skin"]
    layout = fa_core.cached_layout(model, arm.nimble.forearm_mm)[0]
    with_forearm = _skin_state(bpy, skin)
    assert forearm.stump_hidden(skin.data, model)
    stump = layout.hidden[plain["faces"]].any(axis=1)
    assert 0 < stump.sum() < len(stump)
    assert np.array_equal(with_forearm["faces"], plain["faces"][~stump])  # order kept
    assert not layout.hidden[with_forearm["faces"]].any()
    used = np.zeros(len(layout.hidden), bool)
    used[with_forearm["faces"].ravel()] = True
    assert not np.isin(with_forearm["edges"], np.flatnonzero(~used)).any()  # no loose edges
    for k in ("keys", "key names", "groups", "attribute values", "modifiers"):
        assert _same(with_forearm[k], plain[k]), k
    # nothing in the modifier stack changes the topology: the evaluated skin is the mesh
    ev = skin.evaluated_get(bpy.context.evaluated_depsgraph_get())
    assert len(ev.data.polygons) == len(skin.data.polygons)
    assert len(ev.data.vertices) == len(skin.data.vertices)
    # the render scene's views without the forearm show the closed hand, and back
    scene_forearm = importlib.import_module(f"{addon.__name__}.rendering.forearm")
    wrapped = scene_forearm.RigForearm(arm, model)
    wrapped.set_visible(False)
    assert _same(_skin_state(bpy, skin)["faces"], plain["faces"])
    wrapped.set_visible(True)
    assert _same(_skin_state(bpy, skin), with_forearm)
    arm.nimble.forearm_mm = 0.0
    assert not forearm.stump_hidden(skin.data, model)
    restored = _skin_state(bpy, skin)
    different = [k for k in plain if not _same(plain[k], restored[k])]
    assert not different, different
    arm.nimble.forearm_mm = 200.0  # and out again
    assert _same(_skin_state(bpy, skin)["faces"], with_forearm["faces"])


def _wrist_rotation(layout, flex_deg, dev_deg, pro_deg):
    from nimble_addon.rotations import aa_to_matrix, matrix_to_aa

    r = (aa_to_matrix(np.radians(pro_deg) * layout.axis[None])[0]
         @ aa_to_matrix(np.radians(dev_deg) * layout.e2[None])[0]
         @ aa_to_matrix(np.radians(flex_deg) * layout.e1[None])[0])
    return matrix_to_aa(r[None])[0]


def test_no_inverted_triangle_over_the_wrist_range(bpy_clean, addon, model):
    from nimble_addon.rotations import aa_to_matrix

    bpy = bpy_clean
    params, forearm = rig(addon, "params"), rig(addon, "forearm")
    arm = _new_hand(bpy, addon)
    obj = forearm.forearm_of(arm)
    layout = fa_core.cached_layout(model, arm.nimble.forearm_mm)[0]
    skin = rig(addon, "util").hand_meshes(arm)["skin"]
    # the forearm's faces and the hand's skin faces within 25 mm of the seam: the wrist
    sf = _faces(skin)
    t = (model.vert[model.tissue_slices["skin"]] - model.rest_joints()[0, 0]) @ layout.axis
    near = ((t[sf] > layout.cut_mm - 25.0) & ~layout.hidden[sf]).all(axis=1)
    n_skin = len(skin.data.vertices)
    f = np.concatenate([sf[near], _faces(obj) + n_skin])

    def wrist():
        return np.concatenate([_evaluated(bpy, skin), _evaluated(bpy, obj)])

    def normals(v):
        n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    params.set_hand_params(arm, theta=np.zeros(30), root_rotation=np.zeros(3))
    rest_n = normals(wrist())
    worst = 1.0
    theta = np.random.default_rng(5).normal(size=30) * 1.5
    for flex, dev, pro in [(-80, 0, 0), (80, 0, 0), (0, -30, 0), (0, 20, 0), (0, 0, -90),
                           (0, 0, 90), (60, 20, 90), (-80, -30, -90)]:
        rot = _wrist_rotation(layout, flex, dev, pro)
        params.set_hand_params(arm, theta=theta, root_rotation=rot)
        r = aa_to_matrix(rot[None])[0]
        worst = min(worst, float((normals(wrist()) * (rest_n @ r.T)).sum(1).min()))
    print(f"min cos(face normal, rotated rest normal) over the wrist range: {worst:.3f}")
    assert worst > 0.2


def test_left_hand_forearm(bpy_clean, addon, model):
    bpy = bpy_clean
    params, forearm = rig(addon, "params"), rig(addon, "forearm")
    arm = _new_hand(bpy, addon, side="LEFT")
    obj = forearm.forearm_of(arm)
    layout = fa_core.cached_layout(model, arm.nimble.forearm_mm)[0]
    rng = np.random.default_rng(8)
    th, be, ro = rng.normal(size=30), rng.normal(size=20), rng.normal(size=3)
    params.set_hand_params(arm, theta=th, beta=be, root_rotation=ro)
    ref, _ = _core(model, layout, side="left", theta=th, beta=be, root_rotation=ro)
    assert np.abs(_evaluated(bpy, obj) - ref).max() < TOL_MM
    assert obj.vertex_groups[0].name.endswith(".L")
    # outward faces: the evaluated tube's signed volume with a cap at each end is positive
    v = _evaluated(bpy, obj)
    f = _faces(obj)
    c = v[: len(layout.loop)].mean(0)
    vol = np.einsum("ij,ij->i", v[f[:, 0]] - c, np.cross(v[f[:, 1]] - c, v[f[:, 2]] - c)).sum()
    assert vol > 0


def test_render_scene_rig_builder_has_the_forearm(bpy_clean, addon, model):
    scene_mod = importlib.import_module(f"{addon.__name__}.rendering.scene")
    bpy = bpy_clean
    hand = scene_mod.HandScene(bpy.context.scene, tissues=("skin",), builder="rig",
                               forearm_mm=200.0)
    assert hand.forearm is not None and hand.forearm.obj.pass_index == 4
    assert "forearm" not in hand.meshes
    hand.set_params(alpha=np.full(10, 0.8))
    col = np.empty(4 * len(hand.forearm.obj.data.vertices), np.float32)
    hand.forearm.obj.data.attributes["nimble_forearm_colour"].data.foreach_get("color", col)
    assert 0.0 < col.reshape(-1, 4)[:, :3].min() < col.reshape(-1, 4)[:, :3].max() < 1.0
    hand.set_view("xray")
    assert hand.forearm.obj.hide_render
    hand.set_view("skin")
    assert not hand.forearm.obj.hide_render
    hand.remove()
    assert not any(o.name.endswith("forearm") for o in bpy.data.objects)
    # the default render scene builds no forearm for the rig either (forearm_mm = 0)
    hand = scene_mod.HandScene(bpy.context.scene, tissues=("skin",), builder="rig")
    assert hand.forearm is None and hand.armature.nimble.forearm_mm == 0


SAVE = """
import importlib
params = importlib.import_module(ADDON.__name__ + ".rig.params")
hand = importlib.import_module(ADDON.__name__ + ".rig.hand")
arm = hand.add_hand(bpy.context, forearm_mm=180.0)
bpy.ops.wm.save_as_mainfile(filepath=ARGS[0])
emit({"saved": True})
"""

REOPEN = """
import importlib
import numpy as np
import nimble_addon
from nimble_addon import forearm as fa
params = importlib.import_module(ADDON.__name__ + ".rig.params")
rf = importlib.import_module(ADDON.__name__ + ".rig.forearm")
bpy.ops.wm.open_mainfile(filepath=ARGS[0])
arm = bpy.data.objects["NIMBLE Hand"]
obj = rf.forearm_of(arm)
model = nimble_addon.load_model()
layout = fa.build_layout(model, 180.0)
rng = np.random.default_rng(1)
th, be, ro = rng.normal(size=30), rng.normal(size=20), rng.normal(size=3)
params.set_hand_params(arm, theta=th, beta=be, root_rotation=ro)
ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
me = ev.to_mesh()
co = np.array([tuple(v.co) for v in me.vertices])
ev.to_mesh_clear()
M = np.asarray(nimble_addon.MODEL_TO_BLENDER)
mm = (co - M[:3, 3]) @ np.linalg.inv(M[:3, :3]).T
ref = fa.forearm_from_forward(model, layout, model.forward(theta=th, beta=be, root_rotation=ro),
                              be)[0]
emit({"err": float(np.abs(mm - ref).max()), "forearm_mm": arm.nimble.forearm_mm,
      "stump out": rf.stump_hidden(rf.skin_of(arm).data, model),
      "faces": len(rf.skin_of(arm).data.polygons), "model faces": len(model.skin_f)})
"""


def test_saved_file_reopened_in_a_fresh_process(addon_zip, tmp_path):
    blend = tmp_path / "forearm.blend"
    run_fresh_blender(SAVE, zip_path=addon_zip, args=[str(blend)], timeout=400)
    (res,) = run_fresh_blender(REOPEN, zip_path=addon_zip, args=[str(blend)], timeout=400)
    assert res["forearm_mm"] == 180.0 and res["stump out"]
    assert res["faces"] < res["model faces"]
    assert res["err"] < TOL_MM


def test_gltf_export_carries_the_forearm(bpy_clean, addon, model, tmp_path):
    from scipy.spatial import cKDTree

    bpy = bpy_clean
    params, forearm, anim = rig(addon, "params"), rig(addon, "forearm"), rig(addon, "animation")
    arm = _new_hand(bpy, addon, tissues=("skin",))
    rng = np.random.default_rng(3)
    params.set_hand_params(arm, beta=rng.normal(size=20))
    for f in (1, 2):
        params.set_hand_params(arm, theta=rng.normal(size=30), root_rotation=rng.normal(size=3))
        anim.keyframe_pose(arm, f)
    bpy.context.scene.frame_start, bpy.context.scene.frame_end = 1, 2
    obj = forearm.forearm_of(arm)
    skin = rig(addon, "util").hand_meshes(arm)["skin"]
    n_skin = len(skin.data.polygons)  # the stump's faces are out
    assert n_skin < len(model.skin_f)
    ref = {}
    for f in (1, 2):
        bpy.context.scene.frame_set(f)
        ref[f] = _evaluated(bpy, obj)
    out = tmp_path / "hand.glb"
    assert bpy.ops.nimble.export(filepath=str(out), format="GLTF") == {"FINISHED"}
    assert forearm.forearm_of(arm) == obj
    # without the forearm, the skin is exported whole (its copy gets the stump's faces back)
    hand_only = tmp_path / "hand_only.glb"
    assert bpy.ops.nimble.export(filepath=str(hand_only), format="GLTF",
                                 include_forearm=False) == {"FINISHED"}
    assert forearm.stump_hidden(skin.data, model) and len(skin.data.polygons) == n_skin
    n_forearm = len(obj.data.polygons)
    from blender_helpers import clear_scene

    clear_scene()
    bpy.ops.import_scene.gltf(filepath=str(hand_only))
    assert sorted(len(o.data.polygons) for o in bpy.context.scene.objects
                  if o.type == "MESH" and o.find_armature()) == [len(model.skin_f)]
    clear_scene()
    bpy.ops.import_scene.gltf(filepath=str(out))
    meshes = {len(o.data.polygons): o for o in bpy.context.scene.objects
              if o.type == "MESH" and o.find_armature()}
    assert sorted(meshes) == sorted([n_forearm, n_skin])
    imported = meshes[n_forearm]
    worst = 0.0
    for f in (1, 2):
        bpy.context.scene.frame_set(f)
        d, _ = cKDTree(ref[f]).query(_evaluated(bpy, imported))
        worst = max(worst, float(d.max()))
    print(f"glTF forearm round trip: max {worst:.5f} mm")
    assert worst < 0.1


def test_rig_batch_masks_leave_the_forearm_out(tmp_path):
    """A one-sample dataset batch with the rig builder: the forearm is in the render (object
    index 4, its own index in the annotation) and outside the hand's amodal skin mask."""
    import json

    import OpenEXR
    from render_support import run_cli

    job = {"samples": 1, "seed": 3, "preset": "preview", "resolution": [96, 96],
           "cycles_samples": 1, "passes": ["tissue_index", "amodal"], "forearm_mm": 240,
           "tissues": ["skin"]}
    (tmp_path / "job.json").write_text(json.dumps(job))
    out = tmp_path / "out"
    res = run_cli("batch", "--job", tmp_path / "job.json", "--out", out, "--builder", "rig")
    assert res.returncode == 0, res.stderr[-3000:]
    ann = json.loads((out / "000000.json").read_text())
    assert ann["passes"]["tissue_index"]["forearm"] == 4
    with OpenEXR.File(str(out / "000000.masks.exr")) as f:
        skin = np.asarray(f.channels()["skin"].pixels)
    with OpenEXR.File(str(out / "000000.exr"), separate_channels=True) as f:
        part = next(p for p in f.parts if "Object Index" in p.name())
        index = np.rint(next(iter(part.channels.values())).pixels)
    forearm = index == 4
    assert forearm.sum() > 20 and (index == 1).sum() > 20
    # the hand's mask covers the visible hand, not the visible forearm (the hand may lie
    # behind a few forearm pixels)
    assert skin[index == 1].mean() > 0.97
    assert skin[forearm].mean() < 0.1
