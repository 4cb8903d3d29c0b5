"""Export to engines: a short animation written as glTF and read back by Blender's own glTF
importer gives the same evaluated skin on every frame (0.1 mm); FBX round-trips the armature,
the mesh, the corrective shape keys and the keyed frames."""

import numpy as np
import pytest

from blender_helpers import (  # noqa: F401 - fixtures
    addon,
    addon_zip,
    clear_scene,
    requires_bpy,
    rig,
    toy_packaged_file,
)

pytestmark = requires_bpy
TOL_MM = 0.1
FRAMES = (1, 4, 7)


@pytest.fixture
def bpy_clean(addon):
    import bpy

    clear_scene()
    yield bpy
    clear_scene()


def _animated_hand(bpy, addon, path):
    assert bpy.ops.nimble.add_hand(model_path=str(path), tissues={"skin"}) == {"FINISHED"}
    arm = bpy.context.view_layer.objects.active
    params, anim = rig(addon, "params"), rig(addon, "animation")
    rng = np.random.default_rng(5)
    params.set_hand_params(arm, beta=rng.normal(size=20))  # β must be baked in
    for f in FRAMES:
        params.set_hand_params(arm, theta=rng.normal(size=30) * 0.8)
        anim.keyframe_pose(arm, f)
    bpy.context.scene.frame_start, bpy.context.scene.frame_end = FRAMES[0], FRAMES[-1]
    return arm


def _world_vertices(bpy, obj):
    dg = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(dg)
    me = ev.to_mesh()
    try:
        co = np.empty(3 * len(me.vertices), dtype=np.float32)
        me.vertices.foreach_get("co", co)
        mw = np.array(ev.matrix_world)
        co = co.reshape(-1, 3).astype(np.float64) @ mw[:3, :3].T + mw[:3, 3]
    finally:
        ev.to_mesh_clear()
    return co


def _used(obj):
    """Indices of the vertices that faces use (the exporters drop loose ones)."""
    idx = np.empty(len(obj.data.loops), dtype=np.int32)
    obj.data.loops.foreach_get("vertex_index", idx)
    return np.unique(idx)


def _original_frames(bpy, arm, skin, frames):
    out = {}
    for f in frames:
        bpy.context.scene.frame_set(f)
        out[f] = _world_vertices(bpy, skin)[_used(skin)]
    return out


def _nearest(a, b):
    """For each row of a (n, 3), the index of the nearest row of b (m, 3)."""
    from scipy.spatial import cKDTree

    d, i = cKDTree(b).query(a)
    return i, d


@pytest.mark.parametrize("mode", ["KEYS", "FRAMES"])
def test_gltf_round_trip_matches_every_frame(bpy_clean, addon, toy_packaged_file, tmp_path,
                                             mode):
    bpy = bpy_clean
    arm = _animated_hand(bpy, addon, toy_packaged_file)
    skin = rig(addon, "util").hand_meshes(arm)["skin"]
    frames = list(range(FRAMES[0], FRAMES[-1] + 1))
    ref = _original_frames(bpy, arm, skin, frames)
    n_objects = len(bpy.data.objects)
    out = tmp_path / "hand.glb"
    assert bpy.ops.nimble.export(filepath=str(out), format="GLTF", correctives=mode) \
        == {"FINISHED"}
    assert out.is_file() and out.stat().st_size > 0
    assert len(bpy.data.objects) == n_objects  # the temporary copies are gone
    # the correctives matter in these poses: without them the skin is off by more than TOL
    arm.nimble.use_correctives = False
    bpy.context.scene.frame_set(FRAMES[-1])
    no_corr = _world_vertices(bpy, skin)[_used(skin)]
    assert np.abs(no_corr - ref[FRAMES[-1]]).max() * 1000 > TOL_MM
    clear_scene()
    bpy.ops.import_scene.gltf(filepath=str(out))
    # (the importer adds an unskinned icosphere as the bones' display shape)
    meshes = [o for o in bpy.context.scene.objects if o.type == "MESH" and o.find_armature()]
    assert len(meshes) == 1
    imported = meshes[0]
    assert imported.data.shape_keys is not None
    bpy.context.scene.frame_set(frames[0])
    mapping, dist = _nearest(_world_vertices(bpy, imported), ref[frames[0]])
    assert dist.max() * 1000 < TOL_MM
    assert len(np.unique(mapping)) == len(ref[frames[0]])  # every skin vertex came back
    worst = 0.0
    for f in frames:
        bpy.context.scene.frame_set(f)
        err = np.abs(_world_vertices(bpy, imported) - ref[f][mapping]).max() * 1000
        worst = max(worst, err)
    print(f"glTF round trip ({mode}): max {worst:.5f} mm over {len(frames)} frames")
    assert worst < TOL_MM


def test_fbx_round_trip(bpy_clean, addon, toy_packaged_file, tmp_path):
    bpy = bpy_clean
    arm = _animated_hand(bpy, addon, toy_packaged_file)
    skin = rig(addon, "util").hand_meshes(arm)["skin"]
    n_faces = len(skin.data.polygons)
    pose_keys = {kb.name + "_neg" for kb in skin.data.shape_keys.key_blocks
                 if kb.name.startswith("pose_")}
    out = tmp_path / "hand.fbx"
    assert bpy.ops.nimble.export(filepath=str(out), format="FBX") == {"FINISHED"}
    clear_scene()
    bpy.ops.import_scene.fbx(filepath=str(out), anim_offset=0.0)  # (its default shifts by 1)
    arms = [o for o in bpy.context.scene.objects if o.type == "ARMATURE"]
    meshes = [o for o in bpy.context.scene.objects if o.type == "MESH" and o.find_armature()]
    assert len(arms) == 1 and len(meshes) == 1
    import nimble_addon

    assert {b.name for b in arms[0].data.bones} == set(nimble_addon.BONE_NAMES)
    assert len(meshes[0].data.polygons) == n_faces
    keys = {kb.name for kb in meshes[0].data.shape_keys.key_blocks}
    assert pose_keys and pose_keys <= keys
    fcurves = rig(addon, "actions").fcurves_of(arms[0])
    assert fcurves is not None
    keyed = {round(k.co[0]) for fc in fcurves for k in fc.keyframe_points}
    assert set(range(FRAMES[0], FRAMES[-1] + 1)) <= keyed


def test_export_refuses_bad_input(bpy_clean, addon, toy_packaged_file, tmp_path):
    bpy = bpy_clean
    arm = _animated_hand(bpy, addon, toy_packaged_file)
    export = rig(addon, "export")
    before = sorted(o.name for o in bpy.data.objects), len(bpy.data.scenes)
    with pytest.raises(ValueError, match="format"):
        export.export_hand(arm, str(tmp_path / "x.obj"), "OBJ")
    with pytest.raises(ValueError, match="tissues"):
        export.export_hand(arm, str(tmp_path / "x.glb"), "GLTF", tissues=("muscle",))
    with pytest.raises(ValueError, match="correctives"):
        export.export_hand(arm, str(tmp_path / "x.glb"), "GLTF", correctives="SOME")
    assert (sorted(o.name for o in bpy.data.objects), len(bpy.data.scenes)) == before
    assert not list(tmp_path.iterdir())
