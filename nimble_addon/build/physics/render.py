"""Side-by-side renders, LBS (left) vs LBS + correctives (right), for docs/images/.

``render_comparisons(model_path)`` poses the packaged model (numpy), writes the meshes to a
temporary .npz and renders each figure with the bpy module (Cycles CPU) in a child process:
``python -m nimble_addon.build.physics.render --child meshes.npz out.png lbs|cor`` (one
half each, then stitched).
Skin semi-transparent over opaque muscles (red) and bones (ivory), so muscle volume loss and
skin/muscle interpenetration show.
"""

import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[3]
IMAGES = ROOT / "docs" / "images"
#: figure -> (preset, camera direction in model coordinates (towards the camera), framing:
#: "hand" = the whole skin, "muscle" = the muscles (closer, for the thenar region))
FIGURES = {
    "correctives_fist.png": ("fist", (0.35, -1.0, -0.55), "hand"),
    "correctives_thumb_adduction.png": ("thumb_adduction", (0.1, -1.0, -0.7), "muscle"),
}


def _meshes(model, pose_aa):
    keep = model.all_pbs
    out = {}
    try:
        for side, pbs in (("lbs", np.zeros_like(keep)), ("cor", keep)):
            model.all_pbs = pbs
            o = model.forward(dtype=np.float64, pose_aa=pose_aa)
            out[f"{side}_skin"] = o.skin_v[0]
            out[f"{side}_muscle"] = o.muscle_v[0]
            out[f"{side}_bone"] = o.bone_v[0]
    finally:
        model.all_pbs = keep
    out["skin_f"], out["muscle_f"], out["bone_f"] = model.skin_f, model.muscle_f, model.bone_f
    return out


def render_comparisons(model_path, out_dir=IMAGES, size=(960, 480), samples=16):
    """Render every figure in FIGURES; returns {name: path relative to the repo}."""
    from ... import load_packaged

    model = load_packaged(model_path)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    done = {}
    for name, (preset, direction, focus) in FIGURES.items():
        if preset not in model.pose_presets:
            continue
        png = out_dir / name
        halves = []
        with tempfile.TemporaryDirectory() as tmp:
            f = Path(tmp) / "meshes.npz"
            np.savez(f, direction=np.asarray(direction, float),
                     size=np.asarray((size[0] // 2, size[1])), focus=np.array(focus),
                     samples=samples, **_meshes(model, model.pose_presets[preset]))
            for side in ("lbs", "cor"):
                half = Path(tmp) / f"{side}.png"
                proc = subprocess.run([sys.executable, "-m", "nimble_addon.build.physics.render",
                                       "--child", str(f), str(half), side], cwd=ROOT,
                                      capture_output=True, text=True)
                if proc.returncode != 0 or not half.is_file():
                    raise RuntimeError(f"render of {name} failed: {proc.stderr[-1500:]}")
                halves.append(_read_png(half))
        _write_png(png, np.concatenate(halves, axis=1))
        done[name] = str(png.relative_to(ROOT)) if png.is_relative_to(ROOT) else str(png)
    return done


def _read_png(path):
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB"))


def _write_png(path, rgb):
    from PIL import Image

    Image.fromarray(rgb).save(path)


def _child(npz, out_png, side):
    import bpy
    from mathutils import Vector

    from ... import MODEL_TO_BLENDER

    z = np.load(npz)
    M = MODEL_TO_BLENDER

    def tb(v):
        return v @ M[:3, :3].T + M[:3, 3]

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene

    def material(name, color, alpha=1.0, rough=0.5):
        mat = bpy.data.materials.new(name)
        mat.use_nodes = True
        bsdf = mat.node_tree.nodes.get("Principled BSDF")
        bsdf.inputs["Base Color"].default_value = (*color, 1.0)
        bsdf.inputs["Roughness"].default_value = rough
        bsdf.inputs["Alpha"].default_value = alpha
        return mat

    mats = {"skin": material("skin", (0.90, 0.66, 0.55), 0.35, 0.4),
            "muscle": material("muscle", (0.70, 0.08, 0.08), 1.0, 0.6),
            "bone": material("bone", (0.93, 0.89, 0.78), 1.0, 0.55)}
    d_model = z["direction"] / np.linalg.norm(z["direction"])
    direction = Vector(tb(d_model[None])[0].tolist()).normalized()
    pts = tb(z["lbs_skin"])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    extent = float((hi - lo).max())
    if str(z["focus"]) == "muscle":
        mp = tb(z["lbs_muscle"])
        lo, hi = mp.min(axis=0), mp.max(axis=0)
        view = 1.3 * float((hi - lo).max())
    else:
        view = extent
    centre = Vector((0.5 * (lo + hi)).tolist())
    for tissue in ("skin", "muscle", "bone"):
        me = bpy.data.meshes.new(f"{side}_{tissue}")
        v = tb(z[f"{side}_{tissue}"])
        me.from_pydata(v.tolist(), [], z[f"{tissue}_f"].tolist())
        me.update()
        me.shade_smooth()
        ob = bpy.data.objects.new(f"{side}_{tissue}", me)
        scene.collection.objects.link(ob)
        me.materials.append(mats[tissue])
    cam_data = bpy.data.cameras.new("camera")
    cam_data.lens = 50.0
    cam = bpy.data.objects.new("camera", cam_data)
    cam.location = centre + direction * ((2.1 if str(z["focus"]) == "muscle" else 1.8) * view)
    cam.rotation_euler = (-direction).to_track_quat("-Z", "Y").to_euler()
    scene.collection.objects.link(cam)
    scene.camera = cam
    for name, energy, rot in (("key", 3.5, (0.6, -0.2, 0.5)), ("fill", 1.5, (-0.9, 0.3, 2.5)),
                              ("under", 1.0, (3.0, 0.0, 0.0))):
        light = bpy.data.lights.new(name, "SUN")
        light.energy = energy
        ob = bpy.data.objects.new(name, light)
        ob.rotation_euler = rot
        scene.collection.objects.link(ob)
    world = bpy.data.worlds.new("world")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.16, 0.17, 0.19, 1.0)
    scene.world = world
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = int(z["samples"])
    scene.cycles.use_denoising = True
    scene.cycles.transparent_max_bounces = 24
    scene.cycles.max_bounces = 6
    scene.render.threads_mode = "FIXED"
    scene.render.threads = 1
    scene.render.resolution_x, scene.render.resolution_y = (int(s) for s in z["size"])
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = str(Path(out_png).resolve())
    bpy.ops.render.render(write_still=True)


if __name__ == "__main__":
    if len(sys.argv) >= 5 and sys.argv[1] == "--child":
        _child(sys.argv[2], sys.argv[3], sys.argv[4])
    else:
        print("usage: python -m nimble_addon.build.physics.render --child meshes.npz out.png "
              "lbs|cor")
