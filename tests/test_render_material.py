"""Skin, bone and muscle materials, presets and HDRI worlds, in a fresh Blender on the toy
model (tiny Cycles renders)."""

import pytest

from render_support import run_blender

CODE = r"""
import numpy as np, time
from nimble_hand.rendering import material as rmat, presets as rpresets, world as rworld
from nimble_hand.nimble_addon.hdri import hdri_names
from nimble_hand.rendering.scene import HandScene
from nimble_hand.rendering.batch import clear_scene
from nimble_hand.rendering import camera as rcam
import nimble_hand.nimble_addon as core

model = core.load_model(MODEL)
scene = bpy.context.scene
clear_scene(scene)
out = {}

# presets
applied = {}
for name in rpresets.preset_names():
    data = rpresets.apply_preset(scene, name)
    applied[name] = {
        "samples": scene.cycles.samples == data["cycles"]["samples"],
        "denoiser": scene.cycles.use_denoising and scene.cycles.denoiser == "OPENIMAGEDENOISE",
        "res": [scene.render.resolution_x, scene.render.resolution_y] == data["resolution"],
        "bounces": scene.cycles.max_bounces == data["cycles"]["max_bounces"],
        "view": scene.view_settings.view_transform == data["view_settings"]["view_transform"],
        "look": scene.view_settings.look == data["view_settings"]["look"],
    }
out["presets"] = applied

# HDRIs
worlds = {}
for name in hdri_names():
    w = rworld.setup_world(scene, name, rotation_deg=30.0, strength=2.0)
    env = w.node_tree.nodes["NIMBLE Environment"]
    worlds[name] = {"size": list(env.image.size), "world": scene.world.name,
                    "strength":
                        w.node_tree.nodes["NIMBLE Background"].inputs["Strength"].default_value,
                    "rot": w.node_tree.nodes["NIMBLE Mapping"].inputs["Rotation"].default_value[2]}
out["worlds"] = worlds

# skin wiring
hand = HandScene(scene, model=model, tissues=("skin", "muscle", "bone"), builder="mesh")
mat = hand.skin_material
nt = mat.node_tree
bsdf = nt.nodes["Skin BSDF"]

def upstream(socket, seen=None):
    seen = set() if seen is None else seen
    found = []
    for link in socket.links:
        n = link.from_node
        if n.name in seen:
            continue
        seen.add(n.name)
        found.append(n)
        for s in n.inputs:
            found += upstream(s, seen)
        if n.type == "GROUP":
            pass
    return found

def images(socket):
    return sorted((n.image.name, n.image.colorspace_settings.name) for n in upstream(socket)
                  if n.type == "TEX_IMAGE")

def types(socket):
    return sorted({n.type for n in upstream(socket)})

out["wiring"] = {
    "base": images(bsdf.inputs["Base Color"]),
    "base_types": types(bsdf.inputs["Base Color"]),
    "normal": images(bsdf.inputs["Normal"]),
    "normal_direct": bsdf.inputs["Normal"].links[0].from_node.type,
    "spec": images(bsdf.inputs["Specular IOR Level"]),
    "rough": images(bsdf.inputs["Roughness"]),
    "method": bsdf.subsurface_method,
    "ss_weight": bsdf.inputs["Subsurface Weight"].default_value,
    "radius": list(bsdf.inputs["Subsurface Radius"].default_value),
    "scale": bsdf.inputs["Subsurface Scale"].default_value,
    "ior": bsdf.inputs["IOR"].default_value,
    "bone_mats": [m.pass_index for m in hand.meshes["bone"].data.materials],
    "muscle_mats": len(hand.meshes["muscle"].data.materials),
}

# alpha changes the maps and the rendered colour
rpresets.apply_preset(scene, "preview", resolution=(48, 48), samples=4)
scene.cycles.use_denoising = False
rworld.setup_world(scene, "studio")
rcam.frame_hand(scene, hand.skin_points_world(), azimuth=-90, elevation=60)
def render_mean(path):
    scene.render.filepath = path
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    bpy.ops.render.render(write_still=True)
    img = bpy.data.images.load(path)
    px = np.array(img.pixels[:]).reshape(-1, 4)
    bpy.data.images.remove(img)
    return px[:, :3].mean(axis=0).tolist()
c0 = render_mean(TMP + "/a0.exr")
alpha = np.zeros(10); alpha[0] = 3.0; alpha[1] = -3.0
t0 = time.perf_counter(); hand.set_params(alpha=alpha); dt = time.perf_counter() - t0
delta = np.array(rmat.skin_delta_images(mat)["diffuse"].pixels[:]).reshape(-1, 4)[:, :3]
expected = model.textures(alpha)["diffuse"][0]
c1 = render_mean(TMP + "/a1.exr")
out["alpha"] = {"c0": c0, "c1": c1, "update_s": dt, "delta_absmax": float(np.abs(delta).max())}
# the maps the shader forms equal model.textures(alpha)
space = model.textures_space["diffuse"]
mean = np.array(nt.nodes["diffuse mean"].image.pixels[:]).reshape(space.size + (4,))[::-1, :, :3]
d = delta.reshape(space.basis.shape[1:3] + (3,))[::-1]
formed = np.clip(mean + core.model.upsample_bilinear(d, *space.size), 0, 1)
out["alpha"]["map_err"] = float(np.abs(formed - expected).max())

# the camera's OpenCV matrices agree with Blender's projection for any aspect ratio
from bpy_extras.object_utils import world_to_camera_view
from mathutils import Vector
from nimble_hand.nimble_addon import dataset as ds
proj_err = {}
for w, h, shift in ((64, 40, (0.0, 0.0)), (40, 64, (0.1, -0.05)), (50, 50, (0.0, 0.2))):
    scene.render.resolution_x, scene.render.resolution_y = w, h
    cam = rcam.frame_hand(scene, hand.skin_points_world(), azimuth=30, elevation=20, focal_mm=35)
    cam.data.shift_x, cam.data.shift_y = shift
    bpy.context.view_layer.update()
    K, w2c = rcam.camera_matrices(scene)
    pts = hand.joints_world()
    uv, _ = ds.project(pts, K, w2c)
    ref = []
    for p in pts:
        c = world_to_camera_view(scene, cam, Vector(p))
        ref.append([c.x * w - 0.5, (1 - c.y) * h - 0.5])
    proj_err[f"{w}x{h}"] = float(np.abs(uv - np.array(ref)).max())
out["proj_err"] = proj_err
cam.data.shift_x = cam.data.shift_y = 0.0

# x-ray / cutaway switch the transparency factors
for mode in ("xray", "cutaway", "skin"):
    hand.set_view(mode)
    out.setdefault("views", {})[mode] = [nt.nodes["xray"].outputs[0].default_value,
                                         nt.nodes["cutaway"].outputs[0].default_value]
print(json.dumps(out))
"""


