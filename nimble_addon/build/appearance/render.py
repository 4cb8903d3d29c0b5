"""Render the light vs dark skin comparison (docs/images/appearance_light_dark.png) with bpy.

    python -m nimble_addon.build.appearance.render
        [--textures build_cache/appearance/<key>/textures.npz]
        [--out docs/images/appearance_light_dark.png] [--samples 16]

Four hands on the template skin (UVs from the mesh): the population's lightest and darkest
hands (their PCA coefficients, found by least squares), each seen from the dorsum and from the
palm. The material is the add-on's own skin material (``rendering/material.py``:
Principled BSDF, Base Color <- diffuse decoded from sRGB, Normal Map (tangent, UV) <- normal,
spec -> specular level / roughness) when it can be imported, else a minimal Principled BSDF
with the same wiring. Cycles on the CPU, few samples, denoised.
"""

import argparse
import json
import sys
import types
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[3]


def _textures(path):
    from ...model import TextureSpace

    with np.load(path) as z:
        return {m: TextureSpace(mean=z[f"tex_{m}_mean"].astype(np.float32),
                                basis=z[f"tex_{m}_basis"].astype(np.float32),
                                std=z[f"tex_{m}_std"].astype(np.float64))
                for m in ("diffuse", "normal", "spec")}


def fit_alpha(textures, target_maps, mask, n_texels=60000, seed=0):
    """Least-squares α (10,) reproducing ``target_maps`` {map: (H, W, 3)} on skin texels."""
    from .builder import sample_texels

    rng = np.random.default_rng(seed)
    rr, cc = np.nonzero(mask)
    pick = rng.choice(len(rr), min(n_texels, len(rr)), replace=False)
    rr, cc = rr[pick], cc[pick]
    rows_a, rows_b = [], []
    for m in ("diffuse", "normal", "spec"):
        sp_ = textures[m]
        base = sample_texels(sp_, rr, cc, np.zeros((1, 10)), clip=False)[0]
        cols = []
        for k in range(10):
            e = np.zeros((1, 10))
            e[0, k] = 1.0
            cols.append((sample_texels(sp_, rr, cc, e, clip=False)[0] - base).ravel())
        rows_a.append(np.stack(cols, 1))
        rows_b.append((target_maps[m][rr, cc] - base).ravel())
    a, *_ = np.linalg.lstsq(np.vstack(rows_a[:1]), np.concatenate(rows_b[:1]), rcond=None)
    return a


def _load_extension():
    import importlib.util

    if "nimble_hand" in sys.modules:
        return sys.modules["nimble_hand"]
    spec = importlib.util.spec_from_file_location("nimble_hand", ROOT / "__init__.py",
                                                  submodule_search_locations=[str(ROOT)])
    mod = importlib.util.module_from_spec(spec)
    sys.modules["nimble_hand"] = mod
    spec.loader.exec_module(mod)
    return mod


def _mesh_object(bpy, mesh, name, rot, offset):
    v = (mesh.verts - mesh.joints[0]) @ rot.T  # hand frame -> Blender (z up, camera at -y)
    v = v / 1000.0 + offset
    used = np.unique(mesh.faces)
    remap = -np.ones(len(v), np.int64)
    remap[used] = np.arange(len(used))
    me = bpy.data.meshes.new(name)
    me.from_pydata(v[used].tolist(), [], remap[mesh.faces].tolist())
    uvl = me.uv_layers.new(name="UVMap")
    uvl.data.foreach_set("uv", mesh.uv[mesh.uv_f].reshape(-1).astype(np.float32))
    me.polygons.foreach_set("use_smooth", np.ones(len(me.polygons), bool))
    me.update()
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def _fallback_material(bpy, textures, alpha, name):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    bsdf = nt.nodes["Principled BSDF"]
    maps = {m: textures[m].evaluate(alpha[None])[0] for m in textures}
    nodes = {}
    for m, img in maps.items():
        h, w, _ = img.shape
        im = bpy.data.images.new(f"{name} {m}", w, h, alpha=False, float_buffer=True)
        px = np.ones((h, w, 4), np.float32)
        px[..., :3] = img[::-1]
        im.pixels.foreach_set(px.ravel())
        im.colorspace_settings.name = "sRGB" if m == "diffuse" else "Non-Color"
        t = nt.nodes.new("ShaderNodeTexImage")
        t.image = im
        nodes[m] = t
    nt.links.new(nodes["diffuse"].outputs["Color"], bsdf.inputs["Base Color"])
    nm = nt.nodes.new("ShaderNodeNormalMap")
    nm.space = "TANGENT"
    nm.uv_map = "UVMap"
    nt.links.new(nodes["normal"].outputs["Color"], nm.inputs["Color"])
    nt.links.new(nm.outputs["Normal"], bsdf.inputs["Normal"])
    return mat


def render(textures, mesh, alphas, out, samples=16, size=(1600, 640)):
    import bpy

    from .anatomy import HandFrame

    scene = bpy.context.scene
    for ob in list(bpy.data.objects):
        bpy.data.objects.remove(ob)
    frame = HandFrame.from_joints(mesh.joints)
    used_material = "fallback Principled BSDF"
    try:
        ext = _load_extension()
        rmat = sys.modules.get("nimble_hand.rendering.material") or __import__(
            "nimble_hand.rendering.material", fromlist=["material"])
        used_material = "rendering/material.py build_skin_material"
    except Exception as exc:  # noqa: BLE001
        print("material module unavailable:", exc)
        rmat, ext = None, None
    xs = (-0.3, -0.1, 0.1, 0.3)
    views = [("light", "dorsum"), ("light", "palm"), ("dark", "dorsum"), ("dark", "palm")]
    for (tone, side), x in zip(views, xs):
        # fingers up (+z); the viewed side faces the camera (-y)
        toward = -frame.n if side == "dorsum" else frame.n
        right = np.cross(-toward, frame.f)  # x = y × z: a proper rotation (no mirror)
        rot = np.stack([right, -toward, frame.f])  # rows: Blender x, y, z in model coordinates
        ob = _mesh_object(bpy, mesh, f"{tone} {side}", rot, np.array([x, 0.0, -0.09]))
        alpha = alphas[tone]
        if rmat is not None:
            model = types.SimpleNamespace(has_textures=True, textures_space=textures)
            mat = rmat.build_skin_material(
                model, f"{tone} {side} skin", uv_map="UVMap", alpha=alpha
            )
        else:
            mat = _fallback_material(bpy, textures, alpha, f"{tone} {side} skin")
        ob.data.materials.append(mat)
    cam_data = bpy.data.cameras.new("cam")
    cam_data.type = "ORTHO"
    cam_data.ortho_scale = 0.82
    cam = bpy.data.objects.new("cam", cam_data)
    cam.location = (0.0, -1.0, 0.0)
    cam.rotation_euler = (np.pi / 2, 0, 0)
    scene.collection.objects.link(cam)
    scene.camera = cam
    try:
        from nimble_hand.rendering import world as rworld

        rworld.setup_world(scene, "studio", strength=1.0)
    except Exception as exc:  # noqa: BLE001
        print("no HDRI world:", exc)
        w = bpy.data.worlds.new("w")
        w.use_nodes = True
        w.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.6
        scene.world = w
    sun = bpy.data.lights.new("key", "SUN")
    sun.energy = 3.0
    sun.angle = 0.2
    key = bpy.data.objects.new("key", sun)
    key.rotation_euler = (np.radians(60), np.radians(-25), np.radians(-20))
    scene.collection.objects.link(key)
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.cycles.use_denoising = True
    scene.render.threads_mode = "FIXED"
    scene.render.threads = 2
    scene.render.resolution_x, scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = "AgX"
    scene.render.filepath = str(out)
    scene.render.image_settings.file_format = "PNG"
    bpy.ops.render.render(write_still=True)
    del ext
    return used_material


def main(argv=None):
    import time
    import warnings

    warnings.filterwarnings("ignore")
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--textures", default=None)
    p.add_argument("--out", default=str(ROOT / "docs" / "images" / "appearance_light_dark.png"))
    p.add_argument("--samples", type=int, default=16)
    args = p.parse_args(argv)
    from .builder import latest_cache_dir
    from .mesh_inputs import load_skin_mesh
    from .raster import chart_mask

    cdir = Path(args.textures).parent if args.textures else latest_cache_dir()
    textures = _textures(args.textures or cdir / "textures.npz")
    mesh = load_skin_mesh()
    people = json.loads((cdir / "population.json").read_text())
    mel = [p["melanin"] for p in people]
    H = textures["diffuse"].size[0]
    mask = chart_mask(mesh.uv, mesh.uv_f, H)
    alphas = {}
    for tone, i in (("light", int(np.argmin(mel))), ("dark", int(np.argmax(mel)))):
        with np.load(cdir / f"hand_{i:03d}.npz") as z:
            target = {m: z[m].astype(np.float32) for m in ("diffuse", "normal", "spec")}
        alphas[tone] = fit_alpha(textures, target, mask)
        print(tone, "hand", i, people[i]["fitzpatrick"], "alpha", np.round(alphas[tone], 2))
    t = time.time()
    used = render(textures, mesh, alphas, args.out, samples=args.samples)
    info = {"out": args.out, "material": used, "seconds": round(time.time() - t, 1),
            "alphas": {k: v.round(3).tolist() for k, v in alphas.items()}}
    print(json.dumps(info))
    (cdir / "render.json").write_text(json.dumps(info, indent=1))


if __name__ == "__main__":
    main()