@pytest.fixture(scope="module")
def result(toy_official_folder, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("mat")
    code = f"MODEL = {str(toy_official_folder)!r}\nTMP = {str(tmp)!r}\n" + CODE
    res, data = run_blender(code)
    assert res.returncode == 0 and data is not None, res.stdout[-3000:] + res.stderr[-3000:]
    return data


def test_presets_exist_and_apply(result):
    assert set(result["presets"]) >= {"preview", "final", "dataset"}
    for name, checks in result["presets"].items():
        assert all(checks.values()), (name, checks)


def test_hdris_load_as_worlds(result):
    assert set(result["worlds"]) >= {"studio", "outdoor", "interior"}
    for name, w in result["worlds"].items():
        # the synthetic maps are 1024 x 512, the photographed ones 512 x 256
        assert w["size"] in ([1024, 512], [512, 256]), name
        assert w["size"] == [1024, 512] or name not in ("studio", "outdoor", "interior")
        assert w["world"] == "NIMBLE World" and w["strength"] > 0
        assert w["rot"] == pytest.approx(0.5235988, abs=1e-6)


def test_skin_material_wiring(result):
    w = result["wiring"]
    assert [n for n, _ in w["base"]] == ["NIMBLE Hand skin diffuse delta",
                                          "NIMBLE Hand skin diffuse mean"]
    assert "GROUP" in w["base_types"]  # the sRGB decode after the PCA sum
    assert w["normal_direct"] == "NORMAL_MAP"
    assert [n for n, _ in w["normal"]] == ["NIMBLE Hand skin normal delta",
                                            "NIMBLE Hand skin normal mean"]
    assert all(cs == "Non-Color" for _, cs in w["normal"] + w["spec"])
    assert [n for n, _ in w["spec"]] == [n for n, _ in w["rough"]] == [
        "NIMBLE Hand skin spec delta", "NIMBLE Hand skin spec mean"]
    assert w["method"].startswith("RANDOM_WALK") and w["ss_weight"] == 1.0
    assert w["scale"] == pytest.approx(0.001)  # mm radii in a metre scene
    assert w["radius"][0] > w["radius"][1] > w["radius"][2]  # red scatters deepest
    assert w["ior"] == pytest.approx(1.4)
    assert w["bone_mats"] == list(range(1, 21)) and w["muscle_mats"] == 7


def test_alpha_changes_maps_and_rendered_colour(result):
    a = result["alpha"]
    assert a["delta_absmax"] > 0
    assert a["map_err"] < 1.01 / 510  # shader maps == model.textures(alpha) (8-bit mean)
    diff = max(abs(x - y) for x, y in zip(a["c0"], a["c1"]))
    assert diff > 1e-3, a
    # the update time (budget 100 ms) is measured by benchmarks/bench_alpha.py, not asserted


def test_camera_matrices_match_blender_for_any_aspect_and_shift(result):
    for size, err in result["proj_err"].items():
        assert err < 1e-3, (size, err)


def test_view_modes(result):
    v = result["views"]
    assert v["xray"][0] > 0 and v["xray"][1] == 0
    assert v["cutaway"] == [0.0, 1.0] and v["skin"] == [0.0, 0.0]


RIG_CODE = r"""
import numpy as np, time
ext.register()
from nimble_hand.rig.hand import add_hand
from nimble_hand.rig.util import hand_meshes
from nimble_hand.rendering import material as rmat
arm = add_hand(bpy.context, model_path=MODEL)
meshes = hand_meshes(arm)
arm.nimble.alpha = [0.5] * 10          # the α slider: builds the PCA skin on first use
mat = rmat.find_skin_material(meshes["skin"])
img = rmat.skin_delta_images(mat)["diffuse"]
img_name = img.name
before = np.array(img.pixels[:])
times = []
for k in range(5):
    t = time.perf_counter()
    arm.nimble.alpha = list(np.random.default_rng(k).normal(size=10))
    times.append(time.perf_counter() - t)
after = np.array(img.pixels[:])
state = {"mat": mat.name, "slots": [m.name for m in meshes["skin"].data.materials],
         "changed": float(np.abs(after - before).max()), "max_s": max(times)}
# save, reopen: the generated delta images come back blank; the load handler restores them
bpy.ops.wm.save_as_mainfile(filepath=BLEND)
bpy.ops.wm.open_mainfile(filepath=BLEND)
img = bpy.data.images[img_name]
state["reloaded_err"] = float(np.abs(np.array(img.pixels[:]) - after).max())
print(json.dumps(state))
"""


def test_rig_alpha_slider_updates_the_skin_maps(toy_official_folder, tmp_path):
    res, data = run_blender(f"MODEL = {str(toy_official_folder)!r}\n"
                            f"BLEND = {str(tmp_path / 'hand.blend')!r}\n" + RIG_CODE)
    assert data is not None, res.stdout[-2000:] + res.stderr[-2000:]
    assert data["slots"] == [data["mat"]]
    assert data["changed"] > 0
    assert data["reloaded_err"] < 1e-6
